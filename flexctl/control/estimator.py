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

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from flexctl.control.linear_mpc import AffineModel
from flexctl.control.settings import EstimatorSettings
from flexctl.core.kernels import kalman_step

__all__ = ["Estimator", "EstimatorSettings", "PassThrough", "BiasKalman", "make_estimator"]


class Estimator(ABC):
    """The state estimate an MPC layer plans from, one sample at a time.

    Every estimator in flexctl (this module's, :class:`flexctl.control.tracking.DeviationKalman`,
    the bench's :class:`flexctl.hw.strategies.BiasEstimator`) runs the same cycle per sample::

        x_hat = est.correct(y)     # fuse sample k's measurement
        ...                        # the MPC plans from x_hat and sends u
        est.predict(u)             # advance across sample k under what was actually sent

    ``y`` and the returned estimate are in the estimator's own coordinates (its class says
    which); ``u`` is what acted over the sample. The first :meth:`correct` starts the
    estimate at the measurement. :meth:`describe` gives the settings and counters a run's
    statistics report.
    """

    @abstractmethod
    def correct(self, y: np.ndarray) -> np.ndarray:
        """Fuse this sample's measurement ``y``; return the estimate the MPC plans from."""

    @abstractmethod
    def predict(self, u: np.ndarray, model=None) -> None:
        """Advance the estimate across the sample just ended under ``u``, the input actually applied.

        ``model`` is that sample's model, for an estimator that is handed one rather than
        linearising its own (:class:`~flexctl.control.tracking.DeviationKalman`).
        """

    def describe(self) -> dict:
        """Settings and counters for the run's statistics."""
        return {}


class PassThrough(Estimator):
    """No estimator: the MPC plans from the measured state ``[q, theta, q', theta']`` (4n,) as it is.

    Parameters
    ----------
    model : ClosedLoopModel
        The MPC's sample model; :attr:`mpc_model` is its linearisation at the measurement.
    """

    def __init__(self, model) -> None:
        self.model = model
        self.mpc_model: AffineModel | None = None

    def correct(self, y: np.ndarray) -> np.ndarray:
        x = np.asarray(y, dtype=float)
        self.mpc_model = self.model.at(x)
        return x

    def predict(self, u: np.ndarray, model=None) -> None:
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


class BiasKalman(Estimator):
    """Linear time-varying Kalman filter on ``[s (4n), d_q (n), d_theta (n)]`` (see module doc).

    Parameters
    ----------
    cfg : EstimatorSettings
    model : ClosedLoopModel
        The MPC's sample model, re-linearised at every estimate.

    :meth:`correct` takes the measured ``[q, theta, q', theta']`` (4n,) and returns the
    estimate ``s_hat`` (4n,); :attr:`mpc_model` is then the model linearised there, its
    offset shifted for the estimated ``d_theta``; :meth:`predict` takes the set point sent (n,).
    """

    def __init__(self, cfg: EstimatorSettings, model) -> None:
        n = model.plant.n
        self.n = n
        self.cfg = cfg
        T = model.dt_s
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
        self.model = model
        self.mpc_model: AffineModel | None = None
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self._model: AffineModel | None = None
        self._u: np.ndarray | None = None
        self.innovations = 0

    def correct(self, y: np.ndarray) -> np.ndarray:
        """Fuse the measurement of sample k; return ``s_hat`` (4n,) and set :attr:`mpc_model`.

        :attr:`mpc_model` has its offset ``c`` shifted by ``-B d_theta_hat`` so the MPC's
        input is the set point actually sent. The prediction from the last sample and this
        update run in one compiled pass (:func:`flexctl.core.kernels.kalman_step`).
        """
        n = self.n
        y = np.ascontiguousarray(y, dtype=float)
        if self.x is None:
            self.x = np.concatenate([y, np.zeros(2 * n)])
            self.P = np.diag(np.r_[np.full(2 * n, self.noise.angle_var), np.full(2 * n, self.noise.vel_var),
                                   np.full(2 * n, self.noise.angle_var)])
        else:
            if self._u is None:
                raise RuntimeError("BiasKalman.correct called twice without predict in between")
            m = self._model
            A, B, c = (np.ascontiguousarray(a, dtype=float) for a in (m.A, m.B, m.c))
            self.x, self.P, ok = kalman_step(self.x, self.P, A, B, c, self._u, 5 * n, self.Hm, self._R_diag,
                                             self._Qd_diag, y)
            if not ok:
                raise np.linalg.LinAlgError("the innovation covariance is not positive definite")
            self.innovations += 1
        self._u = None
        s_hat = self.x[:4 * n].copy()
        aff = self.model.at(s_hat)
        self._model = aff
        self.mpc_model = AffineModel(aff.A, aff.B, aff.c - aff.B @ self.x[5 * n:], aff.C)
        return s_hat

    def predict(self, u: np.ndarray, model=None) -> None:
        """Record the set point sent for sample k; the prediction runs fused with the next :meth:`correct`."""
        self._u = np.asarray(u, dtype=float).copy()

    @property
    def bias(self) -> np.ndarray:
        """Current offset estimate ``[d_q, d_theta]`` (2n,), rad."""
        return self.x[4 * self.n:].copy()

    def describe(self) -> dict:
        return {**self.cfg.to_dict(), "updates": self.innovations,
                "final_bias_estimate_rad": None if self.x is None else self.bias.tolist()}


def make_estimator(cfg: EstimatorSettings, model) -> PassThrough | BiasKalman:
    """The estimator ``cfg`` asks for, on the MPC's sample model ``model`` (:class:`ClosedLoopModel`)."""
    if cfg.kind == "none":
        return PassThrough(model)
    return BiasKalman(cfg, model)
