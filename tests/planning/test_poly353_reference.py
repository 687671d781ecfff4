"""3-5-3 polynomials against independent references.

* the closed-form coefficients against a 14 x 14 linear system built here from the 14
  boundary and continuity conditions (docs/planning.md) and solved with ``numpy.linalg.solve``;
* the specialised hot-path peaks against the generic root-based peaks, and both
  against dense sampling, for velocity, acceleration and jerk, including degenerate
  motions (a joint that does not move, repeated waypoints, reversals);
* the scaling law in closed form through ``required_scale``;
* evaluation outside the trajectory (holds) and sampling at T.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexctl.core import poly353

P = np.polynomial.polynomial


def _condition_system(w: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 14 conditions as ``D a = b`` for one joint.

    Unknowns in the paper's order (eq. 8): a13 a12 a11 a10, a25 .. a20, a33 a32 a31 a30,
    each segment in its own local time.
    """
    t1, t2, t3 = t

    def pos(x, deg):  # row of h(x) for descending powers deg..0
        return [x ** p for p in range(deg, -1, -1)]

    def vel(x, deg):
        return [p * x ** (p - 1) if p >= 1 else 0.0 for p in range(deg, -1, -1)]

    def acc(x, deg):
        return [p * (p - 1) * x ** (p - 2) if p >= 2 else 0.0 for p in range(deg, -1, -1)]

    z3, z6 = [0.0] * 4, [0.0] * 6
    rows, rhs = [], []

    def add(r1, r2, r3, b):
        rows.append(list(r1) + list(r2) + list(r3))
        rhs.append(b)

    add(pos(0.0, 3), z6, z3, w[0])                                 # h1(0) = phi0
    add(vel(0.0, 3), z6, z3, 0.0)                                  # h1'(0) = 0
    add(acc(0.0, 3), z6, z3, 0.0)                                  # h1''(0) = 0
    add(pos(t1, 3), z6, z3, w[1])                                  # h1(t1) = phi1
    add(z3, pos(0.0, 5), z3, w[1])                                 # h2(0) = phi1
    add(vel(t1, 3), [-v for v in vel(0.0, 5)], z3, 0.0)            # h1'(t1) = h2'(0)
    add(acc(t1, 3), [-a for a in acc(0.0, 5)], z3, 0.0)            # h1''(t1) = h2''(0)
    add(z3, pos(t2, 5), z3, w[2])                                  # h2(t2) = phi2
    add(z3, z6, pos(0.0, 3), w[2])                                 # h3(0) = phi2
    add(z3, vel(t2, 5), [-v for v in vel(0.0, 3)], 0.0)            # h2'(t2) = h3'(0)
    add(z3, acc(t2, 5), [-a for a in acc(0.0, 3)], 0.0)            # h2''(t2) = h3''(0)
    add(z3, z6, pos(t3, 3), w[3])                                  # h3(t3) = phi3
    add(z3, z6, vel(t3, 3), 0.0)                                   # h3'(t3) = 0
    add(z3, z6, acc(t3, 3), 0.0)                                   # h3''(t3) = 0
    return np.array(rows, dtype=float), np.array(rhs, dtype=float)


@pytest.mark.parametrize("seed", range(8))
def test_coefficients_match_the_14_condition_linear_system(seed):
    rng = np.random.default_rng(seed)
    w = rng.normal(0.0, 1.5, (4, 6))
    t = rng.uniform(0.2, 12.0, 3)
    c = poly353.coefficients(w, t)                                   # (6, 3, 6) ascending
    for j in range(6):
        D, b = _condition_system(w[:, j], t)
        a = np.linalg.solve(D, b)
        ref = [a[0:4][::-1], a[4:10][::-1], a[10:14][::-1]]          # to ascending powers
        for k, deg in enumerate((3, 5, 3)):
            got = c[j, k, : deg + 1]
            scale = np.abs(w[:, j]).max() / np.array([t[k] ** p for p in range(deg + 1)])
            assert np.all(np.abs(got - ref[k]) <= 1e-9 * np.maximum(scale, 1e-300) + 1e-12)
            assert np.all(c[j, k, deg + 1:] == 0.0)


def test_batched_coefficients_equal_one_at_a_time():
    rng = np.random.default_rng(3)
    w = rng.normal(0.0, 1.0, (4, 6))
    t = rng.uniform(0.1, 5.0, (5, 7, 3))
    c = poly353.coefficients(w, t)
    assert c.shape == (5, 7, 6, 3, 6)
    for i in (0, 4):
        for k in (0, 6):
            assert np.array_equal(c[i, k], poly353.coefficients(w, t[i, k]))
    # waypoints batched too (one set per leading index)
    wb = rng.normal(0.0, 1.0, (5, 1, 4, 2))
    cb = poly353.coefficients(wb, t)
    assert cb.shape == (5, 7, 2, 3, 6)
    assert np.array_equal(cb[2, 3], poly353.coefficients(wb[2, 0], t[2, 3]))


def _sampled_peaks(c: np.ndarray, t: np.ndarray, n: int = 100_000) -> list[np.ndarray]:
    """Max |h'|, |h''|, |h'''| per joint and segment on n points per segment."""
    out = np.zeros((3, c.shape[0], 3))
    for k in range(3):
        tau = np.linspace(0.0, t[k], n)
        for j in range(c.shape[0]):
            for m in (1, 2, 3):
                out[m - 1, j, k] = np.abs(P.polyval(tau, P.polyder(c[j, k], m))).max()
    return list(out)


def _waypoint_cases() -> list[np.ndarray]:
    rng = np.random.default_rng(11)
    cases = [rng.normal(0.0, 1.0, (4, 6)) for _ in range(4)]
    still = rng.normal(0.0, 1.0, (4, 6))
    still[:, 2] = still[0, 2]                # a joint that does not move
    still[1:3, 4] = still[0, 4]              # start = both via points
    cases.append(still)
    rev = np.array([[0.0, 0.0], [1.0, 0.5], [-1.0, 0.5], [0.0, 2.0]])  # reversals, flat middle
    cases.append(np.hstack([rev, rev[:, ::-1]]))
    return cases


@pytest.mark.parametrize("case", range(6))
def test_peaks_generic_fast_and_sampled_agree(case):
    w = _waypoint_cases()[case]
    rng = np.random.default_rng(case)
    t = rng.uniform(0.3, 6.0, 3)
    c = poly353.coefficients(w, t)
    gen = poly353.peaks(c, t)
    fast = poly353.fast_peaks(w, t, acceleration=True, jerk=True)
    sampled = _sampled_peaks(c, t)
    for g, f, s in zip((gen.velocity_rad_s, gen.acceleration_rad_s2, gen.jerk_rad_s3),
                       (fast.velocity_rad_s, fast.acceleration_rad_s2, fast.jerk_rad_s3), sampled):
        scale = np.maximum(s, 1e-12)
        assert np.allclose(f, g, rtol=1e-12, atol=1e-14)
        assert np.all(g >= s - 1e-12 * scale)                    # never below the sampling
        assert np.all(g - s <= 1e-9 * np.maximum(scale, 1.0))   # and within its resolution


def test_polynomial_abs_max_degenerate_cases():
    T = np.array(1.0)
    cases = {
        "constant": ([-2.0], 2.0),
        "linear": ([1.0, -3.0], 2.0),
        "double root of f'": ([0.0, 0.0, 0.0, 1.0], 1.0),               # x^3 on [0, 1]
        "interior max": ([0.0, 1.0, -1.0], 0.25),                       # x - x^2
        "quartic, two humps": ([0.0, 0.0, 1.0, -2.0, 1.0], 1.0 / 16),   # x^2 (1 - x)^2
        "tangent": ([0.0, -1.0, 3.0, -2.0], None),
    }
    for name, (c, expected) in cases.items():
        c = np.array(c + [0.0] * (5 - len(c)))
        got = float(poly353.polynomial_abs_max(c, T))
        x = np.linspace(0.0, 1.0, 200_001)
        sampled = np.abs(P.polyval(x, c)).max()
        assert got >= sampled - 1e-15 and got - sampled < 1e-9, name
        if expected is not None:
            assert abs(got - expected) < 1e-14, name


def test_required_scale_puts_the_plan_on_its_limits():
    """s(t) t meets its binding limit with equality (scaling law, with acc and jerk limits)."""
    rng = np.random.default_rng(5)
    w = rng.normal(0.0, 1.0, (4, 6))
    t = rng.uniform(0.5, 4.0, 3)
    v, a, j = rng.uniform(0.5, 2.0, (3, 6))
    for lims in ((v, None, None), (v, a, None), (v, None, j), (v, a, j)):
        s = float(poly353.required_scale(w, t, *lims))
        pk = poly353.peaks(poly353.coefficients(w, s * t), s * t)
        ratios = [np.max(pk.velocity_rad_s / lims[0][:, None])]
        if lims[1] is not None:
            ratios.append(np.max(pk.acceleration_rad_s2 / lims[1][:, None]))
        if lims[2] is not None:
            ratios.append(np.max(pk.jerk_rad_s3 / lims[2][:, None]))
        assert abs(max(ratios) - 1.0) < 1e-12
        # the closed form of the law on the unscaled peaks
        pk0 = poly353.peaks(poly353.coefficients(w, t), t)
        pred = [np.max(pk0.velocity_rad_s / lims[0][:, None])]
        if lims[1] is not None:
            pred.append(np.sqrt(np.max(pk0.acceleration_rad_s2 / lims[1][:, None])))
        if lims[2] is not None:
            pred.append(np.cbrt(np.max(pk0.jerk_rad_s3 / lims[2][:, None])))
        assert abs(max(pred) - s) < 1e-12 * s


def test_evaluate_holds_outside_and_sample_covers_the_end():
    rng = np.random.default_rng(2)
    w = rng.normal(0.0, 1.0, (4, 6))
    traj = poly353.Trajectory353(w, np.array([0.7, 1.3, 0.9]))
    q, qd, qdd = traj.evaluate(np.array([-1.0, 0.0, 2.9, 10.0]))
    assert np.array_equal(q[0], w[0]) and np.all(qd[0] == 0) and np.all(qdd[0] == 0)
    assert np.allclose(q[1], w[0], atol=1e-15)
    assert np.allclose(q[2], w[3], atol=1e-12) and np.allclose(q[3], w[3], atol=1e-12)
    assert np.all(qd[3] == 0) and np.all(qdd[3] == 0)
    t, q, qd, qdd = traj.sample(0.02)
    assert t[0] == 0.0 and t[-1] >= traj.duration_s and t[-2] < traj.duration_s
    assert q.shape == qd.shape == qdd.shape == (t.size, 6)
    # sampled values equal pointwise evaluation; velocity is the derivative of position
    q2, qd2, _ = traj.evaluate(t)
    assert np.array_equal(q, q2) and np.array_equal(qd, qd2)
    h = 1e-6
    qp, _, _ = traj.evaluate(np.array([1.0 + h]))
    qm, _, _ = traj.evaluate(np.array([1.0 - h]))
    _, qd1, _ = traj.evaluate(np.array([1.0]))
    assert np.allclose((qp - qm) / (2 * h), qd1, atol=1e-7)


@pytest.mark.parametrize("bad", [[0.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, np.nan, 1.0], [1.0, 1.0]])
def test_trajectory_rejects_bad_times(bad):
    with pytest.raises(ValueError):
        poly353.Trajectory353(np.zeros((4, 6)), np.array(bad))
