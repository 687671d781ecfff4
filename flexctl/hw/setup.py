"""The bench's configuration translated into domain objects, in one place.

The bench loop (:mod:`flexctl.hw.loop`) and the modules below it take what this module
builds (a :class:`~flexctl.hw.rig.Rig` with its :class:`~flexctl.hw.calibration.Calibration`,
:class:`~flexctl.hw.sensor_chain.SensorChain` and :class:`~flexctl.control.servo_model.ServoModel`,
and a strategy) rather than the ``hw`` config section itself.
"""

from __future__ import annotations

import numpy as np

from flexctl.config.hw import HwConfig
from flexctl.control.servo_model import ServoModel
from flexctl.experiments.strategies import make_bench_strategy
from flexctl.hw.calibration import Calibration
from flexctl.hw.loop import Bench, Port
from flexctl.hw.rig import Rig, Target
from flexctl.hw.sensor_chain import SensorChain, SensorMount
from flexctl.hw.settings import BenchMPCSettings, GuardSettings, MetricsSettings
from flexctl.hw.strategies import ServoHierarchicalStrategy

__all__ = ["calibration", "sensor_chain", "servo_model", "servo_hierarchical", "rig", "make_bench"]


def calibration(hw: HwConfig, robot_limits_deg: np.ndarray | None = None) -> Calibration:
    """The servos' calibration of ``hw``; ``robot_limits_deg`` (6, 2) narrows the joint limits."""
    servos = [hw.servo_for_joint(j) for j in range(1, 7)]
    lim = np.array([s.limits_deg for s in servos], dtype=float)
    if robot_limits_deg is not None:
        rl = np.asarray(robot_limits_deg, dtype=float).reshape(6, 2)
        lim = np.column_stack([np.maximum(lim[:, 0], rl[:, 0]), np.minimum(lim[:, 1], rl[:, 1])])
    return Calibration(
        servo_id=np.array([s.servo_id for s in servos], dtype=int),
        centre_us=np.array([s.centre_us for s in servos], dtype=float),
        sign=np.array([s.sign for s in servos], dtype=float),
        us_per_rad=np.degrees(np.array([s.us_per_deg for s in servos], dtype=float)),
        min_us=np.array([s.min_us for s in servos], dtype=int),
        max_us=np.array([s.max_us for s in servos], dtype=int),
        lower=np.radians(lim[:, 0]),
        upper=np.radians(lim[:, 1]),
        sag=np.array([np.radians(s.gravity_sag_deg) if s.joint in hw.planar_chain else 0.0 for s in servos]),
        chain=tuple(j - 1 for j in hw.planar_chain),
    )


def sensor_chain(hw: HwConfig) -> SensorChain:
    """The sensors of ``hw`` on its planar chain."""
    mounts = {name: SensorMount(s.link, s.axis, s.sign, s.zero_deg) for name, s in hw.sensors.items()}
    return SensorChain(mounts, tuple(hw.planar_chain))


def servo_model(hw: HwConfig) -> ServoModel:
    """The controller's servo model of ``hw`` (``hw.servo_model`` at ``hw.period_s``)."""
    sm = hw.servo_model
    return ServoModel.from_params(sm.time_constant_s, sm.rate_limit_deg_s, hw.period_s,
                                  motor_lag_s=sm.motor_lag_s, dead_time_s=sm.dead_time_s,
                                  deadband_deg=sm.deadband_deg, backlash_deg=sm.backlash_deg)


def servo_hierarchical(hw: HwConfig) -> ServoHierarchicalStrategy:
    """The bench factory of ``hierarchical``: the MPC of ``hw.mpc`` over the servos."""
    return ServoHierarchicalStrategy(BenchMPCSettings.of(hw.mpc))


def rig(hw: HwConfig, robot_limits_deg: np.ndarray | None = None) -> Rig:
    """The rig of ``hw``; ``robot_limits_deg`` (6, 2) narrows the joint limits."""
    return Rig(board=hw.board, arm_baud=hw.arm_baud, reply_timeout_s=hw.reply_timeout_s, period_s=hw.period_s,
               calibration=calibration(hw, robot_limits_deg), chain=sensor_chain(hw),
               sensor_baud={n: s.baud for n, s in hw.sensors.items()}, servo=servo_model(hw),
               configure_sensors=hw.configure_sensors, sensor_rate_hz=hw.sensor_rate_hz,
               startup_timeout_s=hw.startup_timeout_s, sensor_timeout_s=hw.sensor_timeout_s,
               start_pose=np.radians(hw.start_pose_deg), lead_in_s=hw.lead_in_s,
               targets=tuple(Target(np.radians(t.pose_deg), t.hold_s) for t in hw.targets),
               guard=GuardSettings.of(hw.guard), metrics=MetricsSettings.of(hw.metrics))


def make_bench(hw: HwConfig, strategy, arm: Port | None, sensors: dict[str, Port], *,
               robot_limits_deg: np.ndarray | None = None, **options) -> Bench:
    """A :class:`~flexctl.hw.loop.Bench` run of ``hw`` with ``strategy`` (a registered name or an object).

    ``options`` are :class:`~flexctl.hw.loop.Bench`'s keywords (``fk``, ``dry_run``, ``clock``,
    ``sleep``, ``on_event``, ``stop_requested``).
    """
    strat = make_bench_strategy(strategy, hw) if isinstance(strategy, str) else strategy
    return Bench(rig(hw, robot_limits_deg), strat, arm, sensors, **options)
