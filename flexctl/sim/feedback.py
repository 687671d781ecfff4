"""The feedback path: measurement noise and disturbances, and how angles are sensed (docs/control.md).

Both controllers see corrupted *measured angles* (theta and q); the true state
is never touched. A corruption produces additive offsets for every PD update of
a sampling window; the MPC sees the offsets of the first update (its sample
instant), the PD sees each update's own. A *sensing* turns the true state plus
offsets into the measurement: exact (default) or encoder-quantised angles with
differentiated velocities.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["FeedbackCorruption", "NoCorruption", "UniformNoise", "StepDisturbance", "Combined", "ExactSensing",
           "EncoderSensing"]


class FeedbackCorruption(Protocol):
    """Additive offsets on measured angles."""

    def offsets(self, t: np.ndarray, n: int) -> np.ndarray:
        """Offsets at PD-update times ``t`` (m,): array (m, 2, n) for (theta, q), rad."""
        ...

    def describe(self) -> dict:
        ...


@dataclass
class NoCorruption:
    """Clean feedback (the nominal case)."""

    def offsets(self, t: np.ndarray, n: int) -> np.ndarray:
        return np.zeros((t.size, 2, n))

    def describe(self) -> dict:
        return {"kind": "none"}


@dataclass
class UniformNoise:
    """Case 1: white noise uniform in [-amplitude, amplitude] rad, fresh at every PD update.

    Draws come from ``rng`` in time order, so a run is reproducible from its seed.
    """

    amplitude_rad: float
    rng: np.random.Generator
    seed: int | None = None

    def offsets(self, t: np.ndarray, n: int) -> np.ndarray:
        return self.rng.uniform(-self.amplitude_rad, self.amplitude_rad, size=(t.size, 2, n))

    def describe(self) -> dict:
        return {"kind": "uniform_noise", "amplitude_rad": self.amplitude_rad, "seed": self.seed}


@dataclass
class StepDisturbance:
    """Case 2: a constant offset on the measured angles of ``joints`` during [start, start + duration)."""

    amplitude_rad: float
    start_s: float
    duration_s: float
    joints: tuple[int, ...]  # 1-based

    def offsets(self, t: np.ndarray, n: int) -> np.ndarray:
        on = (t >= self.start_s - 1e-12) & (t < self.start_s + self.duration_s - 1e-12)
        mask = np.zeros(n)
        mask[[j - 1 for j in self.joints]] = 1.0
        out = np.zeros((t.size, 2, n))
        out[on] = self.amplitude_rad * mask
        return out

    def describe(self) -> dict:
        return {"kind": "step_disturbance", "amplitude_rad": self.amplitude_rad,
                "start_s": self.start_s, "duration_s": self.duration_s, "joints": list(self.joints)}


@dataclass
class Combined:
    """Sum of several corruptions."""

    parts: tuple

    def offsets(self, t: np.ndarray, n: int) -> np.ndarray:
        out = np.zeros((t.size, 2, n))
        for p in self.parts:
            out += p.offsets(t, n)
        return out

    def describe(self) -> dict:
        return {"kind": "combined", "parts": [p.describe() for p in self.parts]}


# -- what the controllers measure --------------------------------------------------------------
class ExactSensing:
    """Measured angles = true angles + corruption offsets; velocities exact (the paper's assumption)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def measure(self, j: int, s: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(q, q', theta, theta')`` measured at PD update ``j`` from state ``s`` (4n,), offsets ``off`` (2, n)."""
        n = self.n
        return s[:n] + off[1], s[2 * n:3 * n].copy(), s[n:2 * n] + off[0], s[3 * n:].copy()

    def describe(self) -> dict:
        return {"kind": "exact"}


class EncoderSensing:
    """Encoder quantisation of the measured angles, velocities by backward differences (docs/control.md).

    The measured angle is ``round((angle + offset) / c) * c`` with ``c = 2 pi /
    counts_per_rev``; the measured velocity is ``(a_j - a_{j-1}) / h`` of the
    quantised angles of consecutive PD updates (zero at the first update). Call
    :meth:`measure` once per PD update in order (a repeated call for the same update
    returns the same measurement).
    """

    def __init__(self, n: int, counts_per_rev: int, h: float) -> None:
        self.n = n
        self.counts_per_rev = int(counts_per_rev)
        self.count_rad = 2 * np.pi / self.counts_per_rev
        self.h = float(h)
        self._j: int | None = None  # last committed update
        self._meas: tuple[np.ndarray, ...] | None = None  # its (q, qd, theta, thetad)

    def quantise(self, angle: np.ndarray) -> np.ndarray:
        """``round(angle / c) * c`` (rad)."""
        return np.round(np.asarray(angle, dtype=float) / self.count_rad) * self.count_rad

    def _angles(self, s: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        return self.quantise(s[..., :n] + off[..., 1, :]), self.quantise(s[..., n:2 * n] + off[..., 0, :])

    def measure(self, j: int, s: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(q, q', theta, theta')`` at update j from state ``s`` (4n,) and offsets ``off`` (2, n); commits j."""
        if self._j == j:
            return self._meas
        q, th = self._angles(s, off)
        if self._meas is None or self._j != j - 1:
            qd, thd = np.zeros(self.n), np.zeros(self.n)
        else:
            qd, thd = (q - self._meas[0]) / self.h, (th - self._meas[2]) / self.h
        self._j, self._meas = j, (q, qd, th, thd)
        return self._meas

    def commit(self, j: int, meas: np.ndarray) -> None:
        """Take ``meas`` (4, n): ``(q, q', theta, theta')`` as the measurement of update ``j`` (made elsewhere)."""
        self._j, self._meas = j, tuple(np.array(m, dtype=float) for m in meas)

    def describe(self) -> dict:
        return {"kind": "encoder", "counts_per_rev": self.counts_per_rev, "count_rad": self.count_rad,
                "velocity": "backward difference over one PD update"}
