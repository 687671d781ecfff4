"""The LeArm bench's servo model: the prediction model of the bench MPC (docs/hardware.md).

Each joint's hobby servo is modelled as a first-order lag towards its set point plus a
rate limit, discretised at the bench period ``T``::

    x(k+1) = x + clip((1 - a) (u + b - x), +-rate T),      a = exp(-T / tau)

with ``u`` the set point and ``b`` an input bias (servo calibration error, gravity sag)
that the bench strategy learns from the sensors. For the MPC the bias is a state that
does not change over the horizon, so the linear part is one constant affine sample model
on ``s = [x, b]`` (:meth:`ServoModel.at`, the contract of
:class:`flexctl.control.mpc.SetpointMPC`'s prediction models)::

    s(k+1) = [[diag a, diag(1 - a)], [0, I]] s(k) + [[diag(1 - a)], [0]] u(k),   y = x

The rate limit is not in the affine model; the MPC keeps the predicted motion within it
with linear constraints (``MPCSettings.dy_max``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flexctl.control.linear_mpc import AffineModel

__all__ = ["ServoModel"]


def _vec(x: float | list[float], n: int = 6) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(n, float(v)) if v.ndim == 0 else v.reshape(n).copy()


@dataclass(frozen=True)
class ServoModel:
    """Per-joint first-order lag plus rate limit, discretised at ``period_s``.

    Attributes
    ----------
    a : ndarray (n,)
        ``exp(-T / tau)``.
    rate : ndarray (n,)
        Rate limit (rad/s).
    period_s : float
    """

    a: np.ndarray
    rate: np.ndarray
    period_s: float

    @classmethod
    def from_params(cls, time_constant_s, rate_limit_deg_s, period_s: float, n: int = 6) -> "ServoModel":
        """From the time constant (s) and rate limit (deg/s), scalars or one per joint."""
        tau = _vec(time_constant_s, n)
        return cls(np.exp(-period_s / tau), np.radians(_vec(rate_limit_deg_s, n)), float(period_s))

    @property
    def n(self) -> int:
        return int(self.a.size)

    def step(self, x: np.ndarray, u: np.ndarray, bias: np.ndarray | float = 0.0) -> np.ndarray:
        """One period of the model from ``x`` under set point ``u`` (rad), rate limit included."""
        dx = (1.0 - self.a) * (np.asarray(u) + bias - x)
        lim = self.rate * self.period_s
        return x + np.clip(dx, -lim, lim)

    @cached_property
    def _affine(self) -> AffineModel:
        n, a = self.n, self.a
        A = np.zeros((2 * n, 2 * n))
        A[:n, :n] = np.diag(a)
        A[:n, n:] = np.diag(1.0 - a)
        A[n:, n:] = np.eye(n)
        B = np.zeros((2 * n, n))
        B[:n] = np.diag(1.0 - a)
        C = np.hstack([np.eye(n), np.zeros((n, n))])
        return AffineModel(A, B, np.zeros(2 * n), C)

    def at(self, state: np.ndarray) -> AffineModel:
        """The affine sample model on ``s = [x, b]`` (2n,); the same at every state (and object)."""
        return self._affine

    @staticmethod
    def state(x: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """The model state ``[x, b]`` (2n,) of :meth:`at`."""
        return np.concatenate([x, bias])

    @property
    def max_move(self) -> np.ndarray:
        """The rate limit as the largest move per period (n,), rad."""
        return self.rate * self.period_s
