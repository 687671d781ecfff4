"""Rigid-body dynamics of the link side: ``H(q) q'' + C(q, q') q' + G(q)`` (paper eq. 2a).

Everything is expressed in the base frame: the outward recursion of the
Newton-Euler algorithm sums per-link terms (angular velocity and acceleration of
a revolute chain add up along it), and the inward recursion sums forces and
moments from the tip. The loops run compiled (:mod:`flexctl.core.kernels`),
batched over any leading shape.

Motor (rotor) inertia is NOT part of these terms: it belongs to the motor
equation ``J theta'' + K (theta - q) = tau`` only (docs/model.md; the Robotics
Toolbox's ``inertia()`` adds it to H, a double-counting trap).
"""

from __future__ import annotations

import numpy as np

from flexctl.core.kernels import rigid_body_terms
from flexctl.core.kinematics import joint_basis, link_transforms
from flexctl.core.robot import RobotModel

__all__ = ["Dynamics"]


def _plain(x: np.ndarray) -> np.ndarray:
    """``x`` as a C-contiguous writeable float array (one array type: one compiled kernel signature)."""
    return x if x.flags.c_contiguous and x.flags.writeable else x.copy()


class Dynamics:
    """Link-side rigid-body terms of a :class:`RobotModel`.

    Parameters
    ----------
    model : RobotModel
        Needs ``mass``, ``com``, ``inertia`` and ``gravity``.

    Notes
    -----
    ``rnea(q, qd, qdd)`` returns the inverse dynamics ``H qdd + C qd + G``
    (Newton-Euler in the base frame: the outward recursion sums the joint rates
    along the chain, the inward one the link forces and moments);
    ``mass_matrix(q)`` is ``H(q)`` (composite form ``sum_i m_i Jv_i' Jv_i +
    Jw_i' I_i Jw_i``), ``bias(q, qd)`` is ``C(q, qd) qd + G(q)`` and
    ``gravity(q)`` is ``G(q)``. :meth:`mass_and_bias` returns both H and the bias
    from one shared kinematics pass (the plant's hot path). All of them run the
    compiled loop :func:`flexctl.core.kernels.rigid_body_terms`, batched over any
    leading shape.
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.n = model.n
        self._mass = np.ascontiguousarray(model.mass, dtype=float)
        self._com = np.ascontiguousarray(model.com, dtype=float)
        self._inertia = np.ascontiguousarray(model.inertia, dtype=float)
        self._g = np.ascontiguousarray(model.gravity, dtype=float)
        self._no_g = np.zeros(3)
        self._basis = tuple(np.ascontiguousarray(C) for C in joint_basis(model))
        self._offset = np.ascontiguousarray(model.offset, dtype=float)
        C0, C1, C2, ax, pt = self._basis
        self.kernel_args = (self._g, C0, C1, C2, self._offset, ax, pt, self._mass, self._com, self._inertia)
        """The arm's arguments of the compiled loops that evaluate it (``g, C0, C1, C2, offset, ax, pt,
        mass, com, inertia``, in the order of :func:`flexctl.core.kernels.rigid_body_terms` after ``g``)."""

    def _terms(self, q: np.ndarray, qd, qdd, g: np.ndarray, want_h: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(H, H qdd + C qd + G)`` with shapes (..., n, n), (..., n); ``qd``/``qdd`` None = zero."""
        q = np.asarray(q, dtype=float)
        n = self.n
        if q.shape[-1] != n:
            raise ValueError(f"q has {q.shape[-1]} joints, model {self.model.name} has {n}")
        lead = q.shape[:-1]
        q2 = _plain(q.reshape(-1, n))
        zero = None

        def flat(x):
            nonlocal zero
            if x is None:
                if zero is None:
                    zero = np.zeros_like(q2)
                return zero
            x = np.asarray(x, dtype=float)
            if x.shape != q.shape:
                x = np.broadcast_to(x, q.shape)
            return _plain(x.reshape(-1, n))

        C0, C1, C2, ax, pt = self._basis
        H, tau = rigid_body_terms(q2, flat(qd), flat(qdd), g, want_h, C0, C1, C2, self._offset,
                                  ax, pt, self._mass, self._com, self._inertia)
        return H.reshape(lead + (n, n)), tau.reshape(lead + (n,))

    # -- public API --------------------------------------------------------------------
    def rnea(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, *, gravity: bool = True) -> np.ndarray:
        """Inverse dynamics ``H(q) qdd + C(q, qd) qd + G(q)`` (N m), shape (..., n)."""
        return self._terms(q, qd, qdd, self._g if gravity else self._no_g, False)[1]

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Link inertia matrix ``H(q)`` (kg m^2), shape (..., n, n); symmetric positive definite."""
        return self._terms(q, None, None, self._no_g, True)[0]

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``C(q, qd) qd + G(q)`` (N m), shape (..., n)."""
        return self._terms(q, qd, None, self._g, False)[1]

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque ``G(q)`` (N m), shape (..., n)."""
        return self._terms(q, None, None, self._g, False)[1]

    def mass_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H(q), C(q, qd) qd + G(q))`` from one kinematics pass."""
        return self._terms(q, qd, None, self._g, True)

    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """Gravitational potential energy ``-sum m_i g . c_i`` (J), shape (...)."""
        T = link_transforms(self.model, np.asarray(q, dtype=float))
        c = T[..., 1:, :3, 3] + (T[..., 1:, :3, :3] @ self._com[:, :, None])[..., 0]  # COM positions (..., n, 3)
        return -np.einsum("...ik,i,k->...", c, self._mass, self._g)

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Link kinetic energy ``1/2 qd' H qd`` (J), shape (...)."""
        H = self.mass_matrix(q)
        qd = np.asarray(qd, dtype=float)
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, H, qd)
