"""The hierarchical strategy: MPC set points (paper eq. 13) over the PD bottom layer."""

from __future__ import annotations

import time

import numpy as np

from flexctl.control.estimator import EstimatorSettings, make_estimator
from flexctl.control.mpc import ClosedLoopModel, MPCSettings, SetpointMPC
from flexctl.control.strategy import StrategyBase
from flexctl.sim.runner import Command, Observation, StrategyContext

__all__ = ["HierarchicalStrategy"]


class HierarchicalStrategy(StrategyBase):
    """Trajectory planning layer -> MPC layer -> PD bottom layer (paper section 4).

    Every sample: estimate the state from the (possibly corrupted) measurement,
    linearise the plant + PD closed loop there, solve the condensed QP over ``Np``
    samples of target preview, apply the first set point.
    """

    name = "hierarchical"

    def __init__(self, mpc: MPCSettings, estimator: EstimatorSettings | None = None) -> None:
        self.settings = mpc
        self.est_settings = estimator or EstimatorSettings()

    def reset(self, ctx: StrategyContext) -> None:
        self.ctx = ctx
        self.model = ClosedLoopModel(ctx.model, ctx.gains, ctx.dt_s, ctx.pd_substeps)
        self.mpc = SetpointMPC(self.model, self.settings)
        self.estimator = make_estimator(self.est_settings, self.model)
        self.u_prev = ctx.target_q[0].copy()
        self.np_ = self.settings.np_
        self._times: list[tuple[float, float]] = []

    def command(self, obs: Observation) -> Command:
        k = obs.k
        t0 = time.perf_counter()
        x_hat = self.estimator.correct(obs.state)  # estimate + linearise
        affine = self.estimator.mpc_model
        t1 = time.perf_counter()
        ref = self.ctx.target_q[k + 1:k + 1 + self.np_]
        u_ff = self.ctx.target_q[k:k + self.np_]
        step = self.mpc.step(x_hat, ref, self.u_prev, affine, u_ff)
        self.u_prev = step.u0
        self.estimator.predict(step.u0)
        self._times.append((t1 - t0, time.perf_counter() - t0))
        return Command(step.u0)

    def stats(self) -> dict:
        """MPC timing per sample: the whole step (estimate, model, condense, QP) and its parts."""
        mpc = self.mpc.stats()
        if self._times:
            est, total = (np.asarray(x) * 1e3 for x in zip(*self._times))
            mpc = {**mpc,
                   "step_time_median_ms": float(np.median(total)),
                   "step_time_p99_ms": float(np.percentile(total, 99)),
                   "step_time_max_ms": float(total.max()),
                   "estimate_and_model_time_median_ms": float(np.median(est)),
                   "clarabel_share_of_step": float(np.sum(self.mpc.solver_times) * 1e3 / total.sum()),
                   "step_time_includes": "state estimate, linearisation + exact discretisation, condensing, QP"}
        return {"mpc": mpc, "estimator": self.estimator.describe()}
