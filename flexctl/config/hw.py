"""Bench-hardware schema (``hw:`` section): LeArm servos, BWT901CL sensors, bench loop, emulator.

docs/hardware.md. Units are in the field names (``_deg``, ``_us``, ``_s``); the bench code converts
them to SI once. Every section has defaults that describe a stock LeArm with three
BWT901CL sensors on links 2-4, so ``HwConfig()`` is a valid bench description.
"""

import re
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from flexctl.config.base import Finite, NonNegativeFinite, PositiveFinite, StrictModel, Vec6, settings_model
from flexctl.config.loader import read_yaml, validate
from flexctl.config.sim import StrategyName
from flexctl.errors import ConfigError
from flexctl.hw.settings import BenchMPCSettings, CalibrateSettings, GuardSettings, IdentifySettings, MetricsSettings

__all__ = [
    "ServoCalibrationConfig",
    "ServoModelConfig",
    "SensorConfig",
    "TargetConfig",
    "BenchMPCConfig",
    "MetricsConfig",
    "GuardConfig",
    "EmulatorConfig",
    "CalibrateConfig",
    "IdentifyConfig",
    "CalibrationFile",
    "HwConfig",
    "apply_bringup_files",
    "apply_bringup",
    "SENSOR_RATES_HZ",
]

SENSOR_RATES_HZ = (10, 20, 50, 100)
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
Limits = Annotated[list[Finite], Field(min_length=2, max_length=2)]
ScalarOrVec6 = PositiveFinite | Annotated[list[PositiveFinite], Field(min_length=6, max_length=6)]


class ServoCalibrationConfig(StrictModel):
    """One joint's PWM servo: ``pulse_us = centre_us + sign * us_per_deg * angle_deg``.

    ``limits_deg`` (joint space) and ``min_us``/``max_us`` (pulse space) are both
    enforced before every send; the bench also intersects ``limits_deg`` with the
    robot model's joint limits.
    """

    joint: Annotated[int, Field(ge=1, le=6)]
    servo_id: Annotated[int, Field(ge=1, le=6, description="Board channel; docs/hardware.md: 7 - joint")]
    centre_us: Annotated[float, Field(ge=500, le=2500, allow_inf_nan=False)] = 1500.0
    sign: Literal[1, -1] = 1
    us_per_deg: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)] = 2000.0 / 180.0
    min_us: Annotated[int, Field(ge=500, le=2500)] = 500
    max_us: Annotated[int, Field(ge=500, le=2500)] = 2500
    limits_deg: Limits = [-90.0, 90.0]
    gravity_sag_deg: Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)] = Field(
        0.0, description="The joint sits gravity_sag_deg * cos(link pitch) below its command; "
                         "the command adds it back (fitted by `flexctl hw calibrate`)")

    @model_validator(mode="after")
    def _check(self) -> "ServoCalibrationConfig":
        if not self.min_us < self.max_us:
            raise ValueError(f"min_us ({self.min_us}) must be below max_us ({self.max_us})")
        if not self.min_us <= self.centre_us <= self.max_us:
            raise ValueError(f"centre_us ({self.centre_us}) must lie in [min_us, max_us] = "
                             f"[{self.min_us}, {self.max_us}]")
        lo, hi = self.limits_deg
        if not lo < 0.0 < hi:
            raise ValueError(f"limits_deg must be [low, high] with low < 0 < high, got {self.limits_deg}")
        return self


def _default_servos() -> list[ServoCalibrationConfig]:
    return [ServoCalibrationConfig(joint=j, servo_id=7 - j) for j in range(1, 7)]


NonNegOrVec6 = NonNegativeFinite | Annotated[list[NonNegativeFinite], Field(min_length=6, max_length=6)]


class ServoModelConfig(StrictModel):
    """The controller's servo model (docs/hardware.md): first-order lag plus a rate limit, per joint.

    ``x(k+1) = x + clip((1 - a) (u - x), +-rate T)`` with ``a = exp(-T / time_constant)``.
    ``flexctl hw identify`` also reports what the first-order model leaves out, when the data
    show it: ``motor_lag_s`` (a velocity lag: the servo's unmodelled inertia), ``deadband_deg``
    (the servo does not move for smaller errors) and ``dead_time_s`` (wire, board ramp, PWM
    frame and sensor latency together). The bench MPC predicts with all of them but the
    deadband (``flexctl.control.servo_model``): with a lag or dead time the model is the
    identified servo (position loop, velocity lag, input delay) instead of the first-order
    lag; the strategy's bias estimator uses the deadband only with ``hw.mpc.rest_step`` off
    (the share of the bias that depends on the way a joint came). The defaults (zeros) give
    the first-order model.
    """

    time_constant_s: ScalarOrVec6 = 0.08
    rate_limit_deg_s: ScalarOrVec6 = 200.0
    motor_lag_s: NonNegOrVec6 = 0.0
    deadband_deg: NonNegOrVec6 = 0.0
    dead_time_s: NonNegOrVec6 = 0.0
    backlash_deg: NonNegOrVec6 = 0.0


class SensorConfig(StrictModel):
    """A BWT901CL on a link of the planar chain (joints 2-4).

    The sensor angle on ``axis`` (after unwrapping) is ``zero_deg + sign * pitch``, where
    ``pitch`` is the link's absolute pitch, the sum of the chain's joint angles up to
    ``link``. ``zero_deg`` is the reading with the arm at its zero pose.
    """

    link: Annotated[int, Field(ge=1, le=6)]
    axis: Literal["roll", "pitch", "yaw"] = "roll"
    sign: Literal[1, -1] = 1
    zero_deg: Finite = 0.0
    baud: Annotated[int, Field(ge=1200, le=921600)] = 115200
    port: str | None = Field(None, description="Default port; --sensor-port NAME=PORT overrides")


def _default_sensors() -> dict[str, SensorConfig]:
    return {"upper_arm": SensorConfig(link=2), "forearm": SensorConfig(link=3),
            "hand": SensorConfig(link=4)}


class TargetConfig(StrictModel):
    """A target pose (joints 1..6, deg) held for ``hold_s`` seconds."""

    pose_deg: Vec6
    hold_s: PositiveFinite = 1.0


def _default_targets() -> list[TargetConfig]:
    return [TargetConfig(pose_deg=[0.0, 30.0, -30.0, 25.0, 0.0, 0.0], hold_s=1.0),
            TargetConfig(pose_deg=[0.0, 5.0, 0.0, -5.0, 0.0, 0.0], hold_s=1.0)]


BenchMPCConfig = settings_model(BenchMPCSettings, "BenchMPCConfig", __name__)


MetricsConfig = settings_model(MetricsSettings, "MetricsConfig", __name__)


GuardConfig = settings_model(GuardSettings, "GuardConfig", __name__)


class EmulatorConfig(StrictModel):
    """The emulated bench (``flexctl hw emulate``): deliberately NOT the controller's model.

    Per servo: proportional position loop ``v_cmd = gain (c - p)`` with a deadband,
    saturated at ``rate_limit_deg_s``, and a motor/load velocity lag ``motor_lag_s``
    (the unmodelled inertia that makes a loaded hobby servo overshoot a step); the
    command ``c`` is the board pulse held per 20 ms PWM frame and read through the
    *true* calibration (nominal plus ``centre_error_us`` and ``scale_error``), plus a
    gravity sag ``-gravity_sag_deg * cos(link pitch)`` on the chain joints. Sensors:
    ``sensor_latency_s`` delay, Gaussian noise, 0.0055 deg quantisation, 10 Hz until the
    host configures the rate. Per servo (scalar or one value per joint) also: a deadband
    that grows with the gravity load, a play between servo and link (``backlash_deg``), a
    servo sign of its own, and a reply latency of the board.
    """

    servo_gain_1_s: ScalarOrVec6 = 13.0
    motor_lag_s: NonNegOrVec6 = 0.045
    rate_limit_deg_s: ScalarOrVec6 = 220.0
    deadband_deg: NonNegOrVec6 = 0.3
    deadband_load_deg: NonNegOrVec6 = Field(
        0.0, description="Deadband added at full gravity load (link horizontal): the band is "
                         "deadband_deg + deadband_load_deg * |cos(link pitch)| on the chain joints")
    backlash_deg: NonNegOrVec6 = Field(
        0.0, description="Total play between servo output and link (the link moves only when pushed)")
    servo_sign: Annotated[list[Literal[1, -1]], Field(min_length=6, max_length=6)] = Field(
        [1] * 6, description="-1: this servo turns the other way than the config's sign says")
    reversed_sensors: list[str] = Field(
        [], description="Sensors mounted the other way than their configured sign says")
    read_back_latency_s: Annotated[float, Field(ge=0.0, le=0.5, allow_inf_nan=False)] = Field(
        0.005, description="Delay of the board's replies (version, read-back, battery)")
    centre_error_us: Vec6 = [4.0, 9.0, -8.0, 7.0, -5.0, 3.0]
    scale_error: Vec6 = [0.01, -0.02, 0.015, 0.02, 0.0, -0.01]
    gravity_sag_deg: Vec6 = [0.0, 1.0, 0.6, 0.3, 0.0, 0.0]
    sensor_noise_deg: NonNegativeFinite = 0.05
    sensor_latency_s: Annotated[float, Field(ge=0.0, le=0.5, allow_inf_nan=False)] = 0.01
    start_pose_deg: Vec6 = [0.0] * 6
    battery_mv: Annotated[int, Field(ge=0, le=20000)] = 7400
    firmware_version: Annotated[int, Field(ge=0, le=255)] = 3
    seed: Annotated[int, Field(ge=0)] = 0


CalibrateConfig = settings_model(CalibrateSettings, "CalibrateConfig", __name__)


IdentifyConfig = settings_model(IdentifySettings, "IdentifyConfig", __name__)


class _CalibratedServo(StrictModel):
    joint: Annotated[int, Field(ge=1, le=6)]
    servo_id: Annotated[int, Field(ge=1, le=6)]
    centre_us: Annotated[float, Field(ge=500, le=2500, allow_inf_nan=False)]
    sign: Literal[1, -1]
    us_per_deg: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)]
    gravity_sag_deg: Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)] = 0.0


class _CalibratedSensor(StrictModel):
    zero_deg: Finite


class CalibrationFile(StrictModel):
    """``calibration.yaml`` written by ``flexctl hw calibrate``.

    ``servos``: per calibrated joint an entry shaped like ``hw.servos[]`` (joint, servo_id,
    centre_us, sign, us_per_deg, gravity_sag_deg); ``sensors``: per sensor its ``zero_deg``.
    Applied over the config by :func:`apply_bringup_files`; joints and sensors not listed
    keep the config's values.
    """

    servos: list[_CalibratedServo] = []
    sensors: dict[str, _CalibratedSensor] = {}


class HwConfig(StrictModel):
    """The bench: LeArm board and servos, BWT901CL sensors, the loop, targets, emulator."""

    period_s: Annotated[float, Field(ge=0.005, le=1.0, allow_inf_nan=False)] = 0.02
    board: Literal["esp32", "lsc6"] = Field(
        "esp32", description="esp32: current ESP32/STM32 board (version, go home, read-back); "
                             "lsc6: older LSC-6 board (battery voltage)")
    arm_baud: Annotated[int, Field(ge=1200, le=921600)] = 9600
    arm_port: str | None = Field(None, description="Default arm port; --port overrides")
    servos: Annotated[list[ServoCalibrationConfig], Field(min_length=6, max_length=6)] = Field(
        default_factory=_default_servos)
    servo_model: ServoModelConfig = ServoModelConfig()
    planar_chain: Annotated[list[int], Field(min_length=1, max_length=6)] = [2, 3, 4]
    sensors: dict[str, SensorConfig] = Field(default_factory=_default_sensors)
    sensor_rate_hz: Literal[10, 20, 50, 100] = 100
    configure_sensors: bool = Field(
        True, description="Send unlock + output-rate frames at start (never the save frame)")
    sensor_timeout_s: PositiveFinite = 0.25
    startup_timeout_s: PositiveFinite = 3.0
    reply_timeout_s: PositiveFinite = 0.5
    start_pose_deg: Vec6 = Field(
        [0.0] * 6, description="Assumed start pose of joints without a sensor when the board "
                               "cannot read back its pulses (lsc6)")
    lead_in_s: NonNegativeFinite = 1.0
    targets: Annotated[list[TargetConfig], Field(min_length=1, max_length=100)] = Field(
        default_factory=_default_targets)
    strategy: StrategyName = Field(
        "hierarchical", description="What drives the servos: a strategy that runs on the bench (pd, hierarchical; "
                                    "checked against the strategy registry when the bench runs)")
    mpc: BenchMPCConfig = BenchMPCConfig()
    strategies: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="Settings of bench strategies that declare their own, by strategy name; validated against "
                    "that strategy's settings when the bench builds it")
    metrics: MetricsConfig = MetricsConfig()
    guard: GuardConfig = GuardConfig()
    emulator: EmulatorConfig = EmulatorConfig()
    calibrate: CalibrateConfig = CalibrateConfig()
    identify: IdentifyConfig = IdentifyConfig()
    calibration_file: str | None = Field(
        None, description="calibration.yaml from `flexctl hw calibrate` (relative to this "
                          "config); applied over servos[] and sensors (--calibration overrides)")
    servo_model_file: str | None = Field(
        None, description="servo_model.yaml from `flexctl hw identify` (relative to this "
                          "config); replaces servo_model (--servo-model overrides)")

    @model_validator(mode="after")
    def _check(self) -> "HwConfig":
        joints = sorted(s.joint for s in self.servos)
        if joints != [1, 2, 3, 4, 5, 6]:
            raise ValueError(f"servos must list joints 1..6 once each, got joints {joints}")
        ids = sorted(s.servo_id for s in self.servos)
        if ids != [1, 2, 3, 4, 5, 6]:
            raise ValueError(f"servo_id values must be 1..6 once each, got {ids}")
        chain = self.planar_chain
        if len(set(chain)) != len(chain) or chain != sorted(chain) or not all(1 <= j <= 6 for j in chain):
            raise ValueError(f"planar_chain must list increasing joint numbers 1..6, got {chain}")
        links: dict[int, str] = {}
        for name, s in self.sensors.items():
            if not _NAME_RE.match(name):
                raise ValueError(f"sensor name {name!r}: use a letter then letters, digits, '_' "
                                 "or '-' (it is used in --sensor-port NAME=PORT and CSV columns)")
            if s.link not in chain:
                raise ValueError(f"sensor {name!r}: link {s.link} is not in planar_chain {chain}; "
                                 "a BWT901CL measures a link's pitch, which only chain links have")
            if s.link in links:
                raise ValueError(f"sensors {links[s.link]!r} and {name!r} are both on link {s.link}")
            links[s.link] = name
        by_joint = {s.joint: s for s in self.servos}
        for k, t in enumerate(self.targets):
            for j, v in enumerate(t.pose_deg, start=1):
                lo, hi = by_joint[j].limits_deg
                if not lo <= v <= hi:
                    raise ValueError(f"targets[{k}].pose_deg joint {j} = {v} deg is outside the "
                                     f"servo limits_deg [{lo}, {hi}]")
        frame_bytes = 10  # the smallest move: one servo, 3*1 + 5 + 2 header bytes
        if frame_bytes * 10.0 / self.arm_baud > self.period_s:
            raise ValueError(f"a one-servo move takes {frame_bytes * 10.0 / self.arm_baud * 1e3:.1f} ms "
                             f"at {self.arm_baud} baud, longer than period_s = {self.period_s}")
        return self

    def servo_for_joint(self, joint: int) -> ServoCalibrationConfig:
        """Calibration of ``joint`` (1..6)."""
        for s in self.servos:
            if s.joint == joint:
                return s
        raise KeyError(joint)


def apply_bringup_files(hw: HwConfig, base_dir: Path, calibration: str | Path | None = None,
                        servo_model: str | Path | None = None) -> HwConfig:
    """``hw`` with a calibration and an identified servo model applied (validated again).

    Parameters
    ----------
    hw : HwConfig
    base_dir : Path
        Folder the config's ``calibration_file`` / ``servo_model_file`` are relative to.
    calibration, servo_model : path, optional
        Files given on the command line; they win over the config's references.

    Raises
    ------
    ConfigError
        A missing or invalid file, a servo entry whose ``servo_id`` differs from the
        config's for that joint, an unknown sensor name, or a result that violates the
        config's limits (e.g. a centre outside ``[min_us, max_us]``).
    """
    def path(given, ref) -> Path | None:
        if given is not None:
            return Path(given)
        return None if ref is None else (Path(ref) if Path(ref).is_absolute() else base_dir / ref)

    cal_path = path(calibration, hw.calibration_file)
    sm_path = path(servo_model, hw.servo_model_file)
    cal = None if cal_path is None else validate(read_yaml(cal_path), CalibrationFile, str(cal_path))
    sm = None if sm_path is None else validate(read_yaml(sm_path), ServoModelConfig, str(sm_path))
    return apply_bringup(hw, cal, sm, str(cal_path), str(sm_path))


def apply_bringup(hw: HwConfig, calibration: CalibrationFile | None = None,
                  servo_model: ServoModelConfig | None = None, calibration_where: str = "calibration",
                  servo_model_where: str = "servo model") -> HwConfig:
    """``hw`` with a calibration and an identified servo model applied (validated again).

    The in-memory core of :func:`apply_bringup_files` (the ``*_where`` name the sources in
    messages); raises :class:`ConfigError` for the same problems.
    """
    data = hw.model_dump(by_alias=True)
    where = []
    if calibration is not None:
        by_joint = {s["joint"]: s for s in data["servos"]}
        problems = []
        for k, entry in enumerate(calibration.servos):
            cur = by_joint[entry.joint]
            if entry.servo_id != cur["servo_id"]:
                problems.append(f"servos[{k}].servo_id: got {entry.servo_id}; expected "
                                f"{cur['servo_id']} (the config's servo of joint {entry.joint})")
            cur.update(entry.model_dump())
        for name, sens in calibration.sensors.items():
            if name not in data["sensors"]:
                problems.append(f"sensors.{name}: unknown sensor; the config names "
                                f"{', '.join(data['sensors'])}")
            else:
                data["sensors"][name]["zero_deg"] = sens.zero_deg
        if problems:
            raise ConfigError(calibration_where, problems)
        where.append(calibration_where)
    if servo_model is not None:
        data["servo_model"] = servo_model.model_dump()
        where.append(servo_model_where)
    if not where:
        return hw
    return validate(data, HwConfig, " + ".join(where) + " applied to the config", prefix="hw")
