"""The compiled kernels of the MPC step against plain numpy definitions of the same quantities.

* the sample model: the PD sub-step composed ``m`` times one by one (not by powering);
* the Kalman step: the textbook predict and Joseph-form update written with dense matrices;
* condensing: the affine model rolled forward step by step with move-blocked inputs;
* the QP terms: the condensed cost evaluated directly (its gradient at zero and its Hessian);
* the unconstrained QP: ``numpy.linalg.solve`` and the bound checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexctl.control.linear_mpc import AffineModel, MPCProblem, condense, qp_data, solve_condensed
from flexctl.control.mpc import ClosedLoopModel
from flexctl.control.pd import bandwidth_gains
from flexctl.core import kernels
from flexctl.core.plant import FlexibleJointPlant
from flexctl.core.qp import solve_qp

RNG = np.random.default_rng(1414)


@pytest.fixture(scope="module")
def closed_loop(paper_model):
    plant = FlexibleJointPlant(paper_model)
    gains = bandwidth_gains(plant.J, np.diag(plant.dyn.mass_matrix(np.zeros(6))), 30.0, 1.0)
    return ClosedLoopModel(plant, gains, 0.02, 30)


def _state(n: int = 6) -> np.ndarray:
    s = np.zeros(4 * n)
    s[:2 * n] = RNG.uniform(-1, 1, 2 * n)
    s[2 * n:] = RNG.uniform(-0.5, 0.5, 2 * n)
    return s


@pytest.mark.parametrize("m", [1, 7, 30])
def test_sample_model_is_the_pd_substep_composed_m_times(closed_loop, m):
    cl = ClosedLoopModel(closed_loop.plant, closed_loop.gains, 0.02, m)
    s = _state()
    H0, b0 = cl.plant.dyn.mass_and_bias(s[:6], s[12:18])
    Ad, Bd, cd = cl.substep(H0, b0)
    F = Ad - Bd @ cl._Kx
    G = Bd * cl.gains.kp
    A, B, c = np.eye(24), np.zeros((24, 6)), np.zeros(24)
    for _ in range(m):  # s+ = F s + G u + cd, one sub-step after the other
        A, B, c = F @ A, F @ B + G, F @ c + cd
    aff = cl.from_terms(H0, b0)
    scale = np.abs(A).max()
    assert np.abs(aff.A - A).max() <= 1e-12 * scale
    assert np.abs(aff.B - B).max() <= 1e-12 * np.abs(B).max()
    assert np.abs(aff.c - c).max() <= 1e-12 * max(np.abs(c).max(), 1e-300)


def test_kalman_step_is_the_textbook_filter():
    ns, nu, ny = 8, 2, 6
    N = ns + 2 * nu
    A = np.eye(ns) + 0.05 * RNG.standard_normal((ns, ns))
    B = RNG.standard_normal((ns, nu))
    c = RNG.standard_normal(ns)
    Hm = np.zeros((ny, N))
    Hm[:, :ny] = np.eye(ny)
    Hm[:nu, ns:ns + nu] = np.eye(nu)
    Hm[nu:2 * nu, ns + nu:] = np.eye(nu)
    M = RNG.standard_normal((N, N))
    P = M @ M.T + np.eye(N)
    x, u, y = RNG.standard_normal(N), RNG.standard_normal(nu), RNG.standard_normal(ny)
    R, Qd = RNG.uniform(0.1, 1, ny), RNG.uniform(0.01, 0.1, N)
    bias = ns + nu
    # reference: dense matrices
    F = np.eye(N)
    F[:ns, :ns] = A
    F[:ns, bias:] = -B
    xp = x.copy()
    xp[:ns] = A @ x[:ns] + B @ (u - x[bias:]) + c
    Pp = F @ P @ F.T + np.diag(Qd)
    S = Hm @ Pp @ Hm.T + np.diag(R)
    K = Pp @ Hm.T @ np.linalg.inv(S)
    x_ref = xp + K @ (y - Hm @ xp)
    IKH = np.eye(N) - K @ Hm
    P_ref = IKH @ Pp @ IKH.T + K @ np.diag(R) @ K.T
    xn, Pn, ok = kernels.kalman_step(x, P, A, B, c, u, bias, Hm, R, Qd, y)
    assert ok
    assert np.allclose(xn, x_ref, rtol=1e-12, atol=1e-12)
    assert np.allclose(Pn, P_ref, rtol=1e-12, atol=1e-12)
    _, _, ok = kernels.kalman_step(x, P, A, B, c, u, bias, Hm, -10 * np.ones(ny) - np.diag(S), Qd, y)
    assert not ok  # innovation covariance made indefinite


def _rollout(model: AffineModel, x0: np.ndarray, U: np.ndarray, np_: int) -> np.ndarray:
    """Outputs y(1..np_) of the model under the moves U (nc, nu), the last one held."""
    x, ys = x0.copy(), []
    for m in range(np_):
        x = model.A @ x + model.B @ U[min(m, len(U) - 1)] + model.c
        ys.append(model.C @ x)
    return np.concatenate(ys)


@pytest.mark.parametrize("np_,nc", [(1, 1), (6, 1), (9, 4), (30, 5)])
def test_condensing_predicts_the_rolled_out_model(np_, nc):
    nx, nu, ny = 7, 3, 2
    A = 0.9 * np.eye(nx) + 0.05 * RNG.standard_normal((nx, nx))
    model = AffineModel(A, RNG.standard_normal((nx, nu)), RNG.standard_normal(nx), RNG.standard_normal((ny, nx)))
    pred = condense(model, np_, nc)
    for _ in range(3):
        x0, U = RNG.standard_normal(nx), RNG.standard_normal((nc, nu))
        ref = _rollout(model, x0, U, np_)
        got = pred.Fx @ x0 + pred.Fu @ U.reshape(-1) + pred.f
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-12)
    for i in range(np_):  # impulse responses C A^i B
        assert np.allclose(pred.impulse[i], model.C @ np.linalg.matrix_power(A, i) @ model.B, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("with_ff", [False, True])
def test_qp_terms_are_the_condensed_cost(with_ff):
    nx, nu, ny, np_, nc = 6, 2, 3, 8, 3
    A = 0.9 * np.eye(nx) + 0.05 * RNG.standard_normal((nx, nx))
    model = AffineModel(A, RNG.standard_normal((nx, nu)), RNG.standard_normal(nx), RNG.standard_normal((ny, nx)))
    pred = condense(model, np_, nc)
    prob = MPCProblem(RNG.uniform(0.5, 2, ny), RNG.uniform(0.1, 1, nu), -np.full(nu, 3.0), np.full(nu, 3.0))
    x0, r, u_prev = RNG.standard_normal(nx), RNG.standard_normal((np_, ny)), RNG.standard_normal(nu)
    uff = RNG.standard_normal((np_, nu)) if with_ff else np.zeros((np_, nu))

    def cost(delta: np.ndarray) -> float:
        """The cost of the offsets ``delta`` (nc, nu) from ``uff`` written out step by step."""
        x, J, prev = x0.copy(), 0.0, u_prev
        for m in range(np_):
            u = uff[m] + delta[min(m, nc - 1)]
            x = model.A @ x + model.B @ u + model.c
            J += np.sum(prob.q_weight * (model.C @ x - r[m]) ** 2)
            if m < nc:
                J += np.sum(prob.r_weight * (u - prev) ** 2)
                prev = u
        return J

    P, q = qp_data(pred, x0, r, u_prev, prob, u_ff=uff if with_ff else None)
    assert np.allclose(P, P.T, rtol=1e-13, atol=0)
    for _ in range(3):  # a quadratic: cost(d) - cost(0) = 1/2 d'Pd + q'd exactly
        d = RNG.standard_normal(nc * nu)
        lhs = cost(d.reshape(nc, nu)) - cost(np.zeros((nc, nu)))
        assert np.isclose(lhs, 0.5 * d @ P @ d + q @ d, rtol=1e-10, atol=1e-10)
    # the bounds of the offsets: every step's input within u_lo..u_hi, the held move the tightest
    sol = solve_condensed(pred, x0, r, u_prev, prob, u_ff=uff if with_ff else None, unconstrained_first=True)
    assert sol.ok
    delta = sol.u - uff[:nc]
    u_all = np.array([uff[m] + delta[min(m, nc - 1)] for m in range(np_)])
    assert np.all(u_all >= prob.u_lo - 1e-7) and np.all(u_all <= prob.u_hi + 1e-7)


def test_unconstrained_qp_against_numpy():
    M = RNG.standard_normal((5, 5))
    P = M @ M.T + np.eye(5)
    q = RNG.standard_normal(5)
    x_ref = np.linalg.solve(P, -q)
    x, code, obj = kernels.unconstrained_qp(P, q, np.empty(0), np.empty(0))
    assert code == 3 and np.allclose(x, x_ref, rtol=1e-13, atol=1e-13)
    assert np.isclose(obj, 0.5 * x_ref @ P @ x_ref + q @ x_ref, rtol=1e-13)
    assert kernels.unconstrained_qp(P, q, x_ref - 1, x_ref + 1)[1] == 3
    assert kernels.unconstrained_qp(P, q, x_ref - 1, x_ref - 0.5)[1] == 2
    assert kernels.unconstrained_qp(P, q, np.full(5, np.nan), x_ref + 1)[1] == 2  # NaN bounds are never met
    assert kernels.unconstrained_qp(-P, q, np.empty(0), np.empty(0))[1] == 1
    bad = P.copy()
    bad[1, 2] = np.inf
    assert kernels.unconstrained_qp(bad, q, np.empty(0), np.empty(0))[1] == 0
    res = solve_qp(bad, q, lb=-np.ones(5), ub=np.ones(5), unconstrained_first=True)
    assert res.status == "InvalidData" and not res.ok
    assert solve_qp(bad, q, lb=-np.ones(5), ub=np.ones(5)).status == "InvalidData"
