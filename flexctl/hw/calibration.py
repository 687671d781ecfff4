"""Joint angle <-> servo pulse per servo, with joint-space and pulse-space limits (docs/hardware.md).

``pulse_us = centre_us + sign * us_per_deg * (angle_deg + gravity_sag_deg * cos(link pitch))``
per joint (the sag term only on the planar chain, where a link's pitch is the sum of the
chain angles up to it; it is 0 unless ``flexctl hw calibrate`` fitted it). Every command goes
through :meth:`Calibration.command`, which clamps the joint angles to the joint limits
(the servo's ``limits_deg`` intersected with the robot model's), converts them, rounds
to whole microseconds and clamps to ``[min_us, max_us]``, and reports what was clamped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Calibration", "PulseCommand"]


@dataclass(frozen=True)
class PulseCommand:
    """One period's servo command after the limits.

    Attributes
    ----------
    angle : ndarray, shape (6,)
        Joint set points actually commanded (rad), after both clamps.
    pulse_us : ndarray of int, shape (6,)
        Pulses per joint (joint order 1..6).
    clamped : ndarray of bool, shape (6,)
        True where a joint or pulse limit changed the request.
    """

    angle: np.ndarray
    pulse_us: np.ndarray
    clamped: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """Per-joint calibration arrays (joint order 1..6), SI angles (built by :func:`flexctl.hw.setup.calibration`).

    Attributes
    ----------
    servo_id : ndarray of int
        Board channel of each joint.
    centre_us, sign, us_per_rad : ndarray
        ``pulse = centre + sign * us_per_rad * angle``.
    min_us, max_us : ndarray of int
        Pulse limits.
    lower, upper : ndarray
        Joint limits (rad).
    sag : ndarray
        Gravity sag per joint (rad), 0 off the planar chain.
    chain : tuple of int
        Joint indices (0-based) of the planar chain, in order.
    """

    servo_id: np.ndarray
    centre_us: np.ndarray
    sign: np.ndarray
    us_per_rad: np.ndarray
    min_us: np.ndarray
    max_us: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    sag: np.ndarray = field(default_factory=lambda: np.zeros(6))
    chain: tuple[int, ...] = ()

    def _sag_term(self, angle: np.ndarray) -> np.ndarray:
        out = np.zeros(6)
        pitch = 0.0
        for i in self.chain:
            pitch += angle[i]
            out[i] = self.sag[i] * np.cos(pitch)
        return out

    def to_pulse(self, angle: np.ndarray) -> np.ndarray:
        """Pulses (float us) for joint angles (rad), no limits."""
        a = np.asarray(angle, dtype=float)
        return self.centre_us + self.sign * self.us_per_rad * (a + self._sag_term(a))

    def to_angle(self, pulse_us: np.ndarray) -> np.ndarray:
        """Joint angles (rad) for pulses (us) (the sag term solved by fixed-point iteration)."""
        x = (np.asarray(pulse_us, dtype=float) - self.centre_us) / (self.sign * self.us_per_rad)
        if not self.sag.any():
            return x
        a = x.copy()
        for _ in range(8):  # contraction: |d sag / d angle| <= |sag| << 1
            a = x - self._sag_term(a)
        return a

    def command(self, angle: np.ndarray) -> PulseCommand:
        """Clamp ``angle`` (rad, joints 1..6) to the joint limits, then the pulse limits.

        Non-finite requests are a bug upstream; they are replaced by the joint's limit
        midpoint clamp (never sent as NaN) and flagged as clamped.
        """
        req = np.asarray(angle, dtype=float).reshape(6)
        bad = ~np.isfinite(req)
        safe = np.where(bad, 0.5 * (self.lower + self.upper), req)
        a = np.clip(safe, self.lower, self.upper)
        p = np.rint(self.to_pulse(a)).astype(int)
        pc = np.clip(p, self.min_us, self.max_us)
        clamped = bad | (a != safe) | (pc != p)
        return PulseCommand(self.to_angle(pc), pc, clamped)
