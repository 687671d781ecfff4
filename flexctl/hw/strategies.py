"""Bench strategies: what set point each joint's servo gets every period.

``pd``
    The paper's PD strategy on the bench: the target goes straight to the servo,
    whose own position loop is the bottom layer (docs/control.md: ``theta_set = q_d``). The
    sensors are logged but not fed back.

``hierarchical``
    An MPC per joint over the servo model of the config (first-order lag, rate limit),
    condensed with :func:`flexctl.control.linear_mpc.condense` and solved by the core
    Clarabel wrapper. Cost over ``np`` steps::

        sum_m  q (x(m) - r)^2  +  s (x(m) - x(m-1))^2      +  sum_{m<nc} R (u(m) - u(m-1))^2

    subject to the joint limits on ``u`` and the model's rate limit on the predicted
    motion ``|x(m) - x(m-1)| <= rate T`` (linear constraints, so the linear model stays
    valid). The speed term ``s`` makes the plan decelerate before the target: the
    servo's unmodelled inertia then has little speed left to overshoot with. Sensor
    feedback enters as an input bias ``b`` (``x+ = a x + (1-a)(u + b)``) learned while
    the model is at rest, which removes calibration error and gravity sag (offset-free
    tracking); during motion the model runs open loop, because there the measurement
    differs from the first-order model mainly by the unmodelled lag, not by a bias.
    Two refinements for servos with a deadband (both off unless configured): with
    ``bias_rest_measured_deg_s`` the bias also waits until the *measured* joint has stopped
    (its speed over :data:`REST_WINDOW` periods), so it does not wind up while the servo,
    late behind the model, is still creeping into place; and when the target changes the
    bias restarts from its persistent part ``b_slow += bias_carry * (bias - b_slow)``
    (``bias_carry`` 1 keeps it all): what the deadband left at the last rest depends on the
    way the joint came, and the next move usually comes from the other side.
    A failed solve holds the previous set point and is counted (never a silent guess).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexctl.config.hw import BenchMPCConfig
from flexctl.control.linear_mpc import AffineModel, MPCProblem, condense, qp_data
from flexctl.core.qp import solve_qp
from flexctl.hw.servo import ServoModel

__all__ = ["PDStrategy", "HierarchicalStrategy", "make_strategy", "REST_WINDOW"]

#: Periods over which the measured joint speed is taken for ``bias_rest_measured_deg_s``.
REST_WINDOW = 5


class PDStrategy:
    """Target as set point; the servo's own loop does the rest."""

    name = "pd"
    extra_columns: tuple[str, ...] = ()

    def reset(self, q0: np.ndarray) -> None:
        """Nothing to initialise."""

    def update(self, target: np.ndarray, q_est: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Set points (rad) for this period."""
        return np.array(target, dtype=float)

    def applied(self, u: np.ndarray) -> None:
        """The set points actually sent (after limits and the serial budget)."""

    def extras(self) -> list[float]:
        return []

    @property
    def failures(self) -> int:
        return 0


@dataclass
class HierarchicalStrategy:
    """MPC over the servo model with a sensor-learned input bias (see module docstring).

    Parameters
    ----------
    model : ServoModel
    cfg : BenchMPCConfig
    lower, upper : ndarray (6,)
        Joint limits (rad) for the set points.
    """

    model: ServoModel
    cfg: BenchMPCConfig
    lower: np.ndarray
    upper: np.ndarray
    x: np.ndarray = field(default_factory=lambda: np.zeros(6))
    bias: np.ndarray = field(default_factory=lambda: np.zeros(6))
    u_prev: np.ndarray = field(default_factory=lambda: np.zeros(6))
    failures: int = 0
    last_ok: bool = True
    name: str = "hierarchical"
    extra_columns: tuple[str, ...] = tuple(f"bias_deg_j{j}" for j in range(1, 7)) + ("mpc_ok",)

    def __post_init__(self) -> None:
        a = self.model.a
        A, B, C = np.diag(a), np.diag(1.0 - a), np.eye(6)
        n_p, n_c = self.cfg.np_, self.cfg.nc
        self._pred = condense(AffineModel(A, B, np.zeros(6), C), n_p, n_c)
        # A is diagonal, so the affine response to c is elementwise: f(c) = f(1) * c
        self._f1 = condense(AffineModel(A, B, np.ones(6), C), n_p, n_c).f
        self._prob = MPCProblem(q_weight=np.full(6, self.cfg.q_weight),
                                r_weight=np.full(6, self.cfg.r_weight),
                                u_lo=self.lower, u_hi=self.upper)
        ny = 6 * n_p
        self._D = np.eye(ny) - np.eye(ny, k=-6)
        self._G = self._D @ self._pred.Fu
        self._GtG = self._G.T @ self._G
        self._lb = np.tile(self.lower, n_c)
        self._ub = np.tile(self.upper, n_c)
        self._rate = np.tile(self.model.rate * self.model.period_s, n_p)
        self._x_prev = self.x.copy()
        self._bias_slow = np.zeros(6)
        self._target: np.ndarray | None = None
        self._q_hist = [self.x.copy()] * (REST_WINDOW + 1)

    def reset(self, q0: np.ndarray) -> None:
        """Start at rest at ``q0`` (rad) with no bias."""
        self.x = np.array(q0, dtype=float)
        self._x_prev = self.x.copy()
        self.bias = np.zeros(6)
        self.u_prev = self.x.copy()
        self._bias_slow = np.zeros(6)
        self._target = None
        self._q_hist = [self.x.copy()] * (REST_WINDOW + 1)

    def _learn_bias(self, q_est: np.ndarray, measured: np.ndarray) -> None:
        speed = np.abs(self.x - self._x_prev) / self.model.period_s
        rest = measured & (speed < np.radians(self.cfg.bias_rest_deg_s))
        self._q_hist = self._q_hist[1:] + [q_est.copy()]
        if self.cfg.bias_rest_measured_deg_s is not None:
            moving = np.abs(self._q_hist[-1] - self._q_hist[0]) / (REST_WINDOW * self.model.period_s)
            rest &= moving < np.radians(self.cfg.bias_rest_measured_deg_s)
        innov = np.where(rest, q_est - self.x, 0.0)
        lim = np.radians(self.cfg.bias_limit_deg)
        self.bias = np.clip(self.bias + self.cfg.bias_gain * innov, -lim, lim)

    def update(self, target: np.ndarray, q_est: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Set points (rad): the first move of the MPC plan."""
        target = np.asarray(target, dtype=float)
        if self._target is not None and np.any(target != self._target):
            # a new target: keep only the persistent part of the bias (see module docstring)
            self._bias_slow += self.cfg.bias_carry * (self.bias - self._bias_slow)
            self.bias = self._bias_slow.copy()
        self._target = target.copy()
        self._learn_bias(np.asarray(q_est, dtype=float), np.asarray(measured, dtype=bool))
        n_p, n_c = self.cfg.np_, self.cfg.nc
        x0 = self.x
        pred = self._pred
        f = self._f1 * np.tile((1.0 - self.model.a) * self.bias, n_p)
        pred_b = type(pred)(pred.Fx, pred.Fu, f, pred.np_, pred.nc, pred.ny, pred.nu)
        ref = np.tile(np.clip(np.asarray(target, dtype=float), self.lower, self.upper), (n_p, 1))
        P, q = qp_data(pred_b, x0, ref, self.u_prev, self._prob)
        free = self._D @ (pred.Fx @ x0 + f)
        free[:6] -= x0
        s = self.cfg.speed_weight
        if s > 0.0:
            P = P + 2.0 * s * self._GtG
            q = q + 2.0 * s * (self._G.T @ free)
        res = solve_qp(P, q, self._G, -self._rate - free, self._rate - free, self._lb, self._ub)
        self.last_ok = res.ok
        if not res.ok:
            self.failures += 1
            return self.u_prev.copy()
        return res.x.reshape(n_c, 6)[0].copy()

    def applied(self, u: np.ndarray) -> None:
        """Advance the model with the set points actually sent."""
        self.u_prev = np.array(u, dtype=float)
        self._x_prev = self.x
        self.x = self.model.step(self.x, self.u_prev, self.bias)

    def extras(self) -> list[float]:
        return [*np.degrees(self.bias).tolist(), 1.0 if self.last_ok else 0.0]


def make_strategy(name: str, model: ServoModel, cfg: BenchMPCConfig, lower: np.ndarray,
                  upper: np.ndarray) -> PDStrategy | HierarchicalStrategy:
    """The strategy called ``name`` ("pd" or "hierarchical")."""
    if name == "pd":
        return PDStrategy()
    if name == "hierarchical":
        return HierarchicalStrategy(model, cfg, np.asarray(lower, float), np.asarray(upper, float))
    raise ValueError(f"unknown strategy {name!r}; expected 'pd' or 'hierarchical'")
