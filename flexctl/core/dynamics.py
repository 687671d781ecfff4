"""Rigid-body dynamics of the link side: ``H(q) q'' + C(q, q') q' + G(q)`` (paper eq. 2a).

Everything is expressed in the base frame and vectorised over the links: the
outward recursion of the Newton-Euler algorithm is a cumulative sum of per-link
terms (angular velocity and acceleration of a revolute chain add up along it),
and the inward recursion is a reverse cumulative sum of forces and moments. So a
6-link arm costs a fixed, small number of numpy calls, batched over any leading
shape.

Motor (rotor) inertia is NOT part of these terms: it belongs to the motor
equation ``J theta'' + K (theta - q) = tau`` only (docs/model.md; the Robotics
Toolbox's ``inertia()`` adds it to H, a double-counting trap).
"""

from __future__ import annotations

import numpy as np

from flexctl.core.kinematics import joint_axes, link_transforms
from flexctl.core.robot import RobotModel

__all__ = ["Dynamics"]


_I1 = [1, 2, 0]
_I2 = [2, 0, 1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (fewer numpy calls than np.cross for small arrays)."""
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


def _revcumsum(x: np.ndarray, axis: int) -> np.ndarray:
    """Reverse cumulative sum: out[i] = sum_{k >= i} x[k] along ``axis``."""
    return np.flip(np.cumsum(np.flip(x, axis), axis=axis), axis)


class Dynamics:
    """Link-side rigid-body terms of a :class:`RobotModel`.

    Parameters
    ----------
    model : RobotModel
        Needs ``mass``, ``com``, ``inertia`` and ``gravity``.

    Notes
    -----
    ``rnea(q, qd, qdd)`` returns the inverse dynamics ``H qdd + C qd + G``;
    ``mass_matrix(q)`` is ``H(q)`` (composite form ``sum_i m_i Jv_i' Jv_i +
    Jw_i' I_i Jw_i``), ``bias(q, qd)`` is ``C(q, qd) qd + G(q)`` and
    ``gravity(q)`` is ``G(q)``. :meth:`mass_and_bias` returns both H and the bias
    from one shared kinematics pass (the plant's hot path).
    """

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        n = model.n
        self.n = n
        self._mass = model.mass.copy()
        self._com = model.com.copy()
        self._inertia = model.inertia.copy()
        self._g = model.gravity.copy()
        # lower-triangular mask: link i is moved by joints j <= i
        # sqrt(m_i) on rows i and the lower-triangular mask (link i is moved by joints j <= i)
        self._mask_m = (np.tril(np.ones((n, n))) * np.sqrt(self._mass)[:, None])[..., None]
        j, k = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        self._mjk = (np.maximum(j, k), j, k)

    # -- shared kinematics -------------------------------------------------------------
    def _kin(self, q: np.ndarray):
        T = link_transforms(self.model, q)
        z, p = joint_axes(self.model, T)  # (..., n, 3): joint i's axis and a point on it; it moves link i
        R = T[..., 1:, :3, :3]  # link frames i = 1..n
        c = T[..., 1:, :3, 3] + (R @ self._com[:, :, None])[..., 0]  # COM positions (..., n, 3)
        Ib = R @ self._inertia @ np.swapaxes(R, -1, -2)  # (..., n, 3, 3) COM inertia, base frame
        return z, p, c, Ib

    def _rnea(self, z, p, c, Ib, qd, qdd, g) -> np.ndarray:
        zq = z * qd[..., None]
        w = np.cumsum(zq, axis=-2)  # angular velocity of link i (revolute chain: a sum)
        wdot = np.cumsum(z * qdd[..., None] + _cross(w, zq), axis=-2)  # (w_{i-1} x z_i qd_i = w_i x zq_i)
        # lever arms: r_i = p_{i+1} - p_i (fixed on link i; last one unused) and rc_i = c_i - p_i
        r = np.zeros_like(p)
        r[..., :-1, :] = p[..., 1:, :] - p[..., :-1, :]
        V = np.stack([r, c - p], axis=-3)  # (..., 2, n, 3)
        acc = _cross(wdot[..., None, :, :], V) + _cross(w[..., None, :, :], _cross(w[..., None, :, :], V))
        # a(p_1) = -g (gravity as a base acceleration); a(p_i) = a(p_1) + sum_{k<i} acc_r[k]
        a_p = np.cumsum(acc[..., 0, :, :], axis=-2) - acc[..., 0, :, :] - g
        f = self._mass[:, None] * (a_p + acc[..., 1, :, :])
        IW = Ib @ np.stack([w, wdot], axis=-1)  # (..., n, 3, 2)
        mom = IW[..., 1] + _cross(w, IW[..., 0]) + _cross(c, f)
        FN = _revcumsum(np.stack([f, mom], axis=-3), axis=-2)  # sums over links i >= j
        return np.sum(z * (FN[..., 1, :, :] - _cross(p, FN[..., 0, :, :])), axis=-1)

    def _mass_from_kin(self, z, p, c, Ib) -> np.ndarray:
        n = self.n
        # translational part: sum_i m_i Jv_i' Jv_i with Jv[i, j] = z_j x (c_i - p_j), j <= i
        Jv = _cross(z[..., None, :, :], c[..., :, None, :] - p[..., None, :, :]) * self._mask_m
        Y = np.swapaxes(Jv, -3, -2).reshape(Jv.shape[:-3] + (n, 3 * n))
        H = Y @ np.swapaxes(Y, -1, -2)
        # rotational part: z_j' (sum_{i >= max(j, k)} I_i) z_k
        cumI = _revcumsum(Ib, axis=-3)  # (..., n, 3, 3)
        zz = z[..., None, :, :]
        G = (zz @ cumI) @ np.swapaxes(zz, -1, -2)  # (..., m, j, k)
        H = H + G[..., self._mjk[0], self._mjk[1], self._mjk[2]]
        return 0.5 * (H + np.swapaxes(H, -1, -2))

    # -- public API --------------------------------------------------------------------
    def rnea(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, *, gravity: bool = True) -> np.ndarray:
        """Inverse dynamics ``H(q) qdd + C(q, qd) qd + G(q)`` (N m), shape (..., n)."""
        q = np.asarray(q, dtype=float)
        qd = np.broadcast_to(np.asarray(qd, dtype=float), q.shape)
        qdd = np.broadcast_to(np.asarray(qdd, dtype=float), q.shape)
        g = self._g if gravity else np.zeros(3)
        return self._rnea(*self._kin(q), qd, qdd, g)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Link inertia matrix ``H(q)`` (kg m^2), shape (..., n, n); symmetric positive definite."""
        return self._mass_from_kin(*self._kin(np.asarray(q, dtype=float)))

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``C(q, qd) qd + G(q)`` (N m), shape (..., n)."""
        q = np.asarray(q, dtype=float)
        return self.rnea(q, qd, np.zeros_like(q))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Gravity torque ``G(q)`` (N m), shape (..., n)."""
        q = np.asarray(q, dtype=float)
        return self.rnea(q, np.zeros_like(q), np.zeros_like(q))

    def mass_and_bias(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H(q), C(q, qd) qd + G(q))`` from one kinematics pass."""
        q = np.asarray(q, dtype=float)
        qd = np.broadcast_to(np.asarray(qd, dtype=float), q.shape)
        kin = self._kin(q)
        return self._mass_from_kin(*kin), self._rnea(*kin, qd, np.zeros_like(q), self._g)

    def potential_energy(self, q: np.ndarray) -> np.ndarray:
        """Gravitational potential energy ``-sum m_i g . c_i`` (J), shape (...)."""
        _, _, c, _ = self._kin(np.asarray(q, dtype=float))
        return -np.einsum("...ik,i,k->...", c, self._mass, self._g)

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Link kinetic energy ``1/2 qd' H qd`` (J), shape (...)."""
        H = self.mass_matrix(q)
        qd = np.asarray(qd, dtype=float)
        return 0.5 * np.einsum("...i,...ij,...j->...", qd, H, qd)
