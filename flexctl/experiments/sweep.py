"""Parameter studies: every strategy at every point of a grid of config values (``flexctl sweep``).

A grid maps dotted config paths (the keys of ``--set``, see
:mod:`flexctl.config.overrides`) to the values each takes; the study runs the
cartesian product of the grid, for every strategy and, in the noise case, every
seed. Each run is one :class:`SweepTask`, a picklable value that
:func:`run_sweep_task` turns into one table row without touching files, so the
tasks can run on any executor (:mod:`flexctl.experiments.executor`) and the rows
do not depend on where or in which order they ran.

Seeds: with ``seeds`` = 1 a point runs the nominal case (clean feedback); with
``seeds`` = N > 1 it runs Case 1 (uniform noise of ``cases.noise.amplitude_rad``)
for the seeds ``cases.noise.seed + i``, i < N. Every point and strategy sees the
same draws for the same seed (common random numbers, as in ``flexctl noise``, whose
seed s gives the same draws): the generator of seed s is
``Generator(PCG64(SeedSequence(s)))``, fixed by the task, never by completion order.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import yaml

from flexctl.config.overrides import Override, parse_override
from flexctl.config.schema import FlexctlConfig, config_from_mapping
from flexctl.errors import ConfigError, FlexctlError, InputError, SimulationError
from flexctl.experiments.executor import ExecutorSpec, run_rows
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.strategies import check_strategy_names, strategy_names
from flexctl.experiments.scenario import scenario_from_config
from flexctl.sim.feedback import UniformNoise

__all__ = ["SweepTask", "SweepPlan", "parse_grid", "merge_grid", "plan_sweep", "run_sweep_task", "run_sweep",
           "summarize", "point_means", "row_key", "value_text", "MAX_RUNS", "STATUSES"]

MAX_RUNS = 100_000
"""Upper bound on points x strategies x seeds of one sweep (refused before anything runs)."""

STATUSES = ("ok", "diverged", "failed", "error")
"""``ok``; ``diverged`` (the simulation left its bounds); ``failed`` (a flexctl error such as an
unbuildable scenario, with the reason); ``error`` (an unexpected exception: a bug to report)."""

_GRID = "--grid"


def value_text(key: str, value: Any) -> str:
    """A grid value as one-line YAML (its ``sweep.csv`` cell): ``30.0``, ``hold``, ``[1, 2]``."""
    return Override(tuple(key.split(".")), value).to_text().partition("=")[2]


def parse_grid(text: str) -> tuple[str, list]:
    """Parse ``KEY=V1,V2,...`` (values as a YAML flow sequence: ``0.01,0.02``, ``[1,2],[3,4]``).

    Raises
    ------
    ConfigError
        No ``=``, a bad key, values that are not YAML, no value or a repeated value.
    """
    if "=" not in text:
        raise ConfigError(_GRID, [f"{text[:80]!r}: expected KEY=V1,V2,... with a dotted KEY, "
                                  "for example control.pd.w_rad_s=15,30,60"])
    key_text, _, raw = text.partition("=")
    key = parse_override(f"{key_text}=null").key  # the key rules of --set
    try:
        values = yaml.safe_load(f"[{raw}]")
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(_GRID, [f"{key}: cannot parse {raw[:80]!r} as comma-separated YAML values "
                                  f"({problem})"]) from None
    return key, _check_values(key, values, _GRID)


def _check_values(key: str, values: Any, where: str) -> list:
    if not isinstance(values, list) or not values:
        raise ConfigError(where, [f"{key}: expected one or more values, got {values!r}"])
    texts = [value_text(key, v) for v in values]
    dup = sorted({t for t in texts if texts.count(t) > 1})
    if dup:
        raise ConfigError(where, [f"{key}: value {dup[0]} is given more than once"])
    return list(values)


def merge_grid(config_grid: Mapping[str, Sequence], cli: Sequence[str]) -> dict[str, list]:
    """The grid of a sweep: ``sweep.grid`` of the config, then each ``--grid`` (which adds or replaces a key)."""
    grid = {k: _check_values(k, list(v), "sweep.grid") for k, v in config_grid.items()}
    seen: set[str] = set()
    for text in cli:
        key, values = parse_grid(text)
        if key in seen:
            raise ConfigError(_GRID, [f"{key}: given more than once; list all its values in one --grid"])
        seen.add(key)
        grid[key] = values
    if not grid:
        raise InputError("nothing to sweep: give --grid KEY=V1,V2,... or a sweep.grid section in the config")
    return grid


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep: a strategy at one grid point (and seed). Picklable; no file handles.

    ``config`` is the raw config mapping (robot inline, see
    :func:`flexctl.config.schema.config_mapping`); ``overrides`` are the ``--set``
    texts then the point's ``KEY=VALUE`` texts; ``point`` pairs each swept key with
    its value text; ``seed`` is the noise seed (None: the nominal case).
    """

    config: Mapping[str, Any]
    overrides: tuple[str, ...]
    point: tuple[tuple[str, str], ...]
    strategy: str
    seed: int | None
    source_file: str | None = None

    @property
    def row_key(self) -> tuple:
        """What identifies the row in ``sweep.csv`` (for ``--resume``)."""
        return row_key({**dict(self.point), "strategy": self.strategy, "seed": _seed_text(self.seed)},
                       [k for k, _ in self.point])


def _seed_text(seed: int | None) -> str:
    return "" if seed is None else str(seed)


def row_key(row: Mapping[str, Any], keys: Sequence[str]) -> tuple:
    """``(value texts of the swept keys, strategy, seed text)`` of a row."""
    return (tuple(str(row[k]) for k in keys), str(row["strategy"]), str(row["seed"]))


def _header(keys: Sequence[str], n_joints: int) -> list[str]:
    return [*keys, "strategy", "seed", "status", "terminal_sse_mm2",
            *[f"joint{i + 1}_sse_deg2" for i in range(n_joints)], "wall_s", "reason"]


def run_sweep_task(task: SweepTask) -> dict[str, Any]:
    """Run one task; return its row (a diverged or failed run is a row with that status).

    Metrics of a run that did not finish are ``None``; ``reason`` says why.
    """
    t0 = time.perf_counter()
    row: dict[str, Any] = {**dict(task.point), "strategy": task.strategy, "seed": _seed_text(task.seed)}
    status, reason, metrics = "ok", "", None
    try:
        cfg = config_from_mapping(dict(task.config), task.overrides, source_file=task.source_file)
        sc = scenario_from_config(cfg)
        corruption = None
        if task.seed is not None:
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(task.seed)))
            corruption = UniformNoise(cfg.cases.noise.amplitude_rad, rng, task.seed)
        metrics = run_strategy(sc, make_strategy(task.strategy, sc), corruption).metrics
    except SimulationError as exc:
        status, reason = "diverged", str(exc)
    except FlexctlError as exc:
        status, reason = "failed", str(exc)
    except Exception as exc:  # one broken point must not abort a long study
        status, reason = "error", f"{type(exc).__name__}: {exc}"
    row["status"] = status
    row["terminal_sse_mm2"] = None if metrics is None else metrics["terminal_sse_mm2"]
    joints = [] if metrics is None else metrics["joint_sse_deg2"]
    row["joint_sse_deg2"] = list(joints)
    row["wall_s"] = time.perf_counter() - t0
    row["reason"] = " ".join(reason.split())
    return row


@dataclass
class SweepPlan:
    """The runs of a sweep, checked: grid, strategies, seeds, the tasks and the table header."""

    grid: dict[str, list]
    strategies: list[str]
    seeds: list[int | None]
    tasks: list[SweepTask]
    header: list[str]
    n_joints: int
    base: dict = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        return list(self.grid)

    @property
    def n_points(self) -> int:
        return math.prod(len(v) for v in self.grid.values())

    def to_dict(self) -> dict:
        return {"grid": self.grid, "keys": self.keys, "strategies": self.strategies,
                "seeds": [s for s in self.seeds if s is not None],
                "case": "nominal" if self.seeds == [None] else "noise",
                "points": self.n_points, "runs": len(self.tasks)}

    def value_texts(self) -> dict[str, list[str]]:
        """Each swept key's values as ``sweep.csv`` cells, in grid order."""
        return {k: [value_text(k, v) for v in vals] for k, vals in self.grid.items()}

    def row_cells(self, row: Mapping[str, Any]) -> list:
        """A task's row as the cells of :attr:`header`."""
        j = list(row.get("joint_sse_deg2") or [])
        joints = j + [None] * (self.n_joints - len(j))
        return [*(row[k] for k in self.keys), row["strategy"], row["seed"], row["status"],
                row["terminal_sse_mm2"], *joints[:self.n_joints], row["wall_s"], row["reason"]]


def _validated(data: dict, overrides: Sequence[str], source_file: str | None, label: str) -> FlexctlConfig:
    try:
        return config_from_mapping(data, overrides, source_file=source_file)
    except ConfigError as exc:
        raise ConfigError(f"{source_file or '<config>'} ({label})", exc.problems) from None


def plan_sweep(data: dict[str, Any], grid_texts: Sequence[str] = (), sets: Sequence[str] = (), *,
               strategies: Sequence[str] | None = None, seeds: int = 1,
               source_file: str | None = None) -> SweepPlan:
    """Check a sweep and list its runs, before any run starts.

    Parameters
    ----------
    data : dict
        The raw config mapping (:func:`flexctl.config.schema.config_mapping`).
    grid_texts : sequence of str
        ``--grid KEY=V1,V2,...`` texts (added to, or replacing keys of, ``sweep.grid``).
    sets : sequence of str
        ``--set KEY=VALUE`` texts applied to every point first.
    strategies : sequence of str, optional
        Default: every registered strategy (:func:`flexctl.experiments.strategies.strategy_names`).
    seeds : int
        1: the nominal case; N > 1: the noise case on N seeds (see the module text).

    Raises
    ------
    ConfigError
        A bad grid key or value (naming it), a point whose combination is invalid.
    InputError
        Unknown strategy, ``seeds < 1``, an empty grid, more than :data:`MAX_RUNS` runs.
    """
    base = _validated(data, sets, source_file, "--set")
    if base.sim is None:
        raise ConfigError(source_file or "<config>", ["sim: missing section; `flexctl sweep` needs it"])
    strategies = check_strategy_names(list(strategies or strategy_names()), "--strategies")
    if seeds < 1:
        raise InputError(f"--seeds: got {seeds}; expected a whole number >= 1")
    grid = merge_grid(base.sweep.grid, grid_texts)
    seed_list: list[int | None] = [None] if seeds == 1 else [base.cases.noise.seed + i for i in range(seeds)]
    n_points = math.prod(len(v) for v in grid.values())
    n_runs = n_points * len(strategies) * len(seed_list)
    if n_runs > MAX_RUNS:
        raise InputError(f"--grid: {n_points} points x {len(strategies)} strategies x {len(seed_list)} seeds = "
                         f"{n_runs} runs; at most {MAX_RUNS} in one sweep")
    keys = list(grid)
    texts = {k: [value_text(k, v) for v in vals] for k, vals in grid.items()}
    for k in keys:  # each value alone first: the error names the key and the value
        for t in texts[k]:
            _validated(data, [*sets, f"{k}={t}"], source_file, f"--grid {k}={t}")
    tasks = []
    for combo in itertools.product(*(texts[k] for k in keys)):
        point = tuple(zip(keys, combo))
        overrides = (*sets, *(f"{k}={t}" for k, t in point))
        if len(keys) > 1:  # a combination can be invalid where each value alone is not
            _validated(data, list(overrides), source_file,
                       "grid point " + ", ".join(f"{k}={t}" for k, t in point))
        for strategy in strategies:
            for seed in seed_list:
                tasks.append(SweepTask(data, overrides, point, strategy, seed, source_file))
    n_joints = base.robot.to_model().n
    return SweepPlan(grid, strategies, seed_list, tasks, _header(keys, n_joints), n_joints,
                     base.resolved())


def run_sweep(plan: SweepPlan, executor: ExecutorSpec, *, skip: Iterable[tuple] = (),
              on_row: Callable[[dict], None] | None = None,
              progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Run the tasks of ``plan`` whose :attr:`SweepTask.row_key` is not in ``skip``.

    ``on_row(row)`` is called as each run finishes (in completion order), to write
    it at once; the rows are returned in task order.
    """
    return run_rows(run_sweep_task, plan.tasks, lambda t: t.row_key, executor=executor, skip=skip, on_row=on_row,
                    progress=progress)


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def point_means(rows: Iterable[Mapping[str, Any]], keys: Sequence[str], strategy: str,
                metric: str = "terminal_sse_mm2") -> dict[tuple[str, ...], float]:
    """Mean of ``metric`` over the seeds of each point of ``strategy`` (NaN unless every seed is ok)."""
    groups: dict[tuple[str, ...], list[float]] = {}
    for r in rows:
        if r["strategy"] != strategy:
            continue
        v = _num(r[metric]) if r["status"] == "ok" else math.nan
        groups.setdefault(tuple(str(r[k]) for k in keys), []).append(v)
    return {p: (math.nan if any(math.isnan(v) for v in vs) else statistics.fmean(vs)) for p, vs in groups.items()}


def _point_dict(keys: Sequence[str], point: tuple[str, ...]) -> dict:
    return {k: yaml.safe_load(t) for k, t in zip(keys, point)}


def summarize(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], strategies: Sequence[str],
              grid: Mapping[str, Sequence] | None = None) -> dict:
    """Per strategy: run counts by status, terminal-SSE spread and the best point; the best overall.

    The best point has the least mean terminal SSE (mm^2) over its seeds, among the
    points where every seed finished ``ok``; ties go to the first in grid order.
    """
    order = None
    if grid is not None:
        order = {p: i for i, p in enumerate(itertools.product(
            *([value_text(k, v) for v in grid[k]] for k in keys)))}
    out: dict[str, Any] = {"metric": "terminal_sse_mm2", "strategies": {}}
    best_all = None
    for s in strategies:
        mine = [r for r in rows if r["strategy"] == s]
        counts = {st: sum(r["status"] == st for r in mine) for st in STATUSES}
        ok = [_num(r["terminal_sse_mm2"]) for r in mine if r["status"] == "ok"]
        means = {p: v for p, v in point_means(mine, keys, s).items() if not math.isnan(v)}
        entry: dict[str, Any] = {"runs": len(mine), "status": counts}
        if ok:
            entry["terminal_sse_mm2"] = {"min": min(ok), "median": statistics.median(ok), "max": max(ok)}
        if means:
            p = min(means, key=lambda q: (means[q], order.get(q, 0) if order else 0))
            entry["best"] = {"point": _point_dict(keys, p), "terminal_sse_mm2": means[p]}
            if best_all is None or means[p] < best_all["terminal_sse_mm2"]:
                best_all = {"strategy": s, **entry["best"]}
        out["strategies"][s] = entry
    out["best"] = best_all
    return out
