"""Robot model schema (``configs/robots/*.yaml``): kinematics, inertia, drives, joints.

A joint is written either as a DH row (``alpha_deg``, ``a_m``, ``d_m`` with the file's
``dh_convention``) or in the general form a URDF uses (``origin_xyz_m``, ``origin_rpy_rad``,
``axis``; a robot file that names a URDF is expanded into that form by
:mod:`flexctl.config.urdf`). docs/model.md describes both.
"""

import math
from typing import Annotated, Literal

import numpy as np

from pydantic import Field, model_serializer, model_validator

from flexctl.config.base import Finite, NonNegativeFinite, PositiveFinite, StrictModel, Vec3
from flexctl.core.robot import RobotModel, inertia_matrix, pose_matrix

__all__ = ["JointConfig", "RobotConfig", "UrdfRecord"]

_GENERAL = ("origin_xyz_m", "origin_rpy_rad", "axis")
_DH = ("alpha_deg", "a_m", "d_m")


class JointConfig(StrictModel):
    """One joint and the link it moves (geometry, inertial data, drive).

    DH columns follow ``RobotConfig.dh_convention``: for ``standard`` the row is
    (alpha_i, a_i, d_i) of frame i; for ``modified`` (Craig) it is (alpha_{i-1},
    a_{i-1}, d_i). Without ``dh_convention`` the joint is ``origin_xyz_m`` /
    ``origin_rpy_rad`` (the joint frame in the previous link frame, URDF ``<origin>``)
    followed by a rotation about ``axis``; ``post_xyz_m`` / ``post_rpy_rad`` place the
    link frame in the joint frame (used for the last joint: the tip link). The joint
    variable enters as ``theta_i = q_i + offset``.
    """

    name: Annotated[str, Field(max_length=128)] = ""
    alpha_deg: Finite | None = None
    a_m: Finite | None = None
    d_m: Finite | None = None
    origin_xyz_m: Vec3 | None = None
    origin_rpy_rad: Vec3 | None = None
    axis: Vec3 | None = None
    post_xyz_m: Vec3 | None = None
    post_rpy_rad: Vec3 | None = None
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
        if self.axis is not None and not np.linalg.norm(self.axis) > 1e-9:
            raise ValueError(f"axis must be a non-zero direction, got {self.axis}")
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # the keys of the form not used (None) and an empty name are left out: a DH file dumps as before
        out = handler(self)
        for key in ("name", *_DH, *_GENERAL, "post_xyz_m", "post_rpy_rad"):
            if out.get(key) in (None, ""):
                out.pop(key, None)
        return out

    @property
    def is_dh(self) -> bool:
        """True for a DH row, False for the general (URDF) form."""
        return self.alpha_deg is not None or self.a_m is not None or self.d_m is not None


class UrdfRecord(StrictModel):
    """Where a robot's chain came from when it was read from a URDF (set by the importer)."""

    path: Annotated[str, Field(max_length=4096)]
    sha256: Annotated[str, Field(max_length=64)]
    robot: Annotated[str, Field(max_length=256)] = ""
    base_link: Annotated[str, Field(max_length=256)]
    tip_link: Annotated[str, Field(max_length=256)]
    notes: Annotated[list[Annotated[str, Field(max_length=1024)]], Field(max_length=200)] = Field(
        default_factory=list, description="Fixed joints merged and off-chain joints locked.")


class RobotConfig(StrictModel):
    """A serial arm with revolute, possibly flexible joints."""

    name: Annotated[str, Field(min_length=1, max_length=64)]
    description: Annotated[str, Field(max_length=4096)] = ""
    dh_convention: Literal["standard", "modified"] | None = Field(
        None, description="DH convention of the joints' alpha_deg/a_m/d_m; omit for joints in the "
                          "general form (origin_xyz_m, origin_rpy_rad, axis)")
    gravity_m_s2: Vec3 = [0.0, 0.0, -9.81]
    joints: Annotated[list[JointConfig], Field(min_length=1, max_length=12)]
    sources: Annotated[dict[str, str], Field(max_length=100)] = Field(default_factory=dict,
                                    description="Where each parameter comes from (free text).")
    from_urdf: UrdfRecord | None = None

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        out = handler(self)
        for key in ("dh_convention", "from_urdf"):
            if out.get(key) is None:
                out.pop(key, None)
        return out

    @model_validator(mode="after")
    def _form(self) -> "RobotConfig":
        for i, j in enumerate(self.joints):
            if self.dh_convention is not None:
                missing = [k for k in _DH if getattr(j, k) is None]
                extra = [k for k in _GENERAL if getattr(j, k) is not None]
                if missing or extra:
                    raise ValueError(f"joints[{i}]: with dh_convention {self.dh_convention!r} every joint "
                                     f"needs {', '.join(_DH)}" + (f" (missing {', '.join(missing)})" if missing
                                                                  else f", not {', '.join(extra)}"))
            else:
                missing = [k for k in _GENERAL if getattr(j, k) is None]
                if j.is_dh:
                    raise ValueError(f"joints[{i}]: a DH row (alpha_deg, a_m, d_m) needs dh_convention "
                                     "(standard or modified) in the robot file")
                if missing:
                    raise ValueError(f"joints[{i}]: without dh_convention every joint needs "
                                     f"{', '.join(_GENERAL)} (missing {', '.join(missing)})")
            if self.dh_convention is not None and (j.post_xyz_m is not None or j.post_rpy_rad is not None):
                raise ValueError(f"joints[{i}]: post_xyz_m / post_rpy_rad belong to the general form, "
                                 "not to a DH row")
        return self

    def to_model(self) -> RobotModel:
        """The numeric model (SI units, radians) used by the core."""
        js = self.joints
        stiff = [j.stiffness_nm_rad for j in js]
        common = dict(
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
        if self.dh_convention is not None:
            return RobotModel.from_params(
                self.name, self.dh_convention,
                np.array([[math.radians(j.alpha_deg), j.a_m, j.d_m] for j in js]), **common)
        axis = np.array([j.axis for j in js], dtype=float)
        return RobotModel.from_chain(
            self.name,
            np.array([pose_matrix(j.origin_xyz_m, j.origin_rpy_rad) for j in js]),
            axis / np.linalg.norm(axis, axis=1, keepdims=True),
            np.array([pose_matrix(j.post_xyz_m or [0.0] * 3, j.post_rpy_rad or [0.0] * 3) for j in js]),
            **common)


def describe_robot(robot: RobotConfig, file: str = "") -> dict:
    """What ``flexctl robot show`` prints: the chain in SI units (angles in deg) and where each value came from.

    Returns
    -------
    dict
        ``name``, ``joints`` (n), ``form`` (``standard DH``, ``modified DH`` or ``URDF chain``),
        ``file``, ``from_urdf`` (or None), ``sources`` and ``chain`` (one dict per joint: geometry,
        limits_deg, mass_kg, com_m, inertia_kg_m2, stiffness_nm_rad, reflected_inertia_kg_m2
        = Jm G^2, spring_damping_nms_rad, viscous_friction_nms_rad).
    """
    model = robot.to_model()
    rows = []
    for i, j in enumerate(robot.joints):
        geo = ({"alpha_deg": j.alpha_deg, "a_m": j.a_m, "d_m": j.d_m, "offset_deg": j.offset_deg} if j.is_dh else
               {"origin_xyz_m": j.origin_xyz_m, "origin_rpy_deg": np.degrees(j.origin_rpy_rad).tolist(),
                "axis": model.axis[i].tolist(), "offset_deg": j.offset_deg,
                **({"post_xyz_m": j.post_xyz_m, "post_rpy_deg": np.degrees(j.post_rpy_rad).tolist()}
                   if j.post_xyz_m is not None else {})})
        rows.append({"joint": i + 1, "name": j.name or f"joint{i + 1}", **geo, "limits_deg": j.limits_deg,
                     "mass_kg": j.mass_kg, "com_m": j.com_m, "inertia_kg_m2": j.inertia_kg_m2,
                     "stiffness_nm_rad": j.stiffness_nm_rad, "motor_inertia_kg_m2": j.motor_inertia_kg_m2,
                     "gear_ratio": j.gear_ratio, "reflected_inertia_kg_m2": float(model.motor_inertia[i]),
                     "spring_damping_nms_rad": j.spring_damping_nms_rad,
                     "viscous_friction_nms_rad": j.viscous_friction_nms_rad})
    form = {"standard": "standard DH", "modified": "modified DH"}.get(robot.dh_convention or "", "URDF chain")
    return {"name": robot.name, "joints": model.n, "form": form, "file": file,
            "gravity_m_s2": robot.gravity_m_s2, "simulable": model.has_dynamics,
            "from_urdf": None if robot.from_urdf is None else robot.from_urdf.model_dump(),
            "sources": dict(robot.sources), "chain": rows}
