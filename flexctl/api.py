"""The public Python API of flexctl: load a config, plan, simulate, compare.

Everything a script needs is available from the package top level
(``import flexctl``; heavy modules load on first use)::

    import flexctl

    cfg = flexctl.load_config("paper.yaml", overrides=["sim.k_max=100"])
    plan = flexctl.plan(cfg, method="exact")        # PlanResult: plan.times_s (3,) in s
    run = flexctl.simulate(cfg, strategy="pd")       # SimResult: run.t (K,), run.q (K, 6) in rad
    cmp = flexctl.compare(cfg, strategies=["pd", "hierarchical"])
    cmp.to_dict()["improvement_pct"]                 # per strategy vs the first one

Results are dataclasses whose array fields are numpy arrays (SI units, time-major
``(n_samples, n_joints)``) and whose ``to_dict()`` gives JSON-ready summaries. Errors
are :class:`flexctl.errors.FlexctlError` subclasses (``ConfigError`` for bad input).
The command line (``flexctl simulate`` ...) runs the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

if TYPE_CHECKING:  # pragma: no cover - typing only
    from flexctl.config.schema import FlexctlConfig
    from flexctl.planning.planner import PlanResult
    from flexctl.sim.runner import SimResult

__all__ = ["load_config", "plan", "simulate", "compare", "strategy_names", "Comparison"]


def load_config(path: str | Path, overrides: Sequence[str] = ()) -> "FlexctlConfig":
    """Read and validate a YAML config, with ``KEY=VALUE`` overrides (as ``--set``).

    Parameters
    ----------
    path : str or Path
        The config file (``flexctl init`` writes ``paper.yaml`` and ``learm.yaml``).
    overrides : sequence of str
        ``"sim.k_max=100"``, ``"control.mpc.np=20"``...: dotted keys, YAML values,
        validated exactly like the file.

    Returns
    -------
    FlexctlConfig
        Frozen; ``cfg.to_dict()`` is the resolved config (robot inline, defaults filled).

    Raises
    ------
    flexctl.errors.ConfigError
        Naming the file, the field, the value and what was expected.
    """
    from flexctl.config.schema import load_config as _load

    return _load(path, list(overrides))


def strategy_names() -> tuple[str, ...]:
    """The strategy names :func:`simulate` and :func:`compare` accept."""
    from flexctl.experiments.strategies import strategy_names as names

    return names("sim")


def plan(cfg: "FlexctlConfig", method: str | None = None, mode: str | None = None,
         seed: int | None = None) -> "PlanResult":
    """Plan the time-optimal 3-5-3 of ``cfg.plan`` (``method`` ga, pso or exact; ``mode`` paper or sync).

    Returns
    -------
    PlanResult
        ``times_s`` (3,) segment times in s, ``total_time_s``, ``feasible``, the exact
        ``optimum`` and ``gap_to_optimum_pct``; ``to_dict()`` for JSON.
    """
    from flexctl.errors import InputError
    from flexctl.experiments.planning import plan_settings, problem_from_config
    from flexctl.planning.planner import METHODS, MODES
    from flexctl.planning.planner import plan as _plan

    for name, value, allowed in (("method", method, METHODS), ("mode", mode, MODES)):
        if value is not None and value not in allowed:
            raise InputError(f"flexctl.plan: {name}={value!r}; expected one of {', '.join(allowed)}")
    return _plan(problem_from_config(cfg), plan_settings(cfg, method, mode, seed))


def _run(sc, name: str, progress: Callable[[int, int], None] | None):
    from flexctl.errors import InputError
    from flexctl.experiments.runs import make_strategy, run_strategy

    if name not in strategy_names():
        raise InputError(f"strategy: got {name!r}; expected one of {list(strategy_names())}")
    return run_strategy(sc, make_strategy(name, sc), progress=progress)


def simulate(cfg: "FlexctlConfig", strategy: str = "pd",
             progress: Callable[[int, int], None] | None = None) -> "SimResult":
    """One closed-loop run of ``strategy`` on the scenario of ``cfg`` (its ``sim`` section).

    Returns
    -------
    SimResult
        ``t`` (K,) in s; ``q``, ``theta``, ``qd``, ``thetad``, ``target``, ``set_points``,
        ``tau`` (K, n) in rad, rad/s and N m; ``terminal_mm`` (K, 3); ``metrics`` (SSE);
        ``to_dict()`` is the run's ``summary.json``.
    """
    from flexctl.experiments.scenario import scenario_from_config

    return _run(scenario_from_config(cfg), strategy, progress)


@dataclass(frozen=True)
class Comparison:
    """Several strategies on one scenario; the first is the baseline.

    Attributes
    ----------
    runs : dict of str to SimResult
        One run per strategy, in the order asked for.
    """

    runs: dict = field(default_factory=dict)

    @property
    def baseline(self) -> str:
        return next(iter(self.runs))

    def improvement_pct(self, name: str) -> dict:
        """SSE reduction of ``name`` against the baseline in % (``terminal`` and per joint)."""
        base, other = self.runs[self.baseline].metrics, self.runs[name].metrics

        def pct(b: float, o: float) -> float:
            return 100.0 * (b - o) / b if b else float("nan")

        return {"terminal": pct(base["terminal_sse_mm2"], other["terminal_sse_mm2"]),
                "joints": [pct(b, o) for b, o in zip(base["joint_sse_deg2"], other["joint_sse_deg2"])]}

    def to_dict(self) -> dict:
        """Summaries per strategy and the improvement of each over the baseline."""
        return {"baseline": self.baseline,
                "runs": {k: r.to_dict() for k, r in self.runs.items()},
                "improvement_pct": {k: self.improvement_pct(k) for k in self.runs if k != self.baseline}}


def compare(cfg: "FlexctlConfig", strategies: Sequence[str] = ("pd", "hierarchical"),
            progress: Callable[[str, int, int], None] | None = None) -> Comparison:
    """Run each of ``strategies`` on the same scenario of ``cfg`` (the first is the baseline).

    ``progress(name, done, total)`` is called as each run advances.
    """
    from flexctl.errors import InputError
    from flexctl.experiments.scenario import scenario_from_config

    names = list(strategies)
    if not names or len(set(names)) != len(names):
        raise InputError(f"strategies: got {names}; expected one or more distinct names of {list(strategy_names())}")
    sc = scenario_from_config(cfg)
    runs = {}
    for name in names:
        upd = None if progress is None else (lambda k, K, _n=name: progress(_n, k, K))
        runs[name] = _run(sc, name, upd)
    return Comparison(runs)
