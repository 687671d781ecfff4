"""Performance figures (``flexctl bench``): plant step cost, PD and both hierarchies' runs, MPC step times.

Speed is measured here, never asserted in unit tests. Each figure is the best
(minimum) of ``repeats`` runs unless stated, which is the usual way to factor out
other load on the machine; the note gives the median too. Every row carries its
target (the project's speed targets, :data:`TARGETS`; README "Performance") and whether it is met; :func:`compare_rows`
sets a new measurement beside an earlier one as ratios.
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

__all__ = ["bench_simulation", "bench_planning", "bench_suite", "BenchRow", "TARGETS", "bench_row", "compare_rows",
           "simulated_time_s"]

BenchRow = dict

TARGETS: dict[str, tuple[str, float]] = {
    # figure key: (">=" or "<=", bound) on the row's value in its unit
    "pd_run": (">=", 30.0),  # x real time, in-process
    "hierarchical_run": (">=", 15.0),
    "mpc_median": ("<=", 0.6),  # ms
    "mpc_p99": ("<=", 2.0),
    "hierarchical_ff_run": (">=", 15.0),
    "hierarchical_ff_mpc_median": ("<=", 0.6),  # ms: the MPC around the feed-forward (filter, model, QP)
    "hierarchical_ff_mpc_p99": ("<=", 2.0),
    "pd_process": (">=", 12.0),  # x real time, whole `flexctl simulate -q` process
    "hierarchical_process": (">=", 8.0),
    "startup": ("<=", 0.5),  # s, `flexctl --version`
    "exact_optimum": ("<=", 50.0),  # ms
    "ga_paper": ("<=", 0.5),  # s
    "suite_report_2w": ("<=", 300.0),  # s, the REPORT's suite (100 test scenarios x every strategy), 2 workers
    "suite_speedup": (">=", 1.7),  # 2 workers against 1
}


HIGHER_IS_BETTER = ("x real time", "sim s / CPU s", "x")
"""Units whose larger values are improvements (the rest are times)."""


def bench_row(name: str, value: float, unit: str, note: str, target: str | None = None) -> BenchRow:
    """One figure; ``target`` a key of :data:`TARGETS` (its bound is shown and checked) or None."""
    if target is None:
        return {"name": name, "value": value, "unit": unit, "target": None, "met": None, "note": note}
    op, bound = TARGETS[target]
    met = value >= bound if op == ">=" else value <= bound
    shown = f"{op} {bound:g}x" if unit == "x real time" else f"{op} {bound:g} {unit}"
    return {"name": name, "value": value, "unit": unit, "target": shown, "met": bool(met), "note": note}


def compare_rows(before: list[BenchRow], now: list[BenchRow]) -> list[dict]:
    """Each row of ``now`` beside the row of the same name in ``before``.

    Returns dicts with ``name``, ``unit``, ``before``, ``now``, ``ratio`` (now / before, None
    when the figure is new or zero before) and ``better`` (True when the change is an
    improvement: higher for :data:`HIGHER_IS_BETTER` units, lower for times; None without a ratio).
    """
    old = {r["name"]: r for r in before}
    out = []
    for r in now:
        b = old.get(r["name"])
        bv = None if b is None else b.get("value")
        ratio = None if not isinstance(bv, (int, float)) or bv == 0 else r["value"] / bv
        better = None if ratio is None else (ratio > 1.0 if r["unit"] in HIGHER_IS_BETTER else ratio < 1.0)
        out.append({"name": r["name"], "unit": r["unit"], "before": bv, "now": r["value"], "ratio": ratio,
                    "better": better, "target": r.get("target"), "met": r.get("met")})
    return out


def simulated_time_s(cfg: FlexctlConfig) -> float:
    """Simulated duration (s) of the config's paper run, ``k_max T``."""
    st = build_scenario(cfg).settings
    return st.k_max * st.dt_s


def _best(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def bench_simulation(cfg: FlexctlConfig, repeats: int = 3,
                     progress: Callable[[str], None] | None = None) -> list[BenchRow]:
    """Rows (:func:`bench_row`) for the simulation side."""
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
    rows.append(bench_row(f"rigid-body H and C q' + G for {m + 1} states (batched)", _best(rb, repeats) * 1e6, "us",
                          "one compiled Newton-Euler + composite-inertia pass"))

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
    rows.append(bench_row(f"plant step: one sample T = {T * 1e3:g} ms ({m} PD sub-steps)", w * 1e3, "ms",
                          f"{w / m * 1e6:.1f} us per PD sub-step, incl. PD"))

    sim_time = sc.settings.k_max * T
    for name in ("pd", "hierarchical", "hierarchical-ff"):
        say(f"{name} run")
        walls, stats = [], {}
        for _ in range(repeats if name == "pd" else max(1, repeats - 1)):
            res = run_strategy(sc, make_strategy(name, sc))
            walls.append(res.wall_time_s)
            if res.wall_time_s <= min(walls):
                stats = res.strategy_stats
        wall = min(walls)
        key = name.replace("-", "_")
        rows.append(bench_row(f"{name} paper run ({sim_time:.1f} s simulated)", sim_time / wall, "x real time",
                              f"wall {wall:.3f} s (best of {len(walls)}, median {np.median(walls):.3f} s)",
                              f"{key}_run"))
        if name == "hierarchical":
            mpc = stats["mpc"]
            qp = mpc.get("qp_method_counts", {})
            rows.append(bench_row("MPC step (estimate, model, QP), median", mpc["step_time_median_ms"], "ms",
                                  f"estimate+model {mpc['estimate_and_model_time_median_ms']:.3f} ms; "
                                  f"QP by Clarabel on {qp.get('clarabel', 0)} of {mpc['steps']} steps "
                                  f"(else the unconstrained optimum: no bound active)", "mpc_median"))
            rows.append(bench_row("MPC step (estimate, model, QP), p99", mpc["step_time_p99_ms"], "ms",
                                  f"max {mpc['step_time_max_ms']:.2f} ms", "mpc_p99"))
        elif name == "hierarchical-ff":
            mpc = stats["mpc"]
            rows.append(bench_row("hierarchical-ff MPC step (filter, model, QP), median", mpc["step_time_median_ms"],
                                  "ms", f"{mpc['step_time_includes']}: {mpc['model_table_s'] * 1e3:.0f} ms "
                                  "once per run", "hierarchical_ff_mpc_median"))
            rows.append(bench_row("hierarchical-ff MPC step (filter, model, QP), p99", mpc["step_time_p99_ms"], "ms",
                                  "", "hierarchical_ff_mpc_p99"))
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
    rows.append(bench_row("exact optimum (paper problem)", t * 1e3, "ms", f"{exact_optimum(problem).total_time_s:.6f} s",
                          "exact_optimum"))
    opt = exact_optimum(problem)
    for label, method, mode, preset, target in (("GA, paper preset, per joint + Step 8", "ga", "paper", "paper", "ga_paper"),
                                                ("GA, default preset, synchronised", "ga", "sync", "default", None),
                                                ("PSO, paper settings, synchronised", "pso", "sync", "paper", None)):
        say(label)
        s = PlanSettings(method, mode, 0, GA_PRESETS[preset], ga_preset=preset)
        t = _best(lambda s=s: timed(lambda: plan(problem, s, optimum=opt)), repeats)
        res = plan(problem, s, optimum=opt)
        rows.append(bench_row(f"one {label} run", t, "s",
                              f"{res.evaluations:,} time triples, gap {res.gap_to_optimum_pct:.3g} %", target))
    return rows


def bench_suite(data: dict, source_file: str, scenarios: int = 8, report_scenarios: int = 100,
                progress: Callable[[str], None] | None = None) -> list[BenchRow]:
    """Suite throughput by strategy (simulated s per CPU s, in process) and the suite's wall time.

    The wall time of ``scenarios`` test scenarios x every strategy is measured on 1 and 2 local
    workers, the workers' start-up apart; the REPORT's suite (``report_scenarios`` scenarios)
    is the start-up plus the tasks' time scaled by the count: an estimate unless
    ``scenarios == report_scenarios`` (runs differ in cost by more than 10x, so a small sample
    can be far off; the row says which it is).
    """
    from flexctl.experiments.executor import ExecutorSpec, iter_tasks, task_pool
    from flexctl.experiments.suite import plan_suite, run_suite_task

    say = progress or (lambda _msg: None)
    plan = plan_suite(data, split="test", scenarios=scenarios, source_file=source_file)
    plan.tasks = [t for t in plan.tasks if t.scenario.index >= 0]  # named scenarios (paper) aside
    rows: list[BenchRow] = []
    sim = {}
    for sc in plan.scenarios:
        if sc.index >= 0:
            sim[sc.name] = next(float(o.partition("=")[2]) for o in sc.overrides if o.startswith("sim.k_max="))
    dt = plan.base["sim"]["dt_s"]
    for e in plan.strategies:
        say(f"suite throughput: {e.label}")
        tasks = [t for t in plan.tasks if t.strategy.label == e.label]
        t0 = time.process_time()
        for t in tasks:
            run_suite_task(t)
        cpu = time.process_time() - t0
        simulated = sum(sim[t.scenario.name] * dt for t in tasks)
        rows.append(bench_row(f"suite throughput: {e.label}", simulated / cpu, "sim s / CPU s",
                              f"{len(tasks)} test scenarios, {simulated:.0f} s simulated in {cpu:.1f} s CPU"))
    walls, startup = {}, {}
    for w in (1, 2):
        say(f"suite on {w} worker(s)")
        with task_pool(ExecutorSpec("local", w)) as pool:
            t0 = time.perf_counter()  # start the workers (imports, compiled kernels) on one task each
            for _ in iter_tasks(run_suite_task, plan.tasks[:w], pool=pool):
                pass
            startup[w] = time.perf_counter() - t0
            t0 = time.perf_counter()
            for _ in iter_tasks(run_suite_task, plan.tasks[w:], pool=pool):
                pass
            walls[w] = time.perf_counter() - t0
    n = len(plan.tasks)
    measured = n == report_scenarios * len(plan.strategies)
    for w in (1, 2):
        # the workers start once per command; the tasks' time scales with their count
        per_task = walls[w] / (n - w)
        total = startup[w] + per_task * report_scenarios * len(plan.strategies)
        how = (f"measured on all {n} runs" if measured else
               f"estimated from {scenarios} scenarios ({n} runs; runs differ in cost by more than 10x, "
               f"measure with --suite-scenarios {report_scenarios})")
        rows.append(bench_row(f"REPORT suite ({report_scenarios} test scenarios x {len(plan.strategies)} strategies), "
                              f"{w} worker{'s' if w > 1 else ''}", total, "s",
                              f"{how}; worker start-up {startup[w]:.1f} s",
                              "suite_report_2w" if w == 2 else None))
    rows.append(bench_row("suite: 2 workers against 1", walls[1] / walls[2] * (n - 2) / (n - 1), "x",
                          "same tasks on started workers, wall time ratio", "suite_speedup"))
    return rows
