"""Joint angles from BWT901CL link angles (docs/model.md, docs/hardware.md).

A sensor on link ``L`` of the planar chain (joints 2-4 on the LeArm, parallel axes)
reports that link's absolute pitch, the sum of the chain's joint angles up to ``L``.
The joint angle is the difference to the link below: the sensor on the next lower
chain link if there is one, otherwise the sum of the current estimates of the chain
joints below (which, for joints without a sensor, are the servo model's prediction).
The first chain link's base is assumed level (the LeArm base only yaws).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Unwrapper", "SensorMount", "SensorChain"]


@dataclass(frozen=True)
class SensorMount:
    """A BWT901CL on link ``link`` (1..6): the reading on ``axis`` is ``zero_deg + sign * pitch``."""

    link: int
    axis: str = "roll"
    sign: int = 1
    zero_deg: float = 0.0


@dataclass
class Unwrapper:
    """Continuous angle (deg) from readings that wrap at +-180 deg."""

    _last_raw: float | None = None
    _value: float = 0.0

    def __call__(self, raw_deg: float) -> float:
        if self._last_raw is None:
            self._value = raw_deg
        else:
            d = (raw_deg - self._last_raw + 180.0) % 360.0 - 180.0
            self._value += d
        self._last_raw = raw_deg
        return self._value


@dataclass
class SensorChain:
    """Sensor readings -> link pitches -> joint angles (rad) along the planar chain.

    Parameters
    ----------
    mounts : dict of str to SensorMount
        The sensors by name.
    planar_chain : tuple of int
        The chain's joints (1..6), base first.
    """

    mounts: dict[str, SensorMount]
    planar_chain: tuple[int, ...]
    _unwrap: dict[str, Unwrapper] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._unwrap = {name: Unwrapper() for name in self.mounts}
        self._by_link: dict[int, str] = {s.link: n for n, s in self.mounts.items()}

    @property
    def measured(self) -> np.ndarray:
        """Bool (6,): joints whose angle comes from sensors (a sensor on their link)."""
        m = np.zeros(6, dtype=bool)
        for link in self._by_link:
            m[link - 1] = True
        return m

    def sensor_axis_deg(self, name: str, roll_deg: float, pitch_deg: float, yaw_deg: float) -> float:
        """The unwrapped reading (deg) on the sensor's configured axis."""
        s = self.mounts[name]
        raw = {"roll": roll_deg, "pitch": pitch_deg, "yaw": yaw_deg}[s.axis]
        return self._unwrap[name](raw)

    def link_pitch(self, name: str, axis_deg: float) -> float:
        """Link pitch (rad) from the unwrapped axis reading (deg)."""
        s = self.mounts[name]
        return math.radians(s.sign * (axis_deg - s.zero_deg))

    def estimate(self, pitch: dict[str, float], model_q: np.ndarray) -> np.ndarray:
        """Joint angles (rad): sensed chain joints from ``pitch``, the rest from ``model_q``."""
        q = np.array(model_q, dtype=float).reshape(6)
        below = 0.0
        for j in self.planar_chain:
            name = self._by_link.get(j)
            if name is not None and name in pitch:
                q[j - 1] = pitch[name] - below
                below = pitch[name]
            else:
                below += q[j - 1]
        return q

    def pitches_from_joints(self, q: np.ndarray) -> dict[str, float]:
        """Inverse map used by the emulator: each sensor's link pitch (rad) for joints ``q``."""
        q = np.asarray(q, dtype=float)
        out: dict[str, float] = {}
        acc = 0.0
        for j in self.planar_chain:
            acc += q[j - 1]
            name = self._by_link.get(j)
            if name is not None:
                out[name] = acc
        return out
