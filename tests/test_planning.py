"""Planning layer: 3-5-3 conditions, exact peaks against dense sampling, scaling, optimum, GA/PSO, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from flexctl import paper
from flexctl.core import poly353
from flexctl.planning.exact import exact_optimum
from flexctl.planning.planner import PlanSettings, plan
from flexctl.planning.problem import PlanningProblem
from flexctl.planning.search import GA_PRESETS
from tests.conftest import PAPER_CFG, ROOT

W_PAPER = np.radians(np.array(paper.TABLE4_DEG))


def _sample(coeffs, times, n=100_000):
    """Dense sampling of every segment (local time), independent of the peak code."""
    out = []
    for k in range(3):
        tau = np.linspace(0.0, times[k], n)
        c = coeffs[:, k, :]  # (joints, 6)
        vel = np.stack([np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(ci)) for ci in c])
        acc = np.stack([np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(ci, 2)) for ci in c])
        jrk = np.stack([np.polynomial.polynomial.polyval(tau, np.polynomial.polynomial.polyder(ci, 3)) for ci in c])
        out.append((np.abs(vel).max(axis=1), np.abs(acc).max(axis=1), np.abs(jrk).max(axis=1)))
    return [np.stack([o[i] for o in out], axis=1) for i in range(3)]  # each (joints, 3)


times_st = st.lists(st.floats(0.2, 20.0), min_size=3, max_size=3)
way_st = st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4)


@settings(max_examples=60, deadline=None)
@given(times_st, way_st)
def test_boundary_and_continuity(times, w):
    t = np.array(times)
    wp = np.array(w)[:, None]
    c = poly353.coefficients(wp, t)[0]  # (3, 6) for the single joint
    P = np.polynomial.polynomial
    seg = [c[k] for k in range(3)]
    d = [[P.polyder(s, m) if m else s for m in range(3)] for s in seg]
    val = lambda k, m, x: P.polyval(x, d[k][m])  # noqa: E731
    tol = 1e-9 * max(1.0, np.abs(wp).max())
    assert abs(val(0, 0, 0) - wp[0, 0]) < tol and abs(val(0, 1, 0)) < tol and abs(val(0, 2, 0)) < tol
    assert abs(val(0, 0, t[0]) - wp[1, 0]) < tol and abs(val(1, 0, 0) - wp[1, 0]) < tol
    assert abs(val(1, 0, t[1]) - wp[2, 0]) < tol and abs(val(2, 0, 0) - wp[2, 0]) < tol
    assert abs(val(2, 0, t[2]) - wp[3, 0]) < tol and abs(val(2, 1, t[2])) < tol and abs(val(2, 2, t[2])) < tol
    for m in (1, 2):  # velocity and acceleration continuous at both junctions
        scale = 1.0 / min(t) ** m
        assert abs(val(0, m, t[0]) - val(1, m, 0)) < tol * scale
        assert abs(val(1, m, t[1]) - val(2, m, 0)) < tol * scale


def test_trajectory_evaluate_holds_end_and_matches_segments():
    traj = poly353.Trajectory353(W_PAPER, np.array(paper.GA_TIMES_S))
    q, qd, qdd = traj.evaluate(np.array([0.0, traj.duration_s, traj.duration_s + 5.0]))
    assert np.allclose(q[0], W_PAPER[0], atol=1e-12) and np.allclose(q[1], W_PAPER[3], atol=1e-9)
    assert np.allclose(q[2], W_PAPER[3], atol=1e-9) and np.allclose(qd[2], 0) and np.allclose(qdd[2], 0)
    t1, t2, _ = paper.GA_TIMES_S
    q, _, _ = traj.evaluate(np.array([t1, t1 + t2]))
    assert np.allclose(q, W_PAPER[1:3], atol=1e-9)


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(times_st, st.lists(way_st, min_size=3, max_size=3))
def test_exact_peaks_against_sampling(times, ws):
    """Exact peaks are never below the 1e5-point sampled maximum and within 1e-9 of it."""
    t = np.array(times)
    wp = np.array(ws).T  # (4, 3 joints)
    c = poly353.coefficients(wp, t)
    pk = poly353.peaks(c, t)
    sv, sa, sj = _sample(c, t)
    for exact, sampled in ((pk.velocity_rad_s, sv), (pk.acceleration_rad_s2, sa), (pk.jerk_rad_s3, sj)):
        scale = np.maximum(1.0, sampled)
        assert np.all(exact >= sampled - 1e-12 * scale)
        assert np.all(exact - sampled <= 1e-9 * scale + 1e-6 * sampled)  # sampling resolution: 1e5 points
    fast = poly353.fast_peaks(wp, t, acceleration=True, jerk=True)
    assert np.allclose(fast.velocity_rad_s, pk.velocity_rad_s, rtol=1e-12, atol=1e-15)


def test_exact_peak_within_1e9_of_dense_sampling_on_the_paper_plan():
    t = np.array(paper.GA_TIMES_S)
    c = poly353.coefficients(W_PAPER, t)
    pk = poly353.peaks(c, t)
    sv, _, _ = _sample(c, t, n=100_000)
    assert np.all(pk.velocity_rad_s >= sv) and np.max(pk.velocity_rad_s - sv) < 1e-9


@pytest.mark.parametrize("s", [0.5, 2.0, 3.7])
def test_scaling_law(s):
    t = np.array(paper.GA_TIMES_S)
    a = poly353.peaks(poly353.coefficients(W_PAPER, t), t)
    b = poly353.peaks(poly353.coefficients(W_PAPER, s * t), s * t)
    assert np.allclose(b.velocity_rad_s, a.velocity_rad_s / s, rtol=1e-10)
    assert np.allclose(b.acceleration_rad_s2, a.acceleration_rad_s2 / s ** 2, rtol=1e-10)
    assert np.allclose(b.jerk_rad_s3, a.jerk_rad_s3 / s ** 3, rtol=1e-10)


def test_paper_ga_times_violate_v_max_and_pso_times_do_not():
    """docs/paper-values.md: the paper's GA times give joint 4 a peak speed of about 1.16 rad/s."""
    pb = PlanningProblem(W_PAPER, paper.V_MAX_RAD_S)
    ga = pb.evaluate(np.array(paper.GA_TIMES_S))
    assert not ga.feasible and 1.15 < ga.peak_velocity_rad_s[3].max() < 1.17
    assert "joint 4" in ga.reason
    assert pb.evaluate(np.array(paper.PSO_TIMES_S)).feasible


def _brute_force(pb: PlanningProblem, n: int = 400) -> float:
    """Grid over the ratio simplex, the smallest feasible scale at each point."""
    u = np.linspace(1e-3, 1 - 1e-3, n)
    U, V = np.meshgrid(u, u, indexing="ij")
    ok = U + V < 1 - 1e-3
    r = np.stack([U[ok], V[ok], 1 - U[ok] - V[ok]], axis=-1)
    s = pb.required_scale(r)
    tot = np.maximum(s, pb.time_bounds_s[0] / r.min(axis=-1))  # total = scale (ratios sum to 1)
    return float(tot.min())


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_exact_optimum_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0, 0.8, (4, 6)), axis=0)
    pb = PlanningProblem(w, rng.uniform(0.5, 2.0, 6), time_bounds_s=(0.01, 1e3))
    opt = exact_optimum(pb)
    brute = _brute_force(pb)
    assert opt.feasible
    assert opt.total_time_s <= brute * (1 + 1e-9)  # never worse than the grid
    assert opt.total_time_s >= brute * (1 - 5e-3)  # and the grid (step 2.5e-3) is close above it
    # a feasible plan is feasible under dense sampling too
    c = poly353.coefficients(w, opt.times_s)
    sv, _, _ = _sample(c, opt.times_s, n=20_000)
    assert np.all(sv <= pb.v_max_rad_s[:, None] * (1 + 1e-9))


@pytest.mark.slow
def test_plans_reported_feasible_are_feasible():
    pb = PlanningProblem(W_PAPER, 1.0)
    for method, mode, preset in (("ga", "paper", "paper"), ("ga", "sync", "default"), ("pso", "sync", "paper")):
        r = plan(pb, PlanSettings(method, mode, 3, GA_PRESETS[preset], ga_preset=preset))
        if r.feasible:
            c = poly353.coefficients(W_PAPER, r.times_s)
            sv, _, _ = _sample(c, r.times_s)
            assert np.all(sv <= 1.0 + 1e-12), (method, mode)
        assert r.gap_to_optimum_pct >= -1e-9


@pytest.mark.slow
def test_default_ga_reaches_the_optimum_and_is_deterministic():
    pb = PlanningProblem(W_PAPER, 1.0)
    opt = exact_optimum(pb)
    a = plan(pb, PlanSettings("ga", "sync", 7), optimum=opt)
    b = plan(pb, PlanSettings("ga", "sync", 7), optimum=opt)
    assert np.array_equal(a.times_s, b.times_s) and a.history_total_s == b.history_total_s
    assert a.feasible and a.gap_to_optimum_pct < 0.1
    c = plan(pb, PlanSettings("ga", "sync", 8), optimum=opt)
    assert not np.array_equal(a.times_s, c.times_s)


def test_acceleration_limit_respected():
    pb = PlanningProblem(W_PAPER, 1.0, a_max_rad_s2=0.2)
    opt = exact_optimum(pb)
    assert opt.feasible and opt.total_time_s > exact_optimum(PlanningProblem(W_PAPER, 1.0)).total_time_s
    pk = poly353.peaks(poly353.coefficients(W_PAPER, opt.times_s), opt.times_s)
    assert pk.acceleration_rad_s2.max() <= 0.2 * (1 + 1e-9)


# -- command line -----------------------------------------------------------------------
def test_plan_command_outputs(tmp_path, cli):
    out = tmp_path / "plan"
    r = cli("plan", str(PAPER_CFG), "--method", "ga", "--mode", "sync", "--seed", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads((out / "plan.json").read_text())
    for key in ("times_s", "total_time_s", "peak_velocity_rad_s", "peak_acceleration_rad_s2", "peak_jerk_rad_s3",
                "feasible", "optimum_total_time_s", "gap_to_optimum_pct", "method", "seed", "runtime_s",
                "history_best_total_s"):
        assert key in d
    assert d["seed"] == 3 and d["method"] == "ga" and len(d["times_s"]) == 3 and len(d["peak_velocity_rad_s"]) == 6
    assert d["feasible"] and abs(d["total_time_s"] - d["optimum_total_time_s"]) / d["optimum_total_time_s"] < 1e-3
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "q6_rad" in header and "qd1_rad_s" in header and "qdd4_rad_s2" in header
    # simulate follows that plan
    cfg = yaml.safe_load(PAPER_CFG.read_text())
    cfg["robot"] = str(ROOT / "configs" / "robots" / "paper-arm.yaml")
    cfg["sim"]["target"] = {"kind": "plan_file", "path": str(out / "plan.json")}
    del cfg["sim"]["k_max"]
    p = tmp_path / "follow.yaml"
    p.write_text(yaml.safe_dump(cfg))
    r = cli("simulate", str(p), "--out", str(tmp_path / "sim"), "-q")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert s["samples"] == int(np.ceil(d["total_time_s"] / 0.02 - 1e-9))


@pytest.mark.slow
def test_table5_study_command(tmp_path, cli):
    out = tmp_path / "study"
    r = cli("plan", str(PAPER_CFG), "--study", "table5", "--runs", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads((out / "study.json").read_text())
    assert len(d["runs"]) == 9
    assert d["paper_times_evaluated"]["ga"]["respects_v_max"] is False
    assert d["paper_times_evaluated"]["pso"]["respects_v_max"] is True
    assert d["summary"]["ga_default"]["gap_to_optimum_pct"]["max"] < 0.1
    assert (out / "study.csv").read_text().count("\n") == 10


def _cfg_with(tmp_path, **plan_changes):
    cfg = yaml.safe_load(PAPER_CFG.read_text())
    cfg["robot"] = str(ROOT / "configs" / "robots" / "paper-arm.yaml")
    for k, v in plan_changes.items():
        if v is None:
            cfg["plan"].pop(k, None)
        else:
            cfg["plan"][k] = v
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


@pytest.mark.parametrize("change,needle", [
    ({"waypoints_deg": [[0.0] * 6] * 3}, "plan.waypoints_deg"),
    ({"waypoints_deg": [[0.0] * 6] * 5}, "plan.waypoints_deg"),
    ({"v_max_rad_s": 0.0}, "plan.v_max_rad_s"),
    ({"v_max_rad_s": -1.0}, "plan.v_max_rad_s"),
    ({"v_max_rad_s": float("nan")}, "plan.v_max_rad_s"),
    ({"time_bounds_s": [0.05, 1.0]}, "time_bounds_s"),
    ({"waypoints_deg": None, "waypoints_mm": [[-431, -150, 452.1], [5000, 0, 0], [-468.1, -130.5, 452.2],
                                              [-478.7, -149.2, 452.1]]}, "waypoints_mm[1]"),
])
def test_bad_plan_input_exits_2(tmp_path, cli, change, needle):
    r = cli("plan", str(_cfg_with(tmp_path, **change)), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_cartesian_waypoints_through_ik(tmp_path, cli):
    p = _cfg_with(tmp_path, waypoints_deg=None, waypoints_mm=[list(x) for x in paper.TABLE3_MM])
    r = cli("plan", str(p), "--method", "exact", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp_path / "o" / "plan.json").read_text())
    w = np.array(d["waypoints_rad"])
    from flexctl.config.schema import load_robot
    from flexctl.core.kinematics import fk

    model = load_robot("paper-arm").to_model()
    assert np.allclose(fk(model, w)[0] * 1e3, np.array(paper.TABLE3_MM), atol=0.01)
    assert np.allclose(w[:, 3:], 0.0)  # wrist joints are not needed for the position: held


def test_exact_paper_mode_is_step8_of_per_joint_optima():
    rng = np.random.default_rng(4)
    w = np.cumsum(rng.normal(0, 0.8, (4, 3)), axis=0)
    pb = PlanningProblem(w, rng.uniform(0.5, 2.0, 3), time_bounds_s=(0.01, 100.0))
    r = plan(pb, PlanSettings("exact", "paper"))
    per = np.array([exact_optimum(pb.joint(j)).times_s for j in range(3)])
    assert np.allclose(r.times_s, per.max(axis=0), rtol=1e-12)
    assert r.evaluation.feasible == pb.evaluate(r.times_s).feasible
    # Step 8 can undercut the synchronised optimum only by breaking a limit: here it does
    # (a joint's speed rises when another joint stretches one of its segments)
    assert r.total_time_s < exact_optimum(pb).total_time_s and not r.feasible
