"""What a bench run needs to know of the rig, as domain objects (built by :func:`flexctl.hw.setup.rig`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexctl.control.servo_model import ServoModel
from flexctl.hw.calibration import Calibration
from flexctl.hw.sensor_chain import SensorChain
from flexctl.hw.settings import GuardSettings, MetricsSettings

__all__ = ["Target", "Rig"]


@dataclass(frozen=True)
class Target:
    """A target pose (6,) (rad) held for ``hold_s`` seconds."""

    pose: np.ndarray
    hold_s: float


@dataclass(frozen=True)
class Rig:
    """The LeArm board, its servos and sensors, and the run's schedule.

    Attributes
    ----------
    board : str
        Board generation, ``"esp32"`` or ``"lsc6"``.
    arm_baud : int
        The board's serial baud rate.
    reply_timeout_s : float
        How long to wait for a board reply.
    period_s : float
        The control period T (s).
    calibration : Calibration
        Joint angle <-> pulse per servo, with the limits.
    chain : SensorChain
        The sensors on the planar chain.
    sensor_baud : dict of str to int
        Each sensor's baud rate (for the messages).
    servo : ServoModel
        The controller's servo model at ``period_s``.
    configure_sensors : bool
        Set the sensors' output rate to ``sensor_rate_hz`` (Hz) at the start.
    sensor_rate_hz : int
    startup_timeout_s, sensor_timeout_s : float
        The first packets' and every later packet's timeout (s).
    start_pose : ndarray (6,)
        The assumed start (rad) when the board cannot read its pulses back.
    lead_in_s : float
        The start is held this long before the first target.
    targets : tuple of Target
    guard : GuardSettings
    metrics : MetricsSettings
    """

    board: str
    arm_baud: int
    reply_timeout_s: float
    period_s: float
    calibration: Calibration
    chain: SensorChain
    sensor_baud: dict[str, int]
    servo: ServoModel
    configure_sensors: bool
    sensor_rate_hz: int
    startup_timeout_s: float
    sensor_timeout_s: float
    start_pose: np.ndarray
    lead_in_s: float
    targets: tuple[Target, ...]
    guard: GuardSettings
    metrics: MetricsSettings

    @property
    def sensors(self) -> list[str]:
        """The sensors' names, in configured order."""
        return list(self.chain.mounts)
