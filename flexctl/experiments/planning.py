"""Planning problems from configs (waypoints in degrees, or Cartesian points through IK)."""

from __future__ import annotations

import numpy as np

from flexctl.config.plan import PlanConfig
from flexctl.config.schema import FlexctlConfig
from flexctl.core.kinematics import fk, ik_position, jacobian
from flexctl.core.poly353 import Trajectory353
from flexctl.core.robot import RobotModel
from flexctl.errors import ConfigError, InputError
from flexctl.planning.planner import PlanResult, PlanSettings, plan
from flexctl.planning.problem import PlanningProblem
from flexctl.planning.search import GA_PRESETS, GASettings, PSOSettings

__all__ = ["position_joints", "waypoints_from_cartesian", "problem_from_config", "plan_settings",
           "plan_from_config"]

IK_TOL_M = 1e-5  # FK(IK(p)) must match p to 0.01 mm (docs/planning.md)


def position_joints(model: RobotModel, q: np.ndarray | None = None) -> list[int]:
    """0-based joints that move the terminal point (non-zero linear Jacobian column)."""
    rng = np.random.default_rng(0)
    qs = [np.zeros(model.n) if q is None else q] + list(rng.uniform(-1, 1, (3, model.n)))
    norms = np.max([np.linalg.norm(jacobian(model, x)[:3], axis=0) for x in qs], axis=0)
    return [int(j) for j in np.nonzero(norms > 1e-9)[0]]


def waypoints_from_cartesian(model: RobotModel, points_mm: np.ndarray, file: str = "<config>") -> np.ndarray:
    """Joint waypoints (4, n) rad for Cartesian points (4, 3) mm by position IK.

    Each point starts from the previous solution; joints not needed for the position are
    held at zero. Raises :class:`InputError` naming the point when FK(IK(p)) misses p by
    more than 0.01 mm (out of reach or outside the joint limits).
    """
    idx = position_joints(model)
    q = np.zeros(model.n)
    out = []
    for i, p in enumerate(np.asarray(points_mm, dtype=float)):
        res = ik_position(model, p / 1e3, q, joints=idx, tol_m=IK_TOL_M / 10, rng=np.random.default_rng(i))
        err = float(np.linalg.norm(fk(model, res.q)[0] - p / 1e3))
        if not res.success or err > IK_TOL_M:
            raise InputError(f"{file}: plan.waypoints_mm[{i}] = {p.tolist()} mm is not reachable: "
                             f"{res.reason or f'residual {err * 1e3:.4g} mm'}")
        q = res.q
        out.append(q.copy())
    return np.array(out)


def problem_from_config(cfg: FlexctlConfig) -> PlanningProblem:
    """The planning problem of ``cfg.plan`` on ``cfg.robot``."""
    file = cfg.source_file or "<config>"
    p = cfg.plan
    if p is None:
        raise ConfigError(file, ["plan: missing section; planning needs the waypoints and V_max"])
    model = cfg.robot.to_model()
    if p.waypoints_deg is not None:
        w = np.radians(np.asarray(p.waypoints_deg, dtype=float))
        if w.shape[1] != model.n:
            raise ConfigError(file, [f"plan.waypoints_deg: got {w.shape[1]} joints per point; the robot "
                                     f"{model.name} has {model.n}"])
    else:
        w = waypoints_from_cartesian(model, np.asarray(p.waypoints_mm, dtype=float), file)
    return PlanningProblem(w, p.v_max_rad_s, p.a_max_rad_s2, p.j_max_rad_s3, tuple(p.time_bounds_s))


def _ga_settings(p: PlanConfig) -> tuple[str, GASettings]:
    base = GA_PRESETS[p.ga.preset]
    over = {k: v for k, v in (("population", p.ga.population), ("generations", p.ga.generations),
                              ("crossover_rate", p.ga.crossover_rate), ("mutation_rate", p.ga.mutation_rate))
            if v is not None}
    return p.ga.preset, GASettings(**{**base.to_dict(), **over})


def plan_settings(cfg: FlexctlConfig, method: str | None = None, mode: str | None = None,
                  seed: int | None = None) -> PlanSettings:
    """Settings from ``cfg.plan`` with command-line overrides."""
    p = cfg.plan
    preset, ga = _ga_settings(p)
    pso = PSOSettings(particles=p.pso.particles, iterations=p.pso.iterations, inertia_start=p.pso.inertia_start,
                      inertia_end=p.pso.inertia_end, c1=p.pso.c1, c2=p.pso.c2)
    return PlanSettings(method or p.method, mode or p.mode, p.seed if seed is None else seed, ga, pso, preset)


def plan_from_config(cfg: FlexctlConfig, method: str | None = None, mode: str | None = None,
                     seed: int | None = None) -> PlanResult:
    """Plan the config's problem (the seed of the config, or ``seed``)."""
    return plan(problem_from_config(cfg), plan_settings(cfg, method, mode, seed))


def target_from_plan(result: PlanResult) -> tuple[Trajectory353, dict]:
    """The planned trajectory as a simulation target, with its provenance."""
    return result.trajectory(), {"kind": "plan", "method": result.settings.method, "mode": result.settings.mode,
                                 "seed": result.settings.seed, "feasible": result.feasible}
