"""MPC layer: condensed QP against least-squares references, bounds, failures, the arm model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import lsq_linear

from flexctl.config.schema import load_config
from flexctl.control.linear_mpc import AffineModel, MPCProblem, condense, solve_condensed
from flexctl.control.mpc import ClosedLoopModel, MPCSettings, SetpointMPC
from flexctl.control.pd import bandwidth_gains, pd_feedback_matrix
from flexctl.core.integrator import TrapezoidWindowIntegrator
from flexctl.core.plant import FlexibleJointPlant
from flexctl.core.qp import solve_qp
from flexctl.core.robot import RobotModel
from flexctl.errors import SolverError
from tests.conftest import PAPER_CFG


def _small_model(seed: int = 0):
    """A 3-state, 2-input, 2-output stable linear plant with an offset."""
    rng = np.random.default_rng(seed)
    A = 0.9 * np.linalg.qr(rng.standard_normal((3, 3)))[0]
    B = rng.standard_normal((3, 2))
    c = 0.01 * rng.standard_normal(3)
    C = rng.standard_normal((2, 3))
    return AffineModel(A, B, c, C)


def _brute_prediction(model: AffineModel, x0, U_full):
    """Simulate y(1..np) for a full input sequence (independent of condense)."""
    x, ys = x0.copy(), []
    for u in U_full:
        x = model.A @ x + model.B @ u + model.c
        ys.append(model.C @ x)
    return np.concatenate(ys)


def _weighted_lsq(model, x0, ref, u_prev, q, r, np_, nc, u_ff=None):
    """The MPC objective as an explicit least-squares problem in the nc free moves."""
    nu = model.B.shape[1]
    uff = np.zeros((np_, nu)) if u_ff is None else u_ff

    def full(delta):
        d = delta.reshape(nc, nu)
        held = np.vstack([d, np.repeat(d[-1:], np_ - nc, axis=0)])
        return uff + held

    def residual(delta):
        U = full(delta)
        ey = (_brute_prediction(model, x0, U) - ref.reshape(-1)) * np.sqrt(np.tile(q, np_))
        prev = np.vstack([u_prev, U[:nc - 1]])
        eu = (U[:nc] - prev).reshape(-1) * np.sqrt(np.tile(r, nc))
        return np.concatenate([ey, eu])

    # residual is affine in delta: build its matrix column by column
    z = np.zeros(nc * nu)
    r0 = residual(z)
    M = np.column_stack([residual(e) - r0 for e in np.eye(nc * nu)])
    return M, -r0, full


@pytest.mark.parametrize("u_ff", [False, True])
def test_unconstrained_mpc_equals_least_squares(u_ff):
    model = _small_model()
    np_, nc = 8, 3
    rng = np.random.default_rng(1)
    x0 = rng.standard_normal(3)
    ref = rng.standard_normal((np_, 2))
    u_prev = rng.standard_normal(2)
    uff = rng.standard_normal((np_, 2)) if u_ff else None
    q, r = np.array([1.0, 2.0]), np.array([0.1, 0.3])
    prob = MPCProblem(q, r, np.full(2, -1e3), np.full(2, 1e3))
    sol = solve_condensed(condense(model, np_, nc), x0, ref, u_prev, prob, u_ff=uff)
    assert sol.ok
    M, b, full = _weighted_lsq(model, x0, ref, u_prev, q, r, np_, nc, uff)
    delta = np.linalg.lstsq(M, b, rcond=None)[0]
    assert np.allclose(sol.u, full(delta)[:nc], atol=1e-7)


def test_active_bounds_respected_and_optimal():
    model = _small_model(2)
    np_, nc = 10, 4
    x0 = np.array([1.0, -2.0, 0.5])
    ref = np.full((np_, 2), 3.0)  # far away: bounds must bind
    u_prev = np.zeros(2)
    q, r = np.ones(2), np.full(2, 0.01)
    lo, hi = np.array([-0.2, -0.3]), np.array([0.25, 0.1])
    sol = solve_condensed(condense(model, np_, nc), x0, ref, u_prev, MPCProblem(q, r, lo, hi))
    assert sol.ok
    assert np.all(sol.u >= lo - 1e-9) and np.all(sol.u <= hi + 1e-9)
    assert np.any(np.isclose(sol.u, lo, atol=1e-6) | np.isclose(sol.u, hi, atol=1e-6))
    M, b, _ = _weighted_lsq(model, x0, ref, u_prev, q, r, np_, nc)
    ref_sol = lsq_linear(M, b, bounds=(np.tile(lo, nc), np.tile(hi, nc)), tol=1e-12)
    assert np.allclose(sol.u.reshape(-1), ref_sol.x, atol=1e-6)


def test_rate_limits_respected():
    model = _small_model(3)
    np_, nc = 6, 3
    du = np.array([0.05, 0.02])
    prob = MPCProblem(np.ones(2), np.full(2, 1e-3), np.full(2, -5.0), np.full(2, 5.0), du)
    u_prev = np.array([0.1, -0.1])
    sol = solve_condensed(condense(model, np_, nc), np.ones(3), np.full((np_, 2), 2.0), u_prev, prob)
    moves = np.diff(np.vstack([u_prev, sol.u]), axis=0)
    assert np.all(np.abs(moves) <= du + 1e-8)
    assert np.any(np.isclose(np.abs(moves), du, atol=1e-6))


def test_qp_wrapper_against_linear_solve():
    rng = np.random.default_rng(5)
    M = rng.standard_normal((12, 12))
    P = M @ M.T + np.eye(12)
    q = rng.standard_normal(12)
    res = solve_qp(P, q)
    assert res.ok and res.status == "Solved"
    assert np.allclose(res.x, np.linalg.solve(P, -q), atol=1e-8)


def test_infeasible_qp_reported_not_hidden():
    P = np.eye(2)
    q = np.zeros(2)
    res = solve_qp(P, q, G=np.array([[1.0, 0.0], [1.0, 0.0]]), lo=np.array([1.0, -np.inf]),
                   hi=np.array([np.inf, -1.0]))
    assert not res.ok and res.x is None
    assert "Infeasible" in res.status and res.reason


def _arm():
    cfg = load_config(PAPER_CFG)
    model = cfg.robot.to_model()
    plant = FlexibleJointPlant(model)
    gains = bandwidth_gains(plant.J, np.diag(plant.dyn.mass_matrix(np.zeros(6))), 30.0, 1.0)
    return plant, gains


def test_mpc_failure_falls_back_or_raises():
    """An infeasible QP (rate limit cannot reach the bounded region): 'hold' falls back, 'error' raises."""
    plant, gains = _arm()
    model = ClosedLoopModel(plant, gains, 0.02, 30)
    s0 = plant.equilibrium(np.zeros(6))
    ref = np.zeros((30, 6))
    settings = dict(np_=30, nc=5, q_weight=np.ones(6), r_weight=np.full(6, 1e-3),
                    u_lo=np.full(6, 1.0), u_hi=np.full(6, 2.0), du_max=np.full(6, 1e-3), blocking="setpoint")
    u_prev = np.zeros(6)  # 1 rad below the box, moves of 1 mrad: infeasible
    hold = SetpointMPC(model, MPCSettings(**settings, on_failure="hold"))
    step = hold.step(s0, ref, u_prev)
    assert step.fallback and hold.fallbacks == 1 and not step.solution.ok
    assert np.all(np.isfinite(step.u0))
    assert hold.stats()["status_counts"] != {"Solved": 1}
    strict = SetpointMPC(model, MPCSettings(**settings, on_failure="error"))
    with pytest.raises(SolverError, match="MPC QP failed"):
        strict.step(s0, ref, u_prev)


@pytest.mark.parametrize("damped", [False, True])
def test_substep_discretisation_is_exact(damped):
    """The modal ZOH map equals the matrix exponential (and the damped path uses it directly)."""
    plant, gains = _arm()
    if damped:
        m = plant.model
        plant = FlexibleJointPlant(RobotModel(**{**m.__dict__, "spring_damping": np.full(6, 0.5),
                                                 "friction": np.full(6, 0.1)}))
    model = ClosedLoopModel(plant, gains, 0.02, 30)
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6)
    H0, b0 = plant.dyn.mass_and_bias(q, qd)
    Ad, Bd, cd = model.substep(H0, b0)
    Ac, Bc, cc = model.continuous(H0, b0)
    N = 24
    aug = np.zeros((31, 31))
    aug[:N, :N], aug[:N, N:30], aug[:N, -1] = Ac, Bc, cc
    E = expm(aug * model.h)
    assert np.allclose(Ad, E[:N, :N], rtol=1e-9, atol=1e-9)
    assert np.allclose(Bd, E[:N, N:30], rtol=1e-9, atol=1e-14)
    assert np.allclose(cd, E[:N, -1], rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("a", [1.9, 2.1])
def test_the_pd_substep_loop_is_stable_only_while_kd_h_over_the_rotor_inertia_is_below_2(a):
    """Closed form: over a PD update h the spring and link barely move, so a rotor under a held
    derivative torque follows v+ = (1 - Kd h / J) v; the loop is unstable once Kd h / J > 2 (the
    limit a bandwidth-rule PD reaches on a light rotor at a high link inertia). Both the sub-step
    model and the nonlinear plant's integrator show it."""
    from flexctl.control.pd import PDGains

    plant, gains = _arm()
    h = 0.02 / 30
    kd = gains.kd.copy()
    kd[0] = a * plant.J[0] / h
    pd = PDGains(gains.kp, kd)
    s = plant.equilibrium(np.zeros(6))
    H0, b0 = plant.dyn.mass_and_bias(s[:6], np.zeros(6))
    eig = np.linalg.eigvals(ClosedLoopModel(plant, pd, h, 1).from_terms(H0, b0).A)
    rotor = eig[np.argmin(np.abs(eig - (1.0 - a)))]  # the other modes sit at |lambda| ~ 1 over one h
    assert abs(rotor - (1.0 - a)) < 0.02 * a
    assert (abs(rotor) > 1.0) == (a > 2.0)
    # the nonlinear plant: a motor-speed perturbation over one sample of 30 PD updates
    s[18] += 1e-3
    integ = TrapezoidWindowIntegrator(plant, h, 30)
    end = integ.step(s, pd_feedback_matrix(pd), np.tile(pd.kp * s[6:12], (30, 1))).states[-1]
    growth = abs(end[18]) / 1e-3
    assert (growth > 5.0) if a > 2.0 else (growth < 0.2), growth


def _differenced_loop(plant, pd, h):
    """The sub-step map with the PD's speed differenced from the motor angles of two updates:
    state ``[s_j, theta_{j-1}]``, ``tau_j = -Kp theta_j - Kd (theta_j - theta_{j-1}) / h``."""
    n, N = plant.n, 4 * plant.n
    s = plant.equilibrium(np.zeros(n))
    H0, b0 = plant.dyn.mass_and_bias(s[:n], np.zeros(n))
    Ad, Bd, _ = ClosedLoopModel(plant, pd, h, 1).substep(H0, b0)
    T = np.zeros((n, N + n))
    T[:, n:2 * n] = -np.diag(pd.kp) - np.diag(pd.kd) / h
    T[:, N:] = np.diag(pd.kd) / h
    M = np.zeros((N + n, N + n))
    M[:N, :N] = Ad
    M[:N] += Bd @ T
    M[N:, n:2 * n] = np.eye(n)
    return M


def _differenced_mode(a):
    """The update mode of joint 1 at update ratio ``a`` in :func:`_differenced_loop`: of the modes
    that ring near a quarter of the update rate, the one nearest the closed form's modulus sqrt(a/2)."""
    from flexctl.control.pd import PDGains

    plant, gains = _arm()
    h = 0.02 / 30
    kd = gains.kd.copy()
    kd[0] = a * plant.J[0] / h
    eig = np.linalg.eigvals(_differenced_loop(plant, PDGains(gains.kp, kd), h))
    fast = eig[np.abs(eig.imag) > 0.5]
    return fast[np.argmin(np.abs(np.abs(fast) - np.sqrt(a / 2.0)))]


@pytest.mark.parametrize("a", [1.6, 1.96])
def test_with_differenced_speeds_the_pd_update_mode_keeps_sqrt_a_over_2_per_update(a):
    """Closed form (flexctl.control.pd.update_limit): a speed differenced from the angles of two
    updates is the mean speed over the update, so the rotor follows v+ = v - (a/2)(v + v-), whose
    complex poles have modulus sqrt(a/2). The full sub-step model (springs, links) has that mode."""
    assert abs(abs(_differenced_mode(a)) - np.sqrt(a / 2.0)) < 0.005


def test_at_the_differenced_update_limit_a_sample_leaves_1_over_e_of_the_update_mode():
    """At ``update_limit(30, differenced=True)`` the full sub-step model's update mode keeps 1/e of
    itself over the 30 updates of a sample (and its modulus is still sqrt(a/2))."""
    from flexctl.control.pd import update_limit

    limit = update_limit(30, differenced=True)
    assert limit == pytest.approx(1.871, abs=1e-3) and update_limit(30, differenced=False) == pytest.approx(1.967, abs=1e-3)
    mode = _differenced_mode(limit)
    assert abs(abs(mode) - np.sqrt(limit / 2.0)) < 0.005
    assert abs(mode) ** 30 == pytest.approx(np.exp(-1.0), rel=0.1)


def test_on_the_plant_a_differenced_speed_leaves_the_update_mode_ringing_where_an_exact_one_does_not():
    """The nonlinear plant, one PD update at a time, a rotor-speed kick of 1e-3 rad/s on joint 1:
    at a = 1.96 (inside the stability limit 2) the exact speed damps the kick to a few per cent
    within three samples (0.96 per update), the differenced one keeps about a third of it (0.99 per
    update); at a = 1.8, below the differenced limit 1.871, both have died out."""
    from flexctl.sim.feedback import EncoderSensing, ExactSensing

    plant, gains = _arm()
    n, h = plant.n, 0.02 / 30

    def left(a, sensing):
        kd = gains.kd.copy()
        kd[0] = a * plant.J[0] / h
        s = plant.equilibrium(np.zeros(n))
        Kx = np.zeros((n, 4 * n))
        Kx[:, n:2 * n] = np.diag(gains.kp)
        integ = TrapezoidWindowIntegrator(plant, h, 1)
        x = s.copy()
        x[3 * n] += 1e-3
        v = [x[3 * n]]
        for j in range(120):
            thd = sensing.measure(j, x, np.zeros((2, n)))[3]
            x = integ.step(x, Kx, (gains.kp * s[n:2 * n] - kd * thd)[None, :]).states[-1]
            v.append(x[3 * n])
        d = np.abs(np.diff(v))  # the update mode, without the slow motion the kick also starts
        return d[90:].max() / d[:10].max()

    fine = 2 ** 52  # counts per revolution: differencing without quantisation
    assert left(1.96, EncoderSensing(n, fine, h)) > 0.25
    assert left(1.96, ExactSensing(n)) < 0.1
    assert left(1.8, EncoderSensing(n, fine, h)) < 0.1


def test_sample_model_predicts_the_plant():
    """One-sample prediction of the linearised closed loop vs the nonlinear plant under the same PD."""
    plant, gains = _arm()
    model = ClosedLoopModel(plant, gains, 0.02, 30)
    rng = np.random.default_rng(4)
    s = plant.equilibrium(np.radians([2, 5, -5, 20, -2, 20]))
    s[12:] = rng.uniform(-0.3, 0.3, 12)
    sp = s[:6] + 0.01
    aff = model.at(s)
    pred = aff.A @ s + aff.B @ sp + aff.c
    integ = TrapezoidWindowIntegrator(plant, 0.02 / 30, 30)
    true = integ.step(s, pd_feedback_matrix(gains), np.tile(gains.kp * sp, (30, 1))).states[-1]
    assert np.max(np.abs(pred[:6] - true[:6])) < 2e-5  # frozen H and bias over 20 ms
    assert np.max(np.abs(pred[:6] - true[:6])) < 0.05 * np.max(np.abs(true[:6] - s[:6]))


def test_only_first_move_is_applied():
    from flexctl.experiments.runs import make_strategy
    from flexctl.experiments.scenario import build_scenario
    from flexctl.sim.runner import SimSettings, simulate

    sc = build_scenario(load_config(PAPER_CFG))
    strat = make_strategy("hierarchical", sc)
    plans = []
    orig = SetpointMPC.step

    def spy(self, *a, **k):
        out = orig(self, *a, **k)
        plans.append(out.solution.u.copy())
        return out

    SetpointMPC.step = spy
    try:
        res = simulate(sc.plant, sc.gains, sc.target.evaluate, strat, SimSettings(k_max=6))
    finally:
        SetpointMPC.step = orig
    assert len(plans) == 7
    for k, plan in enumerate(plans):
        assert plan.shape == (5, 6)
        assert np.array_equal(res.set_points[k], plan[0])
        assert not np.allclose(plan[0], plan[-1])  # the rest of the plan differs and is discarded
