"""Planning-layer benchmark: the issue-4 targets, measured (not asserted).

Usage::

    /work/venv/bin/python benchmarks/bench_planning.py [--runs 10] [--seed 1] [--json OUT]

Measures on the paper's problem (Table 4 waypoints, V_max = 1 rad/s):

* the exact optimum: value and runtime (best and median of repeats; target < 50 ms);
* one GA run with the paper's population and generations (paper preset, paper mode
  per joint + Step 8, and synchronised): runtime (target < 0.5 s);
* ``--runs`` seeds of: GA default preset (synchronised; target: every run within
  0.1 % of the exact optimum), GA paper preset (paper mode; its spread as it is), PSO
  with the paper's settings (synchronised and paper mode);
* the paper's own published GA and PSO times evaluated exactly.

Seeds are ``seed + i`` for run ``i`` (as in ``flexctl plan --study table5``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

from flexctl import paper
from flexctl.planning.exact import exact_optimum
from flexctl.planning.planner import PlanSettings, plan
from flexctl.planning.problem import PlanningProblem
from flexctl.planning.search import GA_PRESETS


def _timed(fn, repeats: int) -> tuple[float, float]:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", default=None, help="also write the results to this file")
    args = ap.parse_args()

    pb = PlanningProblem(np.radians(np.array(paper.TABLE4_DEG)), paper.V_MAX_RAD_S)
    opt = exact_optimum(pb)
    best, med = _timed(lambda: exact_optimum(pb), args.repeats)
    out: dict = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "processor": platform.processor() or platform.machine()},
        "exact_optimum": {"total_time_s": opt.total_time_s, "times_s": opt.times_s.tolist(),
                          "active": opt.active, "runtime_best_ms": best * 1e3,
                          "runtime_median_ms": med * 1e3, "target_ms": 50},
    }

    def settings(method, mode, preset, seed):
        return PlanSettings(method, mode, seed, GA_PRESETS[preset], ga_preset=preset)

    one = {}
    for label, (method, mode, preset) in {"ga_paper_preset_paper_mode": ("ga", "paper", "paper"),
                                          "ga_paper_preset_sync": ("ga", "sync", "paper"),
                                          "ga_default_sync": ("ga", "sync", "default"),
                                          "pso_paper_sync": ("pso", "sync", "paper")}.items():
        s = settings(method, mode, preset, args.seed)
        b, m = _timed(lambda s=s: plan(pb, s, optimum=opt), max(3, args.repeats // 4))
        one[label] = {"runtime_best_s": b, "runtime_median_s": m}
    one["ga_paper_preset_paper_mode"]["target_s"] = 0.5
    out["one_run"] = one

    studies = {}
    for label, (method, mode, preset) in {"ga_default_sync": ("ga", "sync", "default"),
                                          "ga_paper_preset_paper_mode": ("ga", "paper", "paper"),
                                          "ga_paper_preset_sync": ("ga", "sync", "paper"),
                                          "pso_paper_sync": ("pso", "sync", "paper"),
                                          "pso_paper_paper_mode": ("pso", "paper", "paper")}.items():
        rows = []
        for i in range(args.runs):
            r = plan(pb, settings(method, mode, preset, args.seed + i), optimum=opt)
            rows.append({"seed": args.seed + i, "total_time_s": r.total_time_s, "feasible": r.feasible,
                         "gap_to_optimum_pct": r.gap_to_optimum_pct, "runtime_s": r.runtime_s,
                         "times_s": r.times_s.tolist()})
        tot = np.array([x["total_time_s"] for x in rows])
        gap = np.array([x["gap_to_optimum_pct"] for x in rows])
        studies[label] = {
            "runs": rows, "feasible": int(sum(x["feasible"] for x in rows)),
            "total_time_s": {"min": float(tot.min()), "median": float(np.median(tot)),
                             "max": float(tot.max()), "std": float(tot.std())},
            "gap_to_optimum_pct": {"min": float(gap.min()), "max": float(gap.max())},
            "within_0.1_pct": int(np.sum(gap <= 0.1)),
        }
    out["studies"] = studies
    out["paper_table5_s"] = {"ga": list(paper.TABLE5_GA_S), "pso": list(paper.TABLE5_PSO_S)}
    ev = {}
    for name, t in (("ga", paper.GA_TIMES_S), ("pso", paper.PSO_TIMES_S)):
        e = pb.evaluate(np.array(t))
        ev[name] = {"times_s": list(t), "total_time_s": e.total_time_s, "feasible": e.feasible,
                    "peak_velocity_rad_s": e.peak_velocity_rad_s.max(axis=1).tolist(),
                    "required_scale": e.required_scale, "reason": e.reason,
                    "gap_to_optimum_pct": 100 * (e.total_time_s / opt.total_time_s - 1)}
    out["paper_times_evaluated"] = ev
    text = json.dumps(out, indent=2)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    print(text)
    return out


if __name__ == "__main__":
    main()
