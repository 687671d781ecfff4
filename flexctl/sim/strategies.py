"""The hierarchical strategy: MPC set points (paper eq. 13) over the PD bottom layer."""

from __future__ import annotations

import numpy as np

from flexctl.config.control import MPCConfig
from flexctl.control.estimator import make_estimator
from flexctl.control.mpc import ClosedLoopModel, MPCSettings, SetpointMPC
from flexctl.sim.runner import Observation, StrategyContext

__all__ = ["HierarchicalStrategy", "mpc_settings"]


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


class HierarchicalStrategy:
    """Trajectory planning layer -> MPC layer -> PD bottom layer (paper section 4).

    Every sample: estimate the state from the (possibly corrupted) measurement,
    linearise the plant + PD closed loop there, solve the condensed QP over ``Np``
    samples of target preview, apply the first set point.
    """

    name = "hierarchical"

    def __init__(self, cfg: MPCConfig) -> None:
        self.cfg = cfg

    def reset(self, ctx: StrategyContext) -> None:
        n = ctx.plant.n
        self.ctx = ctx
        self.model = ClosedLoopModel(ctx.plant, ctx.gains, ctx.dt_s, ctx.pd_substeps)
        self.mpc = SetpointMPC(self.model, mpc_settings(self.cfg, n, ctx.dt_s))
        self.estimator = make_estimator(self.cfg.estimator, ctx.plant, ctx.gains, ctx.dt_s, ctx.pd_substeps)
        self.u_prev = ctx.target_q[0].copy()
        self.np_ = self.cfg.np_

    def set_points(self, obs: Observation) -> np.ndarray:
        k = obs.k
        x_hat, affine = self.estimator.update(obs, self.u_prev, self.model)
        ref = self.ctx.target_q[k + 1:k + 1 + self.np_]
        u_ff = self.ctx.target_q[k:k + self.np_]
        step = self.mpc.step(x_hat, ref, self.u_prev, affine, u_ff)
        self.u_prev = step.u0
        self.estimator.applied(step.u0)
        return step.u0

    def stats(self) -> dict:
        return {"mpc": self.mpc.stats(), "estimator": self.estimator.describe()}
