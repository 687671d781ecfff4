"""Bench settings, each defined once: the domain objects the bench's controller, guard, metrics
and bring-up programs take.

The config sections that set them (``hw.mpc``, ``hw.metrics``, ``hw.guard``,
``hw.calibrate``, ``hw.identify``) are generated from these dataclasses by
:func:`flexctl.config.base.settings_model`, so a setting has one default, one set of
bounds and one description, and the config-to-domain step is
``Settings.of(section)``. Cross-field rules live in ``__post_init__`` and are
checked when a config is validated.

This module imports only the standard library (and the stdlib-only
:mod:`flexctl.control.settings`): the config layer imports it at every command's start-up.
"""

from __future__ import annotations

from dataclasses import dataclass

from flexctl.control.settings import Settings, setting

__all__ = ["BenchMPCSettings", "MetricsSettings", "GuardSettings", "CalibrateSettings", "IdentifySettings"]


@dataclass(frozen=True)
class BenchMPCSettings(Settings):
    """The bench MPC over the servo model (see :mod:`flexctl.hw.strategies`).

    The simulation's MPC class with the servo model as its prediction model. Cost per
    joint: ``sum_m q (x(m) - r)^2 + speed_weight (x(m) - x(m-1))^2`` over ``np``
    predicted steps plus ``r_weight (u(m) - u(m-1))^2`` over ``nc`` moves; the predicted
    motion respects the model's rate limit (linear constraints). The input bias (servo
    calibration error, gravity sag) is learned from the sensors while the model is at
    rest (slower than ``bias_rest_deg_s``), with gain ``bias_gain`` per period, clamped
    to ``bias_limit_deg``; with an identified servo model (lag or dead time) and
    ``rest_step`` (the default) it is learned in whole steps at rest instead
    (``rest_step_*``, ``flexctl.hw.strategies``); with a deadband and
    ``landing`` (the default) the sensed joints are landed by a simulation of the
    deadband servo (``landing_*``, ``flexctl.hw.landing``).
    """

    np_: int = setting(25, "Prediction horizon (periods); written `np` in a config", ge=2, le=100, alias="np")
    nc: int = setting(5, "Control horizon (set-point moves), at most np", ge=1, le=20)
    q_weight: float = setting(1.0, "Weight of the predicted tracking error", gt=0.0)
    r_weight: float = setting(1.0e-3, "Weight of the set-point moves", ge=0.0)
    speed_weight: float = setting(30.0, "Weight of the predicted joint moves per period (decelerates before "
                                        "the target)", ge=0.0)
    bias_gain: float = setting(0.1, "Share of the innovation the input bias learns per period at rest",
                               ge=0.0, le=1.0)
    bias_rest_deg_s: float = setting(10.0, "The bias learns while the model is slower than this (deg/s)", gt=0.0)
    bias_limit_deg: float = setting(10.0, "Largest input bias (deg)", gt=0.0)
    bias_rest_measured_deg_s: float | None = setting(
        None, "Also require the measured joint slower than this before learning the bias (None: the "
              "model's speed only)", gt=0.0)
    bias_carry: float = setting(
        1.0, "At a new target the bias restarts from its persistent part, which moves this fraction of "
             "the way to the current bias (1: keep it all)", ge=0.0, le=1.0)
    path_margin_deg: float | None = setting(
        1.0, "With an identified servo model (lag or dead time): within a target segment the MPC's set "
             "point stays between its start and the set point holding the target, widened by this, and "
             "never moves back by more than this (no chatter by construction; None: only the joint "
             "limits bound it)", gt=0.0)
    path_back_deg: float = setting(
        4.5, "With path_margin_deg: the set point may back off, against the way to the target, by at "
             "most this from the farthest it has been (the braking a servo with a lag needs; the "
             "bench's aim is no reversal above 5 deg)", gt=0.0)
    drive_limit: bool = setting(
        True, "With an identified servo model (lag or dead time): keep each servo's predicted drive, "
               "gain times its error, inside the identified rate limit (the servo never saturates "
               "along the plan, so the linear model holds)")
    rest_step: bool = setting(
        True, "With an identified servo model (lag or dead time): learn the bias in whole steps at rest, "
              "each followed by a wait for the servo's answer, instead of bias_gain per period and the "
              "deadband re-signing")
    rest_step_model_deg_s: float = setting(2.0, "Rest step: the model must be slower than this", gt=0.0)
    rest_step_measured_deg_s: float = setting(
        3.0, "Rest step: the measured joint must be slower than this (over 5 periods)", gt=0.0)
    rest_step_tol_deg: float = setting(
        0.04, "Rest step: innovations smaller than this are left alone (sensor noise)", gt=0.0)
    rest_step_wait: float = setting(
        1.0, "Rest step: wait the model's delay plus this many (lag + time constant) plus a rest window "
             "before the next step", ge=0.0)
    landing: bool = setting(
        True, "With an identified servo model with a deadband: simulate that servo, take each sensed "
              "joint over near the end of its move and correct it at rest with the set point (whole "
              "pulse steps) whose simulated landing is closest to its target (flexctl.hw.landing)")
    landing_tol_deg: float = setting(
        0.05, "Landing: joints resting within this of their target are left alone", gt=0.0)
    landing_capture_deg: float = setting(
        1.0, "Landing: take a moving joint over from the MPC once holding its set point lets the "
             "simulated joint rest within this of the target", gt=0.0)
    landing_capture_speed_deg_s: float = setting(
        40.0, "Landing: ... and the simulated joint is slower than this", gt=0.0)

    def __post_init__(self) -> None:
        if self.nc > self.np_:
            raise ValueError(f"nc ({self.nc}) must not exceed np ({self.np_})")


@dataclass(frozen=True)
class MetricsSettings(Settings):
    """Step-response metrics of the bench summary (definitions in :mod:`flexctl.hw.metrics`)."""

    band_pct: float = setting(2.0, "Settling band: this % of the step, at least band_min_deg", gt=0.0)
    band_min_deg: float = setting(0.5, "Narrowest settling band (deg)", gt=0.0)
    min_step_deg: float = setting(2.0, "Target changes smaller than this get no rise, overshoot or settling "
                                       "time, only the error terms (deg)", gt=0.0)
    final_window_s: float = setting(0.2, "Start and final values: the mean over a segment's last this long (s)",
                                    gt=0.0)


@dataclass(frozen=True)
class GuardSettings(Settings):
    """The run-time set-point guard (:mod:`flexctl.hw.guard`): a safety stop (exit 9) on chatter.

    ``hw run`` stops with a hold when a joint's set point reverses by more than
    ``max_reversal_deg`` within a target segment or leaves the segment's path by more than
    ``max_excursion_deg``; every run's summary reports the largest of both (``setpoints``).
    The bring-up programs (staircases, steps back and forth) are not guarded.
    """

    enabled: bool = setting(True, "Stop the run when a set point trips the guard")
    max_reversal_deg: float = setting(10.0, "Largest set-point reversal within a target segment (deg)", gt=0.0)
    max_excursion_deg: float = setting(10.0, "Largest set-point excursion beyond the segment's path (deg)",
                                       gt=0.0)


@dataclass(frozen=True)
class CalibrateSettings(Settings):
    """``flexctl hw calibrate``: rest poses around the start pose (see :mod:`flexctl.hw.script`).

    Each sensed joint visits ``poses`` rest poses within ``+-span_deg`` of its start angle
    (all sensed joints at once, in a fixed design that also varies the link pitches), each
    approached once from below and once from above (``approach_deg``), so the servo's
    deadband averages out. Every move is a ramp at ``speed_deg_s``; a pose is held
    ``settle_s`` before ``average_s`` of sensor data are averaged. Poses are clamped to the
    joint limits.
    """

    span_deg: float = setting(40.0, "Poses within +- this of the start angle (deg)", gt=0.0, le=60.0)
    poses: int = setting(7, "Rest poses per joint", ge=3, le=25)
    approach_deg: float = setting(3.0, "Each pose approached from this far below and above (deg)",
                                  ge=0.0, le=10.0)
    speed_deg_s: float = setting(60.0, "Ramp speed of every move (deg/s)", gt=0.0, le=200.0)
    settle_s: float = setting(0.35, "Hold before averaging (s)", ge=0.05, le=5.0)
    average_s: float = setting(0.2, "Sensor data averaged per pose (s)", ge=0.02, le=5.0)
    fit_sag: bool = setting(True, "Fit gravity_sag_deg (needs link pitches that vary by tens of degrees; "
                                  "otherwise it is kept at 0)")


@dataclass(frozen=True)
class IdentifySettings(Settings):
    """``flexctl hw identify``: step and ramp experiments per sensed joint (:mod:`flexctl.hw.script`).

    Per joint, from its start angle: a small step ``+small_step_deg`` and back (the linear
    response: time constant, motor lag), a large step ``large_step_deg`` (the rate limit),
    a ramp back at ``ramp_speed_deg_s`` and a hold; each level is held ``hold_s``. The large
    step goes the way the joint limits leave room for, and shrinks to fit them.

    Then the deadband experiment, towards the same side: a staircase over
    ``2 * deadband_span_deg`` in steps of about ``deadband_step_deg`` (1 us on the LeArm),
    each held ``deadband_dwell_s``, up and the same way back down. Going up the servo stops
    up to a deadband short of its command, going down up to a deadband past it, so the
    hysteresis holds the band's width. ``deadband_span_deg`` must well exceed the deadband
    (the default suits a hobby servo's 0.1-0.5 deg); it shrinks to fit the joint limits.

    Between the two, a frequency sweep: a chirp of ``sweep_amplitude_deg`` from
    ``sweep_start_hz`` to ``sweep_end_hz`` over ``sweep_s``, on the large step's side. The
    closed loop's resonance tells the servo's motor lag from the bench's dead time. Its
    top speed, ``2 pi sweep_end_hz sweep_amplitude_deg`` (75 deg/s with the defaults),
    should stay below the servo's rate limit. About 14.5 s per joint with the defaults (4 s of them the sweep).
    """

    small_step_deg: float = setting(6.0, "Small step and back: the linear response (deg)", gt=0.0, le=20.0)
    large_step_deg: float = setting(35.0, "Large step: the rate limit (deg)", gt=0.0, le=90.0)
    ramp_speed_deg_s: float = setting(100.0, "Ramp back after the large step (deg/s)", gt=0.0, le=500.0)
    hold_s: float = setting(0.6, "Each level held this long (s)", ge=0.2, le=5.0)
    deadband_span_deg: float = setting(1.0, "Deadband staircase: half its span (deg)", gt=0.0, le=5.0)
    deadband_step_deg: float = setting(
        0.09, "Deadband staircase: step (deg); small, so that a servo with a lag hardly coasts past "
              "the band's edge", gt=0.0, le=2.0)
    deadband_dwell_s: float = setting(0.16, "Deadband staircase: each step held this long (s)",
                                      ge=0.04, le=2.0)
    sweep_amplitude_deg: float = setting(3.0, "Frequency sweep: amplitude (deg; 0 = no sweep)", ge=0.0, le=10.0)
    sweep_start_hz: float = setting(0.5, "Frequency sweep: start frequency (Hz)", gt=0.0, le=10.0)
    sweep_end_hz: float = setting(4.0, "Frequency sweep: end frequency (Hz)", gt=0.0, le=12.0)
    sweep_s: float = setting(3.0, "Frequency sweep: duration (s)", ge=0.5, le=20.0)
