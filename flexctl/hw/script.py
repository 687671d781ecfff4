"""Bring-up programs: the set-point sequences ``flexctl hw calibrate`` and ``hw identify`` play.

A program is a set point per bench period for every joint, as offsets (rad) from the
pose the arm is in when the run starts, plus an integer label per period that tells the
fit which rows belong to what (0: nothing to fit). :class:`ProgramStrategy` plays it
through the ordinary bench loop (:class:`flexctl.hw.loop.Bench`), so the joint and
pulse limits, the Stop on any fault and the incremental log are those of ``hw run``.

Calibration program (``hw.calibrate``)
    ``poses`` rest poses of all sensed joints at once, each joint within
    ``+-span_deg`` of its start angle in a fixed design (joint ``i`` visits the fractions
    ``linspace(-1, 1, poses)`` in a different order, so the link pitches vary too). Every
    pose is reached twice, once ramping up from rest ``approach_deg`` below and once down
    from rest ``approach_deg`` above (so every arrival is the same short move whatever
    came before), and held ``settle_s``; the following ``average_s`` are
    labelled with the visit number (1, 2, ...).

Identification program (``hw.identify``)
    One sensed joint after the other (the others hold): a baseline hold, a small step and
    back, a large step (towards the side the joint limits leave more room on, shrunk to fit
    them with a 2 deg margin), a ramp back at ``ramp_speed_deg_s``, each level held
    ``hold_s``; then a frequency sweep (phase 9: a linear chirp of ``sweep_amplitude_deg``
    from ``sweep_start_hz`` to ``sweep_end_hz`` over ``sweep_s``, on the large step's side,
    back to the start angle and held ``hold_s``). Then the deadband staircase, towards the same side: a step to its bottom
    (phase 5), up over ``2 deadband_span_deg`` in steps of about ``deadband_step_deg``
    each held ``deadband_dwell_s`` (phase 6), the same way back down (phase 7) and a step
    back to the start angle (phase 8); the span shrinks to fit the limits. Rows of joint
    ``j`` are labelled ``10 j + phase`` (phase 0..9, the sweep's 9 between 4 and 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexctl.hw.settings import CalibrateSettings, IdentifySettings
from flexctl.control.strategy import Command

__all__ = ["Program", "ProgramStrategy", "calibration_program", "identification_program",
           "visit_table", "LIMIT_MARGIN_DEG"]

LIMIT_MARGIN_DEG = 2.0


class Program:
    """Builder of a set-point program on the period grid (offsets in rad, joints 1..6)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.cur = np.zeros(6)
        self._rows: list[np.ndarray] = []
        self._labels: list[int] = []

    def hold(self, seconds: float, label: int = 0) -> "Program":
        """Keep the current set point for ``seconds``."""
        for _ in range(max(1, int(round(seconds / self.period_s)))):
            self._rows.append(self.cur.copy())
            self._labels.append(label)
        return self

    def step(self, offset: np.ndarray) -> "Program":
        """Jump to ``offset`` (takes effect in the next row)."""
        self.cur = np.asarray(offset, dtype=float).copy()
        return self

    def ramp(self, offset: np.ndarray, speed_rad_s: float, label: int = 0) -> "Program":
        """Move to ``offset`` at ``speed_rad_s`` (the fastest joint sets the duration)."""
        goal = np.asarray(offset, dtype=float)
        dist = float(np.max(np.abs(goal - self.cur)))
        n = max(1, int(math.ceil(dist / (speed_rad_s * self.period_s))))
        start = self.cur.copy()
        for i in range(1, n + 1):
            self._rows.append(start + (goal - start) * i / n)
            self._labels.append(label)
        self.cur = goal.copy()
        return self

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(offsets (n, 6) rad, labels (n,) int)``."""
        return np.array(self._rows, dtype=float).reshape(-1, 6), np.array(self._labels, dtype=int)


def _room(q0: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = math.radians(LIMIT_MARGIN_DEG)
    return np.maximum(upper - m - q0, 0.0), np.maximum(q0 - (lower + m), 0.0)


def _orders(n: int, k: int) -> list[list[int]]:
    """``k`` permutations of range(n): multiplication by distinct units modulo ``n``."""
    units = [a for a in range(1, max(n, 2)) if math.gcd(a, n) == 1]
    picks = [units[min(i * 2, len(units) - 1)] if i else 1 for i in range(k)]
    return [[(m * a + i) % n for m in range(n)] for i, a in enumerate(picks)]


def visit_table(cfg: CalibrateSettings, joints: list[int]) -> np.ndarray:
    """Pose fractions per visit: (2 * poses, len(joints)) in [-1, 1] (visits in order)."""
    f = np.linspace(-1.0, 1.0, cfg.poses)
    orders = _orders(cfg.poses, len(joints))
    poses = np.array([[f[orders[i][m]] for i in range(len(joints))] for m in range(cfg.poses)])
    return np.repeat(poses, 2, axis=0)


def calibration_program(cfg: CalibrateSettings, period_s: float, joints: list[int], q0: np.ndarray,
                        lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The calibration program (module docstring) for the sensed ``joints`` (1-based)."""
    up, down = _room(q0, lower, upper)
    idx = [j - 1 for j in joints]
    span = math.radians(cfg.span_deg)
    appr = math.radians(cfg.approach_deg)
    speed = math.radians(cfg.speed_deg_s)
    prog = Program(period_s).hold(0.2)
    for v, frac in enumerate(visit_table(cfg, joints), start=1):
        pose = np.zeros(6)
        pose[idx] = np.clip(frac * span, -(down[idx] - appr).clip(0.0), (up[idx] - appr).clip(0.0))
        side = -1.0 if v % 2 else 1.0  # odd visits from below, even ones from above
        before = pose.copy()
        before[idx] += side * appr
        prog.ramp(before, speed).hold(0.2).ramp(pose, speed).hold(cfg.settle_s).hold(cfg.average_s, label=v)
    prog.ramp(np.zeros(6), speed).hold(0.2)
    return prog.arrays()


def identification_program(cfg: IdentifySettings, period_s: float, joints: list[int], q0: np.ndarray,
                           lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The identification program (module docstring) for the sensed ``joints`` (1-based)."""
    up, down = _room(q0, lower, upper)
    prog = Program(period_s)
    for j in joints:
        i = j - 1
        direction = 1.0 if up[i] >= down[i] else -1.0
        room = max(up[i], down[i])
        small = min(math.radians(cfg.small_step_deg), room)
        large = min(math.radians(cfg.large_step_deg), room)
        e = np.zeros(6)
        e[i] = direction
        prog.step(np.zeros(6)).hold(0.3, 10 * j)
        prog.step(small * e).hold(cfg.hold_s, 10 * j + 1)
        prog.step(np.zeros(6)).hold(cfg.hold_s, 10 * j + 2)
        prog.step(large * e).hold(cfg.hold_s, 10 * j + 3)
        prog.ramp(np.zeros(6), math.radians(cfg.ramp_speed_deg_s), 10 * j + 4).hold(cfg.hold_s, 10 * j + 4)
        if cfg.sweep_amplitude_deg > 0.0:
            _sweep(prog, cfg, i, up[i], down[i], direction, 10 * j + 9)
        # the deadband staircase: from the start angle towards the large step's side
        span = min(math.radians(cfg.deadband_span_deg), 0.5 * (up[i] + down[i]))
        centre = min(max(direction * span, span - down[i]), up[i] - span)
        n = max(1, int(round(2.0 * span / math.radians(cfg.deadband_step_deg))))
        unit = np.zeros(6)
        unit[i] = 1.0
        prog.step((centre - span) * unit).hold(2.0 * cfg.deadband_dwell_s, 10 * j + 5)
        for phase, way in ((6, 1.0), (7, -1.0)):
            for k in range(1, n + 1):
                prog.step((centre + way * span * (2.0 * k / n - 1.0)) * unit)
                prog.hold(cfg.deadband_dwell_s, 10 * j + phase)
        prog.step(np.zeros(6)).hold(cfg.deadband_dwell_s, 10 * j + 8)
    return prog.arrays()


def _sweep(prog: Program, cfg: IdentifySettings, i: int, up: float, down: float, direction: float,
           label: int) -> None:
    """A linear chirp of joint ``i`` on the large step's side of its start, then back to the start and a hold."""
    amp = min(math.radians(cfg.sweep_amplitude_deg), 0.5 * (up + down))
    centre = min(max(direction * amp, amp - down), up - amp)
    t = np.arange(1, int(round(cfg.sweep_s / prog.period_s)) + 1) * prog.period_s
    f0, f1 = cfg.sweep_start_hz, cfg.sweep_end_hz
    phase = 2.0 * math.pi * (f0 * t + 0.5 * (f1 - f0) / cfg.sweep_s * t ** 2)
    e = np.zeros(6)
    e[i] = 1.0
    prog.step(centre * e).hold(0.3, label)
    for x in centre + amp * np.sin(phase):
        prog.step(x * e).hold(prog.period_s, label)
    prog.step(np.zeros(6)).hold(cfg.hold_s, label)


Builder = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class ProgramStrategy:
    """Plays a program through the bench loop (the strategy interface of :mod:`flexctl.control.strategy`).

    Parameters
    ----------
    name : str
        Shown in the summary (``calibrate``, ``identify``, ``probe``).
    build : callable
        ``build(q0) -> (offsets (n, 6), labels (n,))``, called at :meth:`reset` with the
        start pose (rad), so the program is laid around where the arm really is.
    """

    name: str
    build: Builder
    q0: np.ndarray = field(default_factory=lambda: np.zeros(6))
    offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    labels: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    k: int = 0
    label: int = 0
    log_columns: tuple[str, ...] = ("program_label",)

    def reset(self, ctx) -> None:
        """Lay the program around the start pose ``ctx.q0`` (rad) of a bench context."""
        self.q0 = np.array(ctx.q0, dtype=float)
        self.offsets, self.labels = self.build(self.q0)
        self.k = 0

    @property
    def finished(self) -> bool:
        """True once every row has been played (the bench then ends the run)."""
        return self.k >= len(self.labels)

    def command(self, obs) -> Command:
        """This period's set points (rad): the next row of the program (the target is ignored)."""
        row = min(self.k, len(self.labels) - 1)
        self.label = int(self.labels[row])
        self.k += 1
        return Command(self.q0 + self.offsets[row])

    def log_values(self) -> list[float]:
        """The label of the row just played (logged as ``program_label``)."""
        return [self.label]

    def stats(self) -> dict:
        return {"rows": len(self.labels), "played": self.k}
