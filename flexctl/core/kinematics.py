"""Batched forward kinematics, geometric Jacobian and position IK for serial arms.

Each joint is ``A_i = P_i Rot(k_i, theta_i) Q_i`` (:mod:`flexctl.core.robot`): a URDF joint
has ``P`` = its origin, ``k`` = its axis and ``Q = I``; the DH conventions are that form too:

Standard DH (frame i at the far end of link i, joint i turns about z_{i-1})::

    A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

Modified (Craig) DH (frame i at joint i, joint i turns about z_i)::

    A_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)

with ``theta_i = q_i + offset_i``. Frame 0 is the base; the last frame gives the terminal
point. Arrays are batched over any leading shape:
``q`` is (..., n) in rad, positions are in m.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from flexctl.core.robot import RobotModel

__all__ = [
    "joint_basis",
    "link_transforms",
    "fk",
    "joint_axes",
    "jacobian",
    "IKResult",
    "ik_position",
]


@lru_cache(maxsize=32)
def joint_basis(model: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Constants of the joint transforms: ``(C0, C1, C2, ax, pt)``.

    ``A_i = C0_i + cos(theta_i) C1_i + sin(theta_i) C2_i`` (each (n, 4, 4)): with the joint form
    ``A_i = P_i Rot(k_i, theta_i) Q_i`` of :mod:`flexctl.core.robot` and Rodrigues' formula
    ``Rot(k, t) = k k' + cos t (I - k k') + sin t [k]x`` every entry is affine in (cos, sin).
    ``ax`` and ``pt`` (n, 3) are joint i's axis direction and a point on it (the joint origin) in
    frame i-1. For DH rows every product here multiplies by exact 0 and 1, so the basis equals
    the closed-form DH basis exactly.
    """
    n = model.n
    C0, C1, C2 = np.zeros((n, 4, 4)), np.zeros((n, 4, 4)), np.zeros((n, 4, 4))
    for i in range(n):
        k = model.axis[i]
        kk = np.outer(k, k)
        B0, B1, B2 = np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4))
        B0[:3, :3], B0[3, 3] = kk, 1.0
        B1[:3, :3] = np.eye(3) - kk
        B2[:3, :3] = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]]
        for C, B in ((C0, B0), (C1, B1), (C2, B2)):
            C[i] = model.origin[i] @ B @ model.post[i]
    ax = np.einsum("nij,nj->ni", model.origin[:, :3, :3], model.axis)
    pt = model.origin[:, :3, 3].copy()
    for M in (C0, C1, C2, ax, pt):
        M.setflags(write=False)
    return C0, C1, C2, ax, pt


def _dh_matrices(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Per-joint homogeneous transforms A_i, shape (..., n, 4, 4)."""
    th = q + model.offset
    C0, C1, C2 = joint_basis(model)[:3]
    return C0 + np.cos(th)[..., None, None] * C1 + np.sin(th)[..., None, None] * C2


def link_transforms(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Base-frame poses of frames 0..n.

    Parameters
    ----------
    model : RobotModel
    q : ndarray, shape (..., n)
        Joint angles (rad).

    Returns
    -------
    ndarray, shape (..., n + 1, 4, 4)
        ``T[..., 0]`` is the base (identity), ``T[..., i]`` frame i.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != model.n:
        raise ValueError(f"q has {q.shape[-1]} joints, model {model.name} has {model.n}")
    A = _dh_matrices(model, q)
    T = np.empty(q.shape[:-1] + (model.n + 1, 4, 4))
    T[..., 0, :, :] = np.eye(4)
    for i in range(model.n):
        T[..., i + 1, :, :] = T[..., i, :, :] @ A[..., i, :, :]
    return T


def fk(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and rotation of the last frame: shapes (..., 3) and (..., 3, 3)."""
    T = link_transforms(model, q)[..., -1, :, :]
    return T[..., :3, 3], T[..., :3, :3]


def joint_axes(model: RobotModel, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint axis directions and points on them, from :func:`link_transforms` output.

    Returns
    -------
    z, p : ndarray, shape (..., n, 3)
        Unit axis of joint i and a point on it (the joint origin), base frame. Standard DH:
        z and origin of frame i-1; modified DH: of frame i.
    """
    _, _, _, ax, pt = joint_basis(model)
    R = T[..., :-1, :3, :3]
    return (R @ ax[:, :, None])[..., 0], (R @ pt[:, :, None])[..., 0] + T[..., :-1, :3, 3]


def jacobian(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Geometric Jacobian of the last frame's origin, base frame.

    Returns
    -------
    ndarray, shape (..., 6, n)
        Rows 0-2 linear velocity (m/s per rad/s), rows 3-5 angular velocity.
    """
    T = link_transforms(model, q)
    z, p = joint_axes(model, T)
    o_end = T[..., -1, :3, 3]
    r = o_end[..., None, :] - p
    lin = np.cross(z, r)
    return np.concatenate([np.swapaxes(lin, -1, -2), np.swapaxes(z, -1, -2)], axis=-2)


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`ik_position`.

    Attributes
    ----------
    q : ndarray, shape (n,)
        Joint angles (rad); the best found even when ``success`` is False.
    success : bool
        Residual below tolerance and inside the joint limits.
    residual_m : float
        ``|fk(q) - target|`` (m).
    iterations : int
    reason : str
        Why it failed (empty on success).
    """

    q: np.ndarray
    success: bool
    residual_m: float
    iterations: int
    reason: str = ""
    target_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_dict(self) -> dict:
        return {
            "q_rad": self.q.tolist(),
            "q_deg": np.degrees(self.q).tolist(),
            "success": self.success,
            "residual_mm": self.residual_m * 1e3,
            "iterations": self.iterations,
            "reason": self.reason,
            "target_mm": (self.target_m * 1e3).tolist(),
        }


def ik_position(
    model: RobotModel,
    target_m: np.ndarray,
    q0: np.ndarray | None = None,
    *,
    joints: tuple[int, ...] | list[int] | None = None,
    tol_m: float = 1e-8,
    max_iter: int = 200,
    damping: float = 1e-3,
    restarts: int = 8,
    rng: np.random.Generator | None = None,
    respect_limits: bool = True,
) -> IKResult:
    """Position-only inverse kinematics by damped least squares (Levenberg-Marquardt).

    Joints not in ``joints`` are held at ``q0``. The damping adapts (raised when a
    step does not reduce the error, lowered when it does), so it converges
    quadratically near a regular solution and stays stable near singularities.
    When the first attempt fails, up to ``restarts`` random starts inside the
    joint limits are tried (``rng`` required for that; without it only ``q0``).

    Parameters
    ----------
    model : RobotModel
    target_m : ndarray, shape (3,)
        Target position of the last frame's origin (m).
    q0 : ndarray, shape (n,), optional
        Start (and value of held joints); zeros by default.
    joints : sequence of int, optional
        0-based indices of the joints to move; default all.
    tol_m : float
        Success threshold on the position residual.
    respect_limits : bool
        Reject solutions outside ``model.limits`` (clamping during iteration).

    Returns
    -------
    IKResult
        Never raises for an unreachable point: ``success`` is False with a reason.
    """
    target = np.asarray(target_m, dtype=float).reshape(3)
    q_start = np.zeros(model.n) if q0 is None else np.asarray(q0, dtype=float).reshape(model.n).copy()
    idx = np.arange(model.n) if joints is None else np.asarray(sorted(set(joints)), dtype=int)
    if idx.size == 0 or idx.min() < 0 or idx.max() >= model.n:
        raise ValueError(f"joints must be indices in 0..{model.n - 1}, got {joints}")
    lo, hi = model.limits[idx, 0], model.limits[idx, 1]

    def attempt(q: np.ndarray) -> tuple[np.ndarray, float, int]:
        lam = damping
        p, _ = fk(model, q)
        err = target - p
        e2 = float(err @ err)
        it = 0
        for it in range(1, max_iter + 1):
            if e2 <= tol_m * tol_m:
                break
            Jv = jacobian(model, q)[:3, idx]
            JJt = Jv @ Jv.T
            dq = Jv.T @ np.linalg.solve(JJt + lam * lam * np.eye(3), err)
            q_new = q.copy()
            q_new[idx] += dq
            if respect_limits:
                q_new[idx] = np.clip(q_new[idx], lo, hi)
            p_new, _ = fk(model, q_new)
            err_new = target - p_new
            e2_new = float(err_new @ err_new)
            if e2_new < e2:
                q, err, e2 = q_new, err_new, e2_new
                lam = max(lam * 0.3, 1e-9)
            else:
                lam *= 4.0
                if lam > 1e3:
                    break
        return q, float(np.sqrt(e2)), it

    best_q, best_r, total_it = attempt(q_start)
    tries = 0
    while best_r > tol_m and rng is not None and tries < restarts:
        q_try = q_start.copy()
        q_try[idx] = rng.uniform(lo, hi)
        q, r, it = attempt(q_try)
        total_it += it
        tries += 1
        if r < best_r:
            best_q, best_r = q, r
    ok = best_r <= tol_m
    reason = "" if ok else (
        f"no joint solution within {tol_m * 1e3:.3g} mm: best residual {best_r * 1e3:.4g} mm "
        f"after {1 + tries} start(s); the point is probably out of reach"
        + (" or outside the joint limits" if respect_limits else ""))
    return IKResult(best_q, ok, best_r, total_it, reason, target)
