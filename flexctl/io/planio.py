"""Plan files: ``plan.json`` + ``trajectory.csv`` (written by ``flexctl plan``, read by the simulator)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexctl.config.planfile import read_plan_file
from flexctl.core.poly353 import Trajectory353
from flexctl.io.results import write_csv, write_json
from flexctl.planning.planner import PlanResult

__all__ = ["write_plan", "load_plan", "trajectory_rows"]


def trajectory_rows(traj: Trajectory353, dt_s: float) -> tuple[list[str], np.ndarray]:
    """``trajectory.csv``: the plan sampled at T (t, q, qd, qdd per joint), up to and including the end."""
    t, q, qd, qdd = traj.sample(dt_s)
    n = traj.n_joints
    header = ["t_s", *[f"q{i + 1}_rad" for i in range(n)], *[f"qd{i + 1}_rad_s" for i in range(n)],
              *[f"qdd{i + 1}_rad_s2" for i in range(n)]]
    return header, np.hstack([t[:, None], q, qd, qdd])


def write_plan(folder: Path, result: PlanResult, dt_s: float, extra: dict | None = None) -> None:
    """Write ``plan.json`` and ``trajectory.csv`` into ``folder``."""
    write_json(Path(folder) / "plan.json", {**result.to_dict(), "dt_s": dt_s, **(extra or {})})
    header, rows = trajectory_rows(result.trajectory(), dt_s)
    write_csv(Path(folder) / "trajectory.csv", header, rows)


def load_plan(path: str | Path) -> tuple[Trajectory353, dict]:
    """Rebuild the planned trajectory from a ``plan.json`` (exactly, from waypoints and times).

    Raises :class:`InputError` for a missing, unreadable or malformed file.
    """
    data = read_plan_file(path)
    return Trajectory353(data["waypoints_rad"], data["times_s"]), data
