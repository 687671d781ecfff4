"""Model-based PD baselines: gravity compensation and flatness feed-forward.

Both drive the same PD bottom layer as every strategy,
``tau = Kp (theta_set - theta) - Kd theta' + tau_ff`` (paper eq. 14 plus a
feed-forward torque), with ``theta_set`` and ``tau_ff`` held over the sample
(docs/control.md, "Baselines"):

``pd-gravity``
    ``theta_set = q_d + K^-1 G(q_d)``, ``tau_ff = G(q_d)``: at rest at ``q_d`` the
    spring carries gravity with the motor exactly at its set point, so a static pose
    is held with zero link error (no integral action needed).
``feedforward``
    ``theta_set = theta_d``, ``tau_ff = tau_d + Kd theta_d'`` from the flatness-based
    inverse dynamics (:mod:`flexctl.sim.strategies.reference`), so the PD term
    vanishes on the trajectory and only corrects deviations from it.

Both use the controller's model (``StrategyContext.model``), never the simulated
plant, and evaluate the reference where the zero-order hold makes it count
(:func:`~flexctl.sim.strategies.reference.hold_times`, default ``mid_sample``).
"""

from __future__ import annotations

import numpy as np

from flexctl.sim.runner import Command, Observation, StrategyContext
from flexctl.sim.strategies.reference import ReferenceFn, flat_reference, gravity_reference, hold_times

__all__ = ["GravityPDStrategy", "FeedforwardStrategy"]


class _Precomputed:
    """A strategy whose commands depend only on the sample index: computed once at reset."""

    name = "?"

    def __init__(self, reference: ReferenceFn, timing: str = "mid_sample") -> None:
        self.reference = reference
        self.timing = timing
        hold_times(np.zeros(1), 1.0, 1, timing)  # validates ``timing``

    def reset(self, ctx: StrategyContext) -> None:
        k = np.arange(ctx.target_q.shape[0])
        t_set, t_tau = hold_times(k, ctx.dt_s, ctx.pd_substeps, self.timing)
        self._theta, self._tau = self._table(ctx, t_set, t_tau)

    def _table(self, ctx: StrategyContext, t_set: np.ndarray, t_tau: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def command(self, obs: Observation) -> Command:
        return Command(self._theta[obs.k], self._tau[obs.k])

    def stats(self) -> dict:
        return {"reference_timing": self.timing}


class GravityPDStrategy(_Precomputed):
    """PD with gravity compensation and a spring-deflection-corrected motor set point."""

    name = "pd-gravity"

    def _table(self, ctx, t_set, t_tau):
        theta, g = gravity_reference(ctx.model, self.reference, t_set)
        return theta, g


class FeedforwardStrategy(_Precomputed):
    """PD around the flatness-based inverse dynamics of the flexible-joint model."""

    name = "feedforward"

    def _table(self, ctx, t_set, t_tau):
        at_set = flat_reference(ctx.model, self.reference, t_set)
        at_tau = flat_reference(ctx.model, self.reference, t_tau)
        return at_set.theta, at_tau.tau + ctx.gains.kd * at_set.thetad
