"""The exact optimum against brute force on random problems of every kind.

The brute-force reference is a dense grid over the ratio simplex followed by three
finer grids around its best points; each grid point's total time is the closed-form
smallest feasible scale (scaling law), so every reference value is itself an
achievable total time. The exact optimum must never be worse than any of them.
Problem kinds: speed limits only, plus acceleration and/or jerk limits, one joint, a
joint that does not move, an active lower time bound; and an active / impossible
upper bound.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexctl.core import poly353
from flexctl.errors import InputError
from flexctl.planning.exact import exact_optimum
from flexctl.planning.problem import PlanningProblem


def _totals(pb: PlanningProblem, r: np.ndarray) -> np.ndarray:
    """Smallest feasible total time along ratios r (N, 3) summing to 1 (closed form)."""
    s = pb.required_scale(r)
    return np.maximum(s, pb.time_bounds_s[0] / r.min(axis=-1))


def _simplex_grid(n: int) -> np.ndarray:
    u = np.arange(1, n) / n
    U, V = np.meshgrid(u, u, indexing="ij")
    ok = U + V < 1 - 0.5 / n
    return np.stack([U[ok], V[ok], 1 - U[ok] - V[ok]], axis=-1)


def _brute_force(pb: PlanningProblem, n: int = 160, key=None) -> float:
    key = key or (lambda r: _totals(pb, r))
    r = _simplex_grid(n)
    f = key(r)
    best = float(f.min())
    h = 1.0 / n
    starts = r[np.argsort(f)[:3], :2]
    off = np.linspace(-20, 20, 41)
    dU, dV = np.meshgrid(off, off, indexing="ij")
    for _ in range(4):
        new = []
        for uv in starts:
            U, V = uv[0] + h * dU.ravel(), uv[1] + h * dV.ravel()
            rr = np.stack([U, V, 1 - U - V], axis=-1)
            rr = rr[np.all(rr > 1e-9, axis=-1)]
            ff = key(rr)
            i = int(np.argmin(ff))
            best = min(best, float(ff[i]))
            new.append(rr[i, :2])
        starts, h = new, h / 10
    return best


def _problem(kind: int, seed: int) -> PlanningProblem:
    rng = np.random.default_rng(100 + seed)
    n = 1 if kind == 4 else 6
    w = np.cumsum(rng.normal(0.0, 0.8, (4, n)), axis=0)
    v = rng.uniform(0.5, 2.0, n)
    a = rng.uniform(0.2, 3.0, n) if kind in (1, 3) else None
    j = rng.uniform(0.2, 3.0, n) if kind in (2, 3) else None
    if kind == 5:
        w[:, 1] = w[0, 1]                  # joint 2 does not move
        w[1:, 3] = w[0, 3] + 1e-3          # joint 4 barely moves
    pb = PlanningProblem(w, v, a, j, (0.01, 1e3))
    if kind == 6:                          # a lower time bound that binds
        lo = 1.2 * float(exact_optimum(pb).times_s.min())
        pb = PlanningProblem(w, v, a, j, (lo, 1e3))
    return pb


CASES = [(0, 0), (0, 1), (1, 0), (2, 0), (3, 0), (3, 1), (4, 0), (5, 0), (6, 0)]


@pytest.mark.slow
@pytest.mark.parametrize("kind,seed", CASES)
def test_exact_optimum_never_worse_than_brute_force(kind, seed):
    pb = _problem(kind, seed)
    opt = exact_optimum(pb)
    ref = _brute_force(pb)
    assert opt.feasible, opt.evaluation.reason
    assert opt.total_time_s <= ref * (1 + 1e-9), (opt.total_time_s, ref)
    assert opt.total_time_s >= ref * (1 - 5e-3)
    # reported feasible is feasible: peaks recomputed from scratch respect every limit
    pk = poly353.peaks(poly353.coefficients(pb.waypoints_rad, opt.times_s), opt.times_s)
    assert np.all(pk.velocity_rad_s <= pb.v_max_rad_s[:, None])
    assert np.all(pk.acceleration_rad_s2 <= pb.a_max_rad_s2[:, None])
    assert np.all(pk.jerk_rad_s3 <= pb.j_max_rad_s3[:, None])
    assert np.all(opt.times_s >= pb.time_bounds_s[0])
    if kind == 6:
        assert any("lower time bound" in a for a in opt.active)


def test_optimum_follows_the_scaling_law_of_the_limits():
    """Doubling every speed limit halves the optimum (no other limit binds)."""
    pb = _problem(0, 1)
    t1 = exact_optimum(pb).total_time_s
    t2 = exact_optimum(PlanningProblem(pb.waypoints_rad, 2.0 * pb.v_max_rad_s,
                                       time_bounds_s=(1e-4, 1e3))).total_time_s
    assert abs(t2 - t1 / 2) <= 1e-9 * t1


def test_no_motion_gives_the_lower_bound():
    pb = PlanningProblem(np.full((4, 6), 0.3), 1.0, time_bounds_s=(0.2, 10.0))
    opt = exact_optimum(pb)
    assert opt.feasible and abs(opt.total_time_s - 0.6) < 1e-9
    assert np.allclose(opt.times_s, 0.2, rtol=1e-9)


def test_impossible_upper_bound_is_an_input_error():
    pb = _problem(0, 0)
    free = exact_optimum(pb).total_time_s
    # any plan has a segment of at least total / 3 >= free / 3
    tight = PlanningProblem(pb.waypoints_rad, pb.v_max_rad_s, time_bounds_s=(0.01, 0.3 * free))
    with pytest.raises(InputError, match="time_bounds_s"):
        exact_optimum(tight)


@pytest.mark.slow
def test_active_upper_bound_gives_the_constrained_optimum():
    pb = _problem(0, 0)
    free = exact_optimum(pb)
    longest = lambda r: _totals(pb, r) * r.max(axis=-1)  # noqa: E731  longest segment at min scale
    h_min = _brute_force(pb, key=longest)
    hi = 0.5 * (h_min + free.times_s.max())
    bounded = PlanningProblem(pb.waypoints_rad, pb.v_max_rad_s, time_bounds_s=(0.01, hi))
    opt = exact_optimum(bounded)
    assert opt.feasible and opt.upper_bound_active
    assert opt.times_s.max() <= hi
    assert opt.total_time_s >= free.total_time_s * (1 - 1e-12)

    def constrained(r):
        t = _totals(pb, r)
        return np.where(t * r.max(axis=-1) <= hi, t, np.inf)

    ref = _brute_force(pb, key=constrained)
    assert opt.total_time_s <= ref * (1 + 1e-6), (opt.total_time_s, ref)
