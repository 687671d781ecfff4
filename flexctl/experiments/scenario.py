"""Build a simulation scenario (plant, PD gains, target, settings) from a validated config.

:func:`scenario_from_config` is the one place a config becomes a scenario: it
resolves ``sim.target`` (given times, a ``plan.json`` read through the config
layer, or a plan made now) and assembles the rest with :func:`build_scenario`.
:func:`simulated_plant` is the one place ``plant:`` becomes the simulated arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexctl.config.control import PDConfig
from flexctl.config.limits import run_size_problem
from flexctl.config.planfile import read_plan_file
from flexctl.config.plant import PlantConfig
from flexctl.config.schema import FlexctlConfig
from flexctl.control.pd import PDGains, bandwidth_gains
from flexctl.control.tracking import SensorModel
from flexctl.core.perturb import per_joint, perturbed_model
from flexctl.core.plant import FlexibleJointPlant
from flexctl.core.poly353 import Trajectory353
from flexctl.core.robot import RobotModel
from flexctl.errors import ConfigError
from flexctl.sim.runner import SimSettings

__all__ = ["Scenario", "scenario_from_config", "resolve_target", "build_scenario", "pd_gains", "joint_waypoints",
           "simulated_plant"]


@dataclass
class Scenario:
    """Everything a closed-loop run needs, independent of the strategy.

    ``model`` and ``plant`` are the nominal robot: what the controllers know (PD
    gains, MPC model, estimator, feed-forward). ``true_plant`` is the simulated arm
    (``plant:`` section); it is ``plant`` itself unless the config changes it. ``sensor`` is the
    measurement the run declares (noise, encoder, compute delay; set by
    :func:`flexctl.experiments.cases.run_case`), None where nothing is declared.
    """

    cfg: FlexctlConfig
    model: RobotModel
    plant: FlexibleJointPlant
    gains: PDGains
    target: Trajectory353
    settings: SimSettings
    target_source: dict = field(default_factory=dict)
    true_plant: FlexibleJointPlant | None = None
    sensor: SensorModel | None = None

    def __post_init__(self) -> None:
        if self.true_plant is None:
            self.true_plant = self.plant

    def describe(self) -> dict:
        return {
            "robot": self.model.name,
            "plant": self.cfg.plant.model_dump(),
            "pd_gains": self.gains.to_dict(),
            "target": {**self.target_source, "times_s": self.target.times_s.tolist(),
                       "duration_s": self.target.duration_s},
            "dt_s": self.settings.dt_s,
            "pd_substeps": self.settings.pd_substeps,
            "k_max": self.settings.k_max,
        }


def _cfg_error(cfg: FlexctlConfig, field_path: str, msg: str) -> ConfigError:
    return ConfigError(cfg.source_file or "<config>", [f"{field_path}: {msg}"])


def pd_gains(pd: PDConfig, plant: FlexibleJointPlant, q0: np.ndarray) -> PDGains:
    """PD gains from the config: explicit ``kp``/``kd``, or the bandwidth rule (docs/control.md) at ``q0``."""
    limit = None if pd.torque_limit_nm is None else np.asarray(pd.torque_limit_nm, dtype=float)
    if pd.kp is not None:
        return PDGains(np.asarray(pd.kp, dtype=float), np.asarray(pd.kd, dtype=float), "explicit", limit)
    H0 = plant.dyn.mass_matrix(q0)
    return bandwidth_gains(plant.J, np.diag(H0), pd.w_rad_s, pd.zeta, limit)


def simulated_plant(plant_cfg: PlantConfig, model: RobotModel, nominal: FlexibleJointPlant | None = None,
                    *, file: str = "<config>", prefix: str = "plant") -> FlexibleJointPlant:
    """The simulated arm: ``model`` changed as ``plant_cfg`` says (docs/model.md).

    Returns ``nominal`` (or a new plant of ``model``) when ``plant_cfg`` is all defaults.

    Raises
    ------
    ConfigError
        A per-joint list whose length is not the robot's joint count, or a payload on
        an arm whose last link cannot carry it; names ``prefix.<field>``.
    """
    if plant_cfg.is_nominal:
        return nominal if nominal is not None else FlexibleJointPlant(model)
    p = plant_cfg
    try:
        true_model = perturbed_model(model, stiffness_scale=p.stiffness_scale, link_mass_scale=p.link_mass_scale,
                                     motor_inertia_scale=p.motor_inertia_scale,
                                     viscous_friction_nm_s_rad=p.viscous_friction_nm_s_rad,
                                     spring_damping_nm_s_rad=p.spring_damping_nm_s_rad,
                                     payload_kg=p.payload_kg)
        coulomb = per_joint(p.coulomb_friction_nm, model.n, "coulomb_friction_nm")
    except ValueError as exc:
        raise ConfigError(file, [f"{prefix}: {exc} (robot {model.name!r} has {model.n} joints)"]) from None
    return FlexibleJointPlant(true_model, coulomb_nm=coulomb, coulomb_velocity_rad_s=p.coulomb_velocity_rad_s)


def joint_waypoints(cfg: FlexctlConfig, model: RobotModel,
                    ik: Callable[[FlexctlConfig, RobotModel], np.ndarray] | None = None) -> np.ndarray:
    """The four joint-space waypoints (4, n) in rad from ``plan.waypoints_deg`` (or via ``ik``)."""
    plan = cfg.plan
    if plan is None:
        raise _cfg_error(cfg, "plan", "missing section; the target trajectory needs its waypoints")
    if plan.waypoints_deg is not None:
        w = np.radians(np.asarray(plan.waypoints_deg, dtype=float))
        if w.shape[1] != model.n:
            raise _cfg_error(cfg, "plan.waypoints_deg",
                             f"got {w.shape[1]} joints per point; the robot has {model.n}")
        return w
    if ik is None:
        raise _cfg_error(cfg, "plan.waypoints_mm", "Cartesian waypoints need inverse kinematics")
    return ik(cfg, model)


def build_scenario(cfg: FlexctlConfig, target: Trajectory353 | None = None, *,
                   target_source: dict | None = None,
                   ik: Callable[[FlexctlConfig, RobotModel], np.ndarray] | None = None,
                   pd_override: PDConfig | None = None) -> Scenario:
    """Assemble the scenario of ``cfg``.

    Parameters
    ----------
    cfg : FlexctlConfig
        Needs ``sim`` and, for ``target.kind: times``, ``plan`` waypoints.
    target : Trajectory353, optional
        A target already planned or loaded (``plan`` / ``plan_file`` kinds).
    pd_override : PDConfig, optional
        Replace ``control.pd`` (the PD-gain sweep).
    """
    sim = cfg.sim
    if sim is None:
        raise _cfg_error(cfg, "sim", "missing section; simulations need it")
    model = cfg.robot.to_model()
    if not model.has_dynamics:
        raise _cfg_error(cfg, "robot", f"robot {model.name!r} has no stiffness/motor inertia on every "
                                       "joint; the flexible-joint simulation needs them")
    plant = FlexibleJointPlant(model)
    source = dict(target_source or {})
    if target is None:
        if sim.target.kind != "times":
            raise _cfg_error(cfg, "sim.target.kind", f"{sim.target.kind!r} needs the planned trajectory")
        target = Trajectory353(joint_waypoints(cfg, model, ik), np.asarray(sim.target.times_s))
        source = {"kind": "times", **source}
    if target.n_joints != model.n:
        raise _cfg_error(cfg, "sim.target", f"the target has {target.n_joints} joints; the robot has {model.n}")
    k_max = sim.k_max if sim.k_max is not None else int(math.ceil(target.duration_s / sim.dt_s - 1e-9))
    too_big = run_size_problem(k_max, sim.dt_s, sim.pd_substeps, model.n)  # before any array is made
    if too_big:
        raise _cfg_error(cfg, "sim.k_max" if sim.k_max is not None else "sim.dt_s", too_big)
    settings = SimSettings(dt_s=sim.dt_s, pd_substeps=sim.pd_substeps, k_max=k_max,
                           angle_bound_rad=math.radians(sim.angle_bound_deg),
                           horizon_pad=max(cfg.control.mpc.np_ + 2, 2))
    q0 = target.evaluate(np.zeros(1))[0][0]
    H0 = plant.dyn.mass_matrix(q0)
    if not (np.all(np.isfinite(H0)) and np.all(np.linalg.eigvalsh(0.5 * (H0 + H0.T)) > 0)):
        raise _cfg_error(cfg, "robot", "the link mass matrix H(q) at the first waypoint is not positive "
                                       "definite (every joint must move some mass or inertia)")
    gains = pd_gains(pd_override or cfg.control.pd, plant, q0)
    true_plant = simulated_plant(cfg.plant, model, plant, file=cfg.source_file or "<config>")
    return Scenario(cfg, model, plant, gains, target, settings, source, true_plant)


def resolve_target(cfg: FlexctlConfig) -> dict:
    """Keyword arguments of :func:`build_scenario` for the target ``cfg.sim.target`` asks for.

    ``times``: nothing to do (the scenario builds the 3-5-3 at the given times);
    ``plan_file``: read ``plan.json`` (relative to the config's folder);
    ``plan``: plan now with the config's ``plan`` section.
    """
    sim = cfg.sim
    if sim is None or sim.target.kind == "times":
        return {}
    if sim.target.kind == "plan_file":
        path = cfg.base_dir / sim.target.path
        data = read_plan_file(path)
        return {"target": Trajectory353(data["waypoints_rad"], data["times_s"]),
                "target_source": {"kind": "plan_file", "path": str(path),
                                  "method": data.get("method"), "seed": data.get("seed")}}
    from flexctl.experiments.planning import plan_from_config, target_from_plan  # planners only when planning

    traj, source = target_from_plan(plan_from_config(cfg))
    return {"target": traj, "target_source": source}


def scenario_from_config(cfg: FlexctlConfig, *, pd_override: PDConfig | None = None) -> Scenario:
    """The scenario of ``cfg`` with its target resolved (see :func:`resolve_target`)."""
    return build_scenario(cfg, **resolve_target(cfg), pd_override=pd_override)
