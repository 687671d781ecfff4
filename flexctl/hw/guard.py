"""The run-time set-point guard (docs/hardware.md, Safety behaviour): chatter and excursions.

Per joint, on the set points actually sent (after the limits) and per target segment:

* a **reversal** is a leg of set-point motion (a run of moves the same way) against the
  segment's way, from the set point at its start to the target (in a segment whose
  target equals its start, any leg after the first); its size is the leg's length so
  far. Set points chattering by +-125 deg every period make legs of 125 deg; an MPC set
  point that leads past the target and comes back is one reversal of the size it came
  back by; the landing's corrections (at most 12 pulse steps, about 1 deg) are reversals
  far below any limit.
* an **excursion** is how far a set point leaves the segment's path: the interval between
  the set point at the segment's start and the target, widened by the offset between set
  point and measured joint at the segment's start (the calibration error and sag the
  controller must keep adding).

:class:`SetpointGuard` keeps the largest of each (the summary's ``setpoints``) and says
when one exceeds its limit (``hw.guard``): the bench then stops with a hold (exit 9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SetpointGuard", "GuardReport"]

_EPS = 1e-9


@dataclass
class GuardReport:
    """Largest reversal and excursion per joint (deg), and the number of reversals."""

    largest_reversal_deg: list[float] = field(default_factory=lambda: [0.0] * 6)
    largest_excursion_deg: list[float] = field(default_factory=lambda: [0.0] * 6)
    reversals: list[int] = field(default_factory=lambda: [0] * 6)

    def to_dict(self) -> dict:
        return {"largest_reversal_deg": max(self.largest_reversal_deg),
                "largest_excursion_deg": max(self.largest_excursion_deg),
                "per_joint": {"largest_reversal_deg": [round(v, 4) for v in self.largest_reversal_deg],
                              "largest_excursion_deg": [round(v, 4) for v in self.largest_excursion_deg],
                              "reversals": list(self.reversals)}}


class SetpointGuard:
    """Tracks the set points of a run (rad in, deg out); see the module docstring.

    Parameters
    ----------
    max_reversal_deg, max_excursion_deg : float
        Limits; :meth:`update` returns a message when one is exceeded (``inf``: report only).
    """

    def __init__(self, max_reversal_deg: float, max_excursion_deg: float) -> None:
        self.max_reversal = math.radians(max_reversal_deg)
        self.max_excursion = math.radians(max_excursion_deg)
        self.report = GuardReport()
        self._segment: int | None = None

    def _start(self, u: np.ndarray, target: np.ndarray, q: np.ndarray) -> None:
        self._lo = np.minimum(u, target) - np.abs(u - q)
        self._hi = np.maximum(u, target) + np.abs(u - q)
        self._dir = np.zeros(6)      # direction of the current leg (0: none yet)
        self._way = np.sign(np.where(np.abs(target - u) > 1e-6, target - u, 0.0))
        self._legs = np.zeros(6, dtype=int)
        self._leg_start = u.copy()
        self._last = u.copy()

    def update(self, segment: int, u: np.ndarray, target: np.ndarray, q: np.ndarray,
               u_before: np.ndarray) -> str | None:
        """One period: ``u`` the set points sent, ``u_before`` those of the previous period,
        ``q`` the joint estimate (rad, (6,)). Returns why the guard trips, or None."""
        u = np.asarray(u, float)
        if segment != self._segment:
            self._segment = segment
            self._start(np.asarray(u_before, float), np.asarray(target, float), np.asarray(q, float))
        du = u - self._last
        moving = np.abs(du) > _EPS
        turn = moving & (np.sign(du) != self._dir) & (self._dir != 0)
        new_leg = moving & ((self._dir == 0) | turn)
        self._leg_start = np.where(new_leg, self._last, self._leg_start)
        self._legs = self._legs + new_leg
        self._dir = np.where(moving, np.sign(du), self._dir)
        self._last = u.copy()
        rep = self.report
        reversing = np.where(self._way != 0, self._dir == -self._way, self._legs >= 2)
        rev = np.where(reversing, np.abs(u - self._leg_start), 0.0)
        exc = np.maximum(np.maximum(self._lo - u, u - self._hi), 0.0)
        for j in range(6):
            rep.reversals[j] += int(turn[j])
            rep.largest_reversal_deg[j] = max(rep.largest_reversal_deg[j], math.degrees(rev[j]))
            rep.largest_excursion_deg[j] = max(rep.largest_excursion_deg[j], math.degrees(exc[j]))
        j = int(np.argmax(rev))
        if rev[j] > self.max_reversal:
            return (f"set-point guard: joint {j + 1}'s set point reversed by {math.degrees(rev[j]):.1f} deg "
                    f"(limit hw.guard.max_reversal_deg = {math.degrees(self.max_reversal):g})")
        j = int(np.argmax(exc))
        if exc[j] > self.max_excursion:
            return (f"set-point guard: joint {j + 1}'s set point left its path by {math.degrees(exc[j]):.1f} deg "
                    f"(limit hw.guard.max_excursion_deg = {math.degrees(self.max_excursion):g})")
        return None
