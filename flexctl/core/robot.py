"""Numeric robot model: serial-chain geometry, link inertia and joint drives, SI units throughout.

Every joint is a revolute joint written as ``A_i = P_i Rot(k_i, theta_i) Q_i`` with constant
homogeneous transforms ``P_i`` (the joint origin in the previous link frame), ``Q_i`` (from the
joint frame to the link frame) and a unit axis ``k_i`` in the joint frame; ``theta_i = q_i +
offset_i``. Both DH conventions are this form (:func:`dh_chain`); a URDF chain is the form with
``Q_i = I`` (``P_i`` from ``origin xyz rpy``, ``k_i`` from ``axis``), the last ``Q_n`` the fixed
joints up to the tip link.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RobotModel", "inertia_matrix", "dh_chain", "rot_x", "rot_z", "transl", "rpy_matrix", "pose_matrix", "matrix_rpy", "combine_bodies"]


def inertia_matrix(values: np.ndarray) -> np.ndarray:
    """3x3 inertia tensor from [Ixx, Iyy, Izz] or [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] (kg m^2)."""
    v = np.asarray(values, dtype=float)
    xx, yy, zz = v[:3]
    xy, yz, xz = (v[3:6] if v.size == 6 else np.zeros(3))
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def rot_x(t: float) -> np.ndarray:
    """Homogeneous rotation about x by ``t`` rad, (4, 4)."""
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def rot_z(t: float) -> np.ndarray:
    """Homogeneous rotation about z by ``t`` rad, (4, 4)."""
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])


def transl(x: float, y: float, z: float) -> np.ndarray:
    """Homogeneous translation (m), (4, 4)."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: ``Rz(yaw) Ry(pitch) Rx(roll)``, (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def pose_matrix(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """Homogeneous transform of a URDF ``<origin xyz rpy>``: translation, then ``rpy_matrix``, (4, 4)."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = np.asarray(xyz, dtype=float).reshape(3)
    return T


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad) with ``rpy_matrix(matrix_rpy(R)) == R`` for a rotation ``R`` (3, 3).

    Pitch is taken in [-pi/2, pi/2]; at pitch = +-pi/2 (gimbal lock) yaw is set to 0.
    """
    R = np.asarray(R, dtype=float)
    cp = float(np.hypot(R[0, 0], R[1, 0]))
    pitch = float(np.arctan2(-R[2, 0], cp))
    if cp > 1e-12:
        return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])
    # R = Ry(+-pi/2) Rx(roll): R[0,1] = +-sin(roll), R[1,1] = cos(roll)
    return np.array([np.arctan2(np.sign(-R[2, 0]) * R[0, 1], R[1, 1]), pitch, 0.0])


def combine_bodies(mass: np.ndarray, com: np.ndarray, inertia: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """One rigid body from several in the same frame: total mass, COM and inertia about that COM.

    Parameters
    ----------
    mass : ndarray, shape (k,)
        Masses (kg).
    com : ndarray, shape (k, 3)
        Centres of mass (m).
    inertia : ndarray, shape (k, 3, 3)
        Inertia of each body about its own COM (kg m^2), same frame.

    Returns
    -------
    (float, ndarray (3,), ndarray (3, 3))
        Parallel-axis theorem; the COM is the origin when the total mass is 0.
    """
    m = np.asarray(mass, dtype=float).reshape(-1)
    c = np.asarray(com, dtype=float).reshape(-1, 3)
    inertia = np.asarray(inertia, dtype=float).reshape(-1, 3, 3)
    total = float(m.sum())
    centre = (m @ c) / total if total > 0 else np.zeros(3)
    d = c - centre
    shift = m[:, None, None] * (np.einsum("ki,ki->k", d, d)[:, None, None] * np.eye(3) - np.einsum("ki,kj->kij", d, d))
    out = (inertia + shift).sum(axis=0)
    return total, centre, 0.5 * (out + out.T)


def dh_chain(convention: str, dh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DH rows as the general joint form: ``(P, k, Q)`` with shapes (n, 4, 4), (n, 3), (n, 4, 4).

    standard: ``A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``, so ``P = I``, ``k = z``, ``Q = Tz Tx Rx``;
    modified: ``A_i = Rx(alpha) Tx(a) Rz(theta) Tz(d) = Rx(alpha) Tx(a) Tz(d) Rz(theta)``, so
    ``P = Rx Tx Tz``, ``k = z``, ``Q = I``. ``dh`` is (n, 3) of (alpha rad, a m, d m).
    """
    dh = np.asarray(dh, dtype=float).reshape(-1, 3)
    n = dh.shape[0]
    P, Q = np.tile(np.eye(4), (n, 1, 1)), np.tile(np.eye(4), (n, 1, 1))
    for i, (alpha, a, d) in enumerate(dh):
        fixed = transl(0, 0, d) @ transl(a, 0, 0) @ rot_x(alpha) if convention == "standard" \
            else rot_x(alpha) @ transl(a, 0, 0) @ transl(0, 0, d)
        (Q if convention == "standard" else P)[i] = fixed
    return P, np.tile([0.0, 0.0, 1.0], (n, 1)), Q


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A serial arm of revolute joints, possibly with elastic joints (docs/model.md).

    Attributes
    ----------
    name : str
    convention : {"standard", "modified", "general"}
        How the chain was written: DH (``alpha``, ``a``, ``d``, see :mod:`flexctl.core.kinematics`)
        or a general chain (URDF); the numbers the code uses are ``origin``, ``axis``, ``post``.
    alpha, a, d : ndarray, shape (n,)
        DH twist (rad), length (m), offset (m); NaN for a general chain.
    offset : ndarray, shape (n,)
        Joint-angle offset (rad): the joint turns by ``theta_i = q_i + offset_i``.
    limits : ndarray, shape (n, 2)
        Joint limits (rad).
    mass : ndarray, shape (n,)
        Link masses (kg).
    com : ndarray, shape (n, 3)
        Centre of mass of link i in frame i (m).
    inertia : ndarray, shape (n, 3, 3)
        Inertia about the COM in frame i (kg m^2).
    motor_inertia : ndarray, shape (n,)
        Rotor inertia reflected to the link side, ``J_i = Jm_i G_i^2`` (kg m^2).
        It enters the motor equation only, never ``H(q)``.
    stiffness : ndarray, shape (n,) or None
        Joint spring stiffness ``K_i`` (N m/rad); None for a kinematics-only model.
    spring_damping, friction : ndarray, shape (n,)
        Spring damping (N m s/rad, acts on ``theta' - q'``) and viscous link friction.
    gravity : ndarray, shape (3,)
        Gravity acceleration in the base frame (m/s^2).
    origin, axis, post : ndarray, shapes (n, 4, 4), (n, 3), (n, 4, 4)
        The joint form ``A_i = origin_i Rot(axis_i, theta_i) post_i`` (module docstring); link
        i's frame (the one ``com`` and ``inertia`` are given in) is the frame after ``post_i``.
    """

    name: str
    convention: str
    alpha: np.ndarray
    a: np.ndarray
    d: np.ndarray
    offset: np.ndarray
    limits: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    motor_inertia: np.ndarray
    stiffness: np.ndarray | None
    spring_damping: np.ndarray
    friction: np.ndarray
    gravity: np.ndarray
    origin: np.ndarray
    axis: np.ndarray
    post: np.ndarray

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.axis.shape[0])

    @property
    def has_dynamics(self) -> bool:
        """True when the model carries what the flexible-joint plant needs."""
        return self.stiffness is not None and bool(np.all(self.motor_inertia > 0))

    @classmethod
    def from_params(
        cls,
        name: str,
        convention: str,
        dh: np.ndarray,
        *,
        offset: np.ndarray | None = None,
        limits: np.ndarray | None = None,
        mass: np.ndarray | None = None,
        com: np.ndarray | None = None,
        inertia: np.ndarray | None = None,
        motor_inertia: np.ndarray | None = None,
        stiffness: np.ndarray | None = None,
        spring_damping: np.ndarray | None = None,
        friction: np.ndarray | None = None,
        gravity: np.ndarray | None = None,
    ) -> "RobotModel":
        """Build a model from arrays; ``dh`` is (n, 3) of (alpha rad, a m, d m)."""
        dh = np.asarray(dh, dtype=float).reshape(-1, 3)
        if convention not in ("standard", "modified"):
            raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")
        return cls.from_chain(name, *dh_chain(convention, dh), convention=convention, dh=dh, offset=offset,
                              limits=limits, mass=mass, com=com, inertia=inertia, motor_inertia=motor_inertia,
                              stiffness=stiffness, spring_damping=spring_damping, friction=friction,
                              gravity=gravity)

    @classmethod
    def from_chain(
        cls,
        name: str,
        origin: np.ndarray,
        axis: np.ndarray,
        post: np.ndarray | None = None,
        *,
        convention: str = "general",
        dh: np.ndarray | None = None,
        offset: np.ndarray | None = None,
        limits: np.ndarray | None = None,
        mass: np.ndarray | None = None,
        com: np.ndarray | None = None,
        inertia: np.ndarray | None = None,
        motor_inertia: np.ndarray | None = None,
        stiffness: np.ndarray | None = None,
        spring_damping: np.ndarray | None = None,
        friction: np.ndarray | None = None,
        gravity: np.ndarray | None = None,
    ) -> "RobotModel":
        """Build a model from the general joint form (``origin`` (n, 4, 4), unit ``axis`` (n, 3),
        ``post`` (n, 4, 4), default identities); the other arrays as in :meth:`from_params`."""
        origin = np.asarray(origin, dtype=float).reshape(-1, 4, 4).copy()
        n = origin.shape[0]
        axis = np.asarray(axis, dtype=float).reshape(n, 3).copy()
        if not np.allclose(np.linalg.norm(axis, axis=1), 1.0, rtol=0, atol=1e-9):
            raise ValueError(f"joint axes must be unit vectors, got norms {np.linalg.norm(axis, axis=1).tolist()}")
        post = np.tile(np.eye(4), (n, 1, 1)) if post is None else np.asarray(post, dtype=float).reshape(n, 4, 4).copy()
        dh = np.full((n, 3), np.nan) if dh is None else np.asarray(dh, dtype=float).reshape(n, 3)

        def vec(x: np.ndarray | None, default: float = 0.0) -> np.ndarray:
            return np.full(n, default) if x is None else np.asarray(x, dtype=float).reshape(n).copy()

        inert = np.zeros((n, 3, 3)) if inertia is None else np.asarray(inertia, dtype=float).reshape(n, 3, 3)
        return cls(
            name=name,
            convention=convention,
            origin=origin,
            axis=axis,
            post=post,
            alpha=dh[:, 0].copy(),
            a=dh[:, 1].copy(),
            d=dh[:, 2].copy(),
            offset=vec(offset),
            limits=(np.tile([-np.pi, np.pi], (n, 1)) if limits is None
                    else np.asarray(limits, dtype=float).reshape(n, 2).copy()),
            mass=vec(mass),
            com=np.zeros((n, 3)) if com is None else np.asarray(com, dtype=float).reshape(n, 3).copy(),
            inertia=inert.copy(),
            motor_inertia=vec(motor_inertia),
            stiffness=None if stiffness is None else vec(stiffness),
            spring_damping=vec(spring_damping),
            friction=vec(friction),
            gravity=np.array([0.0, 0.0, -9.81]) if gravity is None else np.asarray(gravity, dtype=float).reshape(3).copy(),
        )
