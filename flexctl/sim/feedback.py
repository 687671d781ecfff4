"""Corruption of the feedback path: measurement noise and disturbances (docs/control.md).

Both controllers see corrupted *measured angles* (theta and q); the true state
is never touched. A corruption produces additive offsets for every PD update of
a sampling window; the MPC sees the offsets of the first update (its sample
instant), the PD sees each update's own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["FeedbackCorruption", "NoCorruption", "UniformNoise", "StepDisturbance", "Combined"]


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
