"""Robots from URDF: the chain between two links, plus the elastic-joint data URDF cannot hold.

A robot file (or a config's ``robot:`` mapping) that has ``urdf:`` is expanded here into the
general joint form of :class:`flexctl.config.robot.RobotConfig` (docs/model.md, "Robots from
URDF")::

    name: panda
    urdf: panda.urdf              # relative to the robot file
    base_link: panda_link0        # default: the URDF's root link
    tip_link: panda_link8         # the terminal point is this link's origin
    elastic:                      # one value, a list (one per joint) or {joint name: value}
      stiffness_nm_rad: 1.0e4
      motor_inertia_kg_m2: [...]
      gear_ratio: 100
      spring_damping_nms_rad: 0
    sources: {stiffness: ..., motor: ..., damping: ...}

Rules: revolute joints move, ``continuous`` ones too (limits +-360 deg, documented); fixed
joints are merged into their parent; prismatic, floating, planar and mimic joints on the chain
are refused; joints off the chain that hang from a moving link (a gripper's fingers) are locked
at their zero position and their links merged; a link with two parents (a loop), a moving link
without ``<inertial>``, a revolute joint without ``<limit>``, Coulomb ``friction`` in
``<dynamics>`` and any missing elastic value are errors that name the element. ``<dynamics
damping>`` becomes the joint's viscous friction.

The file is read with ``yourdfpy`` (the optional extra ``urdf``), imported only here and only
when a URDF is read. The chain arithmetic (transforms, merged inertia) is
:mod:`flexctl.core.robot`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from flexctl.config.limits import short
from flexctl.core.robot import combine_bodies, matrix_rpy
from flexctl.errors import ConfigError

__all__ = ["is_urdf_robot", "expand_urdf_robot", "read_chain", "ELASTIC_KEYS", "CONTINUOUS_LIMIT_DEG"]

URDF_ROBOT_KEYS = ("name", "description", "urdf", "base_link", "tip_link", "gravity_m_s2", "elastic", "sources")
ELASTIC_KEYS = ("stiffness_nm_rad", "motor_inertia_kg_m2", "gear_ratio", "spring_damping_nms_rad")
ELASTIC_SOURCES = ("stiffness", "motor", "damping")
CONTINUOUS_LIMIT_DEG = 360.0
"""Joint limits (+-, deg) given to a URDF ``continuous`` joint (IK and waypoint checks need finite ones)."""
MAX_URDF_BYTES = 10_000_000


def is_urdf_robot(data: Any) -> bool:
    """True for a robot mapping that names a URDF (``urdf:``) and still needs expanding."""
    return isinstance(data, dict) and "urdf" in data


def _load(path: Path, file: str):
    try:
        import yourdfpy  # optional extra, only when a URDF is read
    except ImportError:
        raise ConfigError(file, ["urdf: reading a URDF needs the optional package yourdfpy "
                                 "(pip install 'flexctl[urdf]')"]) from None
    try:
        return yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False).robot
    except Exception as exc:  # yourdfpy/lxml raise many kinds for a malformed file
        raise ConfigError(file, [f"urdf: {path} is not a readable URDF ({type(exc).__name__}: "
                                 f"{short(str(exc))})"]) from None


def _origin(joint) -> np.ndarray:
    return np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)


def _float(value: Any, default: float = 0.0) -> float:
    return default if value is None else float(value)


def read_chain(path: Path, base_link: str | None, tip_link: str, file: str) -> dict[str, Any]:
    """The serial chain from ``base_link`` to ``tip_link`` of a URDF, in the general joint form.

    Returns
    -------
    dict
        ``robot`` (the URDF's name), ``base_link``, ``joints`` (a list of JointConfig
        mappings without elastic data: name, origin_xyz_m, origin_rpy_rad, axis,
        post_xyz_m/post_rpy_rad on the last, limits_deg, mass_kg, com_m, inertia_kg_m2,
        viscous_friction_nms_rad) and ``notes`` (what was merged or locked).

    Raises
    ------
    ConfigError
        Naming the URDF element at fault (see the module docstring for the rules).
    """
    robot = _load(path, file)
    where = f"urdf {path.name}"
    links = {link.name: link for link in robot.links}
    parent_of: dict[str, Any] = {}
    children: dict[str, list] = {name: [] for name in links}
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise ConfigError(file, [f"{where}: joint {j.name!r} names link {end!r}, which is not defined"])
        if j.child in parent_of:
            raise ConfigError(file, [f"{where}: link {j.child!r} has two parents (joints "
                                     f"{parent_of[j.child].name!r} and {j.name!r}): a closed loop; flexctl "
                                     "reads serial chains (trees) only"])
        parent_of[j.child] = j
        children[j.parent].append(j)
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        raise ConfigError(file, [f"{where}: expected one root link, found {len(roots)} "
                                 f"({', '.join(roots) or 'none: the joints form a loop'})"])
    base = roots[0] if base_link is None else base_link
    for key, name in (("base_link", base), ("tip_link", tip_link)):
        if name not in links:
            raise ConfigError(file, [f"{key}: got {name!r}; the URDF has no such link (links: "
                                     f"{short(', '.join(links))})"])
    path_joints = []
    link = tip_link
    while link != base:
        if link not in parent_of:
            raise ConfigError(file, [f"tip_link: {tip_link!r} is not below base_link {base!r} in {path.name}"])
        j = parent_of[link]
        path_joints.append(j)
        link = j.parent
    path_joints.reverse()
    problems = []
    for j in path_joints:
        if j.type not in ("revolute", "continuous", "fixed"):
            problems.append(f"{where}: joint {j.name!r} is {j.type}; the chain from {base!r} to {tip_link!r} "
                            "may hold revolute, continuous and fixed joints only")
        elif j.type != "fixed" and j.mimic is not None:
            problems.append(f"{where}: joint {j.name!r} mimics {j.mimic.joint!r}; coupled (mimic) joints on "
                            "the chain are not supported")
        elif j.type == "revolute" and (j.limit is None or j.limit.lower is None or j.limit.upper is None):
            problems.append(f"{where}: revolute joint {j.name!r} has no <limit lower upper>")
        elif j.type != "fixed" and j.dynamics is not None and _float(j.dynamics.friction) != 0.0:
            problems.append(f"{where}: joint {j.name!r} has <dynamics friction={j.dynamics.friction}> (Coulomb "
                            "friction), which flexctl's robot model does not hold; set it to 0 and give the "
                            "friction as plant.coulomb_friction_nm")
    moving = [j for j in path_joints if j.type != "fixed"]
    if not moving and not problems:
        problems.append(f"{where}: no revolute joint between {base!r} and {tip_link!r}")
    if problems:
        raise ConfigError(file, problems)
    notes: list[str] = []

    def body(joint, stop_joint) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass, COM and inertia (in ``joint``'s child link frame) of everything that moves rigidly with
        that link: fixed children and joints off the chain (locked), up to ``stop_joint``."""
        root_link = joint.child
        ms, cs, Is = [], [], []
        stack = [(root_link, np.eye(4))]
        while stack:
            name, T = stack.pop()
            inert = links[name].inertial
            if inert is None:
                raise ConfigError(file, [f"{where}: link {name!r} has no <inertial>; it moves with joint "
                                         f"{joint.name!r}, so its mass is needed (write <inertial> with "
                                         "mass 0 for a massless frame)"])
            Ti = T @ (np.eye(4) if inert.origin is None else np.asarray(inert.origin, dtype=float))
            ms.append(_float(inert.mass))
            cs.append(Ti[:3, 3])
            inertia_c = np.zeros((3, 3)) if inert.inertia is None else np.asarray(inert.inertia, dtype=float)
            Is.append(Ti[:3, :3] @ inertia_c @ Ti[:3, :3].T)
            for j in children[name]:
                if j is stop_joint:
                    continue
                if j.type != "fixed" and j not in path_joints:
                    notes.append(f"joint {j.name} ({j.type}, off the chain) locked at 0; link {j.child} merged "
                                 f"into {root_link}")
                elif j.type == "fixed":
                    notes.append(f"fixed joint {j.name} merged: link {j.child} into {root_link}")
                stack.append((j.child, T @ _origin(j)))
        return combine_bodies(np.array(ms), np.array(cs), np.array(Is))

    out = []
    pre = np.eye(4)
    for k, j in enumerate(path_joints):
        if j.type == "fixed":
            pre = pre @ _origin(j)
            continue
        T = pre @ _origin(j)
        pre = np.eye(4)
        axis = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=float)
        if not np.linalg.norm(axis) > 1e-9:
            raise ConfigError(file, [f"{where}: joint {j.name!r} has a zero <axis>"])
        axis = axis / np.linalg.norm(axis)
        # the next moving joint starts the next body; the chain's fixed joints up to it stay in this one
        later = [m for m in moving if path_joints.index(m) > k]
        nxt = later[0] if later else None
        mass, com, inertia = body(j, nxt)
        if j.type == "continuous":
            limits = [-CONTINUOUS_LIMIT_DEG, CONTINUOUS_LIMIT_DEG]
            notes.append(f"continuous joint {j.name}: limits_deg +-{CONTINUOUS_LIMIT_DEG:g}")
        else:
            limits = [math.degrees(float(j.limit.lower)), math.degrees(float(j.limit.upper))]
        entry = {
            "name": j.name,
            "origin_xyz_m": T[:3, 3].tolist(),
            "origin_rpy_rad": matrix_rpy(T[:3, :3]).tolist(),
            "axis": axis.tolist(),
            "limits_deg": limits,
            "viscous_friction_nms_rad": _float(None if j.dynamics is None else j.dynamics.damping),
        }
        if nxt is None:  # the tip link's frame: the fixed joints after the last moving joint
            P = np.eye(4)
            for f in path_joints[k + 1:]:
                P = P @ _origin(f)
            R = P[:3, :3]
            com = R.T @ (com - P[:3, 3])
            inertia = R.T @ inertia @ R
            if not np.allclose(P, np.eye(4), rtol=0, atol=0):
                entry["post_xyz_m"] = P[:3, 3].tolist()
                entry["post_rpy_rad"] = matrix_rpy(R).tolist()
        inertia = 0.5 * (inertia + inertia.T)
        entry.update(mass_kg=mass, com_m=np.asarray(com).tolist(),
                     inertia_kg_m2=[inertia[0, 0], inertia[1, 1], inertia[2, 2],
                                    inertia[0, 1], inertia[1, 2], inertia[0, 2]])
        out.append(entry)
    return {"robot": robot.name or "", "base_link": base, "joints": out, "notes": notes}


CHAIN_FORMAT = 1
"""Version of :func:`read_chain`'s output; part of the cache key (bump it when the rules change)."""


def _cache_dir() -> Path | None:
    env = os.environ.get("FLEXCTL_CACHE_DIR")
    if env == "":
        return None  # FLEXCTL_CACHE_DIR= (empty) switches the cache off
    root = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flexctl"
    return root / "urdf"


def cached_chain(path: Path, data: bytes, base_link: str | None, tip_link: str, file: str) -> dict[str, Any]:
    """:func:`read_chain` through an on-disk cache keyed by the URDF's bytes and the two links.

    Reading a URDF with yourdfpy costs about a second (its import pulls in trimesh); the chain
    it yields depends only on the file's content, the links and :data:`CHAIN_FORMAT`, so it is
    kept as JSON under ``$FLEXCTL_CACHE_DIR`` (default ``~/.cache/flexctl``; empty: no cache).
    Errors are never cached; an unreadable or unwritable cache is ignored.
    """
    key = hashlib.sha256(json.dumps([CHAIN_FORMAT, hashlib.sha256(data).hexdigest(), base_link, tip_link])
                         .encode()).hexdigest()
    folder = _cache_dir()
    entry = None if folder is None else folder / f"{key}.json"
    if entry is not None:
        try:
            return json.loads(entry.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            pass
    chain = read_chain(path, base_link, tip_link, file)
    if entry is not None:
        try:
            entry.parent.mkdir(parents=True, exist_ok=True)
            tmp = entry.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(chain), encoding="utf-8")
            os.replace(tmp, entry)
        except OSError:
            pass
    return chain


def _per_joint(spec: dict, key: str, names: list[str], file: str) -> list[float]:
    field = f"elastic.{key}"
    if key not in spec:
        raise ConfigError(file, [f"{field}: missing; URDF holds no {key.split('_')[0]} data, so give one value "
                                 f"for every joint, a list of {len(names)} or {{joint name: value}}"])
    v = spec[key]
    if isinstance(v, bool) or v is None:
        raise ConfigError(file, [f"{field}: got {short(v)}; expected a number, a list or a mapping"])
    if isinstance(v, (int, float, str)):  # a string is checked as a number by the schema (YAML reads 1.0e4 as text)
        return [v] * len(names)
    if isinstance(v, list):
        if len(v) != len(names):
            raise ConfigError(file, [f"{field}: got {len(v)} values; the chain has {len(names)} joints "
                                     f"({', '.join(names)})"])
        return v
    if isinstance(v, dict):
        missing = [n for n in names if n not in v]
        unknown = [k for k in v if k not in names]
        if missing or unknown:
            raise ConfigError(file, [f"{field}: " + "; ".join(
                ([f"no value for joint(s) {', '.join(missing)}"] if missing else [])
                + ([f"unknown joint(s) {', '.join(map(str, unknown))}"] if unknown else []))
                + f" (the chain's joints: {', '.join(names)})"])
        return [v[n] for n in names]
    raise ConfigError(file, [f"{field}: got {short(v)}; expected a number, a list or a mapping"])


def expand_urdf_robot(data: dict[str, Any], base: Path | None, file: str) -> dict[str, Any]:
    """A robot mapping with ``urdf:`` as the :class:`RobotConfig` mapping it describes.

    Parameters
    ----------
    data : dict
        The mapping as written (keys in ``URDF_ROBOT_KEYS``).
    base : Path or None
        Folder a relative ``urdf`` path is resolved against (the robot file's folder).
    file : str
        Named in errors.
    """
    unknown = [k for k in data if k not in URDF_ROBOT_KEYS]
    if unknown:
        raise ConfigError(file, [f"{k}: unknown key for a robot read from a URDF (expected "
                                 f"{', '.join(URDF_ROBOT_KEYS)})" for k in unknown])
    ref = data["urdf"]
    if not isinstance(ref, str) or not ref:
        raise ConfigError(file, [f"urdf: got {short(ref)}; expected the path of a URDF file"])
    path = Path(ref)
    if not path.is_absolute() and base is not None:
        path = base / path
    if not path.is_file():
        raise ConfigError(file, [f"urdf: got {short(ref)}; expected an existing URDF file (looked at {path})"])
    if path.stat().st_size > MAX_URDF_BYTES:
        raise ConfigError(file, [f"urdf: {path} is larger than {MAX_URDF_BYTES} bytes"])
    for key in ("base_link", "tip_link"):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(file, [f"{key}: got {short(data[key])}; expected a link name"])
    if "tip_link" not in data:
        raise ConfigError(file, ["tip_link: missing; name the URDF link whose origin is the terminal point"])
    raw = path.read_bytes()
    chain = cached_chain(path, raw, data.get("base_link"), data["tip_link"], file)
    names = [j["name"] for j in chain["joints"]]
    elastic = data.get("elastic")
    if not isinstance(elastic, dict):
        raise ConfigError(file, [f"elastic: {'missing' if elastic is None else 'got ' + short(elastic)}; a URDF "
                                 "holds no elastic-joint data: give " + ", ".join(ELASTIC_KEYS)
                                 + " (one value, a list or {joint name: value})"])
    extra = [k for k in elastic if k not in ELASTIC_KEYS]
    if extra:
        raise ConfigError(file, [f"elastic.{k}: unknown key (expected {', '.join(ELASTIC_KEYS)})" for k in extra])
    values = {k: _per_joint(elastic, k, names, file) for k in ELASTIC_KEYS}
    sources = data.get("sources") or {}
    if not isinstance(sources, dict):
        raise ConfigError(file, [f"sources: got {short(sources)}; expected a mapping of text"])
    missing = [k for k in ELASTIC_SOURCES if k not in sources]
    if missing:
        raise ConfigError(file, [f"sources.{k}: missing; say where the elastic {k} data comes from"
                                 for k in missing])
    digest = hashlib.sha256(raw).hexdigest()
    joints = [{**j, **{k: values[k][i] for k in ELASTIC_KEYS}} for i, j in enumerate(chain["joints"])]
    src = {"kinematics": f"URDF {path.name} (sha256 {digest[:12]}): joint <origin>, <axis>, <limit>",
           "inertia": f"URDF {path.name}: link <inertial> (fixed links merged into the moving link)",
           "friction": f"URDF {path.name}: joint <dynamics damping> as viscous link friction",
           **sources}
    return {
        "name": data.get("name", chain["robot"] or path.stem),
        "description": data.get("description", ""),
        "gravity_m_s2": data.get("gravity_m_s2", [0.0, 0.0, -9.81]),
        "sources": src,
        "from_urdf": {"path": str(path), "sha256": digest, "robot": chain["robot"],
                      "base_link": chain["base_link"], "tip_link": data["tip_link"], "notes": chain["notes"]},
        "joints": joints,
    }
