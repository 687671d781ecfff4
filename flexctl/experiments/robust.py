"""Monte-Carlo robustness of the strategies over plant uncertainty (``flexctl robust``, docs/control.md).

Draw i of the ``robust:`` distributions comes from
``numpy.random.SeedSequence(seed, spawn_key=(i,))`` alone, so every strategy sees the
same simulated arms whatever the number of workers or the order of completion.
The unit of work, :func:`robust_task`, is a pure top-level function of (config,
overrides, draw, strategy, seed), run through :mod:`flexctl.experiments.executor`
(a local process pool or Dask). A run that
diverges is a result (status ``diverged``, its parameters recorded), not an error.

:func:`robustness_study` is the fixed set of cases of the report's "Robustness
beyond the paper" (stiffness 0.5x and 2x, link masses 1.2x, motor inertia 1.5x,
viscous friction 1 N m s/rad, a torque pulse, a true-state step, and a Monte-Carlo).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from scipy.stats import rankdata

from flexctl.config.plant import SCALE_PARAMETERS, Distribution, PlantConfig, RobustConfig
from flexctl.config.schema import FlexctlConfig, load_config
from flexctl.errors import SimulationError, SolverError
from flexctl.experiments.cases import case_setup, with_sensor
from flexctl.experiments.executor import ExecutorSpec, TaskLog, run_tasks
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import Scenario, scenario_from_config, simulated_plant
from flexctl.experiments.strategies import check_strategy_names
from flexctl.sim.disturbances import ExternalTorque

__all__ = ["draw_distribution", "draw_parameters", "robust_task", "robust_job", "RobustStudy", "robust_study", "parameter_columns",
           "RobustnessStudy", "robustness_study", "REPORT_CASES", "DEFAULT_MC", "PRIOR_CASES", "PRIORS"]

ConfigRef = str | FlexctlConfig


# -- draws -----------------------------------------------------------------------------------
def draw_distribution(d: Distribution, rng: np.random.Generator, size: int | None = None, *,
                      nonnegative: bool = False) -> float | list[float]:
    """One draw of ``d`` (``size`` values as a list, or a float): uniform, or normal truncated at
    mean -+ 5 std; ``nonnegative`` clips at 0 (frictions, damping, payload)."""
    if d.uniform is not None:
        v = rng.uniform(d.uniform[0], d.uniform[1], size=size)
    else:
        lo, hi = d.support()
        v = np.clip(rng.normal(d.normal.mean, d.normal.std, size=size), lo, hi)
    if nonnegative:
        v = np.maximum(v, 0.0)
    return v.tolist() if size else float(v)


def draw_parameters(robust: RobustConfig, draw: int, seed: int | None = None, n: int = 6) -> dict[str, Any]:
    """The ``plant:`` values of draw ``draw``: name -> float, or a list of ``n`` for per-joint draws."""
    rng = np.random.default_rng(np.random.SeedSequence(robust.seed if seed is None else seed, spawn_key=(draw,)))
    return {name: draw_distribution(d, rng, n if d.per_joint else None, nonnegative=name not in SCALE_PARAMETERS)
            for name, d in robust.parameters.items()}


def parameter_columns(robust: RobustConfig, n: int = 6) -> list[str]:
    """Column names of the drawn parameters (``name`` or ``name_j1`` .. ``name_jn``)."""
    cols = []
    for name, d in robust.parameters.items():
        cols += [f"{name}_j{i + 1}" for i in range(n)] if d.per_joint else [name]
    return cols


def _flatten(params: dict[str, Any]) -> list[float]:
    out: list[float] = []
    for v in params.values():
        out += list(v) if isinstance(v, list) else [v]
    return out


# -- one unit of work ------------------------------------------------------------------------
def _load(config: ConfigRef, overrides: Sequence[str]) -> FlexctlConfig:
    return config if isinstance(config, FlexctlConfig) else load_config(config, list(overrides))


def _run(sc: Scenario, plant_update: dict[str, Any], strategy: str, cases: Sequence[str]) -> dict:
    """One run of ``strategy`` on ``sc`` with the simulated arm's ``plant:`` values updated."""
    cfg = sc.cfg
    plant_cfg = PlantConfig.model_validate({**cfg.plant.model_dump(), **plant_update})
    true_plant = simulated_plant(plant_cfg, sc.model, sc.plant, file=cfg.source_file or "<config>")
    run_sc = dataclasses.replace(sc, cfg=cfg.model_copy(update={"plant": plant_cfg}), true_plant=true_plant)
    setup = case_setup(cfg, list(cases), sc.model.n)
    run_sc = with_sensor(run_sc, setup)
    row: dict[str, Any] = {"status": "ok", "reason": ""}
    try:
        res = run_strategy(run_sc, make_strategy(strategy, run_sc), setup.corruption(), None, setup.conditions)
    except SimulationError as exc:
        row.update(status="diverged", reason=str(exc))
    except SolverError as exc:
        row.update(status="solver_failed", reason=str(exc))
    else:
        m = res.metrics
        row.update(terminal_sse_mm2=float(m["terminal_sse_mm2"]), joint_sse_deg2=[float(x) for x in m["joint_sse_deg2"]],
                   terminal_max_mm=float(m["terminal_max_mm"]))
        pulse = next((e for e in setup.conditions.events if isinstance(e, ExternalTorque)), None)
        if pulse is not None:
            row.update(_pulse_recovery(res, pulse, true_plant.K))
        limit = cfg.robust.diverged_above_mm
        if row["terminal_max_mm"] > limit:
            row.update(status="diverged", reason=f"terminal error reached {row['terminal_max_mm']:.1f} mm "
                                                 f"(> robust.diverged_above_mm = {limit:g} mm)")
    return row


RECOVERY_WINDOW_S = 1.0
"""A pulse's recovery is judged from this long after its end (s)."""


def _pulse_recovery(res, pulse: ExternalTorque, stiffness: np.ndarray) -> dict:
    """Per joint: the largest link error from :data:`RECOVERY_WINDOW_S` after the pulse's end (deg).

    Also the most an undamped spring mode can keep ringing after the pulse, whatever the
    controller: a torque step ``tau`` on a link whose motor hardly moves leaves an
    oscillation of amplitude ``tau / K`` about the new deflection, and the pulse's two edges
    add up to at most ``2 tau / K`` (deg).
    """
    after = res.t >= pulse.start_s + pulse.duration_s + RECOVERY_WINDOW_S - 1e-9
    n = res.q.shape[1]
    err = np.degrees(np.max(np.abs(res.q - res.target)[after], axis=0)) if after.any() else np.full(n, np.nan)
    return {"after_pulse_max_deg": [float(x) for x in err],
            "pulse_ringing_bound_deg": [float(x) for x in np.degrees(2 * np.abs(pulse.torque_nm) / stiffness)]}


def robust_task(config: ConfigRef, overrides: Sequence[str], draw: int, strategy: str, seed: int) -> dict:
    """Draw ``draw`` of ``config``'s ``robust:`` distributions, run by ``strategy``.

    Parameters
    ----------
    config : str or FlexctlConfig
        Config file path (loaded with ``overrides``) or an already validated config.
    overrides : sequence of str
        ``KEY=VALUE`` overrides (ignored for a config object).
    draw : int
        Draw index (its own seed stream).
    strategy : str
        A name of :func:`flexctl.experiments.runs.make_strategy`.
    seed : int
        Root seed.

    Returns
    -------
    dict
        ``draw``, ``strategy``, ``params`` (name -> value), ``status`` (``ok``,
        ``diverged``, ``solver_failed``), ``reason`` and, when ok, ``terminal_sse_mm2``,
        ``joint_sse_deg2`` (list), ``terminal_max_mm``.
    """
    cfg = _load(config, overrides)
    sc = scenario_from_config(cfg)
    params = draw_parameters(cfg.robust, draw, seed, sc.model.n)
    return {"draw": draw, "strategy": strategy, "params": params,
            **_run(sc, params, strategy, cfg.robust.cases)}


def _case_task(config: ConfigRef, overrides: Sequence[str], plant_update: dict, cases: tuple[str, ...],
               strategy: str) -> dict:
    """A fixed (not drawn) case of :func:`robustness_study`."""
    cfg = _load(config, overrides)
    return _run(scenario_from_config(cfg), plant_update, strategy, cases)


def robust_job(task: tuple) -> dict:
    """:func:`robust_task` of one argument tuple (the executor's task form)."""
    return robust_task(*task)


def _case_job(task: tuple) -> dict:
    return _case_task(*task)


# -- the study -------------------------------------------------------------------------------
def _stats(x: np.ndarray) -> dict | None:
    if x.size == 0:
        return None
    return {"median": float(np.median(x, axis=0)) if x.ndim == 1 else np.median(x, axis=0).tolist(),
            "p90": float(np.percentile(x, 90, axis=0)) if x.ndim == 1 else np.percentile(x, 90, axis=0).tolist(),
            "max": float(np.max(x, axis=0)) if x.ndim == 1 else np.max(x, axis=0).tolist()}


@dataclass
class RobustStudy:
    """The Monte-Carlo result: one row per draw and strategy."""

    strategies: list[str]
    columns: list[str]
    rows: list[dict]
    seed: int
    samples: int
    distributions: dict
    cases: list[str] = field(default_factory=list)
    diverged_above_mm: float | None = None

    def _of(self, strategy: str) -> list[dict]:
        return [r for r in self.rows if r["strategy"] == strategy]

    def influence(self) -> dict[str, dict[str, float | None]]:
        """Spearman rank correlation of each drawn parameter with the terminal SSE, per strategy.

        Diverged or failed runs rank above every finished one (infinite SSE).
        """
        out: dict[str, dict[str, float | None]] = {}
        for s in self.strategies:
            rows = self._of(s)
            y = rankdata([r.get("terminal_sse_mm2", np.inf) for r in rows])
            P = np.array([_flatten(r["params"]) for r in rows]).reshape(len(rows), -1)
            out[s] = {}
            for c, col in enumerate(self.columns):
                x = rankdata(P[:, c])
                ok = len(rows) > 2 and np.ptp(x) > 0 and np.ptp(y) > 0
                out[s][col] = float(np.corrcoef(x, y)[0, 1]) if ok else None
        return out

    def most_influential(self) -> str | None:
        """The parameter column with the largest mean |rank correlation| over strategies."""
        inf = self.influence()
        best, score = None, -1.0
        for col in self.columns:
            vals = [abs(inf[s][col]) for s in self.strategies if inf[s][col] is not None]
            if vals and float(np.mean(vals)) > score:
                best, score = col, float(np.mean(vals))
        return best

    def summary(self) -> dict:
        """Per strategy: counts and the median / p90 / max of the SSE over finished runs."""
        out = {}
        for s in self.strategies:
            rows = self._of(s)
            ok = [r for r in rows if r["status"] == "ok"]
            out[s] = {"samples": len(rows), "finished": len(ok),
                      "diverged": sum(r["status"] == "diverged" for r in rows),
                      "solver_failed": sum(r["status"] == "solver_failed" for r in rows),
                      "terminal_sse_mm2": _stats(np.array([r["terminal_sse_mm2"] for r in ok])),
                      "joint_sse_deg2": _stats(np.array([r["joint_sse_deg2"] for r in ok])),
                      "diverged_draws": [{"draw": r["draw"], "params": r["params"], "reason": r["reason"]}
                                         for r in rows if r["status"] != "ok"]}
        return out

    def to_dict(self) -> dict:
        return {"samples": self.samples, "seed": self.seed, "seed_rule": "SeedSequence(seed, spawn_key=(draw,))",
                "distributions": self.distributions, "cases": self.cases,
                "diverged_above_mm": self.diverged_above_mm, "strategies": self.summary(),
                "influence_spearman": self.influence(), "most_influential": self.most_influential(),
                "units": {"terminal_sse_mm2": "mm^2 (terminal point, FK of link angles q)",
                          "joint_sse_deg2": "deg^2 (link angles q)"}}

    def table(self) -> tuple[list[str], list[list]]:
        """``samples.csv``: one row per draw and strategy."""
        n = max((len(r["joint_sse_deg2"]) for r in self.rows if "joint_sse_deg2" in r), default=6)
        header = ["draw", "strategy", "status", *self.columns, "terminal_sse_mm2",
                  *[f"joint{i + 1}_sse_deg2" for i in range(n)], "terminal_max_mm"]
        out = []
        for r in self.rows:
            js = r.get("joint_sse_deg2", [""] * n)
            out.append([r["draw"], r["strategy"], r["status"], *_flatten(r["params"]),
                        r.get("terminal_sse_mm2", ""), *js, r.get("terminal_max_mm", "")])
        return header, out


def robust_study(config: ConfigRef, overrides: Sequence[str] = (), *, samples: int | None = None,
                 seed: int | None = None, strategies: Sequence[str] | None = None,
                 executor: ExecutorSpec | str = "local", workers: int | None = None,
                 progress: Callable[[int, int], None] | None = None, log: TaskLog | None = None) -> RobustStudy:
    """The Monte-Carlo of ``config``'s ``robust:`` section (``samples``, ``seed`` default from it).

    Parameters
    ----------
    config : str or FlexctlConfig
        Path (tasks reload it with ``overrides`` in each worker) or a validated config.
    strategies : sequence of str, optional
        Default: the config's ``compare.strategies``.
    executor, workers : ExecutorSpec or str, int, optional
        Where the runs go (:mod:`flexctl.experiments.executor`; default a local pool
        of CPU-count processes); the result does not depend on it.
    log : TaskLog, optional
        Task log of an interruptible run (:func:`flexctl.experiments.executor.run_tasks`):
        the draws it holds are not run again, each finished one is logged.
    """
    cfg = _load(config, overrides)
    rob = cfg.robust
    samples = rob.samples if samples is None else samples
    seed = rob.seed if seed is None else seed
    names = check_strategy_names(list(strategies or cfg.compare.strategies), "strategies")
    sc = scenario_from_config(cfg)
    case_setup(cfg, list(rob.cases), sc.model.n)  # bad cases fail before any work
    tasks = [(config, tuple(overrides), i, s, seed) for i in range(samples) for s in names]
    rows = run_tasks(robust_job, tasks, executor=executor, workers=workers, progress=progress, log=log,
                     part="draws", keys=[f"draw={t[2]}/{t[3]}" for t in tasks])
    dists = {name: d.model_dump(exclude_none=True) for name, d in rob.parameters.items()}
    return RobustStudy(names, parameter_columns(rob, sc.model.n), rows, seed, samples, dists, list(rob.cases),
                       rob.diverged_above_mm)


# -- the report's robustness section ---------------------------------------------------------
REPORT_CASES: tuple[tuple[str, dict, tuple[str, ...]], ...] = (
    ("nominal", {}, ()),
    ("stiffness 0.5x", {"stiffness_scale": 0.5}, ()),
    ("stiffness 2x", {"stiffness_scale": 2.0}, ()),
    ("link masses 1.2x", {"link_mass_scale": 1.2}, ()),
    ("motor inertia 1.5x", {"motor_inertia_scale": 1.5}, ()),
    ("viscous friction 1 N m s/rad", {"viscous_friction_nm_s_rad": 1.0}, ()),
    ("external torque pulse (cases.external_torque)", {}, ("external_torque",)),
    ("true-state step (cases.state_step)", {}, ("state_step",)),
)
"""(label, ``plant:`` values, ``cases:`` names) of :func:`robustness_study`."""

DEFAULT_MC = {"stiffness_scale": {"uniform": [0.8, 1.25]}, "link_mass_scale": {"uniform": [0.9, 1.2]},
              "motor_inertia_scale": {"uniform": [0.8, 1.5]}, "viscous_friction_nm_s_rad": {"uniform": [0.0, 1.0]}}
"""Monte-Carlo of :func:`robustness_study` when the config's ``robust.parameters`` is empty."""

PRIORS: tuple[str, ...] = ("torque", "measurement_offset")
"""The two choices of ``control.mpc_ff.disturbance`` the study sets side by side."""

PRIOR_CASES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("measurement offset (paper Case 2, cases.disturbance)", ("disturbance",)),
    ("true-state step (cases.state_step)", ("state_step",)),
)
"""(label, ``cases:`` names) in which each of :data:`PRIORS` is run by ``hierarchical-ff``."""


@dataclass
class RobustnessStudy:
    """Fixed mismatch and disturbance cases, each strategy's terminal SSE, plus a Monte-Carlo."""

    strategies: list[str]
    cases: list[dict]
    monte_carlo: RobustStudy
    priors: dict = field(default_factory=dict)
    """``default`` (the config's ``control.mpc_ff.disturbance``) and ``cases``: per
    :data:`PRIOR_CASES` label, each prior's result row (empty without ``hierarchical-ff``)."""
    case_settings: dict = field(default_factory=dict)
    """The ``cases:`` entries the fixed cases and :data:`PRIOR_CASES` use (name -> settings)."""

    def to_dict(self) -> dict:
        return {"strategies": self.strategies, "cases": self.cases, "monte_carlo": self.monte_carlo.to_dict(),
                "priors": self.priors, "case_settings": self.case_settings}

    def prior_rows(self) -> tuple[list[str], list[list]]:
        """One row per case of :data:`PRIOR_CASES`: each prior's terminal SSE (mm^2) or status."""
        header = ["case", *[f"{p}_terminal_sse_mm2" for p in PRIORS]]
        rows = [[label, *[_cell(res[p]) for p in PRIORS]] for label, res in self.priors.get("cases", {}).items()]
        return header, rows

    def rows(self) -> tuple[list[str], list[list]]:
        """One row per case: label, then each strategy's terminal SSE (mm^2) or ``diverged``."""
        header = ["case", *[f"{s}_terminal_sse_mm2" for s in self.strategies]]
        out = [[c["case"], *[_cell(c["results"][s]) for s in self.strategies]] for c in self.cases]
        mc = self.monte_carlo.summary()
        for stat in ("median", "p90", "max"):
            out.append([f"Monte-Carlo {self.monte_carlo.samples} draws: {stat}",
                        *[(mc[s]["terminal_sse_mm2"] or {}).get(stat, "-") for s in self.strategies]])
        out.append([f"Monte-Carlo {self.monte_carlo.samples} draws: diverged",
                    *[mc[s]["diverged"] + mc[s]["solver_failed"] for s in self.strategies]])
        return header, out


def _cell(r: dict) -> float | str:
    """A result row as a table cell: the terminal SSE, or the status (with the SSE reached when there is one)."""
    if r["status"] == "ok":
        return r["terminal_sse_mm2"]
    return r["status"] + (f" (SSE {r['terminal_sse_mm2']:.3g})" if "terminal_sse_mm2" in r else "")


def _with_prior(cfg: FlexctlConfig, prior: str) -> FlexctlConfig:
    mpc_ff = cfg.control.mpc_ff.model_copy(update={"disturbance": prior})
    return cfg.model_copy(update={"control": cfg.control.model_copy(update={"mpc_ff": mpc_ff})})


def robustness_study(cfg: FlexctlConfig, *, strategies: Sequence[str] | None = None, samples: int = 50,
                     seed: int | None = None, executor: ExecutorSpec | str = "local", workers: int | None = None,
                     progress: Callable[[int, int], None] | None = None) -> RobustnessStudy:
    """The report's "Robustness beyond the paper": :data:`REPORT_CASES` and a Monte-Carlo of ``samples`` draws.

    With ``hierarchical-ff`` among the strategies it also runs both choices of the
    filter's prior (:data:`PRIORS`) in :data:`PRIOR_CASES`, a sensor offset and a real
    displacement of the same size. The Monte-Carlo uses ``cfg.robust.parameters`` or, when none is given,
    :data:`DEFAULT_MC`. The fixed cases keep the rest of ``cfg.plant``. Strategies
    default to ``cfg.compare.strategies``. (The local pool starts fresh interpreters:
    a script calling this with more than one worker needs ``if __name__ == "__main__":``.)
    """
    names = check_strategy_names(list(strategies or cfg.compare.strategies), "strategies")
    if not cfg.robust.parameters.items():
        cfg = cfg.model_copy(update={"robust": RobustConfig.model_validate(
            {**cfg.robust.model_dump(), "parameters": DEFAULT_MC})})
    jobs = [(cfg, (), upd, cases, s) for _, upd, cases in REPORT_CASES for s in names]
    prior_jobs = [(_with_prior(cfg, p), (), {}, cases, "hierarchical-ff") for _, cases in PRIOR_CASES
                  for p in PRIORS] if "hierarchical-ff" in names else []
    jobs += prior_jobs
    mc_total = samples * len(names)
    total = len(jobs) + mc_total
    fixed = run_tasks(_case_job, jobs, executor=executor, workers=workers,
                      progress=None if progress is None else (lambda i, _: progress(i, total)))
    mc = robust_study(cfg, samples=samples, seed=seed, strategies=names, executor=executor, workers=workers,
                      progress=None if progress is None else (lambda i, _: progress(len(jobs) + i, total)))
    cases = []
    for c, (label, upd, case_names) in enumerate(REPORT_CASES):
        cases.append({"case": label, "plant": upd, "cases": list(case_names),
                      "results": {s: fixed[c * len(names) + k] for k, s in enumerate(names)}})
    priors = {}
    if prior_jobs:
        first = len(REPORT_CASES) * len(names)
        priors = {"default": cfg.control.mpc_ff.disturbance,
                  "cases": {label: {p: fixed[first + c * len(PRIORS) + k] for k, p in enumerate(PRIORS)}
                            for c, (label, _) in enumerate(PRIOR_CASES)}}
    used = sorted({n for _, _, c in REPORT_CASES for n in c} | {n for _, c in PRIOR_CASES for n in c})
    settings = {n: getattr(cfg.cases, n).model_dump() for n in used}
    return RobustnessStudy(names, cases, mc, priors, settings)
