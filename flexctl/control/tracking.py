"""MPC around the flatness feed-forward: deviation model, disturbance-augmented Kalman filter, QP.

Why
---
The paper's MPC re-derives the whole motion every sample from a model linearised
at the estimate, so its linearisation error over the horizon becomes tracking
error (nominally it loses to a plain feed-forward PD), and its filter explains
every mismatch as a *measurement* offset, which under a wrong plant model is not
detectable and destabilises the loop (stiffness 0.5x or 2x). This formulation
(strategy ``hierarchical-ff``, docs/control.md) keeps the paper's structure -- an
MPC computing the PD's set points from a model of the PD closed loop -- and
changes what it optimises:

1. **Nominal input = the flatness feed-forward.** The planned motion
   ``x_d(t) = [q_d, theta_d, q_d', theta_d']`` and the held command
   ``(theta_set, tau_ff)`` that realises it on the nominal model are computed
   once (:mod:`flexctl.sim.strategies.inverse_dynamics`). The MPC optimises only a
   set-point *correction* ``delta``: ``theta_set = theta_d + delta``.
2. **Deviation model.** With ``e = s - x_d`` the sample model of the PD closed
   loop (:class:`~flexctl.control.mpc.ClosedLoopModel`, linearised on the planned
   state) gives ``e(k+1) = A e(k) + B delta(k) + E d(k)``: the nominal part is
   exact by construction, so with a perfect model and a perfect measurement
   ``delta = 0`` and the strategy *is* the feed-forward; it only acts on what
   the measurement says differs.
3. **Disturbance model (the prior).** ``d`` is either a slowly varying torque on
   the links and on the motors (``torque``, default: 2n states; with every state
   measured both are detectable, the link part enters the link equation and the
   motor part the motor equation; together they absorb gravity/mass/stiffness/
   friction/rotor-inertia error, external torques and a real displacement of the
   arm, and make the loop offset-free at rest) or offsets on the measured angles
   (``measurement_offset``:
   the paper's assumption, right for a miscalibrated sensor, wrong for a real
   step). Where gravity does not couple the two give identical measurements, so
   this is a choice, not something an estimator can learn.
4. **Filter tuned from the stated sensor noise** (angle std 5.8e-4 rad, the uniform +-1e-3 rad
   sensor's), with a *slow* torque random walk while the innovations look like noise: under
   pure noise the MPC then only corrects the state deviations it sees, which lowers the
   feed-forward's error instead of adding to it. The stated noise is an upper bound: each
   measured angle's noise is estimated from its own roughness (its second differences over
   the samples; white noise of std s gives 6 s^2, a smooth motion almost nothing) and the
   filter believes a quieter sensor, down to 1 % of the stated std; speeds more than 100x
   rougher than stated (differenced encoder counts) are taken at their roughness. A filter that assumes
   noise which is not there smooths away real deviations of a sub-milliradian size and
   corrects them late -- with a perfect sensor and a rotor-inertia error that cost 2-200x
   the feed-forward's terminal error; the roughness, unlike covariance matching on the
   innovations, does not depend on the filter's own covariance, which point 5 raises.
5. **Innovation checks decide how fast to believe a mismatch** (:meth:`DeviationKalman._adapt`):
   a *jump* (a joint's mean squared normalised innovation far beyond what bounded noise can
   give) opens that joint's torque covariance at once, and its angles' (a jump may be a real
   displacement), at most once per refractory time -- a wrong model keeps the innovations large,
   and reopening every sample makes a high-gain observer that destabilises the loop; a
   *persistent bias* (the averaged signed innovation) lets the torque variances grow up to a
   small cap, for slowly varying model error. The covariance is only ever raised. Links
   whose spring mode lies above the sample's Nyquist frequency (the paper arm's wrist,
   0.4-2.5 kHz, undamped) ring unpredictably after any step; their measured speeds are given
   the matching noise so the filter does not chase the ringing. A gate finally trusts an
   implausible component less for one update.
6. **Rotor inertia.** A rotor inertia error ``dJ`` acts as a motor torque ``-dJ theta''``: it
   follows the planned motor acceleration, which a slowly walking torque state can only
   chase. With ``rotor_inertia`` the filter carries ``dJ`` per joint (prior std half the
   nominal rotor inertia) whose torque along the *planned* acceleration enters the
   prediction and, over the horizon, the MPC's offset. Measured before/after in
   docs/control.md and docs/robustness.md.

Points 7-10 make it do no harm off the paper case (docs/control.md, "Doing no harm"; all off in
:data:`V1_PRESET`, the strategy ``hierarchical-ff-v1``); point 11 is an option, off by default:

7. **Declared sensor.** The measurement noise is the run's declared :class:`SensorModel` (noise
   std, encoder rounding c^2/12 with its correlation time, speeds differenced over a PD update:
   variance 2 s^2 / h^2, correlated 1/sqrt(2) with the angle), the estimation of point 4 only where
   nothing is declared.
8. **Declared compute delay.** The feed-forward is evaluated a delay later, and the MPC predicts
   with the corrections in flight as states (:func:`delay_model`).
9. **Start-up.** The filter starts at the measured rest state, a deflection difference taken as a
   spring torque error (weighted by what one sample resolves); the corrections are phased in.
10. **Trust.** :class:`TrustMonitor` compares the measured terminal deviation with the one the
   feed-forward alone would have left (the measurement less the model's response to the
   corrections sent) and scales the corrections down while they make it worse.
11. **Speed offsets** (``speed_offsets``, off; torque prior only). An offset per measured speed (2n
   random-walk states, ``measured speed = true + offset``): with them the filter has as many
   disturbance states (2n torques, 2n offsets) as measured outputs (2n angles, 2n speeds), the
   condition for offset-free estimation. Without them a model that cannot reproduce the true
   arm's rest (a stiffness error) leaves constant innovations, a stationary point at which the
   terminal point stays off (0.01-0.04 mm tuned) or the hold rings (0.3 mm at the defaults).
   Not the default: under measurement noise with a compute delay they can let the hold drift
   away late (docs/control.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexctl.control.estimator import Estimator
from flexctl.control.linear_mpc import AffineModel, MPCProblem, condense, solve_condensed
from flexctl.control.mpc import ClosedLoopModel
from flexctl.control.settings import V1_PRESET, TrackingSettings
from flexctl.core.kernels import toeplitz_apply
from flexctl.core.plant import FlexibleJointPlant

__all__ = ["V1_PRESET", "SensorModel", "TrackingSettings", "DeviationKalman", "DeviationMPC", "TrustMonitor",
           "delay_model",
           "torque_map", "link_modes"]


@dataclass(frozen=True)
class SensorModel:
    """What a run declares about its measurement (SI): the facts, not a filter's model of them.

    ``noise_std_rad``: std of the white noise on each measured angle (fresh at every PD update);
    ``count_rad``: the encoder's count (0: angles not quantised, speeds exact); with an encoder
    the speeds are backward differences of the quantised angles over one PD update ``pd_update_s``;
    ``compute_delay_s``: the delay from a sample instant until its command acts.
    """

    noise_std_rad: float = 0.0
    count_rad: float = 0.0
    pd_update_s: float = 0.0
    compute_delay_s: float = 0.0

    @classmethod
    def from_sensing(cls, pd_update_s: float, noise_amplitude_rad: float | None = None,
                     encoder_counts_per_rev: int | None = None, compute_delay_s: float = 0.0) -> SensorModel:
        """Uniform noise ``+-noise_amplitude_rad`` (std a / sqrt(3)), then an encoder of
        ``encoder_counts_per_rev`` counts (count ``2 pi / counts``), and a compute delay."""
        return cls(float(noise_amplitude_rad or 0.0) / np.sqrt(3.0),
                   0.0 if encoder_counts_per_rev is None else 2.0 * np.pi / encoder_counts_per_rev,
                   float(pd_update_s), float(compute_delay_s))

    def errors(self, rounding_corr_samples: float = 1.0) -> tuple[float, float, float]:
        """``(angle std rad, speed std rad/s, their correlation)`` at a sample instant (docs/control.md).

        Rounding to counts of c rad adds an error uniform over a count, variance ``c^2 / 12``,
        independent of the noise; it is not white (it stays while the angle stays inside a count),
        which a white model takes into account by the variance times its correlation time in
        samples, ``rounding_corr_samples``. A speed ``(a_j - a_{j-1}) / h`` of two such angles has
        the error ``(eps_j - eps_{j-1}) / h``: variance ``2 s^2 / h^2``, correlated with the angle's
        error ``eps_j`` by ``s^2 / h / (s sqrt(2) s / h) = 1 / sqrt(2)``. Without an encoder the
        speeds are exact.
        """
        var = self.noise_std_rad ** 2
        if not self.count_rad:
            return float(np.sqrt(var)), 0.0, 0.0
        var += rounding_corr_samples * self.count_rad ** 2 / 12.0
        return float(np.sqrt(var)), float(np.sqrt(2.0 * var) / self.pd_update_s), float(1.0 / np.sqrt(2.0))

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def torque_map(model: ClosedLoopModel, H0: np.ndarray, b0: np.ndarray) -> np.ndarray:
    """``E`` (4n, 2n): the change of the next state per N m of constant link torque, then motor torque.

    The offset ``c`` of the affine sample model is linear in the link-side bias
    ``b0``; a torque ``d`` on the links enters as ``b0 - d``, so its columns are
    ``-dc/db0`` (exact up to rounding: ``c`` is linear). A motor torque enters like
    ``Kp`` times a set-point change, so its columns are ``B / Kp``.
    """
    n = model.n
    aff = model.from_terms(H0, b0)
    E = np.empty((4 * n, 2 * n))
    for i in range(n):
        b = b0.copy()
        b[i] -= 1.0
        E[:, i] = model.from_terms(H0, b).c - aff.c
    E[:, n:] = aff.B / model.gains.kp
    return E


def link_modes(plant: FlexibleJointPlant, H0: np.ndarray) -> np.ndarray:
    """Per joint, the link-side spring mode (rad/s) with the other joints held: ``sqrt(K/H_ii + K/J)``.

    The link of joint i on its spring against its motor (two inertias on a spring);
    the paper arm's wrist links have 0.4-2.5 kHz, far above a 50 Hz sample's Nyquist
    frequency, the arm links 11-26 Hz.
    """
    return np.sqrt(plant.K / np.diag(H0) + plant.K / plant.J)


class DeviationKalman(Estimator):
    """Kalman filter on ``z = [e (4n), d, dJ]`` with ``e`` the deviation from the planned state.

    ``d`` is ``[link torque, motor torque]`` (2n, N m) or the offsets of the measured ``[q, theta]`` (2n, rad);
    ``dJ`` (n, kg m^2, only with ``rotor_inertia``) the rotor inertias' errors, whose torque
    ``-dJ a`` follows the planned motor acceleration ``a`` passed with each prediction.
    """

    def __init__(self, cfg: TrackingSettings, n: int, dt_s: float, E: np.ndarray, kp: np.ndarray,
                 link_mode_rad_s: np.ndarray, rotor_inertia_kg_m2: np.ndarray | None = None,
                 sensor: SensorModel | None = None, stiffness_nm_rad: np.ndarray | None = None) -> None:
        if cfg.disturbance not in ("torque", "measurement_offset"):
            raise ValueError(f"disturbance must be 'torque' or 'measurement_offset', got {cfg.disturbance!r}")
        if cfg.sensor_noise not in ("declared", "estimated"):
            raise ValueError(f"sensor_noise must be 'declared' or 'estimated', got {cfg.sensor_noise!r}")
        self.cfg, self.n = cfg, n
        self.stiffness = None if stiffness_nm_rad is None else np.asarray(stiffness_nm_rad, dtype=float)
        self.offsets = cfg.disturbance == "measurement_offset"
        nd = 2 * n
        self.nb = n if (cfg.rotor_inertia and rotor_inertia_kg_m2 is not None) else 0
        # offsets of the measured speeds (module doc, point 11); the offset prior has its own on the angles
        self.ns = 2 * n if cfg.speed_offsets and not self.offsets else 0
        self.nd, self.N = nd, 4 * n + nd + self.nb + self.ns
        self._rotor = slice(4 * n + nd, 4 * n + nd + self.nb)
        self._speed = slice(self.N - self.ns, self.N)
        sa, T = cfg.process_accel_std_rad_s2, dt_s
        walk = np.full(nd, cfg.offset_walk_std_rad) if self.offsets else np.full(nd, cfg.torque_walk_std_nm)
        J = np.zeros(0) if not self.nb else np.asarray(rotor_inertia_kg_m2, dtype=float)
        self.Qd = np.diag(np.r_[np.full(2 * n, (sa * T * T / 2) ** 2), np.full(2 * n, (sa * T) ** 2), walk ** 2,
                                (cfg.rotor_inertia_walk_rel * J) ** 2,
                                np.full(self.ns, cfg.speed_offset_walk_std_rad_s ** 2)])
        self.P_rotor0 = (cfg.rotor_inertia_std_rel * J) ** 2
        v_link = np.full(n, cfg.velocity_noise_std_rad_s)
        if cfg.alias_link_modes:  # link spring modes above the sample's Nyquist frequency ring unpredictably
            fast = link_mode_rad_s > np.pi / dt_s
            v_link[fast] = np.maximum(v_link[fast], link_mode_rad_s[fast] * cfg.angle_noise_std_rad)
        self.R = np.diag(np.r_[np.full(2 * n, cfg.angle_noise_std_rad ** 2), v_link ** 2,
                               np.full(n, cfg.velocity_noise_std_rad_s ** 2)])
        self.declared = sensor is not None and cfg.sensor_noise == "declared"
        self.R_filter = self._declared_noise(sensor, v_link) if self.declared else self.R
        # the jump and bias tests judge the innovations against the stated noise, or a larger declared one
        self.R = np.diag(np.maximum(np.diag(self.R), np.diag(self.R_filter)))
        self.Hm = np.zeros((4 * n, self.N))
        self.Hm[:, :4 * n] = np.eye(4 * n)
        if self.offsets:
            self.Hm[:2 * n, 4 * n:6 * n] = np.eye(2 * n)  # measured angles = true + offset
        if self.ns:
            self.Hm[2 * n:, self._speed] = np.eye(2 * n)  # measured speeds = true + offset
        self.E = E  # [link, motor] torque -> state, per sample
        self._plain = not self.offsets and not self.ns  # Hm = [I 0]: its products are slices (exact)
        self.adaptive = cfg.adaptive and not self.offsets
        self.jump_cap_var = np.tile(kp * cfg.jump_cap_rad, 2) ** 2  # (2n,) N m^2
        self.lam = min(1.0, dt_s / cfg.bias_time_s)
        self.bias = np.zeros(4 * n)  # averaged signed normalised innovation
        self.refractory = max(1, round(cfg.jump_refractory_s / dt_s))
        self.since_jump = np.full(n, self.refractory)
        self._d_diag = np.arange(4 * n, 6 * n) * (self.N + 1)  # flat indices of the torque variances
        self.noise_lam = min(1.0, dt_s / cfg.noise_time_s) if cfg.adapt_noise and not self.declared else 0.0
        self.roughness = np.diag(self.R).copy()  # noise variance estimates, start as stated
        self._last: np.ndarray | None = None
        self._prev: np.ndarray | None = None
        self.z: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.gated = self.jumps = self.biased = 0
        self.updates = 0
        self._predicted = False

    def _start(self, e_meas: np.ndarray) -> None:
        """Initialise at the first measurement ``e_meas`` (4n,) (module doc, point 9).

        With ``rest_start`` (torque prior) the arm is taken to be at rest: a measured spring
        deflection ``dtheta - dq`` different from the plan's is a spring torque error
        ``t = K (dtheta - dq)``, a torque ``-t`` on the link and ``+t`` on the motor, so the
        measured state is an equilibrium of the model and the filter starts consistent with
        it. The estimate is a linear map ``M`` of the measurement, so it starts with the
        covariance ``M R M^T`` (plus the torques' prior); without it the torques start at zero.
        """
        n, N = self.n, self.N
        M = np.zeros((N, 4 * n))
        M[:4 * n] = np.eye(4 * n)
        if self.cfg.rest_start and not self.offsets and self.stiffness is not None:
            # one sample's deflection says something only where the sensor resolves it: the
            # Bayesian weight of a measured deflection (variance of two angles) against the prior
            prior = self.cfg.rest_prior_rad ** 2
            g = prior / (prior + 2.0 * np.diag(self.R_filter)[:n])
            M[4 * n:5 * n, :n] = np.diag(g * self.stiffness)   # link: -K (dtheta - dq)
            M[4 * n:5 * n, n:2 * n] = -np.diag(g * self.stiffness)
            M[5 * n:6 * n] = -M[4 * n:5 * n]                   # motor: +K (dtheta - dq)
        self.z = M @ e_meas
        self.P = M @ self.R_filter @ M.T
        self.P[4 * n:, 4 * n:] += np.diag(np.r_[np.diag(self.Qd)[4 * n:4 * n + self.nd] * 100, self.P_rotor0,
                                                np.full(self.ns, self.cfg.speed_offset_prior_rad_s ** 2)])

    def true_deviation(self, e_meas: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The measured deviation (4n,) less the estimated measurement offsets (offset prior only)."""
        if not self.offsets:
            return e_meas
        out = e_meas.copy()
        out[:2 * self.n] -= z[4 * self.n:6 * self.n]
        return out

    def _declared_noise(self, sensor: SensorModel, v_link_stated: np.ndarray) -> np.ndarray:
        """The measurement covariance (4n, 4n) of the declared ``sensor``: angle and speed variances,
        each angle's error correlated with its own speed's; floored (module doc, point 7)."""
        cfg, n = self.cfg, self.n
        s_a, s_v, corr = sensor.errors(cfg.rounding_corr_samples)
        sa = max(s_a, cfg.noise_floor_rel * cfg.angle_noise_std_rad)
        sv = np.maximum(s_v, np.r_[v_link_stated, np.full(n, cfg.velocity_noise_std_rad_s)])
        R = np.diag(np.r_[np.full(2 * n, sa * sa), sv * sv])
        cov = corr * s_a * s_v
        i = np.arange(2 * n)
        R[i, i + 2 * n] = R[i + 2 * n, i] = np.minimum(cov, 0.999 * np.sqrt(R[i, i] * R[i + 2 * n, i + 2 * n]))
        return R

    def disturbance_offsets(self, z: np.ndarray, B: np.ndarray, accel: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray | None]:
        """Per-sample effect of the estimated disturbances: constant part (4n,), rotor part (m, 4n).

        ``accel`` (m, n) are the planned motor accelerations (rad/s^2, averaged over each
        sample) of the next ``m`` samples; the rotor part is None without ``rotor_inertia``.
        """
        n = self.n
        d = z[4 * n:6 * n]
        const = B @ -d[n:] if self.offsets else self.E @ d
        if not self.nb:
            return const, None
        return const, (accel * -z[self._rotor]) @ self.E[:, n:].T

    def _transition(self, A: np.ndarray, B: np.ndarray, accel: np.ndarray | None) -> np.ndarray:
        n, N = self.n, self.N
        F = np.eye(N)
        F[:4 * n, :4 * n] = A
        if self.offsets:
            F[:4 * n, 5 * n:6 * n] = -B  # the PD acts on theta + offset: as if the set point were lower
        else:
            F[:4 * n, 4 * n:6 * n] = self.E
        if self.nb and accel is not None:
            F[:4 * n, self._rotor] = self.E[:, n:] * -accel  # motor torque -dJ a
        return F

    def predict(self, u: np.ndarray, model: tuple[np.ndarray, ...] | None = None) -> None:
        """Advance across the sample just ended with its model ``model = (A, B[, accel])``.

        ``u`` (4n,) is what the corrections acting over the sample did to the state
        (``B delta`` without a compute delay; with one, the delayed corrections' share of it);
        ``accel`` (n,) is that sample's planned motor acceleration (for the rotor states).
        """
        if self.z is None:
            raise RuntimeError("DeviationKalman.predict before the first correct")
        if model is None:
            raise ValueError("DeviationKalman.predict needs the sample's model (A, B[, accel])")
        F = self._transition(model[0], model[1], model[2] if len(model) > 2 else None)
        self.z = F @ self.z
        self.z[:4 * self.n] += np.asarray(u, dtype=float)
        self.P = F @ self.P @ F.T + self.Qd
        self._predicted = True

    def correct(self, y: np.ndarray) -> np.ndarray:
        """Fuse the measured deviation ``y = e_meas`` (4n,); return ``z_hat``.

        The first call initialises the filter at the measurement; each later one follows a
        :meth:`predict`.
        """
        e_meas = np.asarray(y, dtype=float)
        if self.z is None:
            self._start(e_meas)
            return self.z.copy()
        if not self._predicted:
            raise RuntimeError("DeviationKalman.correct called twice without predict in between")
        self._predicted = False
        R = self._noise(e_meas)
        HP = self._seen()
        S = self._innovation_cov(HP, R)
        nu = e_meas - (self.z[:4 * self.n] if self._plain else self.Hm @ self.z)
        # the jump and bias tests judge the innovations against the stated noise
        if self.adaptive and self._adapt(nu, S if R is self.R else S - R + self.R):
            HP = self._seen()
            S = self._innovation_cov(HP, R)
        big = np.abs(nu) > self.cfg.gate_sigma * np.sqrt(np.diag(S))
        if np.any(big):  # an outlier (or a jump the model did not expect): trust it less this time
            self.gated += 1
            R = R.copy()
            R[big, big] *= (np.abs(nu[big]) / (self.cfg.gate_sigma * np.sqrt(np.diag(S)[big]))) ** 2
            S = self._innovation_cov(HP, R)
        K = np.linalg.solve(S, HP).T
        self.z = self.z + K @ nu
        if self._plain:
            IKH = np.eye(self.N)
            IKH[:, :4 * self.n] -= K
        else:
            IKH = np.eye(self.N) - K @ self.Hm
        self.P = IKH @ self.P @ IKH.T + K @ R @ K.T  # Joseph form
        self.updates += 1
        return self.z.copy()

    def _seen(self) -> np.ndarray:
        """``Hm P`` (4n, N): the covariance as the measurement sees it."""
        return self.P[:4 * self.n].copy() if self._plain else self.Hm @ self.P

    def _innovation_cov(self, HP: np.ndarray, R: np.ndarray) -> np.ndarray:
        """``Hm P Hm^T + R`` (4n, 4n) from ``HP = Hm P``."""
        return (HP[:, :4 * self.n] if self._plain else HP @ self.Hm.T) + R

    def _noise(self, e_meas: np.ndarray) -> np.ndarray:
        """The measurement noise covariance of this update (4n, 4n), diagonal.

        With ``adapt_noise`` every measured component's *roughness* is tracked: its squared
        second difference over the samples, averaged over ``noise_time_s``, over 6 (the value
        for white noise; a smooth motion adds almost nothing). An angle's variance follows it
        between ``noise_floor_rel^2`` times the stated variance and the stated variance: a
        sensor quieter than its specification is believed, a noisier one still treated as
        specified. A speed keeps its stated noise unless its roughness exceeds
        ``speed_noise_max_rel`` times the stated std; then the specification is plainly wrong
        (speeds differenced from an encoder) and the roughness is taken instead. Unlike
        covariance matching on the innovations this does not depend on the filter's own
        covariance, which the jump and bias tests raise (module doc, point 4).
        """
        if not self.noise_lam:
            return self.R_filter
        if self._last is not None:
            if self._prev is not None:
                d2 = e_meas - 2.0 * self._last + self._prev
                self.roughness = (1 - self.noise_lam) * self.roughness + self.noise_lam * d2 * d2 / 6.0
            self._prev = self._last
        self._last = e_meas.copy()
        m = 2 * self.n
        spec = np.diag(self.R)
        r = np.empty_like(spec)
        r[:m] = np.clip(self.roughness[:m], spec[:m] * self.cfg.noise_floor_rel ** 2, spec[:m])
        rough = self.roughness[m:] > (self.cfg.speed_noise_max_rel ** 2) * spec[m:]
        r[m:] = np.where(rough, self.roughness[m:], spec[m:])
        return np.diag(r)

    def _adapt(self, nu: np.ndarray, S: np.ndarray) -> bool:
        """Raise the predicted covariance where the innovation ``nu`` says a real disturbance acts.

        Per joint: a jump (the mean of its four squared normalised innovations above
        ``jump_threshold``; bounded sensor noise never gets there) raises its torque
        std at once to ``Kp jump_cap_rad`` and lets its angles move by the innovation
        itself (a jump may be a displacement), at most once per ``jump_refractory_s``:
        a real step of a load is one jump, while a wrong model keeps the innovations
        large, and re-opening the covariance every sample then makes a high-gain
        observer that destabilises the loop (measured: the stiffness 2x / masses 0.8x
        corner diverges without the refractory time). A persistent bias (the averaged
        signed innovation beyond ``bias_sigma`` of its own spread) lets the torque
        variances grow by up to ``max_growth`` per sample, to at most ``bias_cap_nm^2``.
        The covariance is only ever raised, so the filter stays a Kalman filter whose
        process noise is larger while the evidence lasts. Returns whether an angle
        variance changed (the innovation covariance then changes too).
        """
        cfg, n, lam = self.cfg, self.n, self.lam
        w = nu / np.sqrt(np.diag(S))
        self.since_jump += 1
        jump = ((w * w).reshape(4, n).sum(axis=0) > 4.0 * cfg.jump_threshold) & (self.since_jump >= self.refractory)
        self.bias = (1 - lam) * self.bias + lam * np.clip(w, -cfg.gate_sigma, cfg.gate_sigma)
        zb = np.abs(self.bias).reshape(4, n).max(axis=0) / (cfg.bias_sigma * np.sqrt(lam / (2 - lam)))
        g = np.minimum(zb * zb, cfg.max_growth)  # below 1: no growth (the max below)
        g_bias = np.concatenate((g, g))
        Pv = self.P.reshape(-1)  # a view: the diagonal is Pv[i * (N + 1)]
        p = Pv[self._d_diag]
        p = np.maximum(p, np.minimum(p * g_bias, cfg.bias_cap_nm ** 2))
        self.biased += bool((g > 1.0).any())
        if jump.any():
            self.since_jump[jump] = 0
            both = np.concatenate((jump, jump))
            p = np.where(both, np.maximum(p, self.jump_cap_var), p)
            angles = np.flatnonzero(both)  # q_i and theta_i of the joints that jumped
            Pv[angles * (self.N + 1)] += nu[angles] ** 2
            self.jumps += 1
        Pv[self._d_diag] = p
        return bool(jump.any())

    def describe(self) -> dict:
        return {**self.cfg.to_dict(), "updates": self.updates, "gated_updates": self.gated,
                "jump_updates": self.jumps, "bias_updates": self.biased,
                "final_disturbance_estimate": None if self.z is None else self.z[4 * self.n:6 * self.n].tolist(),
                "final_rotor_inertia_error_kg_m2": None if self.z is None or not self.nb
                else self.z[self._rotor].tolist(),
                "final_speed_offsets_rad_s": None if self.z is None or not self.ns
                else self.z[self._speed].tolist(),
                "disturbance_units": "rad (q, theta offsets)" if self.offsets else "N m (link, motor torque)"}


class TrustMonitor:
    """Do no harm: compare the loop with its corrections to the feed-forward alone, on the measurement.

    The corrections' own effect on the state, ``c(k+1) = A c(k) + (effect of the corrections acting
    over sample k)``, is the model's response to known inputs; ``e_meas - c`` is then what the
    deviation would have been with the feed-forward alone (the measurement noise and every
    disturbance are common to both, so they cancel from the comparison). With ``W`` the
    terminal point's position Jacobian at the planned angles, the averaged squared terminal
    deviations ``J_h = <|W e_q|^2>`` (with the corrections) and ``J_f = <|W (e - c)_q|^2>``
    (without) move the trust ``beta`` by ``(J_f - J_h) / (J_f + J_h)`` per averaging time: down
    while the corrections make the terminal point worse, up while they make it better.
    """

    def __init__(self, n: int, dt_s: float, time_s: float, floor: float) -> None:
        self.n = n
        self.lam = min(1.0, dt_s / time_s)
        self.floor = floor
        self.beta = 1.0
        self.c = np.zeros(4 * n)
        self.J = np.zeros(2)  # J_h, J_f
        self.low = 1.0  # the lowest trust reached

    def update(self, e_meas: np.ndarray, W: np.ndarray) -> float:
        """Fuse the measured deviation ``e_meas`` (4n,) with the terminal Jacobian ``W`` (3, n); the trust."""
        n, lam = self.n, self.lam
        h, f = W @ e_meas[:n], W @ (e_meas[:n] - self.c[:n])
        self.J = (1 - lam) * self.J + lam * np.array([h @ h, f @ f])
        tot = self.J.sum()
        if tot > 0:
            self.beta = float(np.clip(self.beta + lam * (self.J[1] - self.J[0]) / tot, self.floor, 1.0))
        self.low = min(self.low, self.beta)
        return self.beta

    def predict(self, A: np.ndarray, effect: np.ndarray) -> None:
        """Advance the corrections' response over one sample: ``A`` (4n, 4n), ``effect`` (4n,)."""
        self.c = A @ self.c + effect

    def describe(self) -> dict:
        return {"final_trust": self.beta, "lowest_trust": self.low}


def delay_model(A: np.ndarray, B_early: np.ndarray, B_late: np.ndarray, i: int, lags: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """The deviation model with the corrections in flight as states: ``(A_aug, B_aug)``.

    A compute delay of ``i`` samples plus ``r`` PD updates makes the sample ``k`` see the
    correction of sample ``k - i - 1`` over its first ``r`` updates (``B_early``, zero for
    ``r = 0``) and that of ``k - i`` over the rest (``B_late``):
    ``e(k+1) = A e(k) + B_early delta(k-i-1) + B_late delta(k-i)``. The state
    ``[e, delta(k-1), ..., delta(k-lags)]`` (``lags = i + (r > 0)``) makes that a model with the
    input ``delta(k)``: shapes (4n + lags n,) squared and (4n + lags n, n).
    """
    N, n = A.shape[0], B_late.shape[1]
    nx = N + lags * n
    Aa, Ba = np.zeros((nx, nx)), np.zeros((nx, n))
    Aa[:N, :N] = A
    for p, Bp in ((i, B_late), (i + 1, B_early)):  # delta(k - p) enters with Bp
        if p == 0:
            Ba[:N] += Bp
        elif p <= lags:
            Aa[:N, N + (p - 1) * n:N + p * n] += Bp
    Ba[N:N + n] = np.eye(n)  # delta(k) becomes delta((k+1) - 1)
    for p in range(1, lags):
        Aa[N + p * n:N + (p + 1) * n, N + (p - 1) * n:N + p * n] = np.eye(n)
    return Aa, Ba


class DeviationMPC:
    """Condensed MPC on the deviation model: corrections ``delta`` (nc moves, then held).

    Cost ``sum_m |q-deviation(k+m)|^2_Q + sum_m |delta(m) - delta(m-1)|^2_R`` over ``np_``
    samples, with the set point ``theta_d + delta`` kept inside ``[u_lo, u_hi]``.
    """

    def __init__(self, np_: int, nc: int, q_weight: np.ndarray, r_weight: np.ndarray,
                 u_lo: np.ndarray, u_hi: np.ndarray) -> None:
        self.np_, self.nc = np_, nc
        self.q_weight, self.r_weight = q_weight, r_weight
        self.u_lo, self.u_hi = u_lo, u_hi
        self.status: dict[str, int] = {}
        self.fallbacks = 0

    def step(self, A: np.ndarray, B: np.ndarray, offset: np.ndarray, e_hat: np.ndarray,
             delta_prev: np.ndarray, theta_nominal: np.ndarray, offset_varying: np.ndarray | None = None
             ) -> np.ndarray:
        """The correction to apply now (n,).

        ``offset`` (nx,) is the disturbance's constant effect per sample, ``offset_varying``
        (np_, nx) an effect that changes along the horizon (the rotor term); its response
        enters as a shifted reference. ``A`` (nx, nx), ``B`` (nx, n) and ``e_hat`` (nx,) are the
        deviation model, ``nx = 4n`` or, with a compute delay, the deviation and the corrections
        still in flight (:func:`delay_model`).
        """
        n = B.shape[1]
        C = np.hstack([np.eye(n), np.zeros((n, A.shape[0] - n))])
        pred = condense(AffineModel(A, B, offset, C), self.np_, self.nc)
        prob = MPCProblem(self.q_weight, self.r_weight, self.u_lo - theta_nominal, self.u_hi - theta_nominal)
        ref = np.zeros((self.np_, n))
        if offset_varying is not None and np.any(offset_varying):
            # y(m+1) of x+ = A x + c(m) from x(0) = 0: sum_{j <= m} C A^(m-j) c(j), with C A^i from condensing
            CA = np.concatenate((C[None], pred.Fx.reshape(self.np_, n, -1)[:-1]))
            ref = -toeplitz_apply(CA, np.ascontiguousarray(offset_varying, dtype=float)).reshape(self.np_, n)
        sol = solve_condensed(pred, e_hat, ref, delta_prev, prob, unconstrained_first=True)
        self.status[sol.qp.status] = self.status.get(sol.qp.status, 0) + 1
        if not sol.ok:
            self.fallbacks += 1
            return np.clip(delta_prev, prob.u_lo, prob.u_hi)
        return sol.u0

    def describe(self) -> dict:
        return {"np": self.np_, "nc": self.nc, "status_counts": dict(self.status), "fallbacks": self.fallbacks}
