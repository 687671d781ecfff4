"""Strategies against a baseline: the SSE tables (paper Table 6), its robustness cases and a PD sweep.

Every strategy runs on the same scenario with the same PD gains and, in the
robustness cases, the same corruption draws (each strategy gets a fresh
corruption built from the same seed). The improvement of a strategy is
``100 (SSE_baseline - SSE) / SSE_baseline`` (docs/control.md); the baseline is a
choice (``--baseline``, default ``pd``, the paper's), and it is named wherever an
improvement is reported.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Callable, Sequence

import numpy as np

from flexctl import paper
from flexctl.config.control import PDConfig
from flexctl.config.schema import FlexctlConfig
from flexctl.config.sim import DisturbanceCase, NoiseCase
from flexctl.core.poly353 import Trajectory353
from flexctl.experiments.executor import ExecutorSpec, TaskLog, run_tasks
from flexctl.experiments.cases import CaseSetup, with_sensor
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import Scenario, build_scenario
from flexctl.experiments.strategies import check_strategy_names
from flexctl.sim.disturbances import RunConditions
from flexctl.sim.feedback import FeedbackCorruption, StepDisturbance, UniformNoise
from flexctl.sim.metrics import improvement_pct
from flexctl.sim.runner import SimResult

__all__ = ["StrategyScore", "ScoreTable", "compare", "noise_study", "disturbance_case", "pd_sweep",
           "NoiseStudy", "SweepResult", "paper_table6", "select_strategies", "UNITS"]

CorruptionFactory = Callable[[], FeedbackCorruption | None]
UNITS = {"terminal": "mm^2 (wrist centre, FK of link angles q)", "joints": "deg^2 (link angles q)",
         "*_motor_*": "same with motor angles theta", "improvement_pct": "100 (SSE_baseline - SSE) / SSE_baseline"}


def paper_table6() -> dict:
    """The paper's Table 6 (its PD against its hierarchy; units unstated)."""
    t = paper.TABLE6
    return {
        "baseline": "pd",
        "strategies": {name: {"terminal_sse": t[name]["terminal"], "joint_sse": list(t[name]["joints"])}
                       for name in ("pd", "hierarchical")},
        "improvement_pct": {"terminal": t["improvement_pct"]["terminal"],
                            "joints": list(t["improvement_pct"]["joints"])},
        "units": t["units"],
    }


def select_strategies(cfg: FlexctlConfig, strategies: Sequence[str] | None = None,
                      baseline: str | None = None) -> tuple[list[str], str]:
    """The strategies and baseline of a comparison: the arguments, else the config's ``compare`` section.

    The baseline is added in front when it is not among the strategies.
    """
    names = check_strategy_names(list(strategies) if strategies else list(cfg.compare.strategies),
                                 "--strategies" if strategies else "compare.strategies")
    base = baseline or cfg.compare.baseline
    check_strategy_names([base], "--baseline" if baseline else "compare.baseline")
    if base not in names:
        names = [base, *names]
    return names, base


@dataclass(frozen=True)
class StrategyScore:
    """The SSE of one strategy in one case (terminal in mm^2, joints in deg^2, 6 numbers)."""

    terminal_sse_mm2: float
    joint_sse_deg2: list[float]
    terminal_sse_motor_mm2: float
    joint_sse_motor_deg2: list[float]
    terminal_rms_mm: float
    terminal_max_mm: float

    @classmethod
    def from_result(cls, res: SimResult) -> "StrategyScore":
        m = res.metrics
        return cls(float(m["terminal_sse_mm2"]), [float(x) for x in m["joint_sse_deg2"]],
                   float(m["terminal_sse_motor_mm2"]), [float(x) for x in m["joint_sse_motor_deg2"]],
                   float(m["terminal_rms_mm"]), float(m["terminal_max_mm"]))

    @classmethod
    def mean(cls, scores: Sequence["StrategyScore"]) -> "StrategyScore":
        """Entry-wise mean (over seeds)."""
        return cls(**{f.name: _agg([getattr(s, f.name) for s in scores], np.mean) for f in fields(cls)})

    def improvement_over(self, base: "StrategyScore") -> dict:
        """Improvement in % of this score over ``base`` (terminal, joints, and the motor-angle variants)."""
        return {
            "terminal": improvement_pct(base.terminal_sse_mm2, self.terminal_sse_mm2),
            "joints": improvement_pct(base.joint_sse_deg2, self.joint_sse_deg2).tolist(),
            "terminal_motor": improvement_pct(base.terminal_sse_motor_mm2, self.terminal_sse_motor_mm2),
            "joints_motor": improvement_pct(base.joint_sse_motor_deg2, self.joint_sse_motor_deg2).tolist(),
        }

    def to_dict(self) -> dict:
        return asdict(self)


def _agg(values: list, fn: Callable) -> float | list[float]:
    v = fn(np.asarray(values, dtype=float), axis=0)
    return v.tolist() if v.ndim else float(v)


@dataclass
class ScoreTable:
    """SSE of several strategies on one scenario, each with its improvement over ``baseline``."""

    baseline: str
    scores: dict[str, StrategyScore]
    case: dict = field(default_factory=dict)

    @property
    def strategies(self) -> list[str]:
        return list(self.scores)

    @classmethod
    def from_dict(cls, d: dict) -> "ScoreTable":
        """The comparison :meth:`to_dict` wrote (scores and case; the improvements are recomputed)."""
        names = [f.name for f in fields(StrategyScore)]
        return cls(d["baseline"], {n: StrategyScore(**{k: s[k] for k in names}) for n, s in d["strategies"].items()},
                   dict(d.get("case") or {}))

    def improvement(self, name: str) -> dict:
        """Improvement of strategy ``name`` over the baseline (see :meth:`StrategyScore.improvement_over`)."""
        return self.scores[name].improvement_over(self.scores[self.baseline])

    def to_dict(self) -> dict:
        return {
            "baseline": self.baseline,
            "strategies": {name: {**s.to_dict(), "improvement_pct": self.improvement(name)}
                           for name, s in self.scores.items()},
            "units": UNITS,
            "case": self.case,
            "paper_table6": paper_table6(),
        }

    def rows(self) -> tuple[list[str], list[list]]:
        """``compare.csv`` in long (tidy) form: one value per row, with its unit.

        Columns: ``source`` (ours / paper), ``strategy``, ``quantity`` (``sse``,
        ``sse_motor``, ``improvement_pct``), ``location`` (``terminal``, ``joint1`` ..),
        ``value``, ``unit`` (``mm2``, ``deg2``, ``pct``), ``baseline``.
        """
        header = ["source", "strategy", "quantity", "location", "value", "unit", "baseline"]
        rows: list[list] = []

        def add(source, strategy, quantity, terminal, joints, unit_t, unit_j, base):
            rows.append([source, strategy, quantity, "terminal", terminal, unit_t, base])
            rows.extend([source, strategy, quantity, f"joint{i + 1}", v, unit_j, base] for i, v in enumerate(joints))

        for name, s in self.scores.items():
            add("ours", name, "sse", s.terminal_sse_mm2, s.joint_sse_deg2, "mm2", "deg2", "")
            add("ours", name, "sse_motor", s.terminal_sse_motor_mm2, s.joint_sse_motor_deg2, "mm2", "deg2", "")
            if name != self.baseline:
                imp = self.improvement(name)
                add("ours", name, "improvement_pct", imp["terminal"], imp["joints"], "pct", "pct", self.baseline)
                add("ours", name, "improvement_motor_pct", imp["terminal_motor"], imp["joints_motor"], "pct", "pct",
                    self.baseline)
        t6 = paper.TABLE6
        for name in ("pd", "hierarchical"):
            add("paper", name, "sse", t6[name]["terminal"], t6[name]["joints"], "unstated", "unstated", "")
        add("paper", "hierarchical", "improvement_pct", t6["improvement_pct"]["terminal"],
            t6["improvement_pct"]["joints"], "pct", "pct", "pd")
        return header, rows


def compare(sc: Scenario, strategies: Sequence[str] = ("pd", "hierarchical"), baseline: str | None = None,
            corruption: CorruptionFactory | None = None, case: dict | None = None,
            progress: Callable[[str, int, int], None] | None = None,
            conditions: RunConditions | None = None, log: TaskLog | None = None, part: str = "strategies",
            on_run: Callable[[str, SimResult], None] | None = None) -> tuple[ScoreTable, dict[str, SimResult]]:
    """Run every strategy on ``sc`` (same corruption draws for all) and score them against ``baseline``.

    Parameters
    ----------
    sc : Scenario
    strategies : sequence of str
        Registered strategy names, in table order.
    baseline : str, optional
        Default: the first strategy.
    corruption : callable, optional
        Builds a fresh feedback corruption per strategy (same seed -> same draws).
    progress : callable, optional
        ``progress(strategy, k, k_max)`` after every sample.
    conditions : RunConditions, optional
        Physical disturbances, sensing and compute delay (:func:`flexctl.experiments.cases.case_setup`).
    log : TaskLog, optional
        Task log of an interruptible study (:func:`flexctl.experiments.executor.run_tasks`): a
        strategy it holds under ``part`` is not run again (its score is taken from it), and
        each finished strategy's score is logged, after ``on_run(name, result)`` (to write
        its files). The returned runs are those run now.
    """
    names = check_strategy_names(list(strategies), "strategies")
    base = baseline or names[0]
    if base not in names:
        raise ValueError(f"baseline {base!r} is not among the strategies {names}")
    done = log.done(part) if log is not None else {}
    if log is not None:
        log.expect(part, names)
    results: dict[str, SimResult] = {}
    scores: dict[str, StrategyScore] = {}
    for name in names:
        if name in done:
            scores[name] = StrategyScore(**done[name])
            continue
        cb = None if progress is None else (lambda k, K, name=name: progress(name, k, K))
        results[name] = run_strategy(sc, make_strategy(name, sc), corruption() if corruption else None, cb,
                                     conditions)
        scores[name] = StrategyScore.from_result(results[name])
        if on_run is not None:
            on_run(name, results[name])
        if log is not None:
            log.record(part, name, scores[name].to_dict())
    table = ScoreTable(base, scores, case or {})
    return table, results


# -- Case 1: noise over seeds ---------------------------------------------------------------
@dataclass
class NoiseStudy:
    """Case 1 over several seeds: each seed's table and the mean/spread of every entry."""

    seeds: list[int]
    tables: list[ScoreTable]
    case: dict

    @property
    def baseline(self) -> str:
        return self.tables[0].baseline

    def mean_table(self) -> ScoreTable:
        names = self.tables[0].strategies
        return ScoreTable(self.baseline, {n: StrategyScore.mean([t.scores[n] for t in self.tables]) for n in names},
                          {**self.case, "aggregate": f"mean over {len(self.seeds)} seeds"})

    def spread(self) -> dict:
        """Per strategy: mean, std, min and max over seeds of each SSE and improvement."""
        stats = (("mean", np.mean), ("std", np.std), ("min", np.min), ("max", np.max))
        out = {}
        for name in self.tables[0].strategies:
            getters = {"terminal_sse_mm2": lambda t: t.scores[name].terminal_sse_mm2,
                       "joint_sse_deg2": lambda t: t.scores[name].joint_sse_deg2}
            if name != self.baseline:
                getters |= {"improvement_terminal_pct": lambda t: t.improvement(name)["terminal"],
                            "improvement_joints_pct": lambda t: t.improvement(name)["joints"]}
            out[name] = {label: {s: _agg([get(t) for t in self.tables], f) for s, f in stats}
                         for label, get in getters.items()}
        return out

    def to_dict(self) -> dict:
        return {**self.mean_table().to_dict(), "spread": self.spread(),
                "seeds": [{"seed": s, **t.to_dict()} for s, t in zip(self.seeds, self.tables)]}

    def rows(self) -> tuple[list[str], list[list]]:
        """``seeds.csv``: one row per seed and strategy."""
        n = len(self.tables[0].scores[self.baseline].joint_sse_deg2)
        header = ["seed", "strategy", "terminal_sse_mm2", *[f"joint{i + 1}_sse_deg2" for i in range(n)],
                  "improvement_terminal_pct", "baseline"]
        rows = [[seed, name, s.terminal_sse_mm2, *s.joint_sse_deg2,
                 "" if name == t.baseline else t.improvement(name)["terminal"], t.baseline]
                for seed, t in zip(self.seeds, self.tables) for name, s in t.scores.items()]
        return header, rows


def _noise_seed(args: tuple) -> tuple[ScoreTable, dict[str, SimResult] | None]:
    cfg, target, source, case, seed, keep, names, base = args
    sc = build_scenario(cfg, target, target_source=source)
    sc = with_sensor(sc, CaseSetup(("noise",), RunConditions(), case.amplitude_rad, seed))  # the noise is declared
    table, runs = compare(sc, names, base,
                          lambda: UniformNoise(case.amplitude_rad, np.random.default_rng(seed), seed),
                          {"kind": "noise", "amplitude_rad": case.amplitude_rad, "seed": seed})
    return table, (runs if keep else None)


def noise_study(cfg: FlexctlConfig, target: Trajectory353 | None = None, target_source: dict | None = None,
                case: NoiseCase | None = None, seeds: int | None = None, workers: int | None = None,
                keep_first: bool = True, strategies: Sequence[str] = ("pd", "hierarchical"),
                baseline: str | None = None, executor: str | ExecutorSpec = "local",
                progress: Callable[[int, int], None] | None = None, log: TaskLog | None = None,
                on_first: Callable[[dict[str, SimResult]], None] | None = None,
                ) -> tuple[NoiseStudy, dict[str, SimResult] | None]:
    """Case 1 on ``seeds`` consecutive seeds from ``case.seed``, on the executor (local processes or Dask).

    Returns the study and the runs of the first seed (for figures) when ``keep_first``;
    ``on_first(runs)`` is called with them as soon as that seed finishes. With a ``log``
    (see :func:`flexctl.experiments.executor.run_tasks`) the seeds it holds are not run
    again (the first seed's runs are then None: its files are the earlier run's).
    Every seed's result is independent of the executor and the number of workers.
    """
    case = case or cfg.cases.noise
    n = seeds or case.seeds
    seed_list = [case.seed + i for i in range(n)]
    names = list(strategies)
    jobs = [(cfg, target, target_source, case, s, keep_first and i == 0, names, baseline or names[0])
            for i, s in enumerate(seed_list)]
    outs = run_tasks(_noise_seed, jobs, executor=executor, workers=workers, progress=progress, log=log,
                     part="seeds", keys=[f"seed={s}" for s in seed_list], encode=lambda o: o[0].to_dict(),
                     decode=lambda v: (ScoreTable.from_dict(v), None),
                     on_result=None if on_first is None else
                     (lambda i, o: on_first(o[1]) if i == 0 and o[1] is not None else None))
    study = NoiseStudy(seed_list, [o[0] for o in outs],
                       {"kind": "noise", "amplitude_rad": case.amplitude_rad, "distribution": "uniform",
                        "first_seed": case.seed, "seeds": n})
    return study, outs[0][1]


# -- Case 2: disturbance ------------------------------------------------------------------
def disturbance_case(sc: Scenario, case: DisturbanceCase, strategies: Sequence[str] = ("pd", "hierarchical"),
                     baseline: str | None = None,
                     progress: Callable[[str, int, int], None] | None = None) -> tuple[ScoreTable, dict[str, SimResult]]:
    """Case 2: the configured offset on the measured angles for a time window."""
    dist = StepDisturbance(case.amplitude_rad, case.start_s, case.duration_s, tuple(case.joints))
    return compare(sc, strategies, baseline, lambda: dist, dist.describe(), progress)


# -- PD-gain sweep --------------------------------------------------------------------------
@dataclass
class SweepResult:
    """The comparison repeated over PD bandwidths (same MPC settings)."""

    w_rad_s: list[float]
    tables: list[ScoreTable]

    def to_dict(self) -> dict:
        return {"w_rad_s": self.w_rad_s, "baseline": self.tables[0].baseline,
                "entries": [{"w_rad_s": w, **t.to_dict()} for w, t in zip(self.w_rad_s, self.tables)]}

    def rows(self) -> tuple[list[str], list[list]]:
        """``sweep.csv``: one row per bandwidth and strategy."""
        n = len(self.tables[0].scores[self.tables[0].baseline].joint_sse_deg2)
        header = ["w_rad_s", "strategy", "terminal_sse_mm2", "improvement_terminal_pct",
                  *[f"improvement_joint{i + 1}_pct" for i in range(n)], "baseline"]
        rows = []
        for w, t in zip(self.w_rad_s, self.tables):
            for name, s in t.scores.items():
                imp = t.improvement(name) if name != t.baseline else {"terminal": "", "joints": [""] * n}
                rows.append([w, name, s.terminal_sse_mm2, imp["terminal"], *imp["joints"], t.baseline])
        return header, rows


def _sweep_one(args: tuple) -> ScoreTable:
    cfg, target, source, w, names, base = args
    pd_cfg = PDConfig(w_rad_s=w, zeta=cfg.control.pd.zeta, torque_limit_nm=cfg.control.pd.torque_limit_nm)
    sc = build_scenario(cfg, target, target_source=source, pd_override=pd_cfg)
    table, _ = compare(sc, names, base, case={"kind": "pd_sweep", "w_rad_s": w, "pd_gains": sc.gains.to_dict()})
    return table


def pd_sweep(cfg: FlexctlConfig, target: Trajectory353 | None = None, target_source: dict | None = None,
             w_list: list[float] | None = None, workers: int | None = None,
             strategies: Sequence[str] = ("pd", "hierarchical"), baseline: str | None = None,
             executor: str | ExecutorSpec = "local",
             progress: Callable[[int, int], None] | None = None, log: TaskLog | None = None) -> SweepResult:
    """The comparison for each PD bandwidth in ``w_list`` (default ``cfg.sweep.w_rad_s``).

    With a ``log`` (see :func:`flexctl.experiments.executor.run_tasks`) the bandwidths it
    holds are not run again."""
    ws = list(w_list or cfg.sweep.w_rad_s)
    names = list(strategies)
    jobs = [(cfg, target, target_source, w, names, baseline or names[0]) for w in ws]
    return SweepResult(ws, run_tasks(_sweep_one, jobs, executor=executor, workers=workers, progress=progress,
                                     log=log, part="pd_sweep", keys=[f"w_rad_s={w!r}" for w in ws],
                                     encode=ScoreTable.to_dict, decode=ScoreTable.from_dict))
