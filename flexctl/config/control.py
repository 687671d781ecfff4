"""Controller schemas (``control:`` section): the PD bottom layer and the MPC layer."""

from typing import Annotated, Literal

from pydantic import Field, model_validator

from flexctl.config.base import NonNegJointVec, NonNegativeFinite, PositiveFinite, PosJointVec, StrictModel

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


class EstimatorConfig(StrictModel):
    """State estimate fed to the MPC (see docs in flexctl.control.estimator)."""

    kind: Literal["kalman", "none"] = "kalman"
    angle_noise_std_rad: PositiveFinite = 5.8e-4
    velocity_noise_std_rad_s: PositiveFinite = 1.0e-3
    process_accel_std_rad_s2: PositiveFinite = 0.05
    bias_walk_std_rad: PositiveFinite = 1.0e-3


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


class TrackingConfig(StrictModel):
    """Strategy ``hierarchical-ff``: the MPC correcting the flatness feed-forward (docs/control.md).

    Horizons, weights and bounds come from ``control.mpc``; this section sets its filter.
    """

    disturbance: Literal["torque", "measurement_offset"] = Field(
        "torque", description="What the filter assumes a persistent mismatch is: torques on the links and "
                              "motors (default: model error, loads, a real displacement) or offsets on the "
                              "measured angles (a miscalibrated sensor, the paper's assumption)")
    angle_noise_std_rad: PositiveFinite = Field(
        5.8e-4, description="Angle noise the filter assumes (rad, std): the sensor's (uniform +-1e-3 rad has "
                            "std 1e-3/sqrt(3)). The noise/response trade-off is left to the adaptation below")
    velocity_noise_std_rad_s: PositiveFinite = 1.0e-3
    process_accel_std_rad_s2: PositiveFinite = 0.05
    torque_walk_std_nm: PositiveFinite = Field(
        1.0e-3, description="Random-walk step of the torque states per sample while the innovations look like "
                            "noise (N m)")
    offset_walk_std_rad: PositiveFinite = 1.0e-3
    gate_sigma: Annotated[float, Field(gt=1.0, le=1e6, allow_inf_nan=False)] = 6.0
    alias_link_modes: bool = Field(
        True, description="Where a link's spring mode is above the sample's Nyquist frequency (the wrist), assume "
                          "its measured speed carries ringing of angle-noise amplitude (docs/control.md)")
    adaptive: bool = Field(
        True, description="Torque prior: raise the torque states' covariance while the innovations show a jump "
                          "or a persistent bias (docs/control.md); false keeps the fixed random walk")
    jump_threshold: Annotated[float, Field(gt=1.0, le=1e6, allow_inf_nan=False)] = Field(
        9.0, description="Per-joint mean squared normalised innovation that counts as a jump")
    jump_cap_rad: PositiveFinite = Field(
        1.0e-3, description="A jump raises a torque's std at once to Kp times this (rad of PD deflection)")
    jump_refractory_s: PositiveFinite = Field(
        1.0, description="A joint's next jump counts only this long after its last (s): a wrong model keeps "
                         "innovations large, and re-opening the covariance every sample destabilises the loop")
    bias_time_s: PositiveFinite = Field(1.0, description="Time constant of the averaged signed innovation (s)")
    bias_sigma: PositiveFinite = Field(
        4.5, description="Averaged innovation beyond this many of its own standard deviations counts as a bias")
    bias_cap_nm: PositiveFinite = Field(0.3, description="Under a persistent bias a torque's std may grow up to this (N m)")
    max_growth: Annotated[float, Field(ge=1.0, le=1e6, allow_inf_nan=False)] = Field(
        100.0, description="Largest factor on a torque variance per sample under a persistent bias")
    sensor_noise: Literal["declared", "estimated"] = Field(
        "declared", description="The filter's measurement noise: the run's declared sensing (noise std, encoder "
                                "counts with differenced speeds; 'declared', default), the estimation below only "
                                "where nothing is declared; or always estimated ('estimated', hierarchical-ff-v1)")
    rounding_corr_samples: Annotated[float, Field(ge=1.0, le=1e3, allow_inf_nan=False)] = Field(
        4.0, description="Correlation time (samples) the filter gives an encoder's rounding error: its variance "
                         "c^2/12 is taken this many times (the error stays while the angle stays in a count)")
    delay_model: bool = Field(
        True, description="With a declared compute delay: evaluate the feed-forward a delay later and predict with "
                          "the corrections in flight as states of the MPC model (docs/control.md)")
    rest_start: bool = Field(
        True, description="Start the filter at the measured rest state: a spring deflection different from the "
                          "plan's is a spring torque error (docs/control.md)")
    rest_prior_rad: PositiveFinite = Field(
        1.0e-4, description="Deflection difference (rad) the first sample must resolve to be believed at the start: "
                            "its weight is prior^2 / (prior^2 + 2 angle noise variance)")
    startup_ramp_s: NonNegativeFinite = Field(
        0.3, description="The corrections are phased in linearly over this time from the start (s)")
    trust: bool = Field(
        True, description="Do no harm: scale the corrections down while the measured terminal deviation is larger "
                          "than the feed-forward's alone would have been (docs/control.md)")
    trust_time_s: PositiveFinite = Field(0.5, description="Averaging time and rate of the trust (s)")
    trust_floor: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.05, description="Smallest trust: the corrections never vanish entirely, so the comparison goes on")
    adapt_noise: bool = Field(
        True, description="Believe a sensor quieter than stated: estimate each measured angle's noise from its "
                          "roughness, between noise_floor_rel of the stated noise and the stated noise "
                          "(docs/control.md)")
    noise_time_s: PositiveFinite = Field(0.5, description="Averaging time of the innovation power (s)")
    noise_floor_rel: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        0.01, description="Smallest angle noise std the filter assumes, as a fraction of the stated one")
    speed_noise_max_rel: Annotated[float, Field(ge=1.0, le=1e6, allow_inf_nan=False)] = Field(
        100.0, description="Measured speeds rougher than this many times the stated speed noise (std) are "
                           "taken at their own roughness (e.g. speeds differenced from an encoder)")
    rotor_inertia: bool = Field(
        True, description="Also estimate each rotor inertia's error, a motor torque along the planned motor "
                          "acceleration (docs/control.md)")
    rotor_inertia_std_rel: PositiveFinite = Field(
        0.5, description="Prior std of the rotor inertia errors, as a fraction of the nominal rotor inertia")
    rotor_inertia_walk_rel: NonNegativeFinite = Field(
        0.0, description="Random-walk step of the rotor inertia errors per sample, as a fraction of the nominal")


class ControlConfig(StrictModel):
    pd: PDConfig = PDConfig()
    mpc: MPCConfig = MPCConfig()
    baselines: BaselinesConfig = BaselinesConfig()
    mpc_ff: TrackingConfig = TrackingConfig()
