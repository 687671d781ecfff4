"""The general joint form (origin, axis, post) reproduces the DH path it replaced.

``tests/data/dh_reference.npz`` holds link transforms, Jacobians, H, C q' + G and inverse
dynamics computed by the DH-only code before the general chain (commit 4deb0b2) at 50 random
states of the paper arm and the LeArm; the general form must give the same numbers (the paper
arm's exactly up to the sign of zeros, everything to 1e-12).
"""

from pathlib import Path

import numpy as np
import pytest

from flexctl.config.schema import load_robot
from flexctl.core.dynamics import Dynamics
from flexctl.core.kinematics import fk, jacobian, joint_basis, link_transforms
from flexctl.core.robot import RobotModel, rpy_matrix

REF = np.load(Path(__file__).parent / "data" / "dh_reference.npz")


@pytest.mark.parametrize("name", ["paper-arm", "learm"])
def test_kinematics_match_the_dh_path(name):
    key = name.replace("-", "_")
    m = load_robot(name).to_model()
    q = REF[key + "_q"]
    np.testing.assert_allclose(link_transforms(m, q), REF[key + "_T"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(jacobian(m, q), REF[key + "_J"], rtol=0, atol=1e-12)


def test_paper_arm_dynamics_bit_for_bit():
    m = load_robot("paper-arm").to_model()
    q, qd, qdd = REF["paper_arm_q"], REF["paper_arm_qd"], REF["paper_arm_qdd"]
    d = Dynamics(m)
    H, b = d.mass_and_bias(q, qd)
    # == compares -0.0 equal to 0.0: this is bit-for-bit up to the sign of zeros
    assert np.array_equal(H, REF["paper_arm_H"])
    assert np.array_equal(b, REF["paper_arm_b"])
    assert np.array_equal(d.rnea(q, qd, qdd), REF["paper_arm_rnea"])
    assert np.array_equal(link_transforms(m, q), REF["paper_arm_T"])


def _dh_closed_form(model):
    """The closed-form DH basis (independent of the general form's products)."""
    ca, sa, a, d = np.cos(model.alpha), np.sin(model.alpha), model.a, model.d
    n = model.n
    C0, C1, C2 = np.zeros((n, 4, 4)), np.zeros((n, 4, 4)), np.zeros((n, 4, 4))
    C0[:, 3, 3] = 1.0
    if model.convention == "standard":
        C1[:, 0, 0], C2[:, 0, 1], C2[:, 0, 2], C1[:, 0, 3] = 1.0, -ca, sa, a
        C2[:, 1, 0], C1[:, 1, 1], C1[:, 1, 2], C2[:, 1, 3] = 1.0, ca, -sa, a
        C0[:, 2, 1], C0[:, 2, 2], C0[:, 2, 3] = sa, ca, d
    else:
        C1[:, 0, 0], C2[:, 0, 1], C0[:, 0, 3] = 1.0, -1.0, a
        C2[:, 1, 0], C1[:, 1, 1], C0[:, 1, 2], C0[:, 1, 3] = ca, ca, -sa, -sa * d
        C2[:, 2, 0], C1[:, 2, 1], C0[:, 2, 2], C0[:, 2, 3] = sa, sa, ca, ca * d
    return C0, C1, C2


@pytest.mark.parametrize("name", ["paper-arm", "learm"])
def test_dh_rows_give_the_closed_form_basis_exactly(name):
    m = load_robot(name).to_model()
    for got, want in zip(joint_basis(m)[:3], _dh_closed_form(m)):
        assert np.array_equal(got, want)


def test_general_axis_is_a_rotation_about_that_axis():
    # one joint about an arbitrary axis at an arbitrary origin: A = P Rot(k, q) (Rodrigues, scipy-free)
    rng = np.random.default_rng(3)
    k = rng.normal(size=3)
    k /= np.linalg.norm(k)
    P = np.eye(4)
    P[:3, :3], P[:3, 3] = rpy_matrix(rng.uniform(-3, 3, 3)), rng.normal(size=3)
    m = RobotModel.from_chain("one", P[None], k[None], mass=[1.0], com=[[0.1, 0.2, 0.3]],
                              inertia=np.eye(3)[None] * 0.01)
    q = 0.7
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rk = np.eye(3) + np.sin(q) * K + (1 - np.cos(q)) * K @ K
    T = link_transforms(m, np.array([q]))[-1]
    np.testing.assert_allclose(T[:3, :3], P[:3, :3] @ Rk, atol=1e-14)
    np.testing.assert_allclose(T[:3, 3], P[:3, 3], atol=1e-14)
    # a single rigid body turning about a fixed axis: H = m |k x r|^2 + k' I k (base-frame k, r)
    kb = P[:3, :3] @ k
    r = T[:3, :3] @ np.array([0.1, 0.2, 0.3])
    Ib = T[:3, :3] @ (np.eye(3) * 0.01) @ T[:3, :3].T
    H = Dynamics(m).mass_matrix(np.array([q]))
    np.testing.assert_allclose(H[0, 0], np.cross(kb, r) @ np.cross(kb, r) + kb @ Ib @ kb, rtol=1e-13)
    np.testing.assert_allclose(fk(m, np.array([q]))[0], P[:3, 3], atol=1e-14)


def test_rpy_round_trip_including_gimbal_lock():
    from flexctl.core.robot import matrix_rpy

    rng = np.random.default_rng(5)
    for rpy in [*rng.uniform(-3, 3, (20, 3)), [0.3, np.pi / 2, 0.0], [-1.0, -np.pi / 2, 0.0]]:
        R = rpy_matrix(rpy)
        np.testing.assert_allclose(rpy_matrix(matrix_rpy(R)), R, atol=1e-14)


def test_combined_bodies_dumbbell():
    from flexctl.core.robot import combine_bodies

    # two point masses 1 kg and 3 kg on the x axis at 0 and 0.4 m: COM at 0.3 m,
    # inertia about the COM m1 0.3^2 + m2 0.1^2 = 0.12 about y and z, 0 about x
    m, c, inertia = combine_bodies(np.array([1.0, 3.0]), np.array([[0, 0, 0], [0.4, 0, 0]]), np.zeros((2, 3, 3)))
    assert m == 4.0
    np.testing.assert_allclose(c, [0.3, 0, 0], atol=1e-15)
    np.testing.assert_allclose(inertia, np.diag([0.0, 0.12, 0.12]), atol=1e-15)
