"""Every result of the paper from the configs: the data behind ``flexctl reproduce`` (no files here).

Sections (each optional so a caller can run a subset):

* ``planning``: section 5.1 and Table 5 (GA/PSO over seeds, exact optimum, the paper's own times);
* ``table6``: every configured strategy (``compare.strategies``: the paper's PD and hierarchy,
  and the model-based baselines) on the paper's run;
* ``noise``, ``disturbance``: Cases 1 and 2;
* ``sweep``: the PD-gain sweep;
* ``study``: a two-parameter study the paper does not have (PD bandwidth x MPC horizon, every strategy);
* ``bench``: the LeArm bench run on the emulator (paper 5.3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from flexctl.config.schema import FlexctlConfig
from flexctl.experiments.compare import (Comparison, NoiseStudy, StrategyScore, SweepResult, compare,
                                         disturbance_case, noise_study, pd_sweep, select_strategies)
from flexctl.experiments.planning import plan_settings, problem_from_config
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.planning.planner import PlanResult, StudyResult, plan, table5_study
from flexctl.experiments.scenario import build_scenario
from flexctl.sim.runner import SimResult

__all__ = ["SECTIONS", "Reproduction", "reproduce_simulation", "reproduce_planning"]

SECTIONS = ("planning", "table6", "noise", "disturbance", "sweep", "study", "bench")


@dataclass
class Reproduction:
    """Results of the reproduced sections (``None`` where a section was not run)."""

    scenario: dict = field(default_factory=dict)
    table6: Comparison | None = None
    table6_runs: dict[str, SimResult] = field(default_factory=dict)
    table6_literal: Comparison | None = None
    noise: NoiseStudy | None = None
    noise_runs: dict[str, SimResult] = field(default_factory=dict)
    disturbance: Comparison | None = None
    disturbance_runs: dict[str, SimResult] = field(default_factory=dict)
    sweep: SweepResult | None = None
    planning: Any = None
    bench: Any = None
    study: dict | None = None


STUDY_GRID = ("control.pd.w_rad_s=15,30,60", "control.mpc.np=10,20,30")
"""The two-parameter study of the reproduction: PD bandwidth x MPC horizon."""


def two_parameter_study(cfg: FlexctlConfig, names: list[str], workers: int | None = None) -> dict:
    """Every strategy at every point of :data:`STUDY_GRID` (nominal case), on the shared executor.

    Returns the grid and one row per point and strategy (without wall times, so that the
    result is comparable between runs).
    """
    from flexctl.experiments.executor import ExecutorSpec
    from flexctl.experiments.sweep import plan_sweep, run_sweep

    plan = plan_sweep(cfg.resolved(), STUDY_GRID, strategies=names, source_file=cfg.source_file)
    rows = run_sweep(plan, ExecutorSpec("local", workers, None))
    keep = [*plan.keys, "strategy", "status", "terminal_sse_mm2", "joint_sse_deg2"]
    return {"grid": plan.value_texts(), "keys": plan.keys, "strategies": names,
            "rows": [{k: r.get(k) for k in keep} for r in rows]}


def reproduce_simulation(cfg: FlexctlConfig, sections: tuple[str, ...] = SECTIONS, workers: int | None = None,
                         say: Callable[[str], None] | None = None) -> Reproduction:
    """Run the simulation sections (Table 6, Cases 1-2, sweep) of ``cfg`` (the paper's config)."""
    say = say or (lambda _m: None)
    sc = build_scenario(cfg)
    names, base = select_strategies(cfg)
    rep = Reproduction(scenario=sc.describe())
    if "table6" in sections:
        say(f"Table 6: {', '.join(names)} against {base}")
        rep.table6, rep.table6_runs = compare(sc, names, base, case={"kind": "nominal"})
        say("Table 6 with the literal eq. 13d move blocking")
        mpc = cfg.control.mpc.model_copy(update={"move_blocking": "setpoint"})
        literal_cfg = cfg.model_copy(update={"control": cfg.control.model_copy(update={"mpc": mpc})})
        lsc = build_scenario(literal_cfg)
        lit = run_strategy(lsc, make_strategy("hierarchical", lsc))
        rep.table6_literal = Comparison("pd", {"pd": rep.table6.scores["pd"], "hierarchical": StrategyScore.from_result(lit)},
                                        {"kind": "nominal", "move_blocking": "setpoint (paper eq. 13d)"})
    if "noise" in sections:
        say(f"Case 1: noise over {cfg.cases.noise.seeds} seeds")
        rep.noise, first = noise_study(cfg, workers=workers, strategies=names, baseline=base)
        rep.noise_runs = first or {}
    if "disturbance" in sections:
        say("Case 2: disturbance")
        rep.disturbance, rep.disturbance_runs = disturbance_case(sc, cfg.cases.disturbance, names, base)
    if "study" in sections:
        say("two-parameter study: PD bandwidth x MPC horizon")
        rep.study = two_parameter_study(cfg, names, workers)
    if "sweep" in sections:
        say("PD-gain sweep")
        rep.sweep = pd_sweep(cfg, workers=workers, strategies=names, baseline=base)
    return rep


@dataclass
class PlanningReproduction:
    """Section 5.1: the Table 5 study and the exact / default-GA plans of the paper's problem."""

    study: StudyResult
    ga_plan: PlanResult
    exact_plan: PlanResult


def reproduce_planning(cfg: FlexctlConfig, runs: int = 10) -> PlanningReproduction:
    """Table 5 (GA and PSO over ``runs`` seeds from ``plan.seed``) and the config's own GA plan."""
    problem = problem_from_config(cfg)
    study = table5_study(problem, runs, cfg.plan.seed)
    ga = plan(problem, plan_settings(cfg), optimum=study.optimum)
    exact = plan(problem, plan_settings(cfg, method="exact", mode="sync"), optimum=study.optimum)
    return PlanningReproduction(study, ga, exact)
