"""The hierarchy around the feed-forward (strategy ``hierarchical-ff``): MPC corrections of the flat command.

See :mod:`flexctl.control.tracking` for the design and why. Per sample k:

1. measured deviation ``e = s_meas - x_ref(k)`` from the reference state: the nominal model's own
   sampled response to the feed-forward commands, simulated once at reset (the flat state
   ``x_d(kT)`` itself is not what a sampled loop passes through: the held PD torque differs from
   the continuous ``tau_d`` by a zero-mean sawtooth, which leaves the motor speed at the sample
   instants about ``(Kp theta_d' + tau_d') T^2 / (12 J)`` off ``theta_d'``, 0.03 rad/s on the
   paper arm's wrist);
2. the disturbance-augmented Kalman filter fuses it (prediction with last sample's model);
3. the PD closed loop is linearised on the reference state ``x_ref(k)``;
4. the MPC picks the set-point correction ``delta``;
5. the command is the feed-forward's ``(theta_d + delta, tau_ff)``, held over the sample.
"""

from __future__ import annotations

import time

import numpy as np

from flexctl.control.mpc import ClosedLoopModel, MPCSettings
from flexctl.control.tracking import (DeviationKalman, DeviationMPC, SensorModel, TrackingSettings, link_modes,
                                     torque_map)
from flexctl.sim.runner import Command, Observation, SimSettings, StrategyContext, simulate
from flexctl.sim.strategies.baselines import FeedforwardStrategy
from flexctl.sim.strategies.reference import ReferenceFn

__all__ = ["FeedforwardMPCStrategy"]


class FeedforwardMPCStrategy:
    """MPC + PD where the MPC corrects the flatness feed-forward instead of replacing it."""

    name = "hierarchical-ff"

    def __init__(self, reference: ReferenceFn, mpc: MPCSettings, tracking: TrackingSettings,
                 timing: str = "mid_sample", sensor: SensorModel | None = None, name: str = "hierarchical-ff") -> None:
        self.ff = FeedforwardStrategy(reference, timing)
        self.reference = reference
        self.mpc_settings = mpc
        self.tracking = tracking
        self.sensor = sensor
        self.name = name

    def reset(self, ctx: StrategyContext) -> None:
        n = ctx.model.n
        nominal = simulate(ctx.model, ctx.gains, lambda t: tuple(self.reference(t, 2)), self.ff,
                           SimSettings(ctx.dt_s, ctx.pd_substeps, ctx.k_max, angle_bound_rad=np.inf,
                                       horizon_pad=ctx.target_q.shape[0] - ctx.k_max - 1))
        self.x_d = np.hstack([nominal.q, nominal.theta, nominal.qd, nominal.thetad])
        self.ff.reset(ctx)
        self.model = ClosedLoopModel(ctx.model, ctx.gains, ctx.dt_s, ctx.pd_substeps)
        q0 = nominal.q[0]
        H0, b0 = ctx.model.dyn.mass_and_bias(q0, np.zeros(n))
        self.kf = DeviationKalman(self.tracking, n, ctx.dt_s, torque_map(self.model, H0, b0), ctx.gains.kp,
                                  link_modes(ctx.model, H0), ctx.model.J, self.sensor)
        # planned motor acceleration over each sample (the rotor states' regressor), zero past the end
        self.accel = np.zeros((self.x_d.shape[0] + self.mpc_settings.np_, n))
        self.accel[:self.x_d.shape[0] - 1] = np.diff(nominal.thetad, axis=0) / ctx.dt_s
        s = self.mpc_settings
        self.mpc = DeviationMPC(s.np_, s.nc, np.asarray(s.q_weight, float), np.asarray(s.r_weight, float),
                                np.asarray(s.u_lo, float), np.asarray(s.u_hi, float))
        self.delta = np.zeros(n)
        self._AB: tuple[np.ndarray, np.ndarray] | None = None
        self._times: list[float] = []

    def command(self, obs: Observation) -> Command:
        t0 = time.perf_counter()
        k, n = obs.k, self.x_d.shape[1] // 4
        e_meas = obs.state - self.x_d[k]
        z = self.kf.update(e_meas, self._AB, self.delta)
        aff = self.model.at(self.x_d[k])
        offset, varying = self.kf.disturbance_offsets(z, aff.B, self.accel[k:k + self.mpc.np_])
        base = self.ff.command(obs)
        self.delta = self.mpc.step(aff.A, aff.B, offset, z[:4 * n], self.delta, base.theta_set, varying)
        self._AB = (aff.A, aff.B, self.accel[k])
        self._times.append(time.perf_counter() - t0)
        return Command(base.theta_set + self.delta, base.tau_ff)

    def stats(self) -> dict:
        t = np.asarray(self._times) * 1e3
        out = {"mpc": self.mpc.describe(), "estimator": self.kf.describe(), "reference_timing": self.ff.timing,
               "declared_sensor": None if self.sensor is None else self.sensor.to_dict()}
        if t.size:
            out["mpc"] |= {"step_time_median_ms": float(np.median(t)), "step_time_p99_ms": float(np.percentile(t, 99)),
                           "step_time_includes": "deviation, filter, linearisation + exact discretisation, "
                                                 "condensing, QP"}
        return out
