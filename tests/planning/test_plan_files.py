"""plan.json / trajectory.csv: the simulator's loader rebuilds the trajectory exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexctl import paper
from flexctl.errors import InputError
from flexctl.io.planio import load_plan, write_plan
from flexctl.io.results import read_csv
from flexctl.planning.planner import PlanSettings, plan
from flexctl.planning.problem import PlanningProblem
from flexctl.planning.search import GA_PRESETS

W_PAPER = np.radians(np.array(paper.TABLE4_DEG))


@pytest.fixture(scope="module")
def planned():
    pb = PlanningProblem(W_PAPER, 1.0)
    return plan(pb, PlanSettings("pso", "sync", 5, GA_PRESETS["default"]))


def test_load_plan_rebuilds_the_trajectory_exactly(tmp_path, planned):
    write_plan(tmp_path, planned, 0.02)
    traj, data = load_plan(tmp_path / "plan.json")
    ref = planned.trajectory()
    assert np.array_equal(traj.times_s, ref.times_s)
    assert np.array_equal(traj.waypoints_rad, ref.waypoints_rad)
    assert np.array_equal(traj.coeffs, ref.coeffs)
    t = np.linspace(-1.0, ref.duration_s + 2.0, 777)
    for a, b in zip(traj.evaluate(t), ref.evaluate(t)):
        assert np.array_equal(a, b)
    assert data["seed"] == 5 and data["method"] == "pso" and data["feasible"] == planned.feasible


def test_trajectory_csv_is_the_plan_sampled_at_T(tmp_path, planned):
    write_plan(tmp_path, planned, 0.02)
    header, arr = read_csv(tmp_path / "trajectory.csv")
    assert header[0] == "t_s" and len(header) == 1 + 3 * 6
    t, q, qd, qdd = planned.trajectory().sample(0.02)
    assert np.array_equal(arr[:, 0], t)
    assert np.array_equal(arr[:, 1:7], q) and np.array_equal(arr[:, 7:13], qd)
    assert np.array_equal(arr[:, 13:19], qdd)
    assert arr[-1, 0] >= planned.total_time_s and np.allclose(arr[-1, 1:7], W_PAPER[3], atol=1e-12)


def test_load_plan_errors_are_input_errors(tmp_path, planned):
    with pytest.raises(InputError, match="not found"):
        load_plan(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="not a flexctl plan"):
        load_plan(bad)
    write_plan(tmp_path, planned, 0.02)
    d = json.loads((tmp_path / "plan.json").read_text())
    for key, value in (("waypoints_rad", None), ("times_s", [1.0, -2.0, 3.0]), ("times_s", [1.0, 2.0])):
        broken = dict(d)
        if value is None:
            broken.pop(key)
        else:
            broken[key] = value
        p = tmp_path / f"broken_{key}.json"
        p.write_text(json.dumps(broken))
        with pytest.raises(InputError):
            load_plan(p)
