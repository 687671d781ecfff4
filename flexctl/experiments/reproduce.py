"""Every result of the paper from the configs: the data behind ``flexctl reproduce`` (no files here).

Sections (each optional so a caller can run a subset):

* ``planning``: section 5.1 and Table 5 (GA/PSO over seeds, exact optimum, the paper's own times);
* ``table6``: every configured strategy (``compare.strategies``: the paper's PD and hierarchy,
  and the model-based baselines) on the paper's run;
* ``noise``, ``disturbance``: Cases 1 and 2;
* ``sweep``: the PD-gain sweep;
* ``study``: a two-parameter study the paper does not have (PD bandwidth x MPC horizon, every strategy);
* ``robustness``: robustness beyond the paper (plant mismatch, physical disturbances, the filter's
  prior, a Monte-Carlo; :func:`flexctl.experiments.robust.robustness_study`);
* ``generalisation``: every strategy, at its defaults and tuned on the train split, on the test
  split of each packaged suite (:func:`generalisation_study`);
* ``bench``: the LeArm bench run on the emulator (paper 5.3).

:func:`reproduce` runs the chosen sections in this order and returns one
:class:`Reproduction`; writing it is :func:`flexctl.io.reproduction.write_reproduction`'s job.
The bench and the stored integrator reference live at the edges (serial ports, files), so
the caller hands them in: a callable that runs the bench, and the loaded reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import PurePath
from typing import Any, Callable, Sequence

import numpy as np

from flexctl import paper
from flexctl.config.schema import FlexctlConfig
from flexctl.core.kinematics import fk
from flexctl.experiments.compare import (ScoreTable, NoiseStudy, StrategyScore, SweepResult, compare,
                                         disturbance_case, noise_study, pd_sweep, select_strategies)
from flexctl.experiments.planning import plan_settings, problem_from_config
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.planning.planner import PlanResult, StudyResult, plan, table5_study
from flexctl.experiments.robust import RobustnessStudy, robustness_study
from flexctl.experiments.scenario import Scenario, build_scenario
from flexctl.sim.ivp_reference import accuracy, fingerprint
from flexctl.sim.runner import SimResult

__all__ = ["SECTIONS", "STEPS", "Reproduction", "reproduce", "reproduce_planning", "integrator_accuracy",
           "ROBUSTNESS_SAMPLES", "GENERALISATION_SCENARIOS", "SuiteInput", "generalisation_study"]

SECTIONS = ("planning", "table6", "noise", "disturbance", "sweep", "study", "robustness", "generalisation", "bench")

STEPS = {"planning": "planning: section 5.1 and Table 5",
         "table6": "simulation: Table 6, every strategy",
         "noise": "simulation: Case 1, measurement noise",
         "disturbance": "simulation: Case 2, measurement offset",
         "sweep": "simulation: PD-gain sweep",
         "study": "simulation: PD bandwidth x MPC horizon",
         "robustness": "robustness beyond the paper (about 300 runs)",
         "generalisation": "generalisation: held-out suites, defaults and tuned (about 1,400 runs per arm)",
         "bench": "bench on the emulator (real time, about 12 s)"}
"""What each section does, as progress text."""

ROBUSTNESS_SAMPLES = 50
"""Monte-Carlo draws of the reproduction's robustness section."""

GENERALISATION_SCENARIOS = 100
"""Test scenarios of each suite in the reproduction (plus its named ones, e.g. the paper's)."""


@dataclass(frozen=True)
class SuiteInput:
    """One suite of the generalisation section: a label (the arm), its raw config mapping and
    file, and the tuned overlays ``(strategy, overrides)`` found for it."""

    label: str
    data: dict
    source_file: str
    tuned: tuple[tuple[str, tuple[str, ...]], ...] = ()


def generalisation_study(suites: Sequence[SuiteInput], *, scenarios: int = GENERALISATION_SCENARIOS,
                         workers: int | None = None) -> dict:
    """Each suite's test split: every strategy at its defaults and each tuned overlay.

    Returns ``{label: {"plan": ..., "summary": ..., "by_family": ..., "rows": [...]}}``
    (rows without wall times, so that the result compares between runs).
    """
    from flexctl.experiments.executor import ExecutorSpec
    from flexctl.experiments.suite import METRICS, plan_suite, run_suite, summarize_suite, tag_ratios

    out = {}
    for s in suites:
        plan = plan_suite(s.data, split="test", scenarios=scenarios, tuned=s.tuned, source_file=s.source_file)
        rows = run_suite(plan, ExecutorSpec("local", workers, None))
        summary = summarize_suite(rows, plan.strategies, plan.eps_mm2)
        tags = {sc.name: sc.tags for sc in plan.scenarios}
        keep = ["scenario", "strategy", "status", *(m for m in METRICS if m != "wall_s")]
        out[s.label] = {"config": PurePath(s.source_file).name,  # the file's name: a path would differ per machine
                        "plan": plan.to_dict(), "summary": summary,
                        "by_family": tag_ratios(rows, [e.label for e in plan.strategies], plan.eps_mm2, tags),
                        "rows": [{k: r.get(k) for k in keep} | {"tags": list(tags[r["scenario"]])} for r in rows]}
    return out


@dataclass
class Reproduction:
    """Results of the reproduced sections (``None`` where a section was not run)."""

    scenario: dict = field(default_factory=dict)
    table6: ScoreTable | None = None
    table6_runs: dict[str, SimResult] = field(default_factory=dict)
    table6_literal: ScoreTable | None = None
    noise: NoiseStudy | None = None
    noise_runs: dict[str, SimResult] = field(default_factory=dict)
    disturbance: ScoreTable | None = None
    disturbance_runs: dict[str, SimResult] = field(default_factory=dict)
    sweep: SweepResult | None = None
    planning: "PlanningReproduction | None" = None
    bench: Any = None
    study: dict | None = None
    robustness: RobustnessStudy | None = None
    generalisation: dict | None = None
    fk_table4_mm: np.ndarray | None = None
    integrator: dict | None = None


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


def _simulation_section(rep: Reproduction, cfg: FlexctlConfig, sc: Scenario, section: str,
                        workers: int | None) -> None:
    """Run one simulation section of ``cfg`` into ``rep``."""
    names, base = select_strategies(cfg)
    if section == "table6":
        rep.table6, rep.table6_runs = compare(sc, names, base, case={"kind": "nominal"})
        mpc = cfg.control.mpc.model_copy(update={"move_blocking": "setpoint"})
        literal_cfg = cfg.model_copy(update={"control": cfg.control.model_copy(update={"mpc": mpc})})
        lsc = build_scenario(literal_cfg)
        lit = run_strategy(lsc, make_strategy("hierarchical", lsc))
        rep.table6_literal = ScoreTable("pd", {"pd": rep.table6.scores["pd"], "hierarchical": StrategyScore.from_result(lit)},
                                        {"kind": "nominal", "move_blocking": "setpoint (paper eq. 13d)"})
    elif section == "noise":
        rep.noise, first = noise_study(cfg, workers=workers, strategies=names, baseline=base)
        rep.noise_runs = first or {}
    elif section == "disturbance":
        rep.disturbance, rep.disturbance_runs = disturbance_case(sc, cfg.cases.disturbance, names, base)
    elif section == "study":
        rep.study = two_parameter_study(cfg, names, workers)
    elif section == "sweep":
        rep.sweep = pd_sweep(cfg, workers=workers, strategies=names, baseline=base)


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


def integrator_accuracy(sc: Scenario, pd_run: SimResult | None, reference: dict | None) -> dict | None:
    """The paper PD run against the stored ``solve_ivp`` reference, or ``None`` when it does not apply.

    ``reference`` is the loaded reference (``states``, ``set_points``, ``fingerprint`` and the
    solver's settings); it applies only when its fingerprint matches this run's model, gains,
    set points and settings.
    """
    if reference is None or pd_run is None or pd_run.q.shape[0] != reference["states"].shape[0]:
        return None  # (a run of another length, --set sim.k_max: not the reference's run)
    if reference["fingerprint"] != fingerprint(sc.plant, sc.gains, reference["set_points"], sc.settings):
        return None
    acc = accuracy(sc.model, pd_run.q, reference["states"][:, :sc.model.n])
    return {**acc, "method": reference["method"], "rtol": reference["rtol"], "atol": reference["atol"],
            "nfev": reference["nfev"], "reference_wall_time_s_not_compared": reference["wall_time_s"]}


def _pack(values: dict) -> dict:
    """A section's results as a JSON-ready journal value (pickled: the objects are the run's own)."""
    import base64
    import pickle

    return {"pickle": base64.b64encode(pickle.dumps(values, protocol=pickle.HIGHEST_PROTOCOL)).decode("ascii")}


def _unpack(value: dict) -> dict:
    import base64
    import pickle

    return pickle.loads(base64.b64decode(value["pickle"]))


def reproduce(cfg: FlexctlConfig, sections: tuple[str, ...] = SECTIONS, *, workers: int | None = None,
              reference: dict | None = None, bench: Callable[[], Any] | None = None,
              suites: Sequence[SuiteInput] = (),
              on_step: Callable[[int, int, str], None] | None = None, log: Any = None) -> Reproduction:
    """Run ``sections`` of the reproduction of ``cfg`` (the paper's config), in :data:`SECTIONS` order.

    Parameters
    ----------
    cfg : FlexctlConfig
        The paper's config (``paper.yaml``).
    sections : tuple of str
        Which of :data:`SECTIONS` to run.
    workers : int, optional
        Parallel processes for the multi-run sections (default: CPU count).
    reference : dict, optional
        The stored integrator reference (see :func:`integrator_accuracy`).
    bench : callable, optional
        Runs the bench section and returns its result (stored as ``Reproduction.bench``);
        without it the ``bench`` section is skipped.
    suites : sequence of SuiteInput
        The suites of the ``generalisation`` section (skipped without any).
    on_step : callable, optional
        ``on_step(done, total, text)`` before each section and once at the end.
    log : TaskLog, optional
        Task log of an interruptible run (:class:`flexctl.experiments.executor.TaskLog`): a
        section it holds is taken from it (its results, pickled by the run that logged them,
        so resume only a folder flexctl wrote for you), each finished section is logged.
    """
    steps = [s for s in SECTIONS if s in sections and (s != "bench" or bench is not None)
             and (s != "generalisation" or suites)]
    tell = on_step or (lambda _i, _n, _t: None)
    sc = build_scenario(cfg)
    rep = Reproduction(scenario=sc.describe())
    done = log.done("sections") if log is not None else {}
    if log is not None:
        log.expect("sections", steps)
    for i, name in enumerate(steps):
        tell(i, len(steps), STEPS[name] + (" (kept from the interrupted run)" if name in done else ""))
        if name in done:
            for key, value in _unpack(done[name]).items():
                setattr(rep, key, value)
            continue
        before = {f.name: getattr(rep, f.name) for f in fields(rep)}
        _section(rep, cfg, sc, name, workers, bench, suites)
        if log is not None:
            log.record("sections", name, _pack({k: getattr(rep, k) for k in before
                                                if getattr(rep, k) is not before[k]}))
    tell(len(steps), len(steps), "done")
    rep.fk_table4_mm = fk(sc.model, np.radians(np.array(paper.TABLE4_DEG)))[0] * 1e3
    rep.integrator = integrator_accuracy(sc, rep.table6_runs.get("pd"), reference)
    return rep


def _section(rep: Reproduction, cfg: FlexctlConfig, sc: Scenario, name: str, workers: int | None,
             bench: Callable[[], Any] | None, suites: Sequence[SuiteInput] = ()) -> None:
    """Run one section of the reproduction into ``rep``."""
    if name == "planning":
        rep.planning = reproduce_planning(cfg)
    elif name == "bench":
        rep.bench = bench()
    elif name == "robustness":
        rep.robustness = robustness_study(cfg, samples=ROBUSTNESS_SAMPLES, workers=workers)
    elif name == "generalisation":
        rep.generalisation = generalisation_study(suites, workers=workers)
    else:
        _simulation_section(rep, cfg, sc, name, workers)
