"""The flexible-joint plant (paper eq. 1-2, docs/model.md)::

    H(q) q'' + C(q, q') q' + G(q) + F q' + Fc tanh(q'/v_c) = K (theta - q) + D (theta' - q') + tau_ext
    J theta''                                              = tau - K (theta - q) - D (theta' - q')

``q`` link angles, ``theta`` motor angles (link side of the gears), ``tau`` motor
torque, ``K`` joint stiffness, ``J`` reflected rotor inertia, ``D`` optional spring
damping and ``F`` optional viscous link friction (both zero in the paper's model).
``Fc`` is an optional smoothed Coulomb link friction and ``tau_ext`` an external
torque on the links (both zero unless a simulated plant sets them; the controllers'
models never do).

The state vector is ``s = [q, theta, q', theta']`` (4n,), SI units.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from flexctl.core.dynamics import Dynamics
from flexctl.core.robot import RobotModel

__all__ = ["FlexibleJointPlant", "split_state", "join_state"]


def split_state(s: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(q, theta, qd, thetad)`` views of a state of shape (..., 4n)."""
    return s[..., :n], s[..., n:2 * n], s[..., 2 * n:3 * n], s[..., 3 * n:]


def join_state(q: np.ndarray, theta: np.ndarray, qd: np.ndarray, thetad: np.ndarray) -> np.ndarray:
    """Stack ``(q, theta, qd, thetad)`` into a state of shape (..., 4n)."""
    return np.concatenate([q, theta, qd, thetad], axis=-1)


@dataclass(frozen=True)
class _Linear:
    """Constant matrices of the spring/damping coupling, for x = [q, theta], v = [qd, thetad]."""

    S: np.ndarray  # (2n, 2n) stiffness coupling
    Dm: np.ndarray  # (2n, 2n) damping coupling (spring damping + link friction)


class FlexibleJointPlant:
    """Flexible-joint arm dynamics built from a :class:`RobotModel`.

    Parameters
    ----------
    model : RobotModel
        Must carry inertial data, ``motor_inertia`` (J, > 0) and ``stiffness`` (K).
    coulomb_nm : ndarray, shape (n,), optional
        Coulomb link friction ``Fc`` (N m), default none.
    coulomb_velocity_rad_s : float
        Smoothing velocity ``v_c`` of ``Fc tanh(q' / v_c)`` (rad/s).

    Attributes
    ----------
    tau_ext : ndarray, shape (n,)
        External link torque (N m) acting now; zero. A run that applies one works on
        its own :meth:`copy` (see :mod:`flexctl.sim.disturbances`).
    """

    def __init__(self, model: RobotModel, *, coulomb_nm: np.ndarray | None = None,
                 coulomb_velocity_rad_s: float = 1.0e-3) -> None:
        if not model.has_dynamics:
            raise ValueError(f"robot {model.name!r} has no flexible-joint dynamics "
                             "(needs stiffness and motor inertia on every joint)")
        self.model = model
        self.n = model.n
        self.dyn = Dynamics(model)
        self.J = model.motor_inertia.copy()
        self.K = model.stiffness.copy()
        self.Dsp = model.spring_damping.copy()
        self.Fr = model.friction.copy()
        K, Dsp, Fr = np.diag(self.K), np.diag(self.Dsp), np.diag(self.Fr)
        self.lin = _Linear(S=np.block([[K, -K], [-K, K]]),
                           Dm=np.block([[Dsp + Fr, -Dsp], [-Dsp, Dsp]]))
        self.coulomb = np.zeros(self.n) if coulomb_nm is None else np.asarray(coulomb_nm, float).reshape(self.n)
        if coulomb_velocity_rad_s <= 0:
            raise ValueError(f"coulomb_velocity_rad_s must be > 0, got {coulomb_velocity_rad_s}")
        self.coulomb_velocity_rad_s = float(coulomb_velocity_rad_s)
        self.tau_ext = np.zeros(self.n)

    def copy(self) -> "FlexibleJointPlant":
        """A copy whose ``tau_ext`` and ``dyn`` can be changed without touching this plant."""
        other = copy.copy(self)
        other.tau_ext = self.tau_ext.copy()
        return other

    # -- pointwise dynamics (reference right-hand side) --------------------------------
    def mass_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link inertia ``H(q)`` (..., n, n) and every nonlinear link-side term ``b`` (..., n).

        ``b = C(q, q') q' + G(q)`` for the model arm; this is the one place where a
        plant adds further nonlinear link-side torques (so that the integrator, the
        reference right-hand side and any plant variant agree): the smoothed Coulomb
        friction ``Fc tanh(q' / v_c)`` and ``-tau_ext``. Linear terms (springs,
        viscous friction, spring damping) are in :attr:`lin`.
        """
        H, b = self.dyn.mass_and_bias(q, qd)
        if self.coulomb.any():
            b = b + self.coulomb * np.tanh(np.asarray(qd, dtype=float) / self.coulomb_velocity_rad_s)
        if self.tau_ext.any():
            b = b - self.tau_ext
        return H, b

    def accelerations(self, s: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link and motor accelerations ``(q'', theta'')`` at state ``s`` (4n,) under ``tau`` (n,)."""
        q, th, qd, thd = split_state(s, self.n)
        H, b = self.mass_and_bias(q, qd)
        spring = self.K * (th - q) + self.Dsp * (thd - qd)
        qdd = np.linalg.solve(H, spring - b - self.Fr * qd)
        thdd = (tau - spring) / self.J
        return qdd, thdd

    def rhs(self, s: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``ds/dt`` (4n,) for a constant torque ``tau``; usable with ``solve_ivp``."""
        qdd, thdd = self.accelerations(s, tau)
        return np.concatenate([s[2 * self.n:], qdd, thdd])

    # -- states and invariants ---------------------------------------------------------
    def equilibrium(self, q: np.ndarray) -> np.ndarray:
        """At rest at ``q`` with the springs at static equilibrium: ``theta = q + K^-1 G(q)``."""
        q = np.asarray(q, dtype=float).reshape(self.n)
        th = q + self.dyn.gravity(q) / self.K
        z = np.zeros(self.n)
        return join_state(q, th, z, z)

    def energy(self, s: np.ndarray) -> np.ndarray:
        """Total energy (J): link and rotor kinetic + gravity + spring, shape (...)."""
        q, th, qd, thd = split_state(np.asarray(s, dtype=float), self.n)
        kin = self.dyn.kinetic_energy(q, qd) + 0.5 * np.sum(self.J * thd ** 2, axis=-1)
        spring = 0.5 * np.sum(self.K * (th - q) ** 2, axis=-1)
        return kin + self.dyn.potential_energy(q) + spring

    def natural_frequencies(self, q: np.ndarray) -> np.ndarray:
        """Undamped spring-mode frequencies (rad/s) at ``q`` (motor free), ascending, shape (n,)."""
        H = self.dyn.mass_matrix(np.asarray(q, dtype=float))
        M = np.block([[H, np.zeros((self.n, self.n))], [np.zeros((self.n, self.n)), np.diag(self.J)]])
        L = np.linalg.cholesky(M)
        Li = np.linalg.inv(L)
        w2 = np.linalg.eigvalsh(Li @ self.lin.S @ Li.T)
        return np.sqrt(np.clip(w2[self.n:], 0.0, None))
