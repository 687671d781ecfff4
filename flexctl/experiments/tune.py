"""Fair tuning of a strategy on the suite's ``train`` split (``flexctl tune``, docs/suite.md).

Every strategy declares its tunable settings and their ranges at its registration
(:class:`flexctl.experiments.strategies.Tunable`). :func:`tune` searches them with
Optuna's TPE sampler (an optional extra: ``pip install 'flexctl[tune]'``), seeded, in
batches of trials whose runs go through the same executor as every multi-run command.
The objective is the geometric mean of ``terminal SSE + eps`` over the train scenarios,
a diverged or failed run counting as ``suite.divergence_cost_mm2``. The first trial is
the strategy's defaults (the config's values, clipped into the ranges), so the result
can only improve on them. Only ``train`` scenarios are ever drawn here.

A trial whose PD's own update loop would not settle within a sample, or would be unstable, on
some arm of the suite's box is not run (:func:`pd_update_check`, :func:`pd_update_limit`): it
counts as failing every train run. A strategy registered with
``settle_mm`` also counts its *unsettled* train runs (:func:`unsettled`): exact sensing, and the
hold ends ``settle_mm`` or more off the target. The best trial is the one with the fewest failed
runs, then the fewest unsettled ones, then the lowest objective (:attr:`TuneResult.best`).

With ``prune`` (the default) a trial is run on the train scenarios in rungs (the first
quarter, the first half, all; :data:`RUNG_SHARES`) and stopped after a rung where its
objective so far is worse than the median of the finished trials at the same rung
(Optuna's median pruner, from the sixth finished trial on). Every trial sees the
scenarios in the same order, so the partial objectives compare like for like; a pruned
trial is never the best (only finished trials are), and the defaults always finish.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from flexctl.config.overrides import Override, parse_override, parse_overrides
from flexctl.config.schema import FlexctlConfig, config_from_mapping
from flexctl.control.pd import PD_UPDATE_LIMIT, update_limit, update_ratio
from flexctl.core.plant import FlexibleJointPlant
from flexctl.errors import InputError
from flexctl.experiments.executor import ExecutorSpec, iter_tasks, task_pool
from flexctl.experiments.strategies import Tunable, strategy_settings, strategy_spec
from flexctl.experiments.scenario import joint_waypoints, pd_gains
from flexctl.experiments.suite import StrategyEntry, SuiteScenario, SuiteTask, run_suite_task, suite_scenarios

__all__ = ["TuneResult", "tune", "objective", "unsettled", "default_values", "OPTUNA_MISSING", "MAX_BUDGET", "RUNG_SHARES"]

OPTUNA_MISSING = "flexctl tune needs Optuna, which is not installed; install it with: pip install 'flexctl[tune]'"
MAX_BUDGET = 10_000
RUNG_SHARES = (0.25, 0.5)
"""Shares of the train scenarios after which a trial may be pruned (then all of them)."""
PRUNE_STARTUP = 5
"""Finished trials before the first is pruned."""


def _optuna():
    try:
        import optuna  # optional dependency, loaded only by tune
    except ImportError:
        raise InputError(OPTUNA_MISSING) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def objective(rows: Sequence[Mapping[str, Any]], eps: float, divergence_cost: float) -> float:
    """Geometric mean of ``SSE + eps`` (mm^2) over ``rows``; a run not ``ok`` counts as ``divergence_cost``."""
    c = [float(r["terminal_sse_mm2"]) if r["status"] == "ok" else divergence_cost for r in rows]
    return float(math.exp(np.mean(np.log(np.asarray(c) + eps))))


def unsettled(rows: Sequence[Mapping[str, Any]], scenarios: Sequence[SuiteScenario], settle_mm: float | None) -> int:
    """Runs of ``rows`` on an exact scenario of ``scenarios`` (:attr:`SuiteScenario.exact`; a row names
    its scenario) that finished ``ok`` with an end-of-hold error ``final_error_mm >= settle_mm``; 0
    without ``settle_mm``."""
    if settle_mm is None:
        return 0
    exact = {sc.name for sc in scenarios if sc.exact}
    return sum(r["status"] == "ok" and r["scenario"] in exact and float(r["final_error_mm"]) >= settle_mm
               for r in rows)


def _get(cfg: FlexctlConfig, key: str) -> Any:
    """The config value at dotted ``key``; a strategy's own setting absent from the config is its default."""
    parts = key.split(".")
    if parts[:2] == ["control", "strategies"] and len(parts) == 4:
        settings = strategy_settings(cfg.control.strategies, "sim", parts[2], cfg.source_file)
        section = dict(cfg.control.strategies.get(parts[2], {}))
        return section.get(parts[3], getattr(settings, parts[3], None))
    node: Any = cfg.resolved()
    for part in parts:
        node = node[part]
    return node


def default_values(cfg: FlexctlConfig, tunables: Sequence[Tunable]) -> dict[str, float]:
    """The config's own value of each tunable (scalars only), clipped into its range."""
    out = {}
    for t in tunables:
        v = _get(cfg, t.key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out[t.key] = float(min(max(v, t.low), t.high))
    return out


def active_tunables(cfg: FlexctlConfig, tunables: Sequence[Tunable]) -> list[Tunable]:
    """The tunables searched under ``cfg``: those without a condition and those whose ``when`` is true."""
    return [t for t in tunables if t.when is None or _get(cfg, t.when) is True]


def _texts(values: Mapping[str, Any]) -> list[str]:
    return [Override(tuple(k.split(".")), v).to_text() for k, v in values.items()]


def pd_update_limit(cfg: FlexctlConfig) -> float:
    """The update ratio ``Kd h / J`` a trial's PD must stay below on every arm of the suite's box
    (:func:`flexctl.control.pd.update_limit`): its update mode decays by e within one sample, with
    the speeds differenced from encoder angles wherever the box draws encoders."""
    if cfg.sim is None:  # nothing is simulated: the runs report what is missing
        return PD_UPDATE_LIMIT
    return update_limit(cfg.sim.pd_substeps, differenced=cfg.suite.sensing.encoder_probability > 0.0)


def pd_update_check(data: Mapping[str, Any], sets: Sequence[str], train: Sequence[SuiteScenario],
                    source_file: str | None = None) -> Callable[[Mapping[str, Any]], float]:
    """A function of a trial's values: its PD's largest update ratio ``Kd h / J``
    (:func:`flexctl.control.pd.update_ratio`) over the train scenarios' start poses, on the
    lightest rotors of the suite's box (``suite.plant.motor_inertia_scale``'s lower bound, or
    ``plant.motor_inertia_scale``). At :func:`pd_update_limit` or above the PD's own update loop
    on such an arm outlasts a sample, or diverges, whatever the strategy above it does."""
    base = config_from_mapping(dict(data), list(sets), source_file=source_file)
    model = base.robot.to_model()
    if not model.has_dynamics or base.sim is None:
        return lambda values: 0.0  # the runs report what is missing
    plant = FlexibleJointPlant(model)
    box = base.suite.plant.motor_inertia_scale
    scale = box.support()[0] if box is not None else float(np.min(base.plant.motor_inertia_scale))
    h = base.sim.dt_s / base.sim.pd_substeps
    poses = [joint_waypoints(config_from_mapping(dict(data), [*sets, *sc.overrides], source_file=source_file),
                             model)[0] for sc in train]

    def worst(values: Mapping[str, Any]) -> float:
        pd = config_from_mapping(dict(data), [*sets, *_texts(values)], source_file=source_file).control.pd
        return max(float(np.max(update_ratio(pd_gains(pd, plant, q0), plant.J * scale, h))) for q0 in poses)

    return worst


def _value(t: Tunable, v: float) -> float | int:
    return int(round(v)) if t.integer else float(v)


@dataclass
class TuneResult:
    """The search: every trial's values and objective, and the best as a config overlay."""

    strategy: str
    tunables: list[Tunable]
    scenarios: int
    budget: int
    seed: int
    trials: list[dict] = field(default_factory=list)
    wall_s: float = 0.0

    prune: bool = True
    fixed: dict[str, Any] = field(default_factory=dict)
    """The ``control.*`` values set for the whole search (``--set``): part of what was tuned."""
    settle_mm: float | None = None
    """The strategy's end-of-hold requirement on exact train runs (module docstring)."""
    pd_update_limit: float | None = None
    """The PD update ratio at which a trial is not run (:func:`pd_update_limit`)."""

    @property
    def finished(self) -> list[dict]:
        """The trials run on every train scenario (not pruned)."""
        return [tr for tr in self.trials if not tr["pruned"]]

    @property
    def best(self) -> dict:
        """The finished trial with the fewest failed (diverged) train runs, then the fewest unsettled
        ones (module docstring), then the lowest objective.

        In the objective a failed run costs ``suite.divergence_cost_mm2``, which a geometric mean over
        many scenarios can outweigh; a setting that fails a train run another setting passed is not
        chosen for its SSE elsewhere. An end-of-hold error of a few tenths of a millimetre hardly moves
        the terminal SSE, so the objective does not see it.
        """
        return min(self.finished, key=lambda tr: (tr["not_ok"], tr["unsettled"], tr["objective"], tr["trial"]))

    @property
    def default(self) -> dict:
        return self.trials[0]

    def overlay(self) -> dict[str, float | int]:
        """The best trial's values and the fixed ``control.*`` ones: ``{dotted key: value}`` (a ``--set`` /
        ``--tuned`` overlay that reproduces the tuned strategy)."""
        return {**self.fixed, **self.best["values"]}

    def overrides(self) -> list[str]:
        return _texts(self.overlay())

    def to_dict(self) -> dict:
        return {"strategy": self.strategy, "split": "train", "scenarios": self.scenarios, "budget": self.budget,
                "seed": self.seed, "tunables": [t.to_dict() for t in self.tunables], "fixed": self.fixed,
                "objective": "geometric mean of (terminal SSE + suite.eps_mm2) over the train split, mm^2; "
                             "a diverged or failed run counts as suite.divergence_cost_mm2; a trial whose PD update "
                             "ratio Kd h / J reaches pd_update_limit on the box's lightest rotors is not run and "
                             "fails every run",
                "settle_mm": self.settle_mm, "pd_update_limit": self.pd_update_limit,
                "best_rule": "fewest failed train runs, then fewest unsettled (exact sensing, end-of-hold error "
                             ">= settle_mm), then lowest objective",
                "default": self.default, "best": self.best,
                "improvement": self.default["objective"] / self.best["objective"],
                "prune": self.prune, "pruned": len(self.trials) - len(self.finished),
                "runs": sum(tr["scenarios"] for tr in self.trials), "wall_s": self.wall_s}

    def history(self) -> tuple[list[str], list[list]]:
        """``history.csv``: one row per trial (a pruned trial's objective is over its ``scenarios``)."""
        keys = [t.key for t in self.tunables]
        header = ["trial", *keys, "objective_mm2", "scenarios", "pruned", "not_ok", "unsettled", "pd_update_ratio",
                  "wall_s"]
        rows = [[tr["trial"], *(tr["values"].get(k, "") for k in keys), tr["objective"], tr["scenarios"],
                 int(tr["pruned"]), tr["not_ok"], tr["unsettled"], tr["pd_update_ratio"], tr["wall_s"]]
                for tr in self.trials]
        return header, rows


def tune(data: Mapping[str, Any], strategy: str, sets: Sequence[str] = (), *, budget: int = 50,
         scenarios: int | None = None, seed: int = 0, batch: int = 4, executor: ExecutorSpec | None = None,
         source_file: str | None = None, progress: Callable[[int, int], None] | None = None,
         prune: bool = True) -> TuneResult:
    """Tune ``strategy``'s declared settings on the train split.

    Parameters
    ----------
    data : mapping
        The raw config mapping (robot inline).
    strategy : str
        A registered name with tunables.
    budget : int
        Trials, the defaults included.
    scenarios : int, optional
        Train scenarios (default ``suite.train``).
    seed : int
        The sampler's seed.
    batch : int
        Trials evaluated together (their runs share the executor).
    prune : bool
        Stop unpromising trials after a rung of the train scenarios (module docstring).

    Raises
    ------
    InputError
        Optuna missing, a bad budget or batch, a strategy without tunables.
    """
    optuna = _optuna()
    if not 1 <= budget <= MAX_BUDGET:
        raise InputError(f"--budget: got {budget}; expected 1 .. {MAX_BUDGET}")
    if batch < 1:
        raise InputError(f"--batch: got {batch}; expected a whole number >= 1")
    spec = strategy_spec(strategy)
    tunables = list(spec.tunables)
    if not tunables:
        raise InputError(f"--strategy: {strategy!r} declares no tunable settings")
    base = config_from_mapping(dict(data), list(sets), source_file=source_file)
    tunables = active_tunables(base, tunables)
    for t in tunables:  # every declared key must be a config value the strategy can take
        probe = config_from_mapping(dict(data), [*sets, parse_override(f"{t.key}={_value(t, t.low)}").to_text()],
                                    source_file=source_file)
        strategy_settings(probe.control.strategies, "sim", strategy, source_file)
    train = suite_scenarios(base, "train", scenarios)
    pd_ratio, pd_limit = pd_update_check(data, sets, train, source_file), pd_update_limit(base)
    eps, cost = base.suite.eps_mm2, base.suite.divergence_cost_mm2
    dists = {t.key: (optuna.distributions.IntDistribution(int(t.low), int(t.high), log=t.log) if t.integer else
                     optuna.distributions.FloatDistribution(t.low, t.high, log=t.log)) for t in tunables}
    sampler = optuna.samplers.TPESampler(seed=seed, constant_liar=True, n_startup_trials=min(10, budget))
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=PRUNE_STARTUP, n_warmup_steps=0) if prune
              else optuna.pruners.NopPruner())
    study = optuna.create_study(direction="minimize", sampler=sampler, pruner=pruner)
    study.enqueue_trial(default_values(base, tunables))
    fixed = {o.key: o.value for o in parse_overrides(sets) if o.path[0] == "control"}
    result = TuneResult(strategy, tunables, len(train), budget, seed, prune=prune, fixed=fixed,
                        settle_mm=spec.settle_mm, pd_update_limit=pd_limit)
    n = len(train)
    stops = sorted({*(max(1, math.ceil(share * n)) for share in RUNG_SHARES if prune), n})
    t0 = time.perf_counter()
    done = 0
    with task_pool(executor or ExecutorSpec()) as pool:  # one set of workers for every batch and rung
        while done < budget:
            trials = [study.ask(dists) for _ in range(min(batch, budget - done))]
            values = [{t.key: _value(t, tr.params[t.key]) for t in tunables} for tr in trials]
            entries = [StrategyEntry(f"{strategy}#{tr.number}", strategy, tuple(_texts(vals)))
                       for tr, vals in zip(trials, values)]
            ratios = [pd_ratio(vals) for vals in values]
            rows: list[list[dict]] = [[] for _ in trials]
            live, start = [k for k, a in enumerate(ratios) if a < pd_limit], 0
            tb = time.perf_counter()
            for stop in stops:
                where = [(k, i) for k in live for i in range(start, stop)]
                tasks = [SuiteTask(data, source_file, tuple(sets), train[i], entries[k]) for k, i in where]
                got: list[dict | None] = [None] * len(tasks)
                for j, row in iter_tasks(run_suite_task, tasks, pool=pool):
                    got[j] = row
                for (k, _i), row in zip(where, got):
                    if row is not None:
                        rows[k].append(row)
                start = stop
                if stop == n:
                    break
                for k in live:
                    trials[k].report(objective(rows[k], eps, cost), stop)
                cut = [k for k in live if trials[k].should_prune()]
                for k in cut:
                    study.tell(trials[k], state=optuna.trial.TrialState.PRUNED)
                live = [k for k in live if k not in cut]
            wall = (time.perf_counter() - tb) / len(trials)
            for k, (tr, vals) in enumerate(zip(trials, values)):
                unstable = ratios[k] >= pd_limit  # not run: every train run counts as failed
                obj = cost if unstable else objective(rows[k], eps, cost)
                if k in live or unstable:
                    study.tell(tr, obj)
                result.trials.append({"trial": tr.number, "values": vals, "objective": obj,
                                      "scenarios": n if unstable else len(rows[k]),
                                      "pruned": k not in live and not unstable,
                                      "not_ok": n if unstable else sum(r["status"] != "ok" for r in rows[k]),
                                      "unsettled": 0 if unstable else unsettled(rows[k], train, spec.settle_mm),
                                      "pd_update_ratio": ratios[k], "wall_s": wall})
            done += len(trials)
            if progress:
                progress(done, budget)
    result.wall_s = time.perf_counter() - t0
    return result
