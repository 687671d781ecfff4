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
    inverse dynamics (:mod:`flexctl.sim.strategies.inverse_dynamics`), so the PD term
    vanishes on the trajectory and only corrects deviations from it.

``feedforward-i``
    ``feedforward`` plus integral action on the measured link error:
    ``theta_set = theta_d + x_I``, ``x_I(k+1) = clip(x_I(k) + k_I T (q_d(k) - q_meas(k)), -b, b)``
    (clamping anti-windup at ``b`` rad). A constant link torque ``tau_e`` is then
    rejected exactly: at rest ``q = q_d`` needs ``x_I = tau_e (1/K + 1/Kp)``.
``torque-feedback``
    ``feedforward`` plus joint-torque feedback on the measured spring torque
    ``tau_J = K (theta - q)`` (Albu-Schaeffer, Ott and Hirzinger, "A unified
    passivity-based control framework for position, torque and impedance control of
    flexible joint robots", 2007): ``u = J B^-1 u_n + (I - J B^-1) tau_J`` with the
    feed-forward PD as ``u_n`` and the rotor inertia shaped to ``B = J / (1 + K_T)``,
    i.e. ``u = u_n + K_T (u_n - tau_J)``. The bottom-layer PD supplies ``u_n``; the
    torque loop ``K_T (u_n - tau_J)`` is added to ``tau_ff`` from the measurements at the
    sample instant (the bottom layer is the fixed joint PD, so it acts once per sample,
    not in a fast torque loop). At rest ``tau_J = u_n``: the static stiffness is the
    feed-forward PD's whatever ``K_T``.

All use the controller's model (``StrategyContext.model``), never the simulated
plant, and evaluate the reference where the zero-order hold makes it count
(:func:`~flexctl.sim.strategies.inverse_dynamics.hold_times`, default ``mid_sample``).
"""

from __future__ import annotations

import numpy as np

from flexctl.control.strategy import StrategyBase
from flexctl.sim.runner import Command, Observation, StrategyContext
from flexctl.sim.strategies.inverse_dynamics import ReferenceFn, flat_reference, gravity_reference, hold_times

__all__ = ["GravityPDStrategy", "FeedforwardStrategy", "FeedforwardIntegralStrategy", "TorqueFeedbackStrategy"]


class _Precomputed(StrategyBase):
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


class FeedforwardIntegralStrategy(FeedforwardStrategy):
    """``feedforward`` plus a clamped integrator of the measured link error on the set point.

    Parameters
    ----------
    reference, timing : as :class:`FeedforwardStrategy`
    ki_per_s : float
        Integral gain ``k_I`` (1/s): the set point moves by ``k_I T e`` per sample for a
        link error ``e`` (rad).
    bound_rad : float
        Anti-windup clamp of every joint's integral state (rad).
    """

    name = "feedforward-i"

    def __init__(self, reference: ReferenceFn, timing: str = "mid_sample", ki_per_s: float = 5.0,
                 bound_rad: float = 0.05) -> None:
        super().__init__(reference, timing)
        self.ki = float(ki_per_s)
        self.bound = float(bound_rad)

    def reset(self, ctx: StrategyContext) -> None:
        super().reset(ctx)
        self._qd = ctx.target_q
        self._gain = self.ki * ctx.dt_s
        self.x = np.zeros(ctx.target_q.shape[1])
        self._peak = 0.0

    def command(self, obs: Observation) -> Command:
        cmd = Command(self._theta[obs.k] + self.x, self._tau[obs.k])
        self.x = np.clip(self.x + self._gain * (self._qd[obs.k] - obs.q), -self.bound, self.bound)
        self._peak = max(self._peak, float(np.max(np.abs(self.x))))
        return cmd

    def stats(self) -> dict:
        return {**super().stats(), "ki_per_s": self.ki, "bound_rad": self.bound,
                "integral_peak_rad": self._peak, "integral_final_rad": self.x.tolist()}


class TorqueFeedbackStrategy(FeedforwardStrategy):
    """``feedforward`` plus sample-rate joint-torque feedback ``K_T (u_n - K (theta - q))``.

    Parameters
    ----------
    reference, timing : as :class:`FeedforwardStrategy`
    gain : float
        ``K_T = J / B - 1`` (dimensionless, >= 0): how much the rotor inertia is shaped down.
    """

    name = "torque-feedback"

    def __init__(self, reference: ReferenceFn, timing: str = "mid_sample", gain: float = 0.5) -> None:
        super().__init__(reference, timing)
        self.gain = float(gain)

    def reset(self, ctx: StrategyContext) -> None:
        super().reset(ctx)
        self._K = ctx.model.K
        self._kp, self._kd = ctx.gains.kp, ctx.gains.kd

    def command(self, obs: Observation) -> Command:
        k = obs.k
        u_n = self._kp * (self._theta[k] - obs.theta) - self._kd * obs.thetad + self._tau[k]
        tau_j = self._K * (obs.theta - obs.q)
        return Command(self._theta[k], self._tau[k] + self.gain * (u_n - tau_j))

    def stats(self) -> dict:
        return {**super().stats(), "torque_gain": self.gain}
