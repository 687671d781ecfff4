"""State estimate for the MPC layer: a Kalman filter with measurement-bias states.

Why
---
Chasing a corrupted measurement is a real failure of a naive MPC: a noisy or
offset angle looks like a tracking error, and the MPC moves the arm to "correct"
an error that is not there. The PD bottom layer reacts to the same corrupted
motor angle, so an offset ``e`` on theta makes the true arm settle ``e`` away from
where it should be.

Model
-----
The filter runs on the MPC's own sample model (:class:`ClosedLoopModel`,
re-linearised every sample at the current estimate), augmented with slowly
varying offsets on the measured link and motor angles, ``d = [d_q, d_theta]``::

    s(k+1) = A s(k) + B (theta_set(k) - d_theta(k)) + c + w      (the PD sees theta + d_theta)
    d(k+1) = d(k) + w_d                                           (random walk)
    y(k)   = [q + d_q, theta + d_theta, q', theta'] + v

The velocities are measured without offset, so a jump of the measured angles
with no matching velocity is attributed to ``d`` rather than to motion; white
noise is averaged by the model. The MPC then plans with ``x_hat`` and the input
shifted by ``d_theta`` (it pre-compensates what the PD will do with its offset
measurement). ``kind: none`` passes the measurement straight through.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexctl.control.linear_mpc import AffineModel
from flexctl.control.pd import PDGains
from flexctl.control.settings import EstimatorSettings
from flexctl.core.kernels import kalman_step
from flexctl.core.plant import FlexibleJointPlant

__all__ = ["EstimatorSettings", "PassThrough", "BiasKalman", "make_estimator"]


class PassThrough:
    """No estimator: the MPC plans from the measured state as it is."""

    def update(self, obs, u_prev: np.ndarray, model) -> tuple[np.ndarray, AffineModel]:
        x = obs.state
        return x, model.at(x)

    def applied(self, u: np.ndarray) -> None:
        pass

    def describe(self) -> dict:
        return {"kind": "none"}


@dataclass
class _Noise:
    angle_var: float
    vel_var: float
    q_pos: float
    q_vel: float
    bias_var: float


class BiasKalman:
    """Linear time-varying Kalman filter on ``[s (4n), d_q (n), d_theta (n)]`` (see module doc)."""

    def __init__(self, cfg: EstimatorSettings, plant: FlexibleJointPlant, gains: PDGains, dt_s: float) -> None:
        n = plant.n
        self.n = n
        self.cfg = cfg
        T = dt_s
        sa = cfg.process_accel_std_rad_s2
        self.noise = _Noise(cfg.angle_noise_std_rad ** 2, cfg.velocity_noise_std_rad_s ** 2,
                            (sa * T * T / 2) ** 2, (sa * T) ** 2, cfg.bias_walk_std_rad ** 2)
        N = 6 * n
        self.N = N
        self.Hm = np.zeros((4 * n, N))
        self.Hm[:, :4 * n] = np.eye(4 * n)
        self.Hm[:n, 4 * n:5 * n] = np.eye(n)  # measured q = q + d_q
        self.Hm[n:2 * n, 5 * n:] = np.eye(n)  # measured theta = theta + d_theta
        self.R = np.diag(np.r_[np.full(2 * n, self.noise.angle_var), np.full(2 * n, self.noise.vel_var)])
        self._R_diag = np.diag(self.R).copy()
        self.Qd = np.diag(np.r_[np.full(2 * n, self.noise.q_pos), np.full(2 * n, self.noise.q_vel),
                                np.full(2 * n, self.noise.bias_var)])
        self._Qd_diag = np.diag(self.Qd).copy()
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self._model: AffineModel | None = None
        self._u: np.ndarray | None = None
        self.innovations = 0

    def update(self, obs, u_prev: np.ndarray, model) -> tuple[np.ndarray, AffineModel]:
        """Fuse the measurement of sample k; return ``(s_hat, affine model for the MPC)``.

        The affine model returned has its offset ``c`` shifted by ``-B d_theta_hat`` so the
        MPC's input is the set point actually sent. Predict and update run in one compiled
        pass (:func:`flexctl.core.kernels.kalman_step`).
        """
        n = self.n
        y = np.ascontiguousarray(obs.state, dtype=float)
        if self.x is None:
            self.x = np.concatenate([y, np.zeros(2 * n)])
            self.P = np.diag(np.r_[np.full(2 * n, self.noise.angle_var), np.full(2 * n, self.noise.vel_var),
                                   np.full(2 * n, self.noise.angle_var)])
        else:
            m = self._model
            A, B, c = (np.ascontiguousarray(a, dtype=float) for a in (m.A, m.B, m.c))
            self.x, self.P, ok = kalman_step(self.x, self.P, A, B, c, self._u, 5 * n, self.Hm, self._R_diag,
                                             self._Qd_diag, y)
            if not ok:
                raise np.linalg.LinAlgError("the innovation covariance is not positive definite")
            self.innovations += 1
        s_hat = self.x[:4 * n].copy()
        aff = model.at(s_hat)
        self._model = aff
        shifted = AffineModel(aff.A, aff.B, aff.c - aff.B @ self.x[5 * n:], aff.C)
        return s_hat, shifted

    def applied(self, u: np.ndarray) -> None:
        """Record the set point sent for sample k (used by the next prediction)."""
        self._u = np.asarray(u, dtype=float).copy()

    @property
    def bias(self) -> np.ndarray:
        """Current offset estimate ``[d_q, d_theta]`` (2n,), rad."""
        return self.x[4 * self.n:].copy()

    def describe(self) -> dict:
        return {**self.cfg.to_dict(), "updates": self.innovations,
                "final_bias_estimate_rad": None if self.x is None else self.bias.tolist()}


def make_estimator(cfg: EstimatorSettings, plant: FlexibleJointPlant, gains: PDGains, dt_s: float,
                   pd_substeps: int) -> PassThrough | BiasKalman:
    """The estimator the config asks for."""
    if cfg.kind == "none":
        return PassThrough()
    return BiasKalman(cfg, plant, gains, dt_s)
