"""The LeArm bench's servo model: the prediction model of the bench MPC (docs/hardware.md).

First order (the default, ``motor_lag_s`` and ``dead_time_s`` zero): each joint's hobby
servo is a first-order lag towards its set point plus a rate limit, discretised at the
bench period ``T``::

    x(k+1) = x + clip((1 - a) (u + b - x), +-rate T),      a = exp(-T / tau)

with ``u`` the set point and ``b`` an input bias (servo calibration error, gravity sag)
that the bench strategy learns from the sensors. For the MPC the bias is a state that
does not change over the horizon, so the linear part is one constant affine sample model
on ``s = [x, b]`` (:meth:`ServoModel.at`, the contract of
:class:`flexctl.control.mpc.SetpointMPC`'s prediction models)::

    s(k+1) = [[diag a, diag(1 - a)], [0, I]] s(k) + [[diag(1 - a)], [0]] u(k),   y = x

With what ``flexctl hw identify`` measures (``motor_lag_s`` L > 0, ``dead_time_s``) the
model is the identified servo itself: the position loop drives a velocity through the
motor/load lag, ``x' = v``, ``L v' = (u_in + b - x) / tau - v``, discretised exactly
(zero-order hold over T), and the set point reaches the servo the dead time plus half a
period late (the board ramps a move over one period: it takes effect at the ramp's
middle), ``D`` whole periods and a fraction ``f``: in period ``k`` the servo gets
``u(k - D - 1)`` for the first ``f T`` and ``u(k - D)`` after, both discretised exactly.
The state is then ``s = [x, v, b, u(k-1), .., u(k-Dmax)]``; the model is still constant
and affine.

The rate limit is not in the affine model; the MPC keeps the predicted motion within it
with linear constraints (``MPCSettings.dy_max``, leaving out the first moves of a dead
time, which no decision reaches); :meth:`ServoModel.advance` (the estimator's open-loop
model) clips the motion of each period to it. The identified deadband (``deadband``) is
not in the dynamics either; the bench strategy's landing simulates it
(:mod:`flexctl.hw.landing`), and with the landing and the rest steps off its estimator
uses it for the share of the input bias that depends on the way a joint came
(:class:`flexctl.hw.strategies.BiasEstimator`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.linalg import expm

from flexctl.control.linear_mpc import AffineModel, MixedLimit

__all__ = ["ServoModel"]


def _vec(x: float | list[float], n: int = 6) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(n, float(v)) if v.ndim == 0 else v.reshape(n).copy()


@dataclass(frozen=True)
class ServoModel:
    """Per-joint servo model discretised at ``period_s`` (module docstring).

    Attributes
    ----------
    a : ndarray (n,)
        ``exp(-T / tau)``.
    rate : ndarray (n,)
        Rate limit (rad/s).
    period_s : float
    lag_s : ndarray (n,)
        Motor/load velocity lag L (s); 0 = first order.
    delay : ndarray (n,) of int
        Whole periods between a set point and its effect (0 = none).
    frac : ndarray (n,)
        The rest of the delay as a fraction of a period, in [0, 1): in period ``k`` the
        servo gets ``u(k - D - 1)`` for the first ``frac T`` and ``u(k - D)`` after.
    deadband : ndarray (n,)
        The servo's deadband (rad): it stops up to this short of its command; 0 = none.
    backlash : ndarray (n,)
        The play between servo output and link (rad), 0 = rigid; only the landing
        (:mod:`flexctl.hw.landing`) simulates it.
    """

    a: np.ndarray
    rate: np.ndarray
    period_s: float
    lag_s: np.ndarray = field(default_factory=lambda: np.zeros(6))
    delay: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=int))
    deadband: np.ndarray = field(default_factory=lambda: np.zeros(6))
    frac: np.ndarray = field(default_factory=lambda: np.zeros(6))
    backlash: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @classmethod
    def from_params(cls, time_constant_s, rate_limit_deg_s, period_s: float, n: int = 6, *,
                    motor_lag_s=0.0, dead_time_s=0.0, deadband_deg=0.0, backlash_deg=0.0) -> "ServoModel":
        """From time constant (s), rate limit (deg/s), lag (s), dead time (s), deadband and play (deg); scalars or per joint.

        A positive dead time counts with half a period for the board's ramp (the set point
        takes effect at its middle), split into whole periods and a fraction; no dead time
        means none (the first-order model of the config).
        """
        tau = _vec(time_constant_s, n)
        dead = _vec(dead_time_s, n)
        periods = np.where(dead > 0.0, (dead + 0.5 * period_s) / period_s, 0.0)
        periods = np.where(np.abs(periods - np.rint(periods)) < 1e-9, np.rint(periods), periods)
        delay = np.floor(periods).astype(int)
        return cls(np.exp(-period_s / tau), np.radians(_vec(rate_limit_deg_s, n)), float(period_s),
                   _vec(motor_lag_s, n), delay, np.radians(_vec(deadband_deg, n)), periods - delay,
                   np.radians(_vec(backlash_deg, n)))

    @property
    def n(self) -> int:
        return int(self.a.size)

    @property
    def first_order(self) -> bool:
        """True without lag and delay: the state is ``[x, b]``."""
        return not (np.any(self.lag_s > 0.0) or np.any(self.delay > 0) or np.any(self.frac > 0.0))

    @property
    def gain(self) -> np.ndarray:
        """The position loop's gain ``1 / tau`` (n,), 1/s."""
        return -np.log(self.a) / self.period_s

    @property
    def max_move(self) -> np.ndarray:
        """The rate limit as the largest move per period (n,), rad."""
        return self.rate * self.period_s

    def step(self, x: np.ndarray, u: np.ndarray, bias: np.ndarray | float = 0.0) -> np.ndarray:
        """One period of the first-order model from ``x`` under set point ``u`` (rad), rate limit included."""
        dx = (1.0 - self.a) * (np.asarray(u) + bias - x)
        lim = self.rate * self.period_s
        return x + np.clip(dx, -lim, lim)

    # --- the dynamic state z: x, then (not first order) v and the queue u(k-1) .. u(k-Dmax) -------
    @cached_property
    def _dmax(self) -> int:
        return int((self.delay + (self.frac > 0.0)).max()) if self.delay.size else 0

    @cached_property
    def _zoh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per joint ``[x, v]+ = Ad [x, v] + Bn u_new + Bo u_old``: Ad (n, 2, 2), Bn, Bo (n, 2).

        ``u_old`` acts over the first ``frac T`` of the period, ``u_new`` over the rest
        (``Bn + Bo`` is the whole period's input matrix).
        """
        n, T = self.n, self.period_s
        Ad, Bn, Bo = np.zeros((n, 2, 2)), np.zeros((n, 2)), np.zeros((n, 2))
        for j in range(n):
            L, a, f, g = self.lag_s[j], self.a[j], self.frac[j], self.gain[j]
            if L <= 0.0:
                Ad[j, 0, 0], Bn[j, 0] = a, 1.0 - np.exp(-g * (1.0 - f) * T)
                Bo[j, 0] = 1.0 - a - Bn[j, 0]
                continue
            M = np.zeros((3, 3))
            M[0, 1] = 1.0
            M[1, 0], M[1, 1], M[1, 2] = -g / L, -1.0 / L, g / L
            E = expm(M * T)
            Ad[j], Bn[j] = E[:2, :2], expm(M * (1.0 - f) * T)[:2, 2]
            Bo[j] = E[:2, 2] - Bn[j]
        return Ad, Bn, Bo

    def initial(self, q0: np.ndarray) -> np.ndarray:
        """The dynamic state at rest at ``q0`` (rad), set point ``q0`` held."""
        q0 = np.array(q0, dtype=float)
        if self.first_order:
            return q0
        return np.concatenate([q0, np.zeros(self.n), np.tile(q0, self._dmax)])

    def position(self, z: np.ndarray) -> np.ndarray:
        """The joint angles (n,) of a dynamic state."""
        return z[:self.n]

    def _input(self, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The set points the servo gets this period: ``u(k - D)`` and (fraction) ``u(k - D - 1)``."""
        n = self.n
        queue = np.vstack([u, z[2 * n:].reshape(self._dmax, n)])  # u(k), u(k-1), ..
        new = np.array([queue[d, j] for j, d in enumerate(self.delay)])
        old = np.array([queue[d + 1, j] if f > 0.0 else queue[d, j] for j, (d, f) in enumerate(zip(self.delay, self.frac))])
        return new, old

    def advance(self, z: np.ndarray, u: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """One period from dynamic state ``z`` under set point ``u`` (rad) with input bias ``bias``."""
        u = np.asarray(u, dtype=float)
        if self.first_order:
            return self.step(z, u, bias)
        n = self.n
        x, v = z[:n], z[n:2 * n]
        Ad, Bn, Bo = self._zoh
        new, old = self._input(z, u)
        x1 = Ad[:, 0, 0] * x + Ad[:, 0, 1] * v + Bn[:, 0] * (new + bias) + Bo[:, 0] * (old + bias)
        v1 = Ad[:, 1, 0] * x + Ad[:, 1, 1] * v + Bn[:, 1] * (new + bias) + Bo[:, 1] * (old + bias)
        lim = self.max_move
        dx = np.clip(x1 - x, -lim, lim)
        v1 = np.where(dx != x1 - x, np.clip(v1, -self.rate, self.rate), v1)
        queue = np.concatenate([u, z[2 * n:-n] if self._dmax > 1 else np.zeros(0)]) if self._dmax else np.zeros(0)
        return np.concatenate([x + dx, v1, queue])

    def state(self, z: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """The MPC state of :meth:`at`: ``[x, b]`` (first order) or ``[x, v, b, queue]``."""
        n = self.n
        if self.first_order:
            return np.concatenate([z, bias])
        return np.concatenate([z[:2 * n], bias, z[2 * n:]])

    @cached_property
    def _affine(self) -> AffineModel:
        n, a = self.n, self.a
        if self.first_order:
            A = np.zeros((2 * n, 2 * n))
            A[:n, :n] = np.diag(a)
            A[:n, n:] = np.diag(1.0 - a)
            A[n:, n:] = np.eye(n)
            B = np.zeros((2 * n, n))
            B[:n] = np.diag(1.0 - a)
            C = np.hstack([np.eye(n), np.zeros((n, n))])
            return AffineModel(A, B, np.zeros(2 * n), C)
        D = self._dmax
        N = n * (3 + D)
        A, B = np.zeros((N, N)), np.zeros((N, n))
        Ad, Bn, Bo = self._zoh
        X, V, Bi, Q = 0, n, 2 * n, 3 * n  # offsets of x, v, b, queue
        for j in range(n):
            for r, row in ((0, X + j), (1, V + j)):
                A[row, X + j], A[row, V + j] = Ad[j, r, 0], Ad[j, r, 1]
                A[row, Bi + j] = Bn[j, r] + Bo[j, r]  # the bias adds to the input
                d = int(self.delay[j])
                if d == 0:
                    B[row, j] = Bn[j, r]
                else:
                    A[row, Q + (d - 1) * n + j] = Bn[j, r]
                if self.frac[j] > 0.0:  # u(k - d - 1) over the period's first part
                    A[row, Q + d * n + j] += Bo[j, r]
        A[Bi:Bi + n, Bi:Bi + n] = np.eye(n)
        if D:
            B[Q:Q + n] = np.eye(n)  # u(k) enters the queue
            for i in range(1, D):
                A[Q + i * n:Q + (i + 1) * n, Q + (i - 1) * n:Q + i * n] = np.eye(n)
        C = np.zeros((n, N))
        C[:, :n] = np.eye(n)
        return AffineModel(A, B, np.zeros(N), C)

    def drive_limit(self) -> MixedLimit:
        """The servo's error kept inside its rate limit: ``|u_in(m) + b - x(m)| <= rate / gain``.

        ``u_in(m)`` is the set point the servo gets in period ``m`` (``u(m - D)``, from the
        state's queue for a dead time; the fraction's older set point is not counted): a
        position loop whose drive ``gain * error`` stays below its rate limit never
        saturates, so the linear model holds along the whole plan.
        """
        n = self.n
        N = self.at(np.zeros(0)).A.shape[0]
        E, F = np.zeros((n, N)), np.zeros((n, n))
        for j in range(n):
            E[j, j] = -1.0
            if self.first_order:
                E[j, n + j], F[j, j] = 1.0, 1.0
                continue
            E[j, 2 * n + j] = 1.0
            d = int(self.delay[j])
            if d == 0:
                F[j, j] = 1.0
            else:
                E[j, 3 * n + (d - 1) * n + j] = 1.0
        return MixedLimit(E, F, self.rate / self.gain)

    def at(self, state: np.ndarray) -> AffineModel:
        """The affine sample model on the MPC state; the same at every state (and the same object)."""
        return self._affine
