"""PD against the hierarchy: the SSE tables of the paper (Table 6), its robustness cases and a PD sweep.

Both strategies run on the same scenario with the same PD gains and, in the
robustness cases, the same corruption draws (each strategy gets a fresh
corruption built from the same seed).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexctl import paper
from flexctl.config.control import PDConfig
from flexctl.config.schema import FlexctlConfig
from flexctl.config.sim import DisturbanceCase, NoiseCase
from flexctl.core.poly353 import Trajectory353
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import Scenario, build_scenario
from flexctl.sim.feedback import FeedbackCorruption, StepDisturbance, UniformNoise
from flexctl.sim.metrics import improvement_pct
from flexctl.sim.runner import SimResult

__all__ = ["Comparison", "compare", "noise_study", "disturbance_case", "pd_sweep", "NoiseStudy",
           "SweepResult", "paper_table6", "strategy_entry"]

CorruptionFactory = Callable[[], FeedbackCorruption | None]


def paper_table6() -> dict:
    """The paper's Table 6 in the shape of :meth:`Comparison.to_dict`."""
    t = paper.TABLE6
    return {
        "pd": {"terminal_sse": t["pd"]["terminal"], "joint_sse": list(t["pd"]["joints"])},
        "hierarchical": {"terminal_sse": t["hierarchical"]["terminal"],
                         "joint_sse": list(t["hierarchical"]["joints"])},
        "improvement_pct": {"terminal": t["improvement_pct"]["terminal"],
                            "joints": list(t["improvement_pct"]["joints"])},
        "units": t["units"],
    }


def strategy_entry(res: SimResult) -> dict:
    """The SSE entries of one strategy in a comparison table."""
    m = res.metrics
    return {
        "terminal_sse_mm2": m["terminal_sse_mm2"],
        "joint_sse_deg2": list(m["joint_sse_deg2"]),
        "terminal_sse_motor_mm2": m["terminal_sse_motor_mm2"],
        "joint_sse_motor_deg2": list(m["joint_sse_motor_deg2"]),
        "terminal_rms_mm": m["terminal_rms_mm"],
        "terminal_max_mm": m["terminal_max_mm"],
    }


@dataclass
class Comparison:
    """SSE of both strategies on one scenario, and the improvement (docs/control.md)."""

    pd: dict
    hierarchical: dict
    case: dict = field(default_factory=dict)

    @property
    def improvement(self) -> dict:
        pd, hi = self.pd, self.hierarchical
        return {
            "terminal": improvement_pct(pd["terminal_sse_mm2"], hi["terminal_sse_mm2"]),
            "joints": improvement_pct(pd["joint_sse_deg2"], hi["joint_sse_deg2"]).tolist(),
            "terminal_motor": improvement_pct(pd["terminal_sse_motor_mm2"], hi["terminal_sse_motor_mm2"]),
            "joints_motor": improvement_pct(pd["joint_sse_motor_deg2"], hi["joint_sse_motor_deg2"]).tolist(),
        }

    def to_dict(self) -> dict:
        return {
            "pd": self.pd,
            "hierarchical": self.hierarchical,
            "improvement_pct": self.improvement,
            "units": {"terminal": "mm^2 (wrist centre, FK of link angles q)",
                      "joints": "deg^2 (link angles q)", "*_motor_*": "same with motor angles theta"},
            "case": self.case,
            "paper_table6": paper_table6(),
        }

    def rows(self) -> tuple[list[str], list[list]]:
        """``compare.csv``: one row per strategy/improvement, terminal then joints."""
        n = len(self.pd["joint_sse_deg2"])
        header = ["row", "terminal", *[f"joint{i + 1}" for i in range(n)]]
        imp = self.improvement
        t6 = paper.TABLE6
        rows = [
            ["pd_sse", self.pd["terminal_sse_mm2"], *self.pd["joint_sse_deg2"]],
            ["hierarchical_sse", self.hierarchical["terminal_sse_mm2"], *self.hierarchical["joint_sse_deg2"]],
            ["improvement_pct", imp["terminal"], *imp["joints"]],
            ["pd_sse_motor", self.pd["terminal_sse_motor_mm2"], *self.pd["joint_sse_motor_deg2"]],
            ["hierarchical_sse_motor", self.hierarchical["terminal_sse_motor_mm2"],
             *self.hierarchical["joint_sse_motor_deg2"]],
            ["improvement_motor_pct", imp["terminal_motor"], *imp["joints_motor"]],
            ["paper_pd_sse", t6["pd"]["terminal"], *t6["pd"]["joints"]],
            ["paper_hierarchical_sse", t6["hierarchical"]["terminal"], *t6["hierarchical"]["joints"]],
            ["paper_improvement_pct", t6["improvement_pct"]["terminal"], *t6["improvement_pct"]["joints"]],
        ]
        return header, rows


def compare(sc: Scenario, corruption: CorruptionFactory | None = None, case: dict | None = None,
            progress: Callable[[str, int, int], None] | None = None) -> tuple[Comparison, dict[str, SimResult]]:
    """Run PD and the hierarchy on ``sc`` (same corruption draws for both)."""
    results: dict[str, SimResult] = {}
    for name in ("pd", "hierarchical"):
        cb = None if progress is None else (lambda k, K, name=name: progress(name, k, K))
        results[name] = run_strategy(sc, make_strategy(name, sc), corruption() if corruption else None, cb)
    table = Comparison(strategy_entry(results["pd"]), strategy_entry(results["hierarchical"]), case or {})
    return table, results


# -- Case 1: noise over seeds ---------------------------------------------------------------
@dataclass
class NoiseStudy:
    """Case 1 over several seeds: each seed's table and the mean/spread of every entry."""

    seeds: list[int]
    tables: list[Comparison]
    case: dict

    def _stack(self, get: Callable[[Comparison], float | list]) -> np.ndarray:
        return np.array([get(t) for t in self.tables], dtype=float)

    def mean_table(self) -> Comparison:
        def avg(strategy: str, key: str):
            v = self._stack(lambda t: getattr(t, strategy)[key]).mean(axis=0)
            return v.tolist() if v.ndim else float(v)

        keys = self.tables[0].pd.keys()
        return Comparison({k: avg("pd", k) for k in keys}, {k: avg("hierarchical", k) for k in keys},
                          {**self.case, "aggregate": f"mean over {len(self.seeds)} seeds"})

    def spread(self) -> dict:
        """Mean, std, min and max over seeds of each SSE and improvement."""
        out = {}
        for label, get in (
            ("pd_terminal_sse_mm2", lambda t: t.pd["terminal_sse_mm2"]),
            ("hierarchical_terminal_sse_mm2", lambda t: t.hierarchical["terminal_sse_mm2"]),
            ("pd_joint_sse_deg2", lambda t: t.pd["joint_sse_deg2"]),
            ("hierarchical_joint_sse_deg2", lambda t: t.hierarchical["joint_sse_deg2"]),
            ("improvement_terminal_pct", lambda t: t.improvement["terminal"]),
            ("improvement_joints_pct", lambda t: t.improvement["joints"]),
        ):
            v = self._stack(get)
            out[label] = {s: (f(v, axis=0).tolist() if v.ndim > 1 else float(f(v)))
                          for s, f in (("mean", np.mean), ("std", np.std), ("min", np.min), ("max", np.max))}
        return out

    def to_dict(self) -> dict:
        return {**self.mean_table().to_dict(), "spread": self.spread(),
                "seeds": [{"seed": s, **t.to_dict()} for s, t in zip(self.seeds, self.tables)]}


def _noise_seed(args: tuple) -> tuple[Comparison, dict[str, SimResult] | None]:
    cfg, target, source, case, seed, keep = args
    sc = build_scenario(cfg, target, target_source=source)
    table, runs = compare(sc, lambda: UniformNoise(case.amplitude_rad, np.random.default_rng(seed), seed),
                          {"kind": "noise", "amplitude_rad": case.amplitude_rad, "seed": seed})
    return table, (runs if keep else None)


def noise_study(cfg: FlexctlConfig, target: Trajectory353 | None = None, target_source: dict | None = None,
                case: NoiseCase | None = None, seeds: int | None = None, workers: int | None = None,
                keep_first: bool = True,
                progress: Callable[[int, int], None] | None = None) -> tuple[NoiseStudy, dict[str, SimResult] | None]:
    """Case 1 on ``seeds`` consecutive seeds from ``case.seed``, in parallel processes.

    Returns the study and the runs of the first seed (for figures) when ``keep_first``.
    Every seed's result is independent of the number of workers.
    """
    case = case or cfg.cases.noise
    n = seeds or case.seeds
    seed_list = [case.seed + i for i in range(n)]
    jobs = [(cfg, target, target_source, case, s, keep_first and i == 0) for i, s in enumerate(seed_list)]
    workers = max(1, min(workers or os.cpu_count() or 1, n))
    outs = []
    if workers == 1:
        for i, j in enumerate(jobs):
            outs.append(_noise_seed(j))
            if progress:
                progress(i + 1, n)
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            for i, o in enumerate(ex.map(_noise_seed, jobs)):
                outs.append(o)
                if progress:
                    progress(i + 1, n)
    study = NoiseStudy(seed_list, [o[0] for o in outs],
                       {"kind": "noise", "amplitude_rad": case.amplitude_rad, "distribution": "uniform",
                        "first_seed": case.seed, "seeds": n})
    return study, outs[0][1]


# -- Case 2: disturbance ------------------------------------------------------------------
def disturbance_case(sc: Scenario, case: DisturbanceCase,
                     progress: Callable[[str, int, int], None] | None = None) -> tuple[Comparison, dict[str, SimResult]]:
    """Case 2: the configured offset on the measured angles for a time window."""
    dist = StepDisturbance(case.amplitude_rad, case.start_s, case.duration_s, tuple(case.joints))
    return compare(sc, lambda: dist, dist.describe(), progress)


# -- PD-gain sweep --------------------------------------------------------------------------
@dataclass
class SweepResult:
    """The comparison repeated over PD bandwidths (same MPC settings)."""

    w_rad_s: list[float]
    tables: list[Comparison]

    def to_dict(self) -> dict:
        return {"w_rad_s": self.w_rad_s,
                "entries": [{"w_rad_s": w, **t.to_dict()} for w, t in zip(self.w_rad_s, self.tables)]}

    def rows(self) -> tuple[list[str], list[list]]:
        n = len(self.tables[0].pd["joint_sse_deg2"])
        header = ["w_rad_s", "pd_terminal_sse_mm2", "hierarchical_terminal_sse_mm2", "improvement_terminal_pct",
                  *[f"improvement_joint{i + 1}_pct" for i in range(n)]]
        rows = [[w, t.pd["terminal_sse_mm2"], t.hierarchical["terminal_sse_mm2"], t.improvement["terminal"],
                 *t.improvement["joints"]] for w, t in zip(self.w_rad_s, self.tables)]
        return header, rows


def _sweep_one(args: tuple) -> Comparison:
    cfg, target, source, w = args
    pd_cfg = PDConfig(w_rad_s=w, zeta=cfg.control.pd.zeta, torque_limit_nm=cfg.control.pd.torque_limit_nm)
    sc = build_scenario(cfg, target, target_source=source, pd_override=pd_cfg)
    table, _ = compare(sc, case={"kind": "pd_sweep", "w_rad_s": w, "pd_gains": sc.gains.to_dict()})
    return table


def pd_sweep(cfg: FlexctlConfig, target: Trajectory353 | None = None, target_source: dict | None = None,
             w_list: list[float] | None = None, workers: int | None = None) -> SweepResult:
    """The comparison for each PD bandwidth in ``w_list`` (default ``cfg.sweep.w_rad_s``)."""
    ws = list(w_list or cfg.sweep.w_rad_s)
    jobs = [(cfg, target, target_source, w) for w in ws]
    workers = max(1, min(workers or os.cpu_count() or 1, len(ws)))
    if workers == 1:
        tables = [_sweep_one(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            tables = list(ex.map(_sweep_one, jobs))
    return SweepResult(ws, tables)
