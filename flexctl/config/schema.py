"""The root config (one YAML file per run) and :func:`load_config`.

A config file has the sections ``robot`` (a name such as ``paper-arm`` or a path
to a robot YAML), ``plan``, ``control`` (``pd``, ``mpc``), ``sim``, ``plant`` (how the simulated arm
differs from ``robot``), ``cases``, ``robust``,
``sweep`` and ``hw``; every section but ``robot`` is optional where the command
does not need it. Unknown keys anywhere are errors.
"""

import json
from pathlib import Path
from typing import Any, Sequence

import math

from pydantic import Field, model_validator

from flexctl.config.base import StrictModel
from flexctl.config.control import ControlConfig
from flexctl.config.hw import HwConfig
from flexctl.config.overrides import Override, apply_overrides, parse_override
from flexctl.config.limits import run_size_problem, short
from flexctl.config.loader import is_config_mapping, read_yaml, resolve_named_file, robot_search_dirs, validate
from flexctl.config.plan import PlanConfig
from flexctl.config.plant import PlantConfig, RobustConfig
from flexctl.config.robot import RobotConfig
from flexctl.config.urdf import ELASTIC_KEYS, expand_urdf_robot, is_urdf_robot
from flexctl.config.sim import CasesConfig, CompareConfig, SimConfig, SweepConfig
from flexctl.config.suite import SuiteConfig
from flexctl.errors import ConfigError

__all__ = ["FlexctlConfig", "load_config", "load_robot", "json_schema", "require", "config_mapping",
           "config_from_mapping"]


PER_JOINT_FIELDS = (
    "plan.v_max_rad_s", "plan.a_max_rad_s2", "plan.j_max_rad_s3",
    "control.pd.kp", "control.pd.kd", "control.pd.torque_limit_nm",
    "control.mpc.q_weight", "control.mpc.r_weight", "control.mpc.rate_limit_rad_s",
    "plant.stiffness_scale", "plant.link_mass_scale", "plant.motor_inertia_scale",
    "plant.viscous_friction_nm_s_rad", "plant.coulomb_friction_nm", "plant.spring_damping_nm_s_rad",
    "cases.external_torque.torque_nm", "cases.state_step.amplitude_rad",
)
"""Config values that are one number or one per joint: a list must have the robot's joint count."""


def _dotted(obj: Any, key: str) -> Any:
    for part in key.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


class FlexctlConfig(StrictModel):
    """A complete flexctl run configuration (robot resolved to its model)."""

    robot: RobotConfig
    plan: PlanConfig | None = None
    control: ControlConfig = ControlConfig()
    sim: SimConfig | None = None
    plant: PlantConfig = PlantConfig()
    cases: CasesConfig = CasesConfig()
    robust: RobustConfig = RobustConfig()
    sweep: SweepConfig = SweepConfig()
    compare: CompareConfig = CompareConfig()
    suite: SuiteConfig = SuiteConfig()
    hw: HwConfig | None = None
    source_file: str | None = Field(None, exclude=True, description="Set by the loader.")
    overrides: tuple[str, ...] = Field((), exclude=True,
                                       description="The --set overrides applied (KEY=VALUE), set by the loader.")

    @model_validator(mode="after")
    def _consistent(self) -> "FlexctlConfig":
        # checks that need two sections (the robot and what is asked of it)
        n = len(self.robot.joints)
        limits = [j.limits_deg for j in self.robot.joints]
        plan = self.plan
        if plan is not None and plan.waypoints_deg is not None:
            for k, point in enumerate(plan.waypoints_deg):
                if len(point) != n:
                    raise ValueError(f"plan.waypoints_deg[{k}] has {len(point)} joints; the robot "
                                     f"{self.robot.name!r} has {n}")
                for j, (v, (lo, hi)) in enumerate(zip(point, limits), start=1):
                    if not lo <= v <= hi:
                        raise ValueError(f"plan.waypoints_deg[{k}] joint {j} = {v} deg is outside the "
                                         f"robot's limits_deg [{lo}, {hi}]")
        for j in self.cases.disturbance.joints:
            if j > n:
                raise ValueError(f"cases.disturbance.joints: joint {j} does not exist; the robot has {n}")
        for key in PER_JOINT_FIELDS:
            value = _dotted(self, key)
            if isinstance(value, list) and len(value) != n:
                raise ValueError(f"{key}: got {len(value)} values; the robot {self.robot.name!r} has {n} "
                                 f"joints (give one value for all or {n})")
        if self.hw is not None:
            if n != 6:
                raise ValueError(f"hw: the LeArm bench drives 6 joints; the robot {self.robot.name!r} has {n}")
            for k, t in enumerate(self.hw.targets):
                for j, (v, (lo, hi)) in enumerate(zip(t.pose_deg, limits), start=1):
                    if not lo <= v <= hi:
                        raise ValueError(f"hw.targets[{k}].pose_deg joint {j} = {v} deg is outside the "
                                         f"robot's limits_deg [{lo}, {hi}]")
        sim = self.sim
        if sim is not None:
            k_max = sim.k_max
            if k_max is None and sim.target.kind == "times":
                k_max = int(math.ceil(sum(sim.target.times_s) / sim.dt_s - 1e-9))
            problem = None if k_max is None else run_size_problem(k_max, sim.dt_s, sim.pd_substeps, n)
            if problem:
                raise ValueError(f"sim.k_max: {problem}")
        return self

    @property
    def base_dir(self) -> Path:
        """Folder relative paths in this config are resolved against."""
        return Path(self.source_file).parent if self.source_file else Path.cwd()

    def resolved(self) -> dict[str, Any]:
        """The resolved config as a JSON-ready dict (robot inline, defaults filled; keys as
        written in a file, e.g. ``control.mpc.np``)."""
        return json.loads(self.model_dump_json(by_alias=True))

    def to_dict(self) -> dict[str, Any]:
        """Same as :meth:`resolved`."""
        return self.resolved()


def load_robot(ref: str, *, base: Path | None = None, file: str = "<command line>",
               field: str = "robot") -> RobotConfig:
    """Load a robot model by name (``paper-arm``) or path."""
    path = resolve_named_file(ref, robot_search_dirs(base), base, file, field)
    data = read_yaml(path)
    if is_config_mapping(data):
        raise ConfigError(file, [f"{field}: got {short(ref)}, but {path} is a flexctl config, not a robot "
                                 "model (a robot file has name, dh_convention and joints, or urdf)"])
    if is_urdf_robot(data):
        data = expand_urdf_robot(data, path.parent, str(path))
    return validate(data, RobotConfig, str(path))


def load_config(path: str | Path, overrides: Sequence[Override | str] = ()) -> FlexctlConfig:
    """Read, resolve and validate a config file, with ``--set`` overrides applied first.

    Parameters
    ----------
    path : str or Path
        The YAML config file.
    overrides : sequence of Override or ``"KEY=VALUE"`` str
        Applied in order to the mapping as read (see :mod:`flexctl.config.overrides`);
        the result is validated exactly like the file.

    Raises
    ------
    ConfigError
        With the file, the field path, the value and what was expected.
    """
    return config_from_mapping(read_yaml(path), overrides, source_file=str(path))


def config_mapping(path: str | Path) -> dict[str, Any]:
    """The raw mapping of a config file with a robot name or path replaced by the robot's mapping.

    The result is self-contained as far as the robot goes (it can be sent to another
    machine), and ``robot.joints.0.stiffness_nm_rad``-style overrides reach into it.
    """
    data = read_yaml(path)
    robot = data.get("robot")
    if isinstance(robot, str):
        data = {**data, "robot": load_robot(robot, base=Path(path).parent, file=str(path)).model_dump()}
    elif is_urdf_robot(robot):
        data = {**data, "robot": expand_urdf_robot(robot, Path(path).parent, str(path))}
    return data


def config_from_mapping(data: dict[str, Any], overrides: Sequence[Override | str] = (), *,
                        source_file: str | None = None) -> FlexctlConfig:
    """Validate a raw config mapping (as read from YAML) with ``overrides`` applied first.

    ``source_file`` names the file in errors and anchors relative paths (the robot
    file, ``sim.target.path``); without it they resolve against the working folder.
    """
    file = source_file or "<config>"
    for key in ("source_file", "overrides"):
        if key in data:
            raise ConfigError(file, [f"{key}: unknown key; it is set by flexctl"])
    overrides = [parse_override(o) if isinstance(o, str) else o for o in overrides]
    if overrides:
        data = apply_overrides(data, overrides)
        file = f"{file} (with --set {', '.join(o.key for o in overrides)})"
    base = Path(source_file).parent if source_file else Path.cwd()
    robot = data.get("robot")
    if robot is None:
        raise ConfigError(file, ["robot: missing required field (a robot name such as "
                                 "'paper-arm' or a path to a robot YAML)"])
    if isinstance(robot, str):
        data = {**data, "robot": load_robot(robot, base=base, file=file).model_dump()}
    elif is_urdf_robot(robot):
        data = {**data, "robot": expand_urdf_robot(robot, base, file)}
    elif not isinstance(robot, dict):
        raise ConfigError(file, [f"robot: got {short(robot)}; expected a robot name, a path or a mapping"])
    cfg = validate(data, FlexctlConfig, file)
    return cfg.model_copy(update={"source_file": source_file,
                                  "overrides": tuple(o.to_text() for o in overrides)})


def require(cfg: FlexctlConfig, section: str, command: str) -> Any:
    """Return ``cfg.<section>`` or raise a :class:`ConfigError` saying the command needs it."""
    value = getattr(cfg, section)
    if value is None:
        raise ConfigError(cfg.source_file or "<config>",
                          [f"{section}: missing section; `flexctl {command}` needs it"])
    return value


URDF_ROBOT_SCHEMA = {
    "type": "object", "required": ["urdf", "tip_link", "elastic", "sources"], "additionalProperties": False,
    "description": "a robot read from a URDF plus its elastic-joint data (docs/model.md)",
    "properties": {
        "name": {"type": "string"}, "description": {"type": "string"},
        "urdf": {"type": "string", "description": "URDF path (relative to the file)"},
        "base_link": {"type": "string"}, "tip_link": {"type": "string"},
        "gravity_m_s2": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
        "elastic": {"type": "object", "additionalProperties": False, "properties": {
            k: {"anyOf": [{"type": "number"}, {"type": "array", "items": {"type": "number"}},
                          {"type": "object", "additionalProperties": {"type": "number"}}]}
            for k in ELASTIC_KEYS}},
        "sources": {"type": "object", "additionalProperties": {"type": "string"}},
    },
}


def json_schema() -> dict[str, Any]:
    """JSON Schema of a config file as users write it (``robot`` may be a name)."""
    schema = FlexctlConfig.model_json_schema(by_alias=True)
    props = schema.get("properties", {})
    props.pop("source_file", None)
    props.pop("overrides", None)
    if "robot" in props:
        props["robot"] = {"anyOf": [{"type": "string", "description": "robot name or YAML path"},
                                    props["robot"], URDF_ROBOT_SCHEMA]}
    schema["title"] = "flexctl config"
    return schema
