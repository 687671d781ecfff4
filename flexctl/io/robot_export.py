"""Write a robot model as URDF (plus the elastic data beside it) or as MJCF with explicit motor rotors.

URDF (:func:`urdf_text`): one link per joint, each link's frame the joint frame (URDF has no
post transform), so joint i's ``<origin>`` is ``post_{i-1} origin_i Rot(axis_i, offset_i)``
(the joint-angle offset folded in), each link's ``<inertial>`` is moved into its joint frame,
and the last post transform is a fixed joint to a massless ``tip`` link. The elastic data go
into a robot file beside it (:func:`urdf_robot_yaml`) that flexctl reads back.

MJCF (:func:`mjcf_text`): each elastic joint i becomes two hinges about the same axis: a rotor
body with joint ``<name>_motor`` (``armature`` = the reflected rotor inertia J_i = Jm G^2, no
mass: the rotor's kinetic energy is 1/2 J theta'^2 as in the flexible-joint model) and inside it
the link body with joint ``<name>`` carrying the spring (``stiffness`` = K_i, ``damping`` = the
spring damping D_i). The link angle is q_i = theta_i + delta_i (motor qpos plus spring qpos);
a ``<motor>`` actuator drives each rotor joint. Viscous link friction (on q', not on a single
MuJoCo joint) cannot be written and is reported; so is an inertia that MuJoCo would refuse (see
:func:`_mjcf_inertia`).
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from flexctl.core.robot import RobotModel, matrix_rpy

__all__ = ["urdf_text", "urdf_robot_yaml", "mjcf_text", "export_frames"]


def _f(x: float) -> str:
    return repr(float(x))


def _v(v) -> str:
    return " ".join(_f(x) for x in np.asarray(v, dtype=float).reshape(-1))


def _rot(axis: np.ndarray, t: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(t) * K + (1.0 - np.cos(t)) * (K @ K)
    return T


def export_frames(model: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint frames without post transforms: ``(origin (n,4,4), com (n,3), inertia (n,3,3), tip (4,4))``.

    ``origin_i = post_{i-1} origin_i Rot(axis_i, offset_i)``; COM and COM inertia of link i in
    joint frame i; ``tip = post_n`` (the terminal frame in the last joint frame).
    """
    n = model.n
    origin = np.empty((n, 4, 4))
    com = np.empty((n, 3))
    inertia = np.empty((n, 3, 3))
    prev = np.eye(4)
    for i in range(n):
        origin[i] = prev @ model.origin[i] @ _rot(model.axis[i], model.offset[i])
        P = model.post[i]
        com[i] = P[:3, :3] @ model.com[i] + P[:3, 3]
        inertia[i] = P[:3, :3] @ model.inertia[i] @ P[:3, :3].T
        prev = P
    return origin, com, inertia, model.post[-1].copy()


def _inertia_attrs(inertia_c: np.ndarray) -> str:
    return (f'ixx="{_f(inertia_c[0, 0])}" ixy="{_f(inertia_c[0, 1])}" ixz="{_f(inertia_c[0, 2])}" '
            f'iyy="{_f(inertia_c[1, 1])}" iyz="{_f(inertia_c[1, 2])}" izz="{_f(inertia_c[2, 2])}"')


def _names(model: RobotModel, names: list[str] | None) -> list[str]:
    if names and len(names) == model.n and all(names):
        return list(names)
    return [f"joint{i + 1}" for i in range(model.n)]


def urdf_text(model: RobotModel, joint_names: list[str] | None = None) -> str:
    """The rigid part of ``model`` as URDF text (base link ``base_link``, terminal link ``tip``)."""
    origin, com, inertia, tip = export_frames(model)
    names = _names(model, joint_names)
    out = ['<?xml version="1.0" ?>',
           f"<!-- written by flexctl robot export from robot {model.name}; the elastic-joint data are",
           "     in the robot file beside it (URDF cannot hold them). -->",
           f"<robot name={quoteattr(model.name)}>",
           '  <link name="base_link">',
           '    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
           '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
           "  </link>"]
    parent = "base_link"
    for i in range(model.n):
        link = f"link{i + 1}"
        out += [f"  <link name={quoteattr(link)}>",
                f'    <inertial><origin xyz="{_v(com[i])}" rpy="0 0 0"/><mass value="{_f(model.mass[i])}"/>'
                f"<inertia {_inertia_attrs(inertia[i])}/></inertial>",
                "  </link>",
                f'  <joint name={quoteattr(names[i])} type="revolute">',
                f'    <parent link="{parent}"/><child link="{link}"/>',
                f'    <origin xyz="{_v(origin[i][:3, 3])}" rpy="{_v(matrix_rpy(origin[i][:3, :3]))}"/>',
                f'    <axis xyz="{_v(model.axis[i])}"/>',
                f'    <limit lower="{_f(model.limits[i, 0])}" upper="{_f(model.limits[i, 1])}" effort="0" velocity="0"/>',
                f'    <dynamics damping="{_f(model.friction[i])}" friction="0"/>',
                "  </joint>"]
        parent = link
    out += ['  <link name="tip">',
            '    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/>'
            '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>',
            "  </link>",
            '  <joint name="tip_joint" type="fixed">',
            f'    <parent link="{parent}"/><child link="tip"/>',
            f'    <origin xyz="{_v(tip[:3, 3])}" rpy="{_v(matrix_rpy(tip[:3, :3]))}"/>',
            "  </joint>",
            "</robot>", ""]
    return "\n".join(out)


def urdf_robot_yaml(model: RobotModel, urdf_name: str, motor_inertia: list[float], gear_ratio: list[float],
                    sources: dict[str, str], description: str = "") -> str:
    """A robot file that reads ``urdf_name`` back with the elastic data of ``model``.

    ``motor_inertia`` (Jm, kg m^2) and ``gear_ratio`` are per joint, as in the source robot
    file (``model.motor_inertia`` is their product Jm G^2).
    """
    import yaml

    src = dict(sources)
    for key in ("stiffness", "motor", "damping"):
        src.setdefault(key, f"as in robot {model.name} (no source text given there)")
    doc = {
        "name": model.name,
        "description": description or f"robot {model.name} exported by flexctl robot export --urdf",
        "urdf": urdf_name,
        "base_link": "base_link",
        "tip_link": "tip",
        "gravity_m_s2": [float(g) for g in model.gravity],
        "elastic": {
            "stiffness_nm_rad": [float(k) for k in model.stiffness],
            "motor_inertia_kg_m2": [float(j) for j in motor_inertia],
            "gear_ratio": [float(g) for g in gear_ratio],
            "spring_damping_nms_rad": [float(d) for d in model.spring_damping],
        },
        "sources": src,
    }
    return "# written by flexctl robot export --urdf\n" + yaml.safe_dump(doc, sort_keys=False, width=100)


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _mjcf_inertia(inertia_c: np.ndarray, axis: np.ndarray, first: bool) -> tuple[np.ndarray, str]:
    """An inertia MuJoCo accepts (positive principal moments obeying A + B >= C), and a note if changed.

    The first link turns about its joint axis only, so only ``axis' I axis`` matters there:
    adding ``c (1 - axis axis')`` changes nothing in the dynamics. Elsewhere a non-physical
    tensor is written with MuJoCo's ``balanceinertia`` (which changes it) and reported.
    """
    if not np.abs(inertia_c).max() > 0:
        return inertia_c, ""
    ev = np.linalg.eigvalsh(inertia_c)
    if ev.min() > 0 and ev[0] + ev[1] >= ev[2] * (1 - 1e-9):
        return inertia_c, ""
    if first:
        c = max(float(ev[-1]), 1e-9)
        return inertia_c + c * (np.eye(3) - np.outer(axis, axis)), "first link: moments about axes normal to joint 1 raised (no effect on the dynamics)"
    return inertia_c, "not a physical inertia (A + B < C): MuJoCo's balanceinertia changes it"


TINY_MASS_KG = 1e-9
TINY_INERTIA_KG_M2 = 1e-12
"""MuJoCo refuses a moving body without mass and inertia (the massless rotor bodies, a massless link):
they get these, far below anything in the arms (reported in the MJCF's header)."""


def mjcf_text(model: RobotModel, joint_names: list[str] | None = None, timestep_s: float = 2e-5) -> tuple[str, list[str]]:
    """MJCF of the flexible-joint arm; returns ``(text, notes)`` (what could not be written exactly).

    Bodies sit at the joint frames; ``site`` ``tip`` is the terminal point.
    """
    if model.stiffness is None:
        raise ValueError(f"robot {model.name} has no joint stiffness: the MJCF export writes elastic joints")
    origin, com, inertia, tip = export_frames(model)
    names = _names(model, joint_names)
    notes: list[str] = []
    balance = False
    body_lines: list[str] = []
    indent = "    "
    for i in range(model.n):
        inertia_c, note = _mjcf_inertia(inertia[i], model.axis[i], i == 0)
        if note:
            notes.append(f"link {i + 1} ({names[i]}): {note}")
            balance = balance or "balanceinertia" in note
        if model.friction[i] != 0:
            notes.append(f"joint {names[i]}: viscous link friction {model.friction[i]:g} N m s/rad acts on "
                         "q' = theta' + delta', not on one MuJoCo joint: left out")
        mass = max(float(model.mass[i]), TINY_MASS_KG)
        ax = _v(model.axis[i])
        body_lines += [
            f'{indent}<body name="{names[i]}_rotor" pos="{_v(origin[i][:3, 3])}" quat="{_v(_quat(origin[i][:3, :3]))}">',
            f'{indent}  <joint name="{names[i]}_motor" type="hinge" axis="{ax}" armature="{_f(model.motor_inertia[i])}"/>',
            f'{indent}  <inertial pos="0 0 0" mass="{_f(TINY_MASS_KG)}" diaginertia="{_v([TINY_INERTIA_KG_M2] * 3)}"/>',
            f'{indent}  <body name="{names[i]}_link">',
            f'{indent}    <joint name="{names[i]}" type="hinge" axis="{ax}" stiffness="{_f(model.stiffness[i])}" '
            f'damping="{_f(model.spring_damping[i])}"/>',
        ]
        if not np.abs(inertia_c).max() > 0:
            inertia_c = np.eye(3) * TINY_INERTIA_KG_M2
        body_lines.append(
                f'{indent}    <inertial pos="{_v(com[i])}" mass="{_f(mass)}" fullinertia="{_f(inertia_c[0, 0])} {_f(inertia_c[1, 1])} '
                f'{_f(inertia_c[2, 2])} {_f(inertia_c[0, 1])} {_f(inertia_c[0, 2])} {_f(inertia_c[1, 2])}"/>')
        indent += "    "
    body_lines.append(f'{indent}<site name="tip" pos="{_v(tip[:3, 3])}" quat="{_v(_quat(tip[:3, :3]))}"/>')
    for i in range(model.n - 1, -1, -1):
        indent = indent[:-4]
        body_lines += [f"{indent}  </body>", f"{indent}</body>"]
    compiler = '<compiler angle="radian"' + (' balanceinertia="true"' if balance else "") + "/>"
    text = "\n".join([
        f"<mujoco model={quoteattr(model.name)}>",
        "  <!-- written by flexctl robot export --mjcf: each elastic joint is a rotor hinge (armature = J)",
        "       and a link hinge carrying the spring (stiffness = K, damping = spring damping);",
        "       link angle q = motor qpos + spring qpos. Massless bodies carry "
        f"{TINY_MASS_KG:g} kg and {TINY_INERTIA_KG_M2:g} kg m^2 (MuJoCo needs both > 0). -->",
        f"  {compiler}",
        f'  <option gravity="{_v(model.gravity)}" timestep="{_f(timestep_s)}" integrator="RK4"/>',
        "  <worldbody>",
        *body_lines,
        "  </worldbody>",
        "  <actuator>",
        *[f'    <motor name="{nm}_u" joint="{nm}_motor" gear="1"/>' for nm in names],
        "  </actuator>",
        "</mujoco>", ""])
    return text, notes
