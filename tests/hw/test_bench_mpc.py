"""The bench MPC runs through the simulation's MPC class: same set points as the QP it replaced.

``tests/data/hw_bench_mpc_reference.npz`` was recorded from the bench's former hand-assembled
servo-model QP (``flexctl/hw/strategies.py`` at commit 15db16b): two closed-loop runs on the
simulated-time emulator (the default MPC settings with the nominal calibration, and the
deadband settings ``speed_weight 50, bias_gain 0.2, bias_rest_measured_deg_s 4, bias_carry 0.3``
with the emulator's true calibration), 250 periods each. Per period it holds what that
strategy was given (target, joint estimate, the set points actually sent) and what it
returned. Replaying the inputs into the new strategy must give the same set points.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexctl.config.hw import BenchMPCConfig
from flexctl.hw.settings import BenchMPCSettings
from flexctl.control.servo_model import ServoModel
from flexctl.hw.strategies import BenchContext, BenchObservation, ServoHierarchicalStrategy

from hw_bench_helpers import ROOT

REF = np.load(ROOT / "tests" / "data" / "hw_bench_mpc_reference.npz")


@pytest.mark.parametrize("scenario", ["default", "tuned"])
def test_new_mpc_path_gives_the_set_points_of_the_former_hand_assembled_qp(scenario):
    r = {k.split("_", 1)[1]: REF[k] for k in REF.files if k.startswith(scenario + "_")}
    cfg = BenchMPCSettings.of(BenchMPCConfig.model_validate(json.loads(str(r["mpc"]))))
    sm = json.loads(str(r["servo_model"]))
    model = ServoModel.from_params(sm["time_constant_s"], sm["rate_limit_deg_s"], 0.02)
    assert np.allclose(model.a, r["a"], rtol=0, atol=1e-15) and np.allclose(model.rate, r["rate"], atol=1e-15)
    targets = r["target"]
    K = targets.shape[0]
    ctx = BenchContext(0.02, K - 1, np.vstack([targets, np.repeat(targets[-1:], 100, axis=0)]), r["q0"],
                       model, r["lower"], r["upper"], r["measured"])
    strat = ServoHierarchicalStrategy(cfg)
    strat.reset(ctx)
    got = np.empty_like(r["u"])
    for k in range(K):
        applied = r["q0"] if k == 0 else r["applied"][k - 1]
        q = r["q_est"][k]
        obs = BenchObservation(k, 0.02 * k, q, np.zeros(6), q, np.zeros(6), r["measured"], applied)
        got[k] = strat.command(obs).theta_set
    moved = np.abs(np.diff(r["u"], axis=0)).max()
    assert moved > np.radians(5.0)  # the scenario really moves (and hits the rate limit)
    assert np.max(np.abs(got - r["u"])) < 1e-7, np.degrees(np.max(np.abs(got - r["u"])))
    st = strat.stats()["mpc"]
    assert st["fallbacks"] == 0 and st["steps"] == K
    assert st["qp_method_counts"].get("clarabel", 0) > 0  # rate limits active somewhere


def _random_problem(rng, nx=4, nu=2, ny=2, np_=8, nc=3):
    from flexctl.control.linear_mpc import AffineModel

    A = rng.normal(size=(nx, nx))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    model = AffineModel(A, rng.normal(size=(nx, nu)), rng.normal(size=nx) * 0.1, rng.normal(size=(ny, nx)))
    return model, rng.normal(size=nx), rng.normal(size=(np_, ny)), rng.normal(size=nu)


def _rollout_cost(model, x0, ref, u_prev, U, nc, qw, rw, sw):
    """The cost of the input sequence U (nc, nu) by simulating the model step by step."""
    np_ = ref.shape[0]
    x, y_prev, cost, u_last = x0.copy(), model.C @ x0, 0.0, u_prev
    for m in range(np_):
        u = U[min(m, nc - 1)]
        if m < nc:
            cost += np.sum(rw * (u - u_last) ** 2)
            u_last = u
        x = model.A @ x + model.B @ u + model.c
        y = model.C @ x
        cost += np.sum(qw * (y - ref[m]) ** 2) + np.sum(sw * (y - y_prev) ** 2)
        y_prev = y
    return cost


def test_output_move_weight_is_the_predicted_speed_cost():
    from flexctl.control.linear_mpc import MPCProblem, condense, qp_data

    rng = np.random.default_rng(4)
    model, x0, ref, u_prev = _random_problem(rng)
    nc = 3
    qw, rw, sw = np.array([1.0, 2.0]), np.array([0.1, 0.3]), np.array([5.0, 0.5])
    prob = MPCProblem(qw, rw, np.full(2, -9.0), np.full(2, 9.0), dy_weight=sw)
    P, q = qp_data(condense(model, 8, nc), x0, ref, u_prev, prob)
    base = _rollout_cost(model, x0, ref, u_prev, np.zeros((nc, 2)), nc, qw, rw, sw)
    for _ in range(5):
        U = rng.normal(size=(nc, 2))
        quad = 0.5 * U.ravel() @ P @ U.ravel() + q @ U.ravel()
        assert quad == pytest.approx(_rollout_cost(model, x0, ref, u_prev, U, nc, qw, rw, sw) - base, rel=1e-10)


def test_output_move_limits_hold_and_the_qp_shortcut_stays_exact():
    from flexctl.control.linear_mpc import MPCProblem, condense, solve_condensed

    from flexctl.control.linear_mpc import AffineModel

    rng = np.random.default_rng(5)
    model, _, _, _ = _random_problem(rng)
    model = AffineModel(model.A, model.B, np.zeros(4), model.C)  # at rest at x0 = 0, u = 0: feasible
    x0, u_prev, ref = np.zeros(4), np.zeros(2), np.ones((8, 2))
    pred = condense(model, 8, 3)
    for dy_max, active in ((np.full(2, 50.0), False), (np.full(2, 0.05), True)):
        prob = MPCProblem(np.ones(2), np.full(2, 1e-3), np.full(2, -9.0), np.full(2, 9.0), dy_max=dy_max)
        fast = solve_condensed(pred, x0, ref, u_prev, prob, unconstrained_first=True, tol=1e-12)
        slow = solve_condensed(pred, x0, ref, u_prev, prob, unconstrained_first=False, tol=1e-12)
        assert fast.ok and slow.ok
        assert fast.qp.method == ("clarabel" if active else "unconstrained")
        assert np.max(np.abs(fast.u - slow.u)) < 1e-7
        # simulate the plan: every predicted output move within the limit
        x, y_prev, moves = x0.copy(), model.C @ x0, []
        for m in range(8):
            x = model.A @ x + model.B @ fast.u[min(m, 2)] + model.c
            moves.append(model.C @ x - y_prev)
            y_prev = model.C @ x
        worst = np.max(np.abs(moves))
        assert worst <= dy_max[0] * (1 + 1e-6)
        assert (worst > 0.999 * dy_max[0]) == active


@pytest.mark.slow
def test_identified_servo_model_matches_the_emulators_servo_physics():
    """Lag + dead time: the exact discretisation against a fine integration of the same servo."""
    from flexctl.hw.servo import EmulatedServos

    T, tau, lag = 0.02, 0.1, 0.035
    model = ServoModel.from_params(tau, 500.0, T, motor_lag_s=lag, dead_time_s=0.03)
    assert not model.first_order and np.all(model.delay == 2)  # 30 ms + half a period = 2 periods
    fine = EmulatedServos(np.full(6, 1.0 / tau), np.full(6, 1e6), lag, 0.0, np.zeros(6))
    u = np.radians(np.linspace(1.0, 6.0, 6))  # small steps: never at the rate limit
    z = model.initial(np.zeros(6))
    aff = model.at(None)
    s = model.state(z, np.zeros(6))
    for k in range(30):
        z = model.advance(z, u, np.zeros(6))
        s = aff.A @ s + aff.B @ u + aff.c
        c = u if k >= 2 else np.zeros(6)  # the servo sees the set point two periods late
        for _ in range(2000):
            fine.step(c, T / 2000)
        assert np.allclose(model.position(z), fine.p, atol=2e-4 * np.abs(u).max()), k
        assert np.allclose(aff.C @ s, model.position(z), atol=1e-12)  # the MPC's model is the same one
    assert model.at(np.ones(30)) is aff  # constant: condensed once


def test_deadband_share_of_the_bias_is_resigned_with_the_way_the_joint_comes():
    from flexctl.hw.strategies import BiasEstimator

    db = 0.2
    model = ServoModel.from_params(0.08, 200.0, 0.02, deadband_deg=db)
    meas = np.zeros(6, bool)  # nothing learned: only the re-signing acts
    est = BiasEstimator(model, BenchMPCSettings(), np.zeros(6), meas)

    def period(e, target):
        e.retarget(target)
        e.correct(np.zeros(6))

    period(est, np.zeros(6))
    up = np.radians([0, 10, 10, 0, 0, 0])
    period(est, up)  # first move up: the joint will stop db short below
    assert np.allclose(np.degrees(est.bias), [0, -db, -db, 0, 0, 0])
    down = np.radians([0, -10, 10, 0, 0, 0])
    period(est, down)  # joint 2 now comes down: its share flips sign
    assert np.allclose(np.degrees(est.bias), [0, db, -db, 0, 0, 0])
    plain = BiasEstimator(ServoModel.from_params(0.08, 200.0, 0.02), BenchMPCSettings(), np.zeros(6), meas)
    period(plain, np.zeros(6))
    period(plain, up)
    assert np.all(plain.bias == 0.0)  # no identified deadband: the first-order estimator


def test_mixed_limits_hold_along_the_plan_and_agree_with_a_reference_solver():
    """``|E x(m) + F u(m)| <= limit``: the condensed QP against SLSQP on the step-by-step rollout."""
    from scipy.optimize import minimize

    from flexctl.control.linear_mpc import MixedLimit, MPCProblem, condense, condense_mixed, solve_condensed

    rng = np.random.default_rng(7)
    model, x0, ref, u_prev = _random_problem(rng)
    np_, nc = 8, 3
    qw, rw = np.array([1.0, 2.0]), np.array([0.1, 0.3])
    E, F = rng.normal(size=(3, 4)), rng.normal(size=(3, 2))

    def rows(U):  # E x(m) + F u(m), m = 0 .. np_ - 1, by simulating the model
        x, out = x0.copy(), []
        for m in range(np_):
            u = U[min(m, nc - 1)]
            out.append(E @ x + F @ u)
            x = model.A @ x + model.B @ u + model.c
        return np.concatenate(out)

    free = solve_condensed(condense(model, np_, nc), x0, ref, u_prev,
                           MPCProblem(qw, rw, np.full(2, -9.0), np.full(2, 9.0)), tol=1e-12)
    limit = np.full(3, 0.5 * np.abs(rows(free.u)).max())  # half the unconstrained plan's largest: active
    prob = MPCProblem(qw, rw, np.full(2, -9.0), np.full(2, 9.0), mixed=MixedLimit(E, F, limit))
    got = solve_condensed(condense(model, np_, nc), x0, ref, u_prev, prob, tol=1e-12, unconstrained_first=True,
                          mixed_pred=condense_mixed(model, prob.mixed, np_, nc))
    assert got.ok and got.qp.method == "clarabel"
    assert np.abs(rows(got.u)).max() <= limit[0] * (1 + 1e-7)
    assert np.abs(rows(got.u)).max() >= limit[0] * (1 - 1e-7)  # and it binds

    def cost(v):
        return _rollout_cost(model, x0, ref, u_prev, v.reshape(nc, 2), nc, qw, rw, np.zeros(2))

    cons = [{"type": "ineq", "fun": lambda v: limit[0] - rows(v.reshape(nc, 2))},
            {"type": "ineq", "fun": lambda v: limit[0] + rows(v.reshape(nc, 2))}]
    ref_sol = minimize(cost, free.u.ravel(), method="SLSQP", constraints=cons,
                       options={"ftol": 1e-14, "maxiter": 500})
    assert ref_sol.success
    assert np.max(np.abs(got.u.ravel() - ref_sol.x)) < 1e-5
    assert cost(got.u.ravel()) <= ref_sol.fun + 1e-9


def _servo_step_run(drive_limit: bool):
    """A 30 deg step of a lagging, delayed servo under the bench MPC, the servo simulated finely.

    The MPC gets the fine servo's true state. Returns the largest drive ``gain * error`` over
    the rate limit, the overshoot (deg), and how far (deg) the first plan's prediction, the
    servo model's linear response, is from the fine servo driven open loop by that plan.
    """
    from flexctl.control.mpc import SetpointMPC
    from flexctl.hw.servo import EmulatedServos
    from flexctl.hw.strategies import servo_mpc_settings

    T, gain, lag, rate = 0.02, 20.0, 0.05, 150.0  # gain x lag 1.0: the servo rings on its own
    model = ServoModel.from_params(1.0 / gain, rate, T, motor_lag_s=lag, dead_time_s=0.03)
    assert np.all(model.delay == 2) and np.all(model.frac == 0.0)
    cfg = BenchMPCSettings(drive_limit=drive_limit)
    mpc = SetpointMPC(model, servo_mpc_settings(cfg, model, np.full(6, -3.0), np.full(6, 3.0)))
    target = np.radians(np.full(6, 30.0))

    def periods(servo, commands, worst=0.0, peak=-np.inf):  # the servo under u(k - 2), 200 sub-steps a period
        path = []
        for c in commands:
            for _ in range(200):
                worst = max(worst, float(np.max(np.abs(gain * (c - servo.m)))))
                servo.step(c, T / 200)
                peak = max(peak, float(servo.m[0]))
            path.append(servo.m[0])
        return worst, peak, np.array(path)

    servo = EmulatedServos(gain, np.radians(rate), lag, 0.0, np.zeros(6))
    sent = [np.zeros(6), np.zeros(6)]  # u(k-1), u(k-2)
    worst, peak, plan_gap = 0.0, -np.inf, None
    for k in range(60):
        state = np.concatenate([servo.m, servo.v, np.zeros(6), sent[0], sent[1]])
        step = mpc.step(state, np.tile(target, (cfg.np_, 1)), sent[0])
        assert not step.fallback
        if k == 0:  # the whole first plan open loop: the model's prediction against the servo
            U = step.solution.u
            plan = [U[min(m, cfg.nc - 1)] for m in range(cfg.np_)]
            s, predicted = state.copy(), []
            aff = model.at(state)
            for u in plan:
                s = aff.A @ s + aff.B @ u + aff.c
                predicted.append(s[0])
            _, _, actual = periods(EmulatedServos(gain, np.radians(rate), lag, 0.0, np.zeros(6)),
                                   [np.zeros(6), np.zeros(6)] + plan[:-2])
            plan_gap = float(np.degrees(np.max(np.abs(np.array(predicted) - actual))))
        worst, peak, _ = periods(servo, [sent[1]], worst, peak)
        sent = [np.array(step.u0), sent[0]]
    assert abs(np.degrees(servo.m[0]) - 30.0) < 0.05  # arrives
    return worst / np.radians(rate), np.degrees(peak) - 30.0, plan_gap


def test_the_drive_limit_keeps_a_ringing_servo_out_of_saturation_so_the_plan_holds():
    drive, overshoot, gap = _servo_step_run(True)
    assert drive <= 1.0 + 1e-6  # never saturated
    assert overshoot < 0.3  # deg on 30 (1 %)
    assert gap < 0.05  # deg: the linear prediction is the servo's motion
    drive_free, _, gap_free = _servo_step_run(False)
    assert drive_free > 1.5  # without it the plan drives the servo into its rate limit
    assert gap_free > 1.0  # and the servo does not do what the MPC planned


def test_drive_limit_rows_are_the_error_each_servo_sees():
    """``E s + F u`` is ``u_in + b - x`` per joint: ``u_in`` the set point sent now (no dead
    time) or the one sent ``D`` periods ago (the state's queue), for a first-order model too."""
    rng = np.random.default_rng(3)
    dead = np.array([0.0, 0.01, 0.03, 0.05, 0.0, 0.07])  # 0, 1, 2, 3, 0 and 4 periods (T 20 ms, half added)
    model = ServoModel.from_params(0.06, 200.0, 0.02, motor_lag_s=0.03, dead_time_s=dead)
    n, D = 6, model.delay
    assert D.tolist() == [0, 1, 2, 3, 0, 4] and np.all(model.frac == 0.0)
    x, v, b = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    queue = rng.normal(size=(4, n))  # u(k-1) .. u(k-4)
    u = rng.normal(size=n)
    s = np.concatenate([x, v, b, queue.reshape(-1)])
    lim = model.drive_limit()
    u_in = np.array([u[j] if D[j] == 0 else queue[D[j] - 1, j] for j in range(n)])
    assert np.allclose(lim.E @ s + lim.F @ u, u_in + b - x, atol=1e-15)
    assert np.allclose(lim.limit, np.radians(200.0) * 0.06)  # rate x time constant: the error at full drive
    first = ServoModel.from_params(0.06, 200.0, 0.02)
    lim1 = first.drive_limit()
    assert np.allclose(lim1.E @ np.concatenate([x, b]) + lim1.F @ u, u + b - x, atol=1e-15)
    assert np.allclose(lim1.limit, np.radians(200.0) * 0.06)  # rate x time constant
