"""Generated scenario suites: every strategy on held-out scenarios (``flexctl suite``, docs/suite.md).

Scenario ``i`` of split ``k`` (0 ``train``, 1 ``test``) is drawn from
``SeedSequence(suite.seed, spawn_key=(k, i))`` alone (:func:`draw_scenario`): so
the splits never share a scenario, and a scenario is the same whatever else the suite
holds, the worker count or the order of completion. A scenario is a list of
``--set`` overrides of the base config (plus the ``cases:`` it applies), so any one
of them can be rerun by hand with ``flexctl simulate CONFIG --set ...``.

The unit of work, :func:`run_suite_task`, is a pure function of a :class:`SuiteTask`
(scenario, strategy, tuned overrides) returning one table row; a divergence is a
row, not an error. :func:`summarize_suite` turns the rows into the per-strategy
ratios to the best strategy on each scenario, win rates and performance profiles
(Dolan and More, "Benchmarking optimization software with performance profiles",
2002): for scenario p and strategy s with terminal SSE ``c_ps``,
``r_ps = (c_ps + eps) / (min_s c_ps + eps)`` (``inf`` for a divergence) and
``rho_s(tau)`` = share of scenarios with ``r_ps <= tau``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from flexctl.config.overrides import Override
from flexctl.config.plant import SCALE_PARAMETERS
from flexctl.config.schema import FlexctlConfig, config_from_mapping
from flexctl.config.suite import SPLITS, SuiteConfig
from flexctl.errors import ConfigError, FlexctlError, InputError, SimulationError, SolverError
from flexctl.experiments.cases import case_setup, with_sensor
from flexctl.experiments.executor import ExecutorSpec, run_rows
from flexctl.experiments.robust import draw_distribution
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import scenario_from_config
from flexctl.experiments.strategies import check_strategy_names, strategy_spec

__all__ = ["EXACT_TAGS", "SuiteScenario", "SuiteTask", "draw_scenario", "suite_scenarios", "run_suite_task", "run_suite",
           "summarize_suite", "ratio_table", "TAUS", "STATUSES", "METRICS", "StrategyEntry", "SuitePlan",
           "plan_suite", "suite_header", "row_cells", "tag_ratios", "paper_scenario", "TUNED_SUFFIX"]

STATUSES = ("ok", "diverged", "failed", "error")
EXACT_TAGS = frozenset({"clean", "external_torque", "state_step"})
"""Tags of the scenarios with exact sensing and no disturbance that persists (:attr:`SuiteScenario.exact`)."""
METRICS = ("terminal_sse_mm2", "terminal_max_mm", "final_error_mm", "setpoint_rate_max_rad_s", "wall_s")
"""Per run: terminal SSE over the run (mm^2), peak terminal error (mm), the largest terminal
error over the last ``suite.settle_window_s`` (mm), the largest set-point rate (rad/s) and
the wall time of the run (s)."""

TAUS = tuple(float(x) for x in np.round(np.logspace(0.0, 3.0, 61), 6))
"""Ratios at which the performance profiles are tabulated (1 .. 1000, 20 per decade)."""

TUNED_SUFFIX = "+tuned"
"""A strategy run with a ``flexctl tune`` overlay is labelled ``NAME+tuned``."""

WIN_RTOL = 1e-9


# -- scenarios -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SuiteScenario:
    """One generated (or named) scenario: overrides of the base config and the cases it applies.

    Attributes
    ----------
    split : str
        ``train`` or ``test``.
    index : int
        Its index in the split (-1 for a named scenario).
    name : str
        ``train-0003``, ``test-0012`` or a name such as ``paper``.
    overrides : tuple of str
        ``KEY=VALUE`` texts applied to the base config.
    cases : tuple of str
        ``cases:`` entries applied (none: exact sensing, no disturbance).
    params : dict
        The drawn values, flat (one column each in ``scenarios.csv``).
    tags : tuple of str
        What the scenario holds: ``noise``, ``encoder``, ``compute_delay``, a disturbance
        kind, or ``clean`` (exact sensing, no disturbance).
    """

    split: str
    index: int
    name: str
    overrides: tuple[str, ...]
    cases: tuple[str, ...]
    params: dict = field(default_factory=dict)
    tags: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"split": self.split, "index": self.index, "name": self.name, "overrides": list(self.overrides),
                "cases": list(self.cases), "params": self.params, "tags": list(self.tags)}

    @property
    def exact(self) -> bool:
        """Exact sensing (no noise, encoder or compute delay) and nothing that persists to the end
        (a torque pulse or a state step at most, no payload): a settled loop ends at rest on the target."""
        return set(self.tags) <= EXACT_TAGS


def _set(key: str, value: Any) -> str:
    return Override(tuple(key.split(".")), value).to_text()


def _rng(seed: int, split: str, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SPLITS.index(split), index)))


def _waypoints(rng: np.random.Generator, limits_deg: np.ndarray, frac: float, min_travel_deg: float) -> np.ndarray:
    mid = limits_deg.mean(axis=1)
    half = 0.5 * frac * (limits_deg[:, 1] - limits_deg[:, 0])
    for _ in range(100):
        w = rng.uniform(mid - half, mid + half, size=(4, limits_deg.shape[0]))
        if np.max(np.abs(np.diff(w, axis=0))) >= min_travel_deg:
            return w
    raise InputError(f"suite.trajectory: no waypoints with a travel of {min_travel_deg} deg in 100 draws; "
                     "lower min_travel_deg or raise limit_fraction")


def _exact_times(cfg: FlexctlConfig, waypoints_deg: np.ndarray, v_max_rad_s: float) -> np.ndarray:
    """The exact time-optimal segment times of the drawn problem, with ``cfg.plan``'s other limits."""
    from flexctl.planning.exact import exact_optimum  # planners only when drawing
    from flexctl.planning.problem import PlanningProblem

    p = cfg.plan
    problem = PlanningProblem(np.radians(waypoints_deg), v_max_rad_s, p.a_max_rad_s2, p.j_max_rad_s3,
                              tuple(p.time_bounds_s))
    return exact_optimum(problem).times_s


def draw_scenario(cfg: FlexctlConfig, split: str, index: int) -> SuiteScenario:
    """Scenario ``index`` of ``split`` of ``cfg.suite`` (a pure function of the config, split and index).

    Draw order from the scenario's generator (every value is drawn whether used or not,
    so changing one probability never moves the other draws): waypoints (4, n) deg and
    ``v_max``; each ``suite.plant`` distribution in ``plant:`` order; noise (presence,
    amplitude, seed), encoder (presence, counts), delay (presence, seconds); the
    disturbance (presence, kind, start fraction, torque scale, torque duration, state
    step, payload). The segment times are the exact time optimum of the drawn problem
    (paper eq. 10-12 synchronised), then ``hold_s`` is added to the run.

    Raises
    ------
    ConfigError
        The config has no ``plan`` or ``sim`` section, or a drawn value is invalid for it.
    """
    if split not in SPLITS:
        raise InputError(f"--split: got {split!r}; expected one of {', '.join(SPLITS)}")
    file = cfg.source_file or "<config>"
    if cfg.plan is None or cfg.sim is None:
        raise ConfigError(file, ["plan, sim: `flexctl suite` needs both sections (planning limits, sample time)"])
    s: SuiteConfig = cfg.suite
    rng = _rng(s.seed, split, index)
    model = cfg.robot.to_model()
    n = model.n
    limits = np.array([j.limits_deg for j in cfg.robot.joints], dtype=float)
    tr = s.trajectory
    w = _waypoints(rng, limits, tr.limit_fraction, tr.min_travel_deg)
    v_max = draw_distribution(tr.v_max_rad_s, rng, None)
    plant = {name: draw_distribution(d, rng, n if d.per_joint else None, nonnegative=name not in SCALE_PARAMETERS)
             for name, d in s.plant.items()}
    se = s.sensing
    noise = (bool(rng.random() < se.noise_probability),
             draw_distribution(se.noise_amplitude_rad, rng, None), int(rng.integers(0, 2 ** 31)))
    encoder = (bool(rng.random() < se.encoder_probability), int(rng.choice(se.encoder_counts)))
    delay = (bool(rng.random() < se.delay_probability), draw_distribution(se.delay_s, rng, None))
    di = s.disturbance
    dist_on = bool(rng.random() < di.probability)
    kind = di.kinds[int(rng.integers(0, len(di.kinds)))]
    start_frac = float(rng.uniform(*di.start_fraction))
    torque_scale = draw_distribution(di.torque_scale, rng, None)
    torque_dur = draw_distribution(di.torque_duration_s, rng, None)
    step = draw_distribution(di.state_step_rad, rng, None)
    payload = draw_distribution(di.payload_kg, rng, None, nonnegative=True)

    sets = [_set("plan.waypoints_deg", np.round(w, 6).tolist()), _set("plan.v_max_rad_s", v_max)]
    sets += [_set(f"plant.{k}", v) for k, v in plant.items()]
    times = _exact_times(cfg, np.round(w, 6), v_max)
    motion_s = float(np.sum(times))
    k_max = int(math.ceil((motion_s + tr.hold_s) / cfg.sim.dt_s - 1e-9))
    sets += [_set("sim.target", {"kind": "times", "times_s": times.tolist()}), _set("sim.k_max", k_max)]
    cases: list[str] = []
    tags: list[str] = []
    if noise[0]:
        cases.append("noise")
        sets += [_set("cases.noise.amplitude_rad", noise[1]), _set("cases.noise.seed", noise[2])]
    if encoder[0]:
        cases.append("encoder")
        sets.append(_set("cases.encoder.counts_per_rev", encoder[1]))
    if delay[0]:
        cases.append("compute_delay")
        sets.append(_set("cases.compute_delay.delay_s", delay[1]))
    tags += cases
    t_dist = start_frac * motion_s
    if dist_on:
        cases.append(kind)
        tags.append(kind)
        if kind == "external_torque":
            base = np.broadcast_to(np.asarray(cfg.cases.external_torque.torque_nm, dtype=float), (n,))
            sets += [_set("cases.external_torque.torque_nm", (torque_scale * base).tolist()),
                     _set("cases.external_torque.start_s", t_dist),
                     _set("cases.external_torque.duration_s", torque_dur),
                     _set("cases.external_torque.joints", list(range(1, n + 1)))]
        elif kind == "state_step":
            sets += [_set("cases.state_step.amplitude_rad", step), _set("cases.state_step.t_s", t_dist),
                     _set("cases.state_step.joints", list(range(1, n + 1))), _set("cases.state_step.move", "both")]
        else:
            sets += [_set("cases.payload.delta_kg", payload), _set("cases.payload.t_s", t_dist)]
    params: dict[str, Any] = {}
    for p in range(4):
        for j in range(n):
            params[f"waypoint{p}_j{j + 1}_deg"] = float(np.round(w[p, j], 6))
    params["v_max_rad_s"] = v_max
    params.update({f"t{i + 1}_s": float(t) for i, t in enumerate(times)})
    params["motion_s"] = motion_s
    for name, v in plant.items():
        if isinstance(v, list):
            params.update({f"{name}_j{j + 1}": x for j, x in enumerate(v)})
        else:
            params[name] = v
    params["noise_amplitude_rad"] = noise[1] if noise[0] else 0.0
    params["encoder_counts"] = encoder[1] if encoder[0] else 0
    params["delay_s"] = delay[1] if delay[0] else 0.0
    params["disturbance"] = kind if dist_on else ""
    params["disturbance_t_s"] = t_dist if dist_on else 0.0
    params["disturbance_value"] = ({"external_torque": torque_scale, "state_step": step, "payload": payload}[kind]
                                   if dist_on else 0.0)
    name = f"{split}-{index:04d}"
    return SuiteScenario(split, index, name, tuple(sets), tuple(cases), params, tuple(tags or ["clean"]))


def paper_scenario(cfg: FlexctlConfig) -> SuiteScenario:
    """The config's own scenario (its target and ``plant:``), exact sensing, no disturbance."""
    params = {k: "" for k in _param_names(cfg)}
    return SuiteScenario("test", -1, "paper", (), (), params, ("clean",))


def _param_names(cfg: FlexctlConfig) -> list[str]:
    n = len(cfg.robot.joints)
    names = [f"waypoint{p}_j{j + 1}_deg" for p in range(4) for j in range(n)]
    names += ["v_max_rad_s", "t1_s", "t2_s", "t3_s", "motion_s"]
    for name, d in cfg.suite.plant.items():
        names += [f"{name}_j{j + 1}" for j in range(n)] if d.per_joint else [name]
    return names + ["noise_amplitude_rad", "encoder_counts", "delay_s", "disturbance", "disturbance_t_s",
                    "disturbance_value"]


def suite_scenarios(cfg: FlexctlConfig, split: str, count: int | None = None) -> list[SuiteScenario]:
    """The first ``count`` scenarios of ``split`` (default ``suite.train`` / ``suite.test``), plus the
    named ones of ``suite.include`` on the test split."""
    count = getattr(cfg.suite, split) if count is None else count
    if count < 1:
        raise InputError(f"--scenarios: got {count}; expected a whole number >= 1")
    out = [draw_scenario(cfg, split, i) for i in range(count)]
    if split == "test" and "paper" in cfg.suite.include:
        out.append(paper_scenario(cfg))
    return out


# -- one run -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StrategyEntry:
    """A strategy as the suite runs it: ``label`` (``NAME`` or ``NAME+tuned``), the registered
    ``name`` and the ``overrides`` of a tuned overlay (``KEY=VALUE`` texts)."""

    label: str
    name: str
    overrides: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"label": self.label, "strategy": self.name, "overrides": list(self.overrides),
                "family": strategy_spec(self.name).family}


@dataclass(frozen=True)
class SuiteTask:
    """One run: a strategy on a scenario. Picklable, a pure function of its fields."""

    config: Mapping[str, Any]
    source_file: str | None
    sets: tuple[str, ...]
    scenario: SuiteScenario
    strategy: StrategyEntry

    @property
    def row_key(self) -> tuple[str, str]:
        return (self.scenario.name, self.strategy.label)


def _run_metrics(res, settle_samples: int) -> dict[str, float]:
    err = np.linalg.norm(res.terminal_mm - res.target_terminal_mm, axis=1)
    rate = np.max(np.abs(np.diff(res.set_points, axis=0))) / (res.t[1] - res.t[0]) if len(res.t) > 1 else 0.0
    return {"terminal_sse_mm2": float(res.metrics["terminal_sse_mm2"]),
            "terminal_max_mm": float(res.metrics["terminal_max_mm"]),
            "final_error_mm": float(np.max(err[-settle_samples:])),
            "setpoint_rate_max_rad_s": float(rate)}


def run_suite_task(task: SuiteTask) -> dict[str, Any]:
    """Run one task; return its row (``status`` ok / diverged / failed / error, metrics, ``reason``)."""
    t0 = time.perf_counter()
    sc_ = task.scenario
    row: dict[str, Any] = {"split": sc_.split, "scenario": sc_.name, "strategy": task.strategy.label,
                           "status": "ok", "reason": "", **{m: None for m in METRICS}}
    try:
        cfg = config_from_mapping(dict(task.config), [*task.sets, *sc_.overrides, *task.strategy.overrides],
                                  source_file=task.source_file)
        sc = scenario_from_config(cfg)
        setup = case_setup(cfg, sc_.cases, sc.model.n)
        sc = with_sensor(sc, setup)  # the scenario's sensing is declared to the strategies (never plant:)
        res = run_strategy(sc, make_strategy(task.strategy.name, sc), setup.corruption(), None, setup.conditions)
        settle = max(1, int(round(cfg.suite.settle_window_s / cfg.sim.dt_s)))
        row.update(_run_metrics(res, settle))
        if row["terminal_max_mm"] > cfg.suite.diverged_above_mm:
            row.update(status="diverged", reason=f"terminal error reached {row['terminal_max_mm']:.4g} mm "
                                                 f"(> suite.diverged_above_mm = {cfg.suite.diverged_above_mm:g} mm)")
    except SimulationError as exc:
        row.update(status="diverged", reason=str(exc))
    except (SolverError, FlexctlError) as exc:
        row.update(status="failed", reason=str(exc))
    except Exception as exc:  # one broken run must not abort a long study
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - t0
    row["reason"] = " ".join(row["reason"].split())
    return row


# -- the plan of a suite ---------------------------------------------------------------------------
@dataclass
class SuitePlan:
    """Scenarios x strategies of one suite command, checked before anything runs."""

    split: str
    scenarios: list[SuiteScenario]
    strategies: list[StrategyEntry]
    tasks: list[SuiteTask]
    header: list[str]
    param_names: list[str]
    base: dict
    eps_mm2: float

    def to_dict(self) -> dict:
        return {"split": self.split, "scenarios": len(self.scenarios),
                "strategies": [s.to_dict() for s in self.strategies], "runs": len(self.tasks),
                "eps_mm2": self.eps_mm2,
                "seed_rule": "scenario i of split k: SeedSequence(suite.seed, spawn_key=(k, i)), train k=0, test k=1"}


def suite_header(param_names: Sequence[str]) -> list[str]:
    return ["split", "scenario", "strategy", "status", *METRICS, "tags", *param_names, "reason"]


def row_cells(row: Mapping[str, Any], scenario: SuiteScenario, param_names: Sequence[str]) -> list:
    """A run's row as the cells of :func:`suite_header` (the scenario's drawn values repeated)."""
    return [row["split"], row["scenario"], row["strategy"], row["status"], *(row[m] for m in METRICS),
            " ".join(scenario.tags), *(scenario.params.get(p, "") for p in param_names), row["reason"]]


def plan_suite(data: Mapping[str, Any], sets: Sequence[str] = (), *, split: str = "test",
               scenarios: int | None = None, strategies: Sequence[str] | None = None,
               tuned: Sequence[tuple[str, Sequence[str]]] = (), source_file: str | None = None) -> SuitePlan:
    """Check a suite and list its runs.

    Parameters
    ----------
    data : mapping
        The raw config mapping (robot inline, :func:`flexctl.config.schema.config_mapping`).
    sets : sequence of str
        ``--set`` texts applied first.
    split : {"train", "test"}
    scenarios : int, optional
        How many scenarios of the split (default ``suite.<split>``).
    strategies : sequence of str, optional
        Registered names (default ``compare.strategies``).
    tuned : sequence of (name, overrides)
        Tuned overlays: each adds ``NAME+tuned`` with those overrides.

    Raises
    ------
    ConfigError, InputError
        A bad config, split, count or strategy; a scenario the config cannot build.
    """
    base = config_from_mapping(dict(data), list(sets), source_file=source_file)
    names = check_strategy_names(list(strategies or base.compare.strategies), "--strategies")
    entries = [StrategyEntry(s, s) for s in names]
    for name, over in tuned:
        check_strategy_names([name], "--tuned")
        entries.append(StrategyEntry(name + TUNED_SUFFIX, name, tuple(over)))
    labels = [e.label for e in entries]
    if len(set(labels)) != len(labels):
        raise InputError(f"--tuned: a strategy is tuned twice ({', '.join(labels)})")
    scs = suite_scenarios(base, split, scenarios)
    for e in entries:  # an overlay that does not fit the config fails here, naming it
        if e.overrides:
            config_from_mapping(dict(data), [*sets, *e.overrides], source_file=source_file)
    tasks = [SuiteTask(data, source_file, tuple(sets), sc, e) for sc in scs for e in entries]
    pnames = _param_names(base)
    return SuitePlan(split, scs, entries, tasks, suite_header(pnames), pnames, base.resolved(), base.suite.eps_mm2)


def run_suite(plan: SuitePlan, executor: ExecutorSpec, *, skip: Iterable[tuple] = (),
              on_row: Callable[[dict], None] | None = None,
              progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Run the tasks of ``plan`` not in ``skip`` (row keys); ``on_row`` as each finishes; rows in task order."""
    return run_rows(run_suite_task, plan.tasks, lambda t: t.row_key, executor=executor, skip=skip, on_row=on_row,
                    progress=progress)


# -- summaries -----------------------------------------------------------------------------------
def _cost(row: Mapping[str, Any]) -> float:
    if str(row["status"]) != "ok":
        return math.inf
    return float(row["terminal_sse_mm2"])


def ratio_table(rows: Iterable[Mapping[str, Any]], labels: Sequence[str], eps: float,
                among: Sequence[str] | None = None) -> tuple[list[str], np.ndarray]:
    """Scenarios (those with a row for every label) and their ratios, shape (scenarios, labels).

    ``r_ps = (c_ps + eps) / (min_{s in among} c_ps + eps)``, ``inf`` for a run that did not
    finish ``ok``; where every strategy of ``among`` (default all) failed, the finished
    runs get ``inf`` as well (nobody is within any factor of a failure).
    """
    cost: dict[str, dict[str, float]] = {}
    for r in rows:
        cost.setdefault(str(r["scenario"]), {})[str(r["strategy"])] = _cost(r)
    among = list(labels if among is None else among)
    names = [p for p, c in cost.items() if all(s in c for s in labels) and all(s in c for s in among)]
    C = np.array([[cost[p][s] for s in labels] for p in names], dtype=float).reshape(len(names), len(labels))
    B = np.array([[cost[p][s] for s in among] for p in names], dtype=float).reshape(len(names), len(among))
    best = B.min(axis=1) if among else np.full(len(names), np.inf)
    with np.errstate(invalid="ignore"):
        R = (C + eps) / (best[:, None] + eps)
    R[~np.isfinite(C)] = np.inf
    R[~np.isfinite(best)] = np.inf
    return names, R


def _stats(r: np.ndarray) -> dict[str, float | None]:
    if r.size == 0:
        return {"median": None, "p90": None, "worst": None}
    return {"median": float(np.median(r)), "p90": float(np.percentile(r, 90)), "worst": float(np.max(r))}


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def summarize_suite(rows: Sequence[Mapping[str, Any]], strategies: Sequence[StrategyEntry], eps: float,
                    reference: str | None = "feedforward") -> dict:
    """Per strategy: ratios to the best, win rate, share within 1.2x, divergences, profile.

    Also, for each strategy, the ratio to the best *baseline* on each scenario (the
    best of the strategies whose registration family is ``baseline``, defaults and
    tuned) and, when ``reference`` is among the labels, the ratio to it (e.g. "never
    worse than the feed-forward it corrects"). Ratios of ``inf`` (a divergence) are
    kept in the quantiles; ``worst`` is then ``inf`` (written as null in JSON).
    """
    labels = [s.label for s in strategies]
    baselines = [s.label for s in strategies if strategy_spec(s.name).family == "baseline"]
    names, R = ratio_table(rows, labels, eps)
    _, RB = ratio_table(rows, labels, eps, among=baselines) if baselines else ([], np.empty((0, len(labels))))
    ref = reference if reference in labels else None
    if ref is not None:
        _, RF = ratio_table(rows, labels, eps, among=[ref])
    by = {(str(r["scenario"]), str(r["strategy"])): r for r in rows}
    out: dict[str, Any] = {}
    for k, s in enumerate(strategies):
        r = R[:, k]
        mine = [by[(p, s.label)] for p in names]
        status = {st: sum(str(m["status"]) == st for m in mine) for st in STATUSES}
        ok = np.array([float(m["terminal_sse_mm2"]) for m in mine if str(m["status"]) == "ok"])
        entry: dict[str, Any] = {
            "strategy": s.name, "family": strategy_spec(s.name).family, "overrides": list(s.overrides),
            "scenarios": len(names), "status": status,
            "win_rate": float(np.mean(r <= 1.0 + WIN_RTOL)) if len(names) else None,
            "within_1_2": float(np.mean(r <= 1.2)) if len(names) else None,
            "ratio": {k2: (None if v is None else _finite(v)) for k2, v in _stats(r).items()},
            "geomean_sse_mm2": float(np.exp(np.mean(np.log(ok + eps)))) if ok.size else None,
            "median_sse_mm2": float(np.median(ok)) if ok.size else None,
            "profile": [float(np.mean(r <= t)) if len(names) else 0.0 for t in TAUS],
        }
        if baselines:
            rb = RB[:, k]
            entry["vs_best_baseline"] = {**{k2: (None if v is None else _finite(v)) for k2, v in _stats(rb).items()},
                                         "within_1_2": float(np.mean(rb <= 1.2)) if len(names) else None}
        if ref is not None:
            rf = RF[:, k]
            entry[f"vs_{ref}"] = {**{k2: (None if v is None else _finite(v)) for k2, v in _stats(rf).items()},
                                  "within_1_2": float(np.mean(rf <= 1.2)) if len(names) else None}
        out[s.label] = entry
    return {"eps_mm2": eps, "scenarios": len(names), "taus": list(TAUS), "baselines": baselines,
            "reference": ref, "strategies": out}


def tag_ratios(rows: Sequence[Mapping[str, Any]], labels: Sequence[str], eps: float,
               tags: Mapping[str, Sequence[str]]) -> dict[str, dict[str, float | None]]:
    """Median ratio to the best per scenario tag (family) and strategy: tag -> label -> median."""
    names, R = ratio_table(rows, labels, eps)
    out: dict[str, dict[str, float | None]] = {}
    all_tags = sorted({t for p in names for t in tags.get(p, ())})
    for t in all_tags:
        idx = [i for i, p in enumerate(names) if t in tags.get(p, ())]
        out[t] = {s: _finite(float(np.median(R[idx, k]))) for k, s in enumerate(labels)}
    return out

