"""Kinematics against the paper's tables, explicit matrix products, finite differences and round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexctl import paper
from flexctl.config.schema import load_robot
from flexctl.core.kinematics import fk, ik_position, jacobian, link_transforms
from tests.conftest import CONFIGS


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    M = np.eye(4)
    i, j = {"x": (1, 2), "z": (0, 1)}[axis]
    M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
    return M


def _trans(axis: str, d: float) -> np.ndarray:
    M = np.eye(4)
    M[{"x": 0, "z": 2}[axis], 3] = d
    return M


def _explicit_fk(model, q):
    T = np.eye(4)
    for i in range(model.n):
        th = q[i] + model.offset[i]
        if model.convention == "standard":
            A = _rot("z", th) @ _trans("z", model.d[i]) @ _trans("x", model.a[i]) @ _rot("x", model.alpha[i])
        else:
            A = _rot("x", model.alpha[i]) @ _trans("x", model.a[i]) @ _rot("z", th) @ _trans("z", model.d[i])
        T = T @ A
    return T


def test_table4_reproduces_table3(paper_model, table4_rad):
    """docs/paper-values.md: FK of the Table 4 waypoints is within 0.5 mm of the paper's Table 3."""
    p, _ = fk(paper_model, table4_rad)
    err = np.linalg.norm(p * 1e3 - np.array(paper.TABLE3_MM), axis=1)
    assert np.all(err < 0.5), err
    # and equals the values docs/paper-values.md lists (computed with a2 = 431.8 mm, d4 = 431 mm, +90 deg on joint 2)
    spec = np.array([(-431.00, -150.00, 452.10), (-444.15, -128.54, 452.18),
                     (-468.11, -130.06, 452.17), (-478.73, -149.16, 452.08)])
    assert np.allclose(p * 1e3, spec, atol=0.006)


@pytest.mark.parametrize("robot", ["paper-arm", "learm"])
def test_batched_fk_matches_explicit_products(robot):
    model = load_robot(robot, base=CONFIGS).to_model()
    rng = np.random.default_rng(3)
    Q = rng.uniform(-np.pi, np.pi, (7, model.n))
    T = link_transforms(model, Q)[:, -1]
    for q, Tq in zip(Q, T):
        assert np.allclose(Tq, _explicit_fk(model, q), atol=1e-14)


def test_learm_zero_pose():
    """Modified DH of Table 7 at q = 0: the planar chain stretches along x at shoulder height."""
    model = load_robot("learm", base=CONFIGS).to_model()
    p, _ = fk(model, np.zeros(6))
    assert np.allclose(p, [0.100 + 0.090 + 0.156, 0.0, 0.149], atol=1e-12)


@pytest.mark.parametrize("robot", ["paper-arm", "learm"])
def test_jacobian_matches_finite_differences(robot):
    model = load_robot(robot, base=CONFIGS).to_model()
    rng = np.random.default_rng(7)
    for q in rng.uniform(-2.5, 2.5, (5, model.n)):
        J = jacobian(model, q)
        eps = 1e-6
        num_v = np.zeros((3, model.n))
        num_w = np.zeros((3, model.n))
        R0 = fk(model, q)[1]
        for j in range(model.n):
            dq = np.zeros(model.n)
            dq[j] = eps
            pp, Rp = fk(model, q + dq)
            pm, Rm = fk(model, q - dq)
            num_v[:, j] = (pp - pm) / (2 * eps)
            W = (Rp - Rm) / (2 * eps) @ R0.T  # skew(omega)
            num_w[:, j] = [W[2, 1], W[0, 2], W[1, 0]]
        assert np.allclose(J[:3], num_v, atol=1e-8)
        assert np.allclose(J[3:], num_w, atol=1e-8)


@pytest.mark.parametrize("start_deg", [(0, 0, 0), (10, -20, 15), (-30, 25, -40), (5, 40, -60)])
def test_ik_round_trip_from_several_starts(paper_model, table4_rad, start_deg):
    q0 = np.zeros(6)
    q0[:3] = np.radians(start_deg)
    for target_q in table4_rad:
        p, _ = fk(paper_model, target_q)
        res = ik_position(paper_model, p, q0, joints=[0, 1, 2], tol_m=1e-8)
        assert res.success, res.reason
        p2, _ = fk(paper_model, res.q)
        assert np.linalg.norm(p2 - p) * 1e3 < 0.01  # 0.01 mm
        assert np.allclose(res.q[3:], q0[3:])  # held joints stay


def test_ik_unreachable_reports_failure(paper_model):
    res = ik_position(paper_model, np.array([2.0, 0.0, 0.0]), np.zeros(6), joints=[0, 1, 2],
                      rng=np.random.default_rng(0))
    assert not res.success
    assert res.residual_m > 0.5
    assert "out of reach" in res.reason


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1.2, 1.2), min_size=3, max_size=3))
def test_ik_recovers_reachable_points(qs):
    model = load_robot("paper-arm", base=CONFIGS).to_model()
    q = np.zeros(6)
    q[:3] = qs
    p, _ = fk(model, q)
    res = ik_position(model, p, np.zeros(6), joints=[0, 1, 2], tol_m=1e-8, rng=np.random.default_rng(1))
    assert res.success and np.linalg.norm(fk(model, res.q)[0] - p) < 1e-8


def test_fk_and_ik_commands(cli):
    deg = [str(v) for v in paper.TABLE4_DEG[3]]
    r = cli("fk", "--robot", "paper-arm", "--deg", *deg, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert np.allclose(out["position_mm"], [-478.73, -149.16, 452.08], atol=0.006)
    R = np.array(out["rotation"])
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    r = cli("ik", "--robot", "paper-arm", "--mm", *map(str, out["position_mm"]), "--json")
    assert r.returncode == 0, r.stderr
    ik = json.loads(r.stdout)
    assert ik["success"] and ik["residual_mm"] < 0.01 and len(ik["q_deg"]) == 6
    assert np.allclose(ik["q_deg"][:3], paper.TABLE4_DEG[3][:3], atol=1e-4)


def test_ik_command_unreachable_exits_nonzero(cli):
    r = cli("ik", "--mm", "5000", "0", "0", "--json")
    assert r.returncode == 2
    assert json.loads(r.stdout)["success"] is False
    assert "Traceback" not in r.stderr


def test_fk_command_bad_robot(cli):
    r = cli("fk", "--robot", "nope", "--deg", "0", "0", "0", "0", "0", "0")
    assert r.returncode == 2 and "nope" in r.stderr and "Traceback" not in r.stderr
