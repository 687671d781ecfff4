"""The simulated arm as a changed copy of the robot model (docs/model.md, "Plant versus model").

Pure model arithmetic, no config: :func:`perturbed_model` scales stiffness, link
inertia and rotor inertia, adds friction and spring damping, and merges a payload
into the last link with :func:`add_point_mass`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flexctl.core.robot import RobotModel

__all__ = ["perturbed_model", "add_point_mass", "per_joint"]


def per_joint(value: float | np.ndarray | list, n: int, name: str = "value") -> np.ndarray:
    """A scalar or an (n,) sequence as an (n,) float array."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or {n} values, got shape {a.shape}")
    return a.copy()


def add_point_mass(model: RobotModel, mass_kg: float, point_m: np.ndarray | None = None) -> RobotModel:
    """``model`` with a point mass merged into its last link.

    Parameters
    ----------
    model : RobotModel
    mass_kg : float
        Mass added (kg). Negative values remove a point mass added before at the same
        point (the merged mass, first and second moments are linear in it); the
        last link's mass must stay > 0 then.
    point_m : ndarray, shape (3,), optional
        Where, in the last link frame (m); default its origin (the terminal point of
        :func:`flexctl.core.kinematics.fk`).

    Returns
    -------
    RobotModel
        New mass, centre of mass and inertia about the new centre of mass of the last
        link (parallel-axis theorem); everything else unchanged.
    """
    p = np.zeros(3) if point_m is None else np.asarray(point_m, dtype=float).reshape(3)
    i = model.n - 1
    m0, c0, I0 = float(model.mass[i]), model.com[i], model.inertia[i]
    m1 = m0 + float(mass_kg)
    if m1 <= 0 and mass_kg != 0:
        raise ValueError(f"payload change of {mass_kg} kg leaves link {i + 1} with mass {m1} kg")
    if mass_kg == 0:
        return model
    c1 = (m0 * c0 + mass_kg * p) / m1

    def shift(m: float, d: np.ndarray) -> np.ndarray:  # point-mass inertia about c1
        return m * (float(d @ d) * np.eye(3) - np.outer(d, d))

    I1 = I0 + shift(m0, c0 - c1) + shift(mass_kg, p - c1)
    mass, com, inertia = model.mass.copy(), model.com.copy(), model.inertia.copy()
    mass[i], com[i], inertia[i] = m1, c1, 0.5 * (I1 + I1.T)
    return dataclasses.replace(model, mass=mass, com=com, inertia=inertia)


def perturbed_model(
    model: RobotModel,
    *,
    stiffness_scale: float | np.ndarray = 1.0,
    link_mass_scale: float | np.ndarray = 1.0,
    motor_inertia_scale: float | np.ndarray = 1.0,
    viscous_friction_nm_s_rad: float | np.ndarray = 0.0,
    spring_damping_nm_s_rad: float | np.ndarray = 0.0,
    payload_kg: float = 0.0,
) -> RobotModel:
    """The robot model of the simulated arm.

    Parameters
    ----------
    model : RobotModel
        The nominal robot (must carry stiffness).
    stiffness_scale, link_mass_scale, motor_inertia_scale : float or ndarray (n,)
        Multiply ``K``, each link's mass and COM inertia tensor (COM positions kept),
        and ``J``.
    viscous_friction_nm_s_rad, spring_damping_nm_s_rad : float or ndarray (n,)
        Added to the model's viscous link friction and spring damping.
    payload_kg : float
        Point mass at the terminal point (:func:`add_point_mass`).

    Returns
    -------
    RobotModel
        ``model`` itself when nothing changes, else a new model.
    """
    n = model.n
    ks = per_joint(stiffness_scale, n, "stiffness_scale")
    ms = per_joint(link_mass_scale, n, "link_mass_scale")
    js = per_joint(motor_inertia_scale, n, "motor_inertia_scale")
    fr = per_joint(viscous_friction_nm_s_rad, n, "viscous_friction_nm_s_rad")
    sd = per_joint(spring_damping_nm_s_rad, n, "spring_damping_nm_s_rad")
    for name, v in (("stiffness_scale", ks), ("link_mass_scale", ms), ("motor_inertia_scale", js)):
        if np.any(v <= 0) or not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: every factor must be finite and > 0, got {v.tolist()}")
    if np.all(ks == 1) and np.all(ms == 1) and np.all(js == 1) and not fr.any() and not sd.any() \
            and payload_kg == 0:
        return model
    out = dataclasses.replace(
        model,
        stiffness=None if model.stiffness is None else model.stiffness * ks,
        mass=model.mass * ms,
        inertia=model.inertia * ms[:, None, None],
        motor_inertia=model.motor_inertia * js,
        friction=model.friction + fr,
        spring_damping=model.spring_damping + sd,
    )
    return add_point_mass(out, payload_kg)
