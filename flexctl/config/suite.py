"""Generated scenario suites (``suite:`` section) for ``flexctl suite`` and ``flexctl tune``.

A suite is two disjoint splits of generated scenarios, ``train`` (tuning) and ``test``
(judging). Scenario ``i`` of split ``k`` (0 train, 1 test) is drawn from
``numpy.random.SeedSequence(seed, spawn_key=(k, i))`` alone: a trajectory (random
waypoints within a fraction of each joint's limits, a speed limit, the exact
time-optimal segment times, then a hold), a simulated arm (distributions over the
``plant:`` parameters, as in ``robust:``), sensing (noise, encoder, compute delay) and
at most one physical disturbance (docs/suite.md)::

    suite:
      seed: 0
      train: 50
      test: 100
      plant:
        stiffness_scale: {uniform: [0.5, 2.0]}
      sensing: {noise_probability: 0.3, encoder_probability: 0.3, delay_probability: 0.3}
      disturbance: {probability: 0.33}
"""

from typing import Annotated, Literal

from pydantic import Field, model_validator

from flexctl.config.base import NonNegativeFinite, PositiveFinite, StrictModel
from flexctl.config.limits import MAX_DURATION_S, MAX_SEED
from flexctl.config.plant import Distribution, RobustParameters

__all__ = ["SuiteConfig", "SuiteTrajectory", "SuiteSensing", "SuiteDisturbance", "DISTURBANCE_KINDS",
           "DEFAULT_PLANT_BOX", "SPLITS"]

Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
SPLITS = ("train", "test")
"""The two splits, in spawn-key order (``train`` = 0, ``test`` = 1)."""

DISTURBANCE_KINDS = ("external_torque", "state_step", "payload")

DEFAULT_PLANT_BOX = {"stiffness_scale": {"uniform": [0.5, 2.0]}, "link_mass_scale": {"uniform": [0.8, 1.2]},
                     "motor_inertia_scale": {"uniform": [0.7, 1.5]},
                     "viscous_friction_nm_s_rad": {"uniform": [0.0, 1.0]},
                     "spring_damping_nm_s_rad": {"uniform": [0.0, 10.0]}}
"""The default simulated-arm box: the design box of docs/robustness.md plus spring damping."""


def _positive(d: Distribution, name: str) -> None:
    if d.support()[0] <= 0:
        raise ValueError(f"{name}: must stay > 0; its lowest draw would be {d.support()[0]:g}")


class SuiteTrajectory(StrictModel):
    """How a scenario's target is drawn.

    Attributes
    ----------
    limit_fraction : float
        Waypoints are uniform within this fraction of each joint's range
        (``robot.joints[*].limits_deg``) about its middle.
    min_travel_deg : float
        Redraw (up to 100 times, same stream) while no joint travels this far between
        two neighbouring waypoints (so that every scenario is a motion).
    v_max_rad_s : Distribution
        The speed limit of the planning problem (one value for all joints).
    hold_s : float
        Simulated time after the motion's end, the target holding its last point, so
        that settling and ringing count.
    """

    limit_fraction: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = 0.2
    min_travel_deg: NonNegativeFinite = 5.0
    v_max_rad_s: Distribution = Distribution(uniform=[0.75, 2.0])
    hold_s: Annotated[float, Field(ge=0.0, le=MAX_DURATION_S, allow_inf_nan=False)] = 2.0

    @model_validator(mode="after")
    def _check(self) -> "SuiteTrajectory":
        _positive(self.v_max_rad_s, "v_max_rad_s")
        return self


class SuiteSensing(StrictModel):
    """Sensing and computing of a scenario: each part present with its probability.

    Noise is uniform on every measured angle (Case 1) with an amplitude drawn from
    ``noise_amplitude_rad``; an encoder quantises every angle with one of
    ``encoder_counts`` (velocities differenced); a compute delay drawn from
    ``delay_s`` holds each set point that long before it acts.
    """

    noise_probability: Probability = 0.3
    noise_amplitude_rad: Distribution = Distribution(uniform=[2.0e-4, 1.0e-3])
    encoder_probability: Probability = 0.3
    encoder_counts: Annotated[list[Annotated[int, Field(ge=64, le=2 ** 24)]],
                              Field(min_length=1, max_length=32)] = [1024, 4096, 16384, 65536]
    delay_probability: Probability = 0.3
    delay_s: Distribution = Distribution(uniform=[0.0, 0.02])

    @model_validator(mode="after")
    def _check(self) -> "SuiteSensing":
        _positive(self.noise_amplitude_rad, "noise_amplitude_rad")
        lo, hi = self.delay_s.support()
        if lo < 0 or hi > 1.0:
            raise ValueError(f"delay_s: draws must lie in [0, 1] s; the distribution spans [{lo:g}, {hi:g}]")
        return self


class SuiteDisturbance(StrictModel):
    """At most one physical disturbance per scenario, present with ``probability``.

    Its kind is uniform over ``kinds``; it starts at a uniform fraction
    ``start_fraction`` of the motion. ``torque_scale`` multiplies
    ``cases.external_torque.torque_nm`` (sign included); ``torque_duration_s`` is
    its length; ``state_step_rad`` the true-state step of every joint; ``payload_kg``
    the mass picked up.
    """

    probability: Probability = 1.0 / 3.0
    kinds: Annotated[list[Literal["external_torque", "state_step", "payload"]],
                     Field(min_length=1, max_length=3)] = list(DISTURBANCE_KINDS)
    start_fraction: Annotated[list[Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]],
                              Field(min_length=2, max_length=2)] = [0.1, 0.9]
    torque_scale: Distribution = Distribution(uniform=[-1.0, 1.0])
    torque_duration_s: Distribution = Distribution(uniform=[0.2, 1.0])
    state_step_rad: Distribution = Distribution(uniform=[-0.005, 0.005])
    payload_kg: Distribution = Distribution(uniform=[0.5, 2.0])

    @model_validator(mode="after")
    def _check(self) -> "SuiteDisturbance":
        lo, hi = self.start_fraction
        if not lo <= hi:
            raise ValueError(f"start_fraction must be [low, high] with low <= high, got {self.start_fraction}")
        _positive(self.torque_duration_s, "torque_duration_s")
        if self.payload_kg.support()[0] < 0:
            raise ValueError("payload_kg: a picked-up mass must be >= 0")
        return self


class SuiteConfig(StrictModel):
    """A generated suite: seed, split sizes, and what each scenario draws.

    Attributes
    ----------
    seed : int
        Root seed of both splits.
    train, test : int
        Scenarios in each split (``--scenarios`` overrides the one a command uses).
    include : list of str
        Named scenarios added to the test split: ``paper`` is the config's own
        scenario (its target, ``plant:``, no disturbance, exact sensing).
    plant : RobustParameters
        Distributions of the simulated arm (default :data:`DEFAULT_PLANT_BOX`).
    eps_mm2 : float
        Floor added to every terminal SSE before ratios are taken (mm^2): below about
        1e-4 mm^2 differences are numerically meaningless.
    diverged_above_mm : float
        A run whose terminal point strays further from the target counts as diverged.
    divergence_cost_mm2 : float
        The SSE a diverged run counts as in ``tune``'s objective.
    settle_window_s : float
        The error at the end of the hold is the largest terminal error over this last
        stretch of the run (mm).
    """

    seed: Annotated[int, Field(ge=0, le=MAX_SEED)] = 0
    train: Annotated[int, Field(ge=1, le=100_000)] = 50
    test: Annotated[int, Field(ge=1, le=100_000)] = 100
    include: Annotated[list[Literal["paper"]], Field(max_length=1)] = []
    trajectory: SuiteTrajectory = SuiteTrajectory()
    plant: RobustParameters = RobustParameters.model_validate(DEFAULT_PLANT_BOX)
    sensing: SuiteSensing = SuiteSensing()
    disturbance: SuiteDisturbance = SuiteDisturbance()
    eps_mm2: PositiveFinite = 1.0e-4
    diverged_above_mm: PositiveFinite = 1000.0
    divergence_cost_mm2: PositiveFinite = 1.0e6
    settle_window_s: Annotated[float, Field(gt=0.0, le=MAX_DURATION_S, allow_inf_nan=False)] = 0.2
