"""The hierarchy around the feed-forward (strategy ``hierarchical-ff``): MPC corrections of the flat command.

See :mod:`flexctl.control.tracking` for the design and why. Per sample k:

1. measured deviation ``e = s_meas - x_ref(k)`` from the reference state: the nominal model's own
   sampled response to the feed-forward commands, simulated once at reset (the flat state
   ``x_d(kT)`` itself is not what a sampled loop passes through: the held PD torque differs from
   the continuous ``tau_d`` by a zero-mean sawtooth, which leaves the motor speed at the sample
   instants about ``(Kp theta_d' + tau_d') T^2 / (12 J)`` off ``theta_d'``, 0.03 rad/s on the
   paper arm's wrist);
2. the disturbance-augmented Kalman filter fuses it (prediction with last sample's model and the
   corrections that acted over it; measurement noise from the declared sensor, ``Scenario.sensor``);
3. the PD closed loop linearised on the reference state ``x_ref(k)`` (known before the run, so
   tabulated at reset for every sample, up to :data:`MODEL_TABLE_BYTES`);
4. the MPC picks the set-point correction ``delta`` (with a declared compute delay, the corrections
   in flight are states of its model and the feed-forward is evaluated a delay later);
5. the correction is scaled by the trust (do no harm) and, over the first ``startup_ramp_s``,
   phased in; the command is the feed-forward's ``(theta_d + delta, tau_ff)``, held over the sample.
"""

from __future__ import annotations

import time

import numpy as np

from flexctl.control.mpc import ClosedLoopModel, MPCSettings
from flexctl.control.tracking import (DeviationKalman, DeviationMPC, SensorModel, TrackingSettings, TrustMonitor,
                                     delay_model, link_modes, torque_map)
from flexctl.core.kinematics import jacobian
from flexctl.sim.disturbances import RunConditions, update_index
from flexctl.control.strategy import StrategyBase
from flexctl.sim.runner import Command, Observation, SimSettings, StrategyContext, simulate
from flexctl.sim.strategies.baselines import FeedforwardStrategy
from flexctl.sim.strategies.inverse_dynamics import ReferenceFn

__all__ = ["FeedforwardMPCStrategy", "MODEL_TABLE_BYTES"]

MODEL_TABLE_BYTES = 256_000_000
"""Memory for the sample models tabulated at reset (a 14 s paper run takes 4 MB)."""


class FeedforwardMPCStrategy(StrategyBase):
    """MPC + PD where the MPC corrects the flatness feed-forward instead of replacing it."""

    name = "hierarchical-ff"

    def __init__(self, reference: ReferenceFn, mpc: MPCSettings, tracking: TrackingSettings,
                 timing: str = "mid_sample", sensor: SensorModel | None = None, name: str = "hierarchical-ff") -> None:
        self.reference = reference
        self.mpc_settings = mpc
        self.tracking = tracking
        self.sensor = sensor
        self.name = name
        self.delay_s = sensor.compute_delay_s if sensor is not None and tracking.delay_model else 0.0
        d = self.delay_s  # a command acts d after its sample instant: evaluate the plan d later
        self.ff = FeedforwardStrategy(reference if not d else (lambda t, order: reference(t + d, order)), timing)

    def reset(self, ctx: StrategyContext) -> None:
        n = ctx.model.n
        nominal = simulate(ctx.model, ctx.gains, lambda t: tuple(self.reference(t, 2)), self.ff,
                           SimSettings(ctx.dt_s, ctx.pd_substeps, ctx.k_max, angle_bound_rad=np.inf,
                                       horizon_pad=ctx.target_q.shape[0] - ctx.k_max - 1),
                           conditions=RunConditions(compute_delay_s=self.delay_s) if self.delay_s else None)
        self.x_d = np.hstack([nominal.q, nominal.theta, nominal.qd, nominal.thetad])
        self.ff.reset(ctx)
        self.model = ClosedLoopModel(ctx.model, ctx.gains, ctx.dt_s, ctx.pd_substeps)
        m = ctx.pd_substeps  # the delay in samples i and PD updates r, as the runner's hold rounds it
        self.lag_i, r = divmod(update_index(self.delay_s, ctx.dt_s / m), m)
        self.lags = self.lag_i + (r > 0)
        self.late = ClosedLoopModel(ctx.model, ctx.gains, (m - r) * ctx.dt_s / m, m - r) if r else None
        # the sample models depend on the plan only: linearised once per sample here, not in the loop
        # (as many samples as MODEL_TABLE_BYTES hold; any later ones are linearised when reached)
        t0 = time.perf_counter()
        N = 4 * n
        per_sample = 8 * N * (N + (2 if r else 1) * n)
        rows = min(ctx.k_max + 1, max(1, MODEL_TABLE_BYTES // per_sample))
        self._A = np.empty((rows, N, N))
        self._B_late = np.empty((rows, N, n))
        self._B_early = np.empty((rows, N, n)) if r else None
        for k in range(rows):
            A, B_early, B_late = self._linearise(k)
            self._A[k], self._B_late[k] = A, B_late
            if r:
                self._B_early[k] = B_early
        self._table_s = time.perf_counter() - t0
        q0 = nominal.q[0]
        H0, b0 = ctx.model.dyn.mass_and_bias(q0, np.zeros(n))
        self.kf = DeviationKalman(self.tracking, n, ctx.dt_s, torque_map(self.model, H0, b0), ctx.gains.kp,
                                  link_modes(ctx.model, H0), ctx.model.J, self.sensor, ctx.model.K)
        self.ramp = max(1, round(self.tracking.startup_ramp_s / ctx.dt_s))
        t = self.tracking
        self.trust = TrustMonitor(n, ctx.dt_s, t.trust_time_s, t.trust_floor) if t.trust else None
        self.W = jacobian(ctx.model.model, nominal.q)[:, :3] if t.trust else None  # (K, 3, n)
        # planned motor acceleration over each sample (the rotor states' regressor), zero past the end
        self.accel = np.zeros((self.x_d.shape[0] + self.mpc_settings.np_, n))
        self.accel[:self.x_d.shape[0] - 1] = np.diff(nominal.thetad, axis=0) / ctx.dt_s
        s = self.mpc_settings
        self.mpc = DeviationMPC(s.np_, s.nc, np.asarray(s.q_weight, float), np.asarray(s.r_weight, float),
                                np.asarray(s.u_lo, float), np.asarray(s.u_hi, float))
        self.delta = np.zeros(n)
        self._sent: list[np.ndarray] = []  # the corrections sent, sample by sample
        self._effect = np.zeros(4 * n)
        self._times: list[float] = []

    def _sent_at(self, k: int) -> np.ndarray:
        """The correction of sample ``k`` (the first one holds before it: the runner's hold)."""
        return self._sent[min(max(k, 0), len(self._sent) - 1)] if self._sent else np.zeros_like(self.delta)

    def _linearise(self, k: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """``(A, B_early, B_late)`` of sample k on the reference state (module doc of the delay;
        ``B_early`` None without a part-sample delay)."""
        q, _, qd, _ = np.split(self.x_d[k], 4)
        H0, b0 = self.model.plant.dyn.mass_and_bias(q, qd)
        aff = self.model.from_terms(H0, b0)
        if self.late is None:
            return aff.A, None, aff.B
        B_late = self.late.from_terms(H0, b0).B
        return aff.A, aff.B - B_late, B_late

    def _models(self, k: int) -> tuple[np.ndarray, ...]:
        """``(A, B, B_early, B_late, A_m, B_m)`` of sample k: the sample model, its input matrix split
        by the delay, and the model the MPC predicts with (with a compute delay, the corrections in
        flight as states, :func:`delay_model`)."""
        if k < self._A.shape[0]:
            A, B_late = self._A[k], self._B_late[k]
            B_early = None if self._B_early is None else self._B_early[k]
        else:
            A, B_early, B_late = self._linearise(k)
        if B_early is None:
            B_early, B = np.zeros_like(B_late), B_late
        else:
            B = B_early + B_late
        if not self.lags:
            return A, B, B_early, B_late, A, B
        return A, B, B_early, B_late, *delay_model(A, B_early, B_late, self.lag_i, self.lags)

    def command(self, obs: Observation) -> Command:
        t0 = time.perf_counter()
        k, n = obs.k, self.x_d.shape[1] // 4
        e_meas = obs.state - self.x_d[k]
        z = self.kf.correct(e_meas)
        beta = 1.0 if self.trust is None else self.trust.update(self.kf.true_deviation(e_meas, z), self.W[k])
        A, B, B_early, B_late, A_m, B_m = self._models(k)
        offset, varying = self.kf.disturbance_offsets(z, B, self.accel[k:k + self.mpc.np_])
        base = self.ff.command(obs)
        x0 = z[:4 * n]
        if self.lags:  # the corrections in flight as states
            pad = self.lags * n
            x0 = np.r_[x0, np.concatenate([self._sent_at(k - p) for p in range(1, self.lags + 1)])]
            offset = np.r_[offset, np.zeros(pad)]
            varying = None if varying is None else np.hstack([varying, np.zeros((varying.shape[0], pad))])
        self.delta = self.mpc.step(A_m, B_m, offset, x0, self.delta, base.theta_set, varying)
        beta *= min(1.0, (k + 1) / self.ramp)  # phased in over the first samples
        self.delta = beta * self.delta
        self._sent.append(self.delta.copy())
        # what the corrections acting over this sample do to the next state (the filter's input)
        self._effect = B_early @ self._sent_at(k - self.lag_i - 1) + B_late @ self._sent_at(k - self.lag_i)
        self.kf.predict(self._effect, (A, B, self.accel[k]))
        if self.trust is not None:
            self.trust.predict(A, self._effect)
        self._times.append(time.perf_counter() - t0)
        return Command(base.theta_set + self.delta, base.tau_ff)

    def stats(self) -> dict:
        t = np.asarray(self._times) * 1e3
        out = {"mpc": self.mpc.describe(), "estimator": self.kf.describe(), "reference_timing": self.ff.timing,
               "declared_sensor": None if self.sensor is None else self.sensor.to_dict(),
               "trust": None if self.trust is None else self.trust.describe()}
        if t.size:
            out["mpc"] |= {"step_time_median_ms": float(np.median(t)), "step_time_p99_ms": float(np.percentile(t, 99)),
                           "step_time_includes": "deviation, filter, condensing, QP (the sample models along the "
                                                 "plan are linearised and discretised at reset)",
                           "model_table_s": self._table_s}
        return out
