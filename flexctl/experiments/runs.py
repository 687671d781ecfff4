"""Run strategies on a scenario: the building block of simulate, compare, noise and disturb."""

from __future__ import annotations

from typing import Callable

import numpy as np

from flexctl.config.control import MPCConfig
from flexctl.control.estimator import EstimatorSettings
from flexctl.control.mpc import MPCSettings
from flexctl.experiments.scenario import Scenario
from flexctl.sim.disturbances import RunConditions
from flexctl.sim.feedback import FeedbackCorruption
from flexctl.sim.runner import PDStrategy, SimResult, Strategy, simulate
from flexctl.sim.strategies import HierarchicalStrategy

__all__ = ["make_strategy", "run_strategy", "mpc_settings", "estimator_settings", "STRATEGIES"]

STRATEGIES = ("pd", "hierarchical")


def _vec(x: float | list[float] | None, n: int) -> np.ndarray | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=float)
    return np.full(n, float(a)) if a.ndim == 0 else a.reshape(n)


def mpc_settings(cfg: MPCConfig, n: int, dt_s: float) -> MPCSettings:
    """:class:`MPCSettings` from the config section (degrees and rates converted to SI per sample)."""
    rate = _vec(cfg.rate_limit_rad_s, n)
    lo, hi = np.radians(cfg.setpoint_bounds_deg)
    return MPCSettings(np_=cfg.np_, nc=cfg.nc, q_weight=_vec(cfg.q_weight, n), r_weight=_vec(cfg.r_weight, n),
                       u_lo=np.full(n, lo), u_hi=np.full(n, hi),
                       du_max=None if rate is None else rate * dt_s, on_failure=cfg.on_failure,
                       blocking=cfg.move_blocking)


def estimator_settings(cfg: MPCConfig) -> EstimatorSettings:
    e = cfg.estimator
    return EstimatorSettings(e.kind, e.angle_noise_std_rad, e.velocity_noise_std_rad_s,
                             e.process_accel_std_rad_s2, e.bias_walk_std_rad)


def make_strategy(name: str, sc: Scenario) -> Strategy:
    """``pd`` (set point = target) or ``hierarchical`` (MPC set points, config ``control.mpc``)."""
    if name == "pd":
        return PDStrategy()
    if name == "hierarchical":
        mpc = sc.cfg.control.mpc
        return HierarchicalStrategy(mpc_settings(mpc, sc.model.n, sc.settings.dt_s), estimator_settings(mpc))
    raise ValueError(f"unknown strategy {name!r}; expected one of {STRATEGIES}")


def run_strategy(sc: Scenario, strategy: Strategy, corruption: FeedbackCorruption | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 conditions: RunConditions | None = None) -> SimResult:
    """One closed-loop run of ``strategy`` on ``sc``.

    The simulated arm is ``sc.true_plant`` (the ``plant:`` section); the strategy
    sees the nominal ``sc.plant``. ``conditions`` adds physical disturbances,
    encoder sensing or a compute delay (see :func:`flexctl.experiments.cases.run_case`).
    """
    return simulate(sc.true_plant, sc.gains, sc.target.evaluate, strategy, sc.settings, corruption,
                    progress=progress, model=sc.plant, conditions=conditions)
