"""Robot model schema (``configs/robots/*.yaml``): kinematics, inertia, drives, joints."""

import math
from typing import Annotated, Literal

import numpy as np

from pydantic import Field, model_validator

from flexctl.config.base import Finite, NonNegativeFinite, PositiveFinite, StrictModel, Vec3
from flexctl.core.robot import RobotModel, inertia_matrix

__all__ = ["JointConfig", "RobotConfig"]


class JointConfig(StrictModel):
    """One joint and the link it moves (DH row, inertial data, drive).

    DH columns follow ``RobotConfig.dh_convention``: for ``standard`` the row is
    (alpha_i, a_i, d_i) of frame i; for ``modified`` (Craig) it is (alpha_{i-1},
    a_{i-1}, d_i). The joint variable enters as ``theta_i = q_i + offset``.
    """

    alpha_deg: Finite
    a_m: Finite
    d_m: Finite
    offset_deg: Finite = 0.0
    limits_deg: Annotated[list[Finite], Field(min_length=2, max_length=2)] = [-180.0, 180.0]
    mass_kg: NonNegativeFinite = 0.0
    com_m: Vec3 = [0.0, 0.0, 0.0]
    inertia_kg_m2: Annotated[list[Finite], Field(
        min_length=3, max_length=6,
        description="About the centre of mass in the link frame: [Ixx, Iyy, Izz] or "
                    "[Ixx, Iyy, Izz, Ixy, Iyz, Ixz]")] = [0.0, 0.0, 0.0]
    motor_inertia_kg_m2: NonNegativeFinite = 0.0
    gear_ratio: Annotated[float, Field(ge=-1e6, le=1e6, allow_inf_nan=False)] = 1.0
    stiffness_nm_rad: PositiveFinite | None = Field(
        None, description="Joint spring stiffness K_i; null for a rigid joint (not supported by "
                          "the flexible-joint plant)")
    spring_damping_nms_rad: NonNegativeFinite = 0.0
    viscous_friction_nms_rad: NonNegativeFinite = 0.0

    @model_validator(mode="after")
    def _check(self) -> "JointConfig":
        lo, hi = self.limits_deg
        if not lo < hi:
            raise ValueError(f"limits_deg must be [low, high] with low < high, got {self.limits_deg}")
        if len(self.inertia_kg_m2) not in (3, 6):
            raise ValueError("inertia_kg_m2 must have 3 (diagonal) or 6 (with products) entries, "
                             f"got {len(self.inertia_kg_m2)}")
        tensor = inertia_matrix(self.inertia_kg_m2)
        moments = np.linalg.eigvalsh(tensor)
        if moments.min() < -1e-9 * max(1.0, float(np.abs(moments).max())):
            raise ValueError("inertia_kg_m2 must describe a physical inertia tensor (positive "
                             f"semi-definite: principal moments >= 0), got principal moments "
                             f"{[float(f'{m:.6g}') for m in moments]} kg m^2")
        if self.gear_ratio == 0:
            raise ValueError("gear_ratio must not be 0 (the motor would not move the joint)")
        return self


class RobotConfig(StrictModel):
    """A serial arm with revolute, possibly flexible joints."""

    name: Annotated[str, Field(min_length=1, max_length=64)]
    description: Annotated[str, Field(max_length=4096)] = ""
    dh_convention: Literal["standard", "modified"]
    gravity_m_s2: Vec3 = [0.0, 0.0, -9.81]
    joints: Annotated[list[JointConfig], Field(min_length=1, max_length=12)]
    sources: Annotated[dict[str, str], Field(max_length=100)] = Field(default_factory=dict,
                                    description="Where each parameter comes from (free text).")

    def to_model(self) -> RobotModel:
        """The numeric model (SI units, radians) used by the core."""
        js = self.joints
        stiff = [j.stiffness_nm_rad for j in js]
        return RobotModel.from_params(
            self.name,
            self.dh_convention,
            np.array([[math.radians(j.alpha_deg), j.a_m, j.d_m] for j in js]),
            offset=np.radians([j.offset_deg for j in js]),
            limits=np.radians([j.limits_deg for j in js]),
            mass=np.array([j.mass_kg for j in js]),
            com=np.array([j.com_m for j in js]),
            inertia=np.array([inertia_matrix(j.inertia_kg_m2) for j in js]),
            motor_inertia=np.array([j.motor_inertia_kg_m2 * j.gear_ratio ** 2 for j in js]),
            stiffness=None if any(k is None for k in stiff) else np.array(stiff),
            spring_damping=np.array([j.spring_damping_nms_rad for j in js]),
            friction=np.array([j.viscous_friction_nms_rad for j in js]),
            gravity=np.array(self.gravity_m_s2),
        )
