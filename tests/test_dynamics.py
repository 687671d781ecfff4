"""Rigid-body dynamics against closed forms and physical invariants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexctl.core.dynamics import Dynamics
from flexctl.core.robot import RobotModel

RNG = np.random.default_rng(11)
QS = RNG.uniform(-np.pi, np.pi, (8, 6))
QDS = RNG.uniform(-2, 2, (8, 6))


def test_mass_matrix_symmetric_positive_definite(paper_plant):
    H = paper_plant.dyn.mass_matrix(QS)
    assert np.allclose(H, np.swapaxes(H, -1, -2), atol=1e-14)
    assert np.all(np.linalg.eigvalsh(H) > 0)


def test_mass_matrix_excludes_motor_inertia(paper_plant, paper_model):
    """docs/model.md: J lives in the motor equation only; H(0) diagonal is the link-only value."""
    H0 = paper_plant.dyn.mass_matrix(np.zeros(6))
    # docs/control.md quotes the bandwidth rule's Kp = (J + H_ii) w^2 = (2397, 4010, 844, 173, 154, 175) at w = 30
    kp = (paper_model.motor_inertia + np.diag(H0)) * 30.0 ** 2
    assert np.allclose(kp, [2397, 4010, 844, 173, 154, 175], rtol=2e-3)
    assert np.allclose(paper_model.motor_inertia, [0.7840, 2.3248, 0.5769, 0.1908, 0.1707, 0.1941], atol=1e-4)


def test_gravity_is_gradient_of_potential(paper_plant):
    dyn = paper_plant.dyn
    eps = 1e-6
    for q in QS:
        num = np.array([(dyn.potential_energy(q + eps * e) - dyn.potential_energy(q - eps * e)) / (2 * eps)
                        for e in np.eye(6)])
        assert np.allclose(dyn.gravity(q), num, atol=1e-7)


def test_coriolis_matches_christoffel_form(paper_plant):
    """C(q, qd) qd = dH/dt qd - 1/2 d/dq (qd' H qd), from finite differences of H alone."""
    dyn = paper_plant.dyn
    eps = 1e-6
    for q, qd in zip(QS, QDS):
        dH = [(dyn.mass_matrix(q + eps * e) - dyn.mass_matrix(q - eps * e)) / (2 * eps) for e in np.eye(6)]
        Hdot = sum(dH[k] * qd[k] for k in range(6))
        grad = np.array([qd @ dH[k] @ qd for k in range(6)])
        expected = Hdot @ qd - 0.5 * grad
        assert np.allclose(dyn.bias(q, qd) - dyn.gravity(q), expected, atol=1e-7)


def test_rnea_consistent_with_mass_and_bias(paper_plant):
    dyn = paper_plant.dyn
    qdd = RNG.uniform(-3, 3, QS.shape)
    H, b = dyn.mass_and_bias(QS, QDS)
    assert np.allclose(np.einsum("bij,bj->bi", H, qdd) + b, dyn.rnea(QS, QDS, qdd), atol=1e-12)


def _two_link(m1=1.3, m2=0.8, a1=0.5, a2=0.4, lc1=0.2, lc2=0.15, I1=0.03, I2=0.02, g=9.81):
    model = RobotModel.from_params(
        "planar2", "standard", np.array([[0.0, a1, 0.0], [0.0, a2, 0.0]]),
        mass=np.array([m1, m2]),
        com=np.array([[lc1 - a1, 0, 0], [lc2 - a2, 0, 0]]),  # COM in the distal frame
        inertia=np.array([np.diag([0, 0, I1]), np.diag([0, 0, I2])]),
        gravity=np.array([0.0, -g, 0.0]))
    return model, (m1, m2, a1, a2, lc1, lc2, I1, I2, g)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3.1, 3.1), min_size=6, max_size=6))
def test_two_link_planar_matches_lagrange(v):
    """A planar 2-link arm against its closed-form Lagrange equations."""
    model, (m1, m2, a1, a2, lc1, lc2, I1, I2, g) = _two_link()
    q, qd, qdd = np.array(v[:2]), np.array(v[2:4]), np.array(v[4:6])
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    H = np.array([[I1 + I2 + m1 * lc1 ** 2 + m2 * (a1 ** 2 + lc2 ** 2 + 2 * a1 * lc2 * c2),
                   I2 + m2 * (lc2 ** 2 + a1 * lc2 * c2)],
                  [I2 + m2 * (lc2 ** 2 + a1 * lc2 * c2), I2 + m2 * lc2 ** 2]])
    hh = -m2 * a1 * lc2 * s2
    Cqd = np.array([hh * (2 * qd[0] * qd[1] + qd[1] ** 2), -hh * qd[0] ** 2])
    G = np.array([(m1 * lc1 + m2 * a1) * g * np.cos(q[0]) + m2 * lc2 * g * np.cos(q[0] + q[1]),
                  m2 * lc2 * g * np.cos(q[0] + q[1])])
    dyn = Dynamics(model)
    assert np.allclose(dyn.mass_matrix(q), H, atol=1e-12)
    assert np.allclose(dyn.rnea(q, qd, qdd), H @ qdd + Cqd + G, atol=1e-11)


def test_batched_equals_pointwise(paper_plant):
    dyn = paper_plant.dyn
    H, b = dyn.mass_and_bias(QS, QDS)
    for i in range(len(QS)):
        Hi, bi = dyn.mass_and_bias(QS[i], QDS[i])
        assert np.array_equal(H[i], Hi) or np.allclose(H[i], Hi, atol=1e-15)
        assert np.allclose(b[i], bi, atol=1e-13)


@pytest.mark.parametrize("q", [np.zeros(6), np.radians([10, -20, 30, -40, 50, -60])])
def test_kinetic_energy_is_half_qd_h_qd(paper_plant, q):
    """Kinetic energy from link velocities (sum of 1/2 m v^2 + 1/2 w' I w) equals 1/2 qd' H qd."""
    dyn = paper_plant.dyn
    model = paper_plant.model
    qd = np.array([0.3, -0.5, 0.7, 1.1, -0.9, 0.4])
    # independent: finite-difference link COM velocities and orientation rates
    eps = 1e-7
    from flexctl.core.kinematics import link_transforms

    Tp, Tm = link_transforms(model, q + eps * qd), link_transforms(model, q - eps * qd)
    T = link_transforms(model, q)
    ke = 0.0
    for i in range(6):
        cp = Tp[i + 1, :3, 3] + Tp[i + 1, :3, :3] @ model.com[i]
        cm = Tm[i + 1, :3, 3] + Tm[i + 1, :3, :3] @ model.com[i]
        v = (cp - cm) / (2 * eps)
        W = (Tp[i + 1, :3, :3] - Tm[i + 1, :3, :3]) / (2 * eps) @ T[i + 1, :3, :3].T
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        Ib = T[i + 1, :3, :3] @ model.inertia[i] @ T[i + 1, :3, :3].T
        ke += 0.5 * model.mass[i] * v @ v + 0.5 * w @ Ib @ w
    assert np.isclose(dyn.kinetic_energy(q, qd), ke, rtol=1e-7)
