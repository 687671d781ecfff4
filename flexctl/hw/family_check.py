"""The bench's targets on an emulated servo family (docs/hardware.md, "Servo families").

For one emulator (``hw.emulator`` updated with a servo family, e.g. from
:func:`flexctl.hw.emulator.draw_servo_family`) and a few seeds, in simulated time:
:func:`flexctl.hw.bringup.simulated_bringup` (calibrate, identify), then the config's run
with the hierarchical strategy and with ``pd`` on a fresh emulator (seed ``1000 + seed``).
Per run: the segments of joints 2-4 within ``0.1 deg`` steady-state error and ``1 %``
overshoot (on the bench's sensor-based estimate, what ``summary.json`` reports), the worst
segment error, the set-point guard's largest reversal and excursion, and whether the true
joints stayed inside their limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexctl.config.schema import FlexctlConfig
from flexctl.hw.bringup import simulated_bringup
from flexctl.hw.calibration import Calibration
from flexctl.hw.setup import calibration, make_bench

__all__ = ["RunCheck", "FamilyCheck", "check_family", "SSE_AIM_DEG", "OVERSHOOT_AIM_PCT"]

SSE_AIM_DEG = 0.1
OVERSHOOT_AIM_PCT = 1.0
CHAIN = (2, 3, 4)


class _Sink:
    def write(self, values) -> None:
        pass


@dataclass
class RunCheck:
    """One seed: the hierarchical run's figures and ``pd``'s worst segment on the same servo."""

    seed: int
    segments: int
    segments_ok: int
    worst_error_deg: float
    worst_overshoot_pct: float
    pd_worst_error_deg: float
    pd_worst_overshoot_pct: float
    largest_reversal_deg: float
    largest_excursion_deg: float
    within_limits: bool
    status: str
    identified: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class FamilyCheck:
    """All seeds of one family."""

    family: dict
    runs: list[RunCheck]

    @property
    def share_ok(self) -> float:
        return sum(r.segments_ok for r in self.runs) / max(1, sum(r.segments for r in self.runs))

    def to_dict(self) -> dict:
        return {"family": self.family, "share_ok": self.share_ok, "runs": [r.to_dict() for r in self.runs]}


def _run(run_hw, truth_hw, strategy: str, seed: int, cal: Calibration):
    from flexctl.hw.emulator import SimulatedBench  # the emulator only when asked

    sim = SimulatedBench(truth_hw, np.random.default_rng(seed))
    inside = [True]
    sleep = sim.sleep

    def watched_sleep(seconds: float) -> None:
        sleep(seconds)
        q = sim.physics.joints
        inside[0] &= bool(np.all(q >= cal.lower - 1e-9) and np.all(q <= cal.upper + 1e-9))

    res = make_bench(run_hw, strategy, sim.arm, sim.sensors, clock=sim.clock, sleep=watched_sleep).run(_Sink())
    segs = [s for j in CHAIN for s in res.joints[j - 1].segments]
    return res, segs, inside[0]


def check_family(cfg: FlexctlConfig, seeds: tuple[int, ...] = (0, 1, 2, 3, 4)) -> FamilyCheck:
    """Bring-up then the run, per seed, on ``cfg.hw.emulator`` (the truth); see the module docstring."""
    truth = cfg.hw
    cal = calibration(truth)
    runs = []
    for seed in seeds:
        hw, _, sm = simulated_bringup(cfg, np.random.default_rng(seed))
        res, segs, inside = _run(hw, truth, "hierarchical", 1000 + seed, cal)
        _, pd_segs, _ = _run(hw, truth, "pd", 1000 + seed, cal)
        ok = [abs(s.steady_state_error_deg) <= SSE_AIM_DEG and (s.overshoot_pct or 0.0) <= OVERSHOOT_AIM_PCT
              for s in segs]
        runs.append(RunCheck(
            seed=seed, segments=len(segs), segments_ok=int(sum(ok)),
            worst_error_deg=max((abs(s.steady_state_error_deg) for s in segs), default=float("nan")),
            worst_overshoot_pct=max((s.overshoot_pct or 0.0 for s in segs), default=float("nan")),
            pd_worst_error_deg=max((abs(s.steady_state_error_deg) for s in pd_segs), default=float("nan")),
            pd_worst_overshoot_pct=max((s.overshoot_pct or 0.0 for s in pd_segs), default=float("nan")),
            largest_reversal_deg=res.setpoints["largest_reversal_deg"],
            largest_excursion_deg=res.setpoints["largest_excursion_deg"],
            within_limits=inside, status=res.status, identified=sm))
    em = truth.emulator
    family = {k: getattr(em, k) for k in ("servo_gain_1_s", "motor_lag_s", "deadband_deg", "rate_limit_deg_s",
                                          "backlash_deg")}
    return FamilyCheck(family, runs)
