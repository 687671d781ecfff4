"""Performance figures (``flexctl bench``): plant step cost, PD and hierarchical runs, MPC step times.

Speed is measured here, never asserted in unit tests. Each figure is the best
(minimum) of ``repeats`` runs unless stated, which is the usual way to factor out
other load on the machine.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from flexctl.config.schema import FlexctlConfig
from flexctl.control.pd import pd_feedback_matrix
from flexctl.core.integrator import TrapezoidWindowIntegrator
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.planning import problem_from_config
from flexctl.experiments.scenario import build_scenario
from flexctl.planning.exact import exact_optimum
from flexctl.planning.planner import PlanSettings, plan
from flexctl.planning.search import GA_PRESETS

__all__ = ["bench_simulation", "bench_planning", "BenchRow"]

BenchRow = dict


def _best(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def bench_simulation(cfg: FlexctlConfig, repeats: int = 3,
                     progress: Callable[[str], None] | None = None) -> list[BenchRow]:
    """Rows ``{name, value, unit, target, note}`` for the simulation side."""
    say = progress or (lambda _msg: None)
    sc = build_scenario(cfg)
    rows: list[BenchRow] = []
    plant, n = sc.plant, sc.model.n
    T, m = sc.settings.dt_s, sc.settings.pd_substeps

    # rigid-body terms for one window's nodes (the integrator's batched call)
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (m + 1, n))
    qd = rng.uniform(-1, 1, (m + 1, n))

    def rb() -> float:
        t0 = time.perf_counter()
        for _ in range(50):
            plant.dyn.mass_and_bias(q, qd)
        return (time.perf_counter() - t0) / 50

    say("rigid-body terms")
    rows.append({"name": f"rigid-body H and C q' + G for {m + 1} states (batched)", "value": _best(rb, repeats) * 1e6,
                 "unit": "us", "target": None, "note": "one vectorised RNEA/CRB pass"})

    integ = TrapezoidWindowIntegrator(plant, T / m, m)
    s0 = plant.equilibrium(np.zeros(n))
    Kx = pd_feedback_matrix(sc.gains)
    u = np.tile(sc.gains.kp * 0.01, (m, 1))

    def window() -> float:
        integ.reset()
        integ.step(s0, Kx, u)  # prime the predictor as in a run
        t0 = time.perf_counter()
        for _ in range(20):
            integ.step(integ._last[-1], Kx, u)
        return (time.perf_counter() - t0) / 20

    say("plant window")
    w = _best(window, repeats)
    rows.append({"name": f"plant step: one sample T = {T * 1e3:g} ms ({m} PD sub-steps)", "value": w * 1e3,
                 "unit": "ms", "target": None, "note": f"{w / m * 1e6:.1f} us per PD sub-step, incl. PD"})

    sim_time = sc.settings.k_max * T
    for name, target in (("pd", 5.0), ("hierarchical", 4.0)):
        say(f"{name} run")
        walls, stats = [], {}
        for _ in range(repeats if name == "pd" else max(1, repeats - 1)):
            res = run_strategy(sc, make_strategy(name, sc))
            walls.append(res.wall_time_s)
            stats = res.strategy_stats
        wall = min(walls)
        rows.append({"name": f"{name} paper run ({sim_time:.1f} s simulated)", "value": sim_time / wall,
                     "unit": "x real time", "target": f">= {target:g}x",
                     "note": f"wall {wall:.2f} s (best of {len(walls)})"})
        if name == "hierarchical":
            mpc = stats["mpc"]
            rows.append({"name": "MPC step (estimate, model, QP), median", "value": mpc["step_time_median_ms"],
                         "unit": "ms", "target": "< 1.5 ms",
                         "note": f"estimate+model {mpc['estimate_and_model_time_median_ms']:.2f} ms, "
                                 f"Clarabel {mpc['clarabel_solve_time_median_ms']:.2f} ms "
                                 f"({100 * mpc['clarabel_share_of_step']:.0f} % of the step)"})
            rows.append({"name": "MPC step (estimate, model, QP), p99", "value": mpc["step_time_p99_ms"], "unit": "ms",
                         "target": "< 4 ms", "note": f"max {mpc['step_time_max_ms']:.2f} ms"})
    return rows


def bench_planning(cfg: FlexctlConfig, repeats: int = 3,
                   progress: Callable[[str], None] | None = None) -> list[BenchRow]:
    """Rows for the planning side: exact optimum, one GA run (paper and default presets), PSO."""
    say = progress or (lambda _msg: None)
    problem = problem_from_config(cfg)
    rows: list[BenchRow] = []

    def timed(fn) -> float:
        t0 = time.perf_counter()
        fn()
        return time.perf_counter() - t0

    say("exact optimum")
    t = _best(lambda: timed(lambda: exact_optimum(problem)), repeats)
    rows.append({"name": "exact optimum (paper problem)", "value": t * 1e3, "unit": "ms", "target": "< 50 ms",
                 "note": f"{exact_optimum(problem).total_time_s:.6f} s"})
    opt = exact_optimum(problem)
    for label, method, mode, preset, target in (("GA, paper preset, per joint + Step 8", "ga", "paper", "paper", "< 0.5 s"),
                                                ("GA, default preset, synchronised", "ga", "sync", "default", None),
                                                ("PSO, paper settings, synchronised", "pso", "sync", "paper", None)):
        say(label)
        s = PlanSettings(method, mode, 0, GA_PRESETS[preset], ga_preset=preset)
        t = _best(lambda s=s: timed(lambda: plan(problem, s, optimum=opt)), repeats)
        res = plan(problem, s, optimum=opt)
        rows.append({"name": f"one {label} run", "value": t, "unit": "s", "target": target,
                     "note": f"{res.evaluations:,} time triples, gap {res.gap_to_optimum_pct:.3g} %"})
    return rows
