"""Controller schemas (``control:`` section): the PD bottom layer and the MPC layer."""

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from flexctl.config.base import NonNegJointVec, PositiveFinite, PosJointVec, StrictModel, settings_model
from flexctl.control.settings import EstimatorSettings, TrackingSettings

__all__ = ["PDConfig", "EstimatorConfig", "MPCConfig", "BaselinesConfig", "TrackingConfig", "ControlConfig"]

ScalarOrVec6 = PositiveFinite | PosJointVec  # one value per joint (checked against the robot)


class PDConfig(StrictModel):
    """Joint PD (paper eq. 14), ``tau = -Kp (theta - theta_set) - Kd theta'``.

    Gains default to the bandwidth rule of docs/control.md: ``Kp = Jeff w^2``,
    ``Kd = 2 zeta Jeff w`` with ``Jeff = J + diag H(q at the first waypoint)``.
    Explicit ``kp``/``kd`` override the rule.
    """

    w_rad_s: PositiveFinite = 30.0
    zeta: PositiveFinite = 1.0
    kp: PosJointVec | None = None
    kd: NonNegJointVec | None = None
    torque_limit_nm: PosJointVec | None = None

    @model_validator(mode="after")
    def _check(self) -> "PDConfig":
        if (self.kp is None) != (self.kd is None):
            raise ValueError("give both kp and kd (explicit gains) or neither (bandwidth rule)")
        return self


EstimatorConfig = settings_model(EstimatorSettings, "EstimatorConfig", __name__)
"""``control.mpc.estimator``: :class:`flexctl.control.settings.EstimatorSettings` (fields defined there)."""


class MPCConfig(StrictModel):
    """Set-point MPC (paper eq. 13) over the PD-controlled flexible-joint arm."""

    np_: Annotated[int, Field(ge=1, le=200, alias="np")] = 30
    nc: Annotated[int, Field(ge=1, le=50)] = 5
    q_weight: ScalarOrVec6 = 1.0
    r_weight: ScalarOrVec6 = 1.0e-3
    setpoint_bounds_deg: Annotated[list[float], Field(min_length=2, max_length=2)] = [-180.0, 180.0]
    rate_limit_rad_s: ScalarOrVec6 | None = None
    on_failure: Literal["hold", "error"] = "hold"
    move_blocking: Literal["offset", "setpoint"] = Field(
        "offset", description="What is held from nc on: the set point's offset from the target "
                              "('offset', default) or the set point itself ('setpoint', paper eq. 13d)")
    estimator: EstimatorConfig = EstimatorConfig()

    model_config = StrictModel.model_config | {"populate_by_name": True}

    @property
    def np(self) -> int:
        """The prediction horizon ``np`` (stored as ``np_``: ``np`` names numpy in Python code)."""
        return self.np_

    @model_validator(mode="after")
    def _check(self) -> "MPCConfig":
        if self.nc > self.np_:
            raise ValueError(f"nc ({self.nc}) must not exceed np ({self.np_})")
        lo, hi = self.setpoint_bounds_deg
        if not lo < hi:
            raise ValueError(f"setpoint_bounds_deg must be [low, high] with low < high, got {self.setpoint_bounds_deg}")
        return self


class BaselinesConfig(StrictModel):
    """Settings of the model-based PD baselines (docs/control.md, "Baselines")."""

    reference_timing: Literal["mid_sample", "sample_instant"] = Field(
        "mid_sample", description="Where in each held sample the reference is evaluated: the middle of "
                                  "the hold (default, compensates the zero-order hold) or its start")
    integral_gain_per_s: Annotated[float, Field(ge=0.0, le=1e4, allow_inf_nan=False)] = Field(
        5.0, description="feedforward-i: integral gain k_I on the measured link error (1/s)")
    integral_bound_rad: PositiveFinite = Field(
        0.05, description="feedforward-i: anti-windup clamp of each joint's integral state (rad)")
    torque_feedback_gain: Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)] = Field(
        0.5, description="torque-feedback: K_T, motor torque added per N m of measured spring-torque error")


TrackingConfig = settings_model(TrackingSettings, "TrackingConfig", __name__, doc="""Strategy ``hierarchical-ff``: the MPC correcting the flatness feed-forward (docs/control.md).

Horizons, weights and bounds come from ``control.mpc``; this section sets its filter, its
start-up and its trust (fields defined in :class:`flexctl.control.settings.TrackingSettings`).
""")


class ControlConfig(StrictModel):
    pd: PDConfig = PDConfig()
    mpc: MPCConfig = MPCConfig()
    baselines: BaselinesConfig = BaselinesConfig()
    mpc_ff: TrackingConfig = TrackingConfig()
    strategies: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="Settings of registered strategies that declare their own (flexctl strategies), by strategy "
                    "name; validated against that strategy's settings when it is built and by flexctl check")
