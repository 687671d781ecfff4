"""Numeric robot model: DH geometry, link inertia and joint drives, SI units throughout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RobotModel", "inertia_matrix"]


def inertia_matrix(values: np.ndarray) -> np.ndarray:
    """3x3 inertia tensor from [Ixx, Iyy, Izz] or [Ixx, Iyy, Izz, Ixy, Iyz, Ixz] (kg m^2)."""
    v = np.asarray(values, dtype=float)
    xx, yy, zz = v[:3]
    xy, yz, xz = (v[3:6] if v.size == 6 else np.zeros(3))
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A serial arm of revolute joints, possibly with elastic joints (docs/model.md).

    Attributes
    ----------
    name : str
    convention : {"standard", "modified"}
        DH convention of ``alpha``, ``a``, ``d`` (see :mod:`flexctl.core.kinematics`).
    alpha, a, d, offset : ndarray, shape (n,)
        DH twist (rad), length (m), offset (m) and joint-angle offset (rad):
        the DH angle is ``theta_i = q_i + offset_i``.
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

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.alpha.size)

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
        n = dh.shape[0]
        if convention not in ("standard", "modified"):
            raise ValueError(f"convention must be 'standard' or 'modified', got {convention!r}")

        def vec(x: np.ndarray | None, default: float = 0.0) -> np.ndarray:
            return np.full(n, default) if x is None else np.asarray(x, dtype=float).reshape(n).copy()

        inert = np.zeros((n, 3, 3)) if inertia is None else np.asarray(inertia, dtype=float).reshape(n, 3, 3)
        return cls(
            name=name,
            convention=convention,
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
