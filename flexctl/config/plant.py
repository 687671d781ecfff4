"""How the simulated arm differs from the robot model (``plant:``) and its uncertainty (``robust:``).

The controllers (PD gain rule, MPC prediction model, state estimator, feed-forward)
always use the nominal robot of ``robot:``; ``plant:`` changes only the simulated
arm (docs/model.md, "Plant versus model"). Every default leaves the plant identical
to the robot. Scale factors and added terms are a scalar (all joints) or one value
per joint.

``robust:`` describes, for ``flexctl robust``, a distribution for any of the
``plant:`` parameters::

    robust:
      samples: 50
      seed: 0
      parameters:
        stiffness_scale: {uniform: [0.8, 1.25]}
        link_mass_scale: {normal: {mean: 1.0, std: 0.05}, per_joint: true}
"""

from typing import Annotated

from pydantic import Field, model_validator

from flexctl.config.base import NonNegJointVec, NonNegativeFinite, PositiveFinite, PosJointVec, StrictModel
from flexctl.config.sim import CaseName

__all__ = ["PlantConfig", "Distribution", "NormalParams", "RobustConfig", "PLANT_PARAMETERS",
           "SCALE_PARAMETERS"]

Scale = PositiveFinite | PosJointVec  # one value, or one per joint (checked against the robot)
Added = NonNegativeFinite | NonNegJointVec

SCALE_PARAMETERS = ("stiffness_scale", "link_mass_scale", "motor_inertia_scale")
"""Multiplicative parameters (must stay > 0)."""

PLANT_PARAMETERS = (*SCALE_PARAMETERS, "viscous_friction_nm_s_rad", "coulomb_friction_nm",
                    "spring_damping_nm_s_rad", "payload_kg")
"""The ``plant:`` parameters a ``robust:`` distribution may be given for (in draw order)."""


class PlantConfig(StrictModel):
    """The simulated arm relative to ``robot:`` (defaults: identical to it).

    Attributes
    ----------
    stiffness_scale : float or one float per joint
        Multiplies the joint stiffness K.
    link_mass_scale : float or one float per joint
        Multiplies each link's mass and its inertia tensor about its centre of mass
        (centre-of-mass positions unchanged).
    motor_inertia_scale : float or one float per joint
        Multiplies the reflected rotor inertia J.
    viscous_friction_nm_s_rad : float or one float per joint
        Viscous link friction added to the robot's (N m s/rad, on q').
    coulomb_friction_nm : float or one float per joint
        Coulomb link friction (N m), smoothed as ``Fc tanh(q' / coulomb_velocity_rad_s)``
        so that the right-hand side stays smooth for the integrator.
    coulomb_velocity_rad_s : float
        Smoothing velocity of the Coulomb term (rad/s): below it the friction torque
        is about proportional to the speed.
    spring_damping_nm_s_rad : float or one float per joint
        Spring damping added to the robot's (N m s/rad, on theta' - q').
    payload_kg : float
        A point mass at the terminal point (the origin of the last link frame),
        merged into the last link's mass, centre of mass and inertia.
    """

    stiffness_scale: Scale = 1.0
    link_mass_scale: Scale = 1.0
    motor_inertia_scale: Scale = 1.0
    viscous_friction_nm_s_rad: Added = 0.0
    coulomb_friction_nm: Added = 0.0
    coulomb_velocity_rad_s: PositiveFinite = 1.0e-3
    spring_damping_nm_s_rad: Added = 0.0
    payload_kg: NonNegativeFinite = 0.0

    @property
    def is_nominal(self) -> bool:
        """True when the plant equals the robot (every default)."""
        return self == PlantConfig()


class NormalParams(StrictModel):
    mean: float = Field(allow_inf_nan=False)
    std: NonNegativeFinite


class Distribution(StrictModel):
    """One parameter's distribution: exactly one of ``uniform: [lo, hi]`` or ``normal: {mean, std}``.

    ``per_joint: true`` draws each joint independently (6 values), otherwise one
    value for all joints. Normal draws of non-negative parameters (frictions, damping,
    payload) are clipped at 0; scale factors must stay clearly positive (checked).
    """

    uniform: Annotated[list[float], Field(min_length=2, max_length=2)] | None = None
    normal: NormalParams | None = None
    per_joint: bool = False

    @model_validator(mode="after")
    def _check(self) -> "Distribution":
        if (self.uniform is None) == (self.normal is None):
            raise ValueError("give exactly one of uniform: [low, high] or normal: {mean: ..., std: ...}")
        if self.uniform is not None:
            lo, hi = self.uniform
            if not lo <= hi:
                raise ValueError(f"uniform must be [low, high] with low <= high, got {self.uniform}")
        return self

    def support(self) -> tuple[float, float]:
        """Lower and (for uniform) upper bound of the draws; normal: mean -+ 5 std."""
        if self.uniform is not None:
            return float(self.uniform[0]), float(self.uniform[1])
        return self.normal.mean - 5 * self.normal.std, self.normal.mean + 5 * self.normal.std


class RobustParameters(StrictModel):
    """A distribution for any of the ``plant:`` parameters (unlisted ones keep their ``plant:`` value)."""

    stiffness_scale: Distribution | None = None
    link_mass_scale: Distribution | None = None
    motor_inertia_scale: Distribution | None = None
    viscous_friction_nm_s_rad: Distribution | None = None
    coulomb_friction_nm: Distribution | None = None
    spring_damping_nm_s_rad: Distribution | None = None
    payload_kg: Distribution | None = None

    @model_validator(mode="after")
    def _check(self) -> "RobustParameters":
        for name in SCALE_PARAMETERS:
            d = getattr(self, name)
            if d is not None and d.support()[0] <= 0:
                what = "low" if d.uniform is not None else "mean - 5 std"
                raise ValueError(f"{name}: a scale factor must stay > 0; {what} = {d.support()[0]:g}")
        for name in PLANT_PARAMETERS[len(SCALE_PARAMETERS):]:
            d = getattr(self, name)
            if d is not None and d.uniform is not None and d.uniform[0] < 0:
                raise ValueError(f"{name}: must be >= 0; uniform low = {d.uniform[0]:g}")
        if self.payload_kg is not None and self.payload_kg.per_joint:
            raise ValueError("payload_kg: a single point mass; per_joint is not allowed")
        return self

    def items(self) -> list[tuple[str, Distribution]]:
        """The given distributions in draw order."""
        return [(n, getattr(self, n)) for n in PLANT_PARAMETERS if getattr(self, n) is not None]


class RobustConfig(StrictModel):
    """Monte-Carlo over the plant parameters (``flexctl robust``).

    Attributes
    ----------
    samples : int
        Number of draws (``--samples`` overrides).
    seed : int
        Root seed: draw i uses ``numpy.random.SeedSequence(seed, spawn_key=(i,))``,
        so every strategy sees the same draws whatever the worker count.
    parameters : RobustParameters
        The distributions.
    cases : list of str
        ``cases:`` entries applied in every run as well (default none: the nominal run).
    diverged_above_mm : float
        A run that finishes but whose terminal point strays further than this from
        the target at some sample counts as diverged (as does one stopped by
        ``sim.angle_bound_deg``); its SSE is still recorded but left out of the statistics.
    """

    samples: Annotated[int, Field(ge=1, le=100000)] = 50
    seed: Annotated[int, Field(ge=0)] = 0
    parameters: RobustParameters = RobustParameters()
    cases: list[CaseName] = []
    diverged_above_mm: PositiveFinite = 50.0
