"""GA / PSO building blocks and run-level properties (independent of their tuning).

* fitness switching: any feasible individual ranks above every infeasible one;
* the scaling repair lands exactly on the limit boundary (scaling law) and respects
  the time bounds;
* no run reported feasible beats the exact optimum, and its feasibility survives an
  independent dense-sampling check;
* paper mode's Step 8 is the per-segment maximum of the per-joint results, and each
  per-joint result respects that joint's own limit;
* the same seed reproduces a run bit for bit, another seed does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexctl import paper
from flexctl.core import poly353
from flexctl.planning.exact import exact_optimum
from flexctl.planning.planner import PlanSettings, plan
from flexctl.planning.problem import PlanningProblem, ProblemBatch, better, rank_order
from flexctl.planning.search import GA_PRESETS

W_PAPER = np.radians(np.array(paper.TABLE4_DEG))


def test_rank_order_puts_every_feasible_first():
    rng = np.random.default_rng(0)
    feas = rng.random((3, 50)) < 0.4
    total = rng.uniform(1, 100, (3, 50))
    viol = np.where(feas, rng.uniform(0, 1, (3, 50)), rng.uniform(1, 3, (3, 50)))
    order = rank_order(feas, total, viol)
    for p in range(3):
        f = feas[p, order[p]]
        n = int(f.sum())
        assert f[:n].all() and not f[n:].any()
        assert np.all(np.diff(total[p, order[p][:n]]) >= 0)       # feasible: by total time
        assert np.all(np.diff(viol[p, order[p][n:]]) >= 0)        # infeasible: by violation
    # a feasible slow individual beats an infeasible fast one; ties keep the incumbent
    assert better(np.array(True), np.array(99.0), np.array(False), np.array(1.01))
    assert not better(np.array(False), np.array(1.01), np.array(True), np.array(99.0))
    assert not better(np.array(True), np.array(5.0), np.array(True), np.array(5.0))


def test_scaling_repair_lands_on_the_boundary():
    pb = PlanningProblem(W_PAPER, 1.0, a_max_rad_s2=0.5, time_bounds_s=(0.05, 60.0))
    batch = ProblemBatch([pb])
    rng = np.random.default_rng(1)
    t = rng.uniform(0.5, 20.0, (1, 200, 3))
    s = batch.required_scale(t)
    rt, rs = batch.repair_by_scaling(t, s)
    assert np.all((rt >= 0.05) & (rt <= 60.0))
    s_new = batch.required_scale(rt)
    assert np.allclose(s_new, rs, rtol=1e-10)                    # reported scale is the true one
    clipped = np.isclose(rt.max(-1), 60.0, rtol=0, atol=1e-12)   # would exceed the upper bound
    on_lower = np.isclose(rt.min(-1), 0.05, rtol=1e-12)
    assert clipped.any() and (~clipped).sum() > 100
    ok = ~clipped
    ratio = lambda x: x / x.sum(-1, keepdims=True)  # noqa: E731
    assert np.allclose(ratio(rt)[ok], ratio(t)[ok], rtol=1e-12)  # repaired along its own ratio
    assert np.all(s_new[ok] <= 1.0)
    assert np.all(s_new[ok & ~on_lower] > 1.0 - 1e-9)            # exactly on the boundary


def _sampled_ok(pb: PlanningProblem, t: np.ndarray, n: int = 20_000) -> bool:
    c = poly353.coefficients(pb.waypoints_rad, t)
    P = np.polynomial.polynomial
    for k in range(3):
        tau = np.linspace(0.0, t[k], n)
        for j in range(pb.n_joints):
            if np.abs(P.polyval(tau, P.polyder(c[j, k], 1))).max() > pb.v_max_rad_s[j]:
                return False
    return True


CONFIGS = [("ga", "paper", "paper"), ("ga", "sync", "paper"), ("ga", "sync", "default"),
           ("pso", "sync", "paper"), ("pso", "paper", "paper")]


@pytest.mark.slow
@pytest.mark.parametrize("method,mode,preset", CONFIGS)
def test_no_feasible_run_beats_the_exact_optimum(method, mode, preset):
    rng = np.random.default_rng(7)
    w = np.cumsum(rng.normal(0.0, 0.6, (4, 6)), axis=0)
    pb = PlanningProblem(w, rng.uniform(0.5, 1.5, 6), time_bounds_s=(0.05, 30.0))
    opt = exact_optimum(pb)
    for seed in range(3):
        r = plan(pb, PlanSettings(method, mode, seed, GA_PRESETS[preset], ga_preset=preset), optimum=opt)
        assert r.feasible == pb.evaluate(r.times_s).feasible
        if r.feasible:
            assert r.total_time_s >= opt.total_time_s * (1 - 1e-12)
            assert _sampled_ok(pb, r.times_s)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ga", "pso"])
def test_paper_mode_step8_is_the_per_segment_maximum(method):
    pb = PlanningProblem(W_PAPER, 1.0)
    r = plan(pb, PlanSettings(method, "paper", 4, GA_PRESETS["paper"], ga_preset="paper"))
    per_joint = np.array(r.per_joint_times_s)
    assert per_joint.shape == (6, 3)
    assert np.array_equal(r.times_s, per_joint.max(axis=0))
    for j in range(6):                       # each joint's own result respects its own limit
        assert pb.joint(j).evaluate(per_joint[j]).feasible


@pytest.mark.slow
@pytest.mark.parametrize("method,mode,preset", [("ga", "paper", "paper"), ("pso", "sync", "paper")])
def test_same_seed_same_run_other_seed_other_run(method, mode, preset):
    pb = PlanningProblem(W_PAPER, 1.0)
    opt = exact_optimum(pb)

    def run(seed):
        return plan(pb, PlanSettings(method, mode, seed, GA_PRESETS[preset], ga_preset=preset), optimum=opt)

    a, b, c = run(11), run(11), run(12)
    assert np.array_equal(a.times_s, b.times_s)
    assert a.to_dict()["history_best_total_s"] == b.to_dict()["history_best_total_s"]
    assert not np.array_equal(a.times_s, c.times_s)
