"""Controller settings, each defined once: name, type, default, bounds and meaning.

The dataclasses here are the domain objects the controllers take
(:class:`EstimatorSettings` for the hierarchy's Kalman filter,
:class:`TrackingSettings` for ``hierarchical-ff``). The config sections that set them
(``control.mpc.estimator``, ``control.mpc_ff``) are generated from them by
:func:`flexctl.config.base.settings_model`, so a setting has one default and one set of
bounds, and the config-to-domain translation is ``Settings.of(section)``.

This module imports only the standard library: the config layer imports it at every
command's start-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Literal

__all__ = ["Settings", "setting", "bounds_of", "doc_of", "alias_of", "EstimatorSettings", "TrackingSettings", "V1_PRESET"]


def setting(default: Any, doc: str, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
            le: float | None = None, alias: str | None = None) -> Any:
    """A dataclass field with its meaning ``doc`` and the bounds a config value must meet.

    Floats are also required to be finite. The bounds are the valid range of the setting,
    not a suggested one (the ranges ``flexctl tune`` searches are the registry's).
    ``alias`` is its name in a config file where that differs (``np`` for ``np_``).
    """
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    return field(default=default, metadata={"doc": doc, "bounds": bounds, "alias": alias})


def bounds_of(f) -> dict:
    """The bounds of a :func:`setting` field (``{}`` for a plain field)."""
    return dict(f.metadata.get("bounds", {}))


def doc_of(f) -> str:
    """The meaning of a :func:`setting` field (``""`` for a plain field)."""
    return f.metadata.get("doc", "")


def alias_of(f) -> str | None:
    """The config-file name of a :func:`setting` field, where it differs from the field's."""
    return f.metadata.get("alias")


class Settings:
    """Base of the settings dataclasses: built from their config section, ``to_dict()`` of the fields."""

    @classmethod
    def of(cls, section: Any) -> Any:
        """The settings a validated config section (generated from this class) holds."""
        return cls(**section.model_dump())

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class EstimatorSettings(Settings):
    """Noise model of the state estimate of ``hierarchical`` (standard deviations, SI).

    The filter itself is :class:`flexctl.control.estimator.BiasKalman`.
    """

    kind: Literal["kalman", "none"] = setting(
        "kalman", "'kalman': the offset-augmented Kalman filter; 'none': the measured state as it is")
    angle_noise_std_rad: float = setting(
        5.8e-4, "Std of the measured angles (rad); uniform +-a has std a / sqrt(3)", gt=0.0)
    velocity_noise_std_rad_s: float = setting(1.0e-3, "Std of the measured velocities (rad/s)", gt=0.0)
    process_accel_std_rad_s2: float = setting(
        0.05, "Unmodelled acceleration, white over a sample (rad/s^2, std)", gt=0.0)
    bias_walk_std_rad: float = setting(1.0e-3, "Step of the offsets' random walk per sample (rad, std)", gt=0.0)


@dataclass(frozen=True)
class TrackingSettings(Settings):
    """Settings of ``hierarchical-ff``, the MPC around the feed-forward (SI; standard deviations per sample).

    The design is in :mod:`flexctl.control.tracking` (numbered points) and docs/control.md;
    each field's doc says what it sets.
    """

    disturbance: Literal["torque", "measurement_offset"] = setting(
        "torque", "What the filter assumes a persistent mismatch is: torques on the links and motors (default: "
                  "model error, loads, a real displacement) or offsets on the measured angles (a miscalibrated "
                  "sensor, the paper's assumption)")
    angle_noise_std_rad: float = setting(
        5.8e-4, "Angle noise the filter assumes (rad, std) where no sensing is declared: the stated sensor's "
                "(uniform +-1e-3 rad has std 1e-3/sqrt(3))", gt=0.0)
    velocity_noise_std_rad_s: float = setting(
        1.0e-3, "Speed noise the filter assumes (rad/s, std) where no sensing is declared", gt=0.0)
    process_accel_std_rad_s2: float = setting(
        0.05, "Unmodelled acceleration, white over a sample (rad/s^2, std)", gt=0.0)
    torque_walk_std_nm: float = setting(
        1.0e-3, "Random-walk step of the torque states per sample while the innovations look like noise (N m)",
        gt=0.0)
    offset_walk_std_rad: float = setting(
        1.0e-3, "Random-walk step of the measurement offsets per sample (rad)", gt=0.0)
    gate_sigma: float = setting(6.0, "Innovation gate (normalised, per measured component)", gt=1.0, le=1e6)
    alias_link_modes: bool = setting(
        True, "Where a link's spring mode is above the sample's Nyquist frequency (the wrist), assume its measured "
              "speed carries ringing of angle-noise amplitude, std w * angle_noise_std_rad (docs/control.md)")
    adaptive: bool = setting(
        True, "Torque prior: raise the torque states' covariance while the innovations show a jump or a persistent "
              "bias (docs/control.md); false keeps the fixed random walk")
    jump_threshold: float = setting(
        9.0, "Per-joint mean squared normalised innovation that counts as a jump", gt=1.0, le=1e6)
    jump_cap_rad: float = setting(
        1.0e-3, "A jump raises a torque's std at once to Kp times this (rad of PD deflection)", gt=0.0)
    jump_refractory_s: float = setting(
        1.0, "A joint's next jump counts only this long after its last (s): a wrong model keeps innovations "
             "large, and re-opening the covariance every sample destabilises the loop", gt=0.0)
    bias_time_s: float = setting(1.0, "Time constant of the averaged signed innovation (s)", gt=0.0)
    bias_sigma: float = setting(
        4.5, "Averaged innovation beyond this many of its own standard deviations counts as a bias", gt=0.0)
    bias_cap_nm: float = setting(0.3, "Under a persistent bias a torque's std may grow up to this (N m)", gt=0.0)
    max_growth: float = setting(
        100.0, "Largest factor on a torque variance per sample under a persistent bias", ge=1.0, le=1e6)
    sensor_noise: Literal["declared", "estimated"] = setting(
        "declared", "The filter's measurement noise: the run's declared sensing (noise std, encoder counts with "
                    "differenced speeds; 'declared', default), the estimation (adapt_noise) only where nothing is "
                    "declared; or always estimated ('estimated', hierarchical-ff-v1)")
    rounding_corr_samples: float = setting(
        4.0, "Correlation time (samples) the filter gives an encoder's rounding error: its variance c^2/12 is "
             "taken this many times (the error stays while the angle stays in a count)", ge=1.0, le=1e3)
    delay_model: bool = setting(
        True, "With a declared compute delay: evaluate the feed-forward a delay later and predict with the "
              "corrections in flight as states of the MPC model (docs/control.md)")
    rest_start: bool = setting(
        True, "Start the filter at the measured rest state: a spring deflection different from the plan's is a "
              "spring torque error (docs/control.md)")
    rest_prior_rad: float = setting(
        1.0e-4, "Deflection difference (rad) the first sample must resolve to be believed at the start: its "
                "weight is prior^2 / (prior^2 + 2 angle noise variance)", gt=0.0)
    startup_ramp_s: float = setting(
        0.3, "The corrections are phased in linearly over this time from the start (s)", ge=0.0)
    trust: bool = setting(
        True, "Do no harm: scale the corrections down while the measured terminal deviation is larger than the "
              "feed-forward's alone would have been (docs/control.md)")
    trust_time_s: float = setting(0.5, "Averaging time and rate of the trust (s)", gt=0.0)
    trust_floor: float = setting(
        0.05, "Smallest trust: the corrections never vanish entirely, so the comparison goes on", ge=0.0, le=1.0)
    adapt_noise: bool = setting(
        True, "Believe a sensor quieter than stated: estimate each measured angle's noise from its roughness, "
              "between noise_floor_rel of the stated noise and the stated noise")
    noise_time_s: float = setting(0.5, "Averaging time of the innovation power (s)", gt=0.0)
    noise_floor_rel: float = setting(
        0.01, "Smallest angle noise std the filter assumes, as a fraction of the stated one", gt=0.0, le=1.0)
    speed_noise_max_rel: float = setting(
        100.0, "Measured speeds rougher than this many times the stated speed noise (std) are taken at their own "
               "roughness (e.g. speeds differenced from an encoder)", ge=1.0, le=1e6)
    rotor_inertia: bool = setting(
        True, "Also estimate each rotor inertia's error, a motor torque along the planned motor acceleration "
              "(docs/control.md)")
    rotor_inertia_std_rel: float = setting(
        0.5, "Prior std of the rotor inertia errors, as a fraction of the nominal rotor inertia", gt=0.0)
    rotor_inertia_walk_rel: float = setting(
        0.0, "Random-walk step of the rotor inertia errors per sample, as a fraction of the nominal", ge=0.0)
    speed_offsets: bool = setting(
        False, "Also estimate an offset on each measured speed: the model's one-sample prediction of a link it has "
               "wrong can then differ from the measured speed without biasing the torques (docs/control.md)")
    speed_offset_walk_std_rad_s: float = setting(
        2.0e-4, "Random-walk step of the speed offsets per sample (rad/s)", gt=0.0)
    speed_offset_prior_rad_s: float = setting(
        1.0e-6, "Prior std of the speed offsets at the start (rad/s)", gt=0.0)


V1_PRESET: dict = {"sensor_noise": "estimated", "delay_model": False, "rest_start": False, "startup_ramp_s": 0.0,
                   "trust": False, "speed_offsets": False}
"""The settings that make ``hierarchical-ff-v1``: the hierarchy as first built (docs/control.md)."""
