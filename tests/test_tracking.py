"""The hierarchy around the feed-forward (``hierarchical-ff``): exact nominally, stable and offset-free under model error.

References: the ``feedforward`` baseline on the same scenario (the nominal case must be
identical; its residual after a pulse is the plant's own undamped wrist ringing), the
closed-form static deflection of a PD under a link torque (``tau (1/K + 1/Kp)``), and
boundedness on the corner plants of the uncertainty box of the issue "A hierarchy that holds up".
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from flexctl.config.schema import load_config
from flexctl.core.poly353 import Trajectory353
from flexctl.experiments.cases import case_setup
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import build_scenario, scenario_from_config
from flexctl.sim.runner import simulate
from tests.conftest import PAPER_CFG


def _pulse(sc) -> str:
    """The link torque whose static deflection under the plain PD is 0.005 rad on every joint."""
    tau = 0.005 / (1.0 / sc.model.stiffness + 1.0 / sc.gains.kp)
    return "[" + ",".join(repr(float(x)) for x in tau) + "]"


def _case(overrides, cases, names):
    cfg = load_config(PAPER_CFG, overrides)
    sc = scenario_from_config(cfg)
    setup = case_setup(cfg, cases, sc.model.n)
    return sc, {s: run_strategy(sc, make_strategy(s, sc), setup.corruption(), None, setup.conditions) for s in names}


def test_nominal_run_is_the_feedforward_itself():
    """With the plant equal to the model the deviation is zero and so is every correction."""
    sc = build_scenario(load_config(PAPER_CFG, ["sim.k_max=150"]))
    ff = run_strategy(sc, make_strategy("feedforward", sc))
    hf = run_strategy(sc, make_strategy("hierarchical-ff", sc))
    assert np.max(np.abs(hf.set_points - ff.set_points)) < 1e-9  # rad: the QP's tolerance, nothing more
    assert np.isclose(hf.metrics["terminal_sse_mm2"], ff.metrics["terminal_sse_mm2"], rtol=1e-4)
    assert hf.strategy_stats["estimator"]["jump_updates"] == 0


@pytest.mark.parametrize("delay_s", [0.0, 0.0273])
def test_models_tabulated_at_reset_equal_those_linearised_in_the_loop(monkeypatch, delay_s):
    """The sample models along the plan are tabulated at reset up to ``MODEL_TABLE_BYTES`` and
    linearised in the loop beyond: a run whose table holds a single sample must give the same
    set points to the last bit (a 27.3 ms delay: one sample and a part, the corrections in
    flight as states and the input split into an early and a late part)."""
    import flexctl.sim.strategies.tracking as tracking_mod
    from flexctl.experiments.cases import run_case

    cfg = load_config(PAPER_CFG, ["sim.k_max=120", f"cases.compute_delay.delay_s={delay_s}",
                                  "plant.stiffness_scale=1.5"])  # a model error: the MPC corrects
    sc = scenario_from_config(cfg)
    setup = case_setup(cfg, ["compute_delay"] if delay_s else [], sc.model.n)
    runs = run_case(sc, setup, ["hierarchical-ff", "feedforward"])
    monkeypatch.setattr(tracking_mod, "MODEL_TABLE_BYTES", 1)
    capped = run_case(sc, setup, ["hierarchical-ff"])["hierarchical-ff"]
    assert np.array_equal(runs["hierarchical-ff"].set_points, capped.set_points)
    assert np.max(np.abs(capped.set_points - runs["feedforward"].set_points)) > 1e-4  # rad of corrections


@pytest.mark.slow
def test_offset_free_at_rest_under_a_constant_link_torque():
    """A constant torque on every link at a static pose: the PD settles at ``tau (1/K + 1/Kp)``, the hierarchy at 0.

    The torque states are integrators, so the error must keep shrinking to zero; the
    jump detection takes most of it within a second, the rest goes at the quiet walk's rate
    (measured: 0.3 % of the deflection left after 39 s).
    """
    cfg = load_config(PAPER_CFG, ["sim.k_max=2000", "cases.external_torque.start_s=1.0",
                                  "cases.external_torque.duration_s=100"])
    w = np.radians(np.tile([10.0, -40.0, 30.0, 0.0, 20.0, 0.0], (4, 1)))
    sc = build_scenario(cfg, Trajectory353(w, np.array([1.0, 1.0, 1.0])), target_source={"kind": "static"})
    cfg = load_config(PAPER_CFG, ["sim.k_max=2000", "cases.external_torque.start_s=1.0",
                                  "cases.external_torque.duration_s=100", f"cases.external_torque.torque_nm={_pulse(sc)}"])
    setup = case_setup(cfg, ["external_torque"], sc.model.n)
    s0 = sc.plant.equilibrium(w[0])
    runs = {s: simulate(sc.plant, sc.gains, sc.target.evaluate, make_strategy(s, sc), sc.settings, s0=s0,
                        model=sc.plant, conditions=setup.conditions) for s in ("pd-gravity", "hierarchical-ff")}
    pg = runs["pd-gravity"].q[-250:].mean(axis=0) - w[0]
    assert np.all(np.abs(pg) > 0.004)  # the PD-type baseline settles off target, about 0.005 rad
    d = runs["hierarchical-ff"].q - w[0]
    # the wrist links ring undamped after the torque step (spring modes 0.4-2.5 kHz, amplitude tau/K), so
    # the steady error is the time average; the arm joints are checked sample by sample
    assert np.max(np.abs(d[100:, :3])) < 0.1 * 0.005  # from 1 s after the torque came on
    late = np.abs(d[-250:].mean(axis=0))
    assert np.all(late < 0.01 * np.abs(pg))
    assert np.mean(late) < np.mean(np.abs(d[500:750].mean(axis=0)))  # still shrinking: integral action


@pytest.mark.slow
def test_torque_pulse_recovery_and_sse():
    """A 1 s link torque pulse sized to 0.005 rad of plain-PD deflection on every joint.

    The arm joints (1-3) are back below 0.01 deg within 1 s of the pulse's end; the wrist
    links (spring modes 0.4-2.5 kHz, undamped in the model, above any controller's rate)
    keep ringing after the pulse for every strategy, so there the reference is the
    feed-forward baseline's own residual. The SSE is no higher than the best baseline's.
    """
    sc = scenario_from_config(load_config(PAPER_CFG))
    names = ("pd", "pd-gravity", "feedforward", "hierarchical-ff")
    sc, runs = _case([f"cases.external_torque.torque_nm={_pulse(sc)}"], ["external_torque"], names)
    c = sc.cfg.cases.external_torque
    after = runs["feedforward"].t >= c.start_s + c.duration_s + 1.0 - 1e-9
    def late(r):
        return np.degrees(np.max(np.abs(r.q - r.target)[after], axis=0))
    hf, ff = late(runs["hierarchical-ff"]), late(runs["feedforward"])
    assert np.all(hf[:3] < 0.01)
    assert np.all(hf[3:] < 1.25 * ff[3:])  # measured 1.11x on joint 6: 0.0113 against 0.0102 deg
    best = min(runs[s].metrics["terminal_sse_mm2"] for s in names[:3])
    assert runs["hierarchical-ff"].metrics["terminal_sse_mm2"] < best


@pytest.mark.slow
@pytest.mark.parametrize("prior", ["torque", "measurement_offset"])
def test_the_offset_versus_displacement_prior_is_a_setting(prior):
    """The same measurements, two priors: each wins the case it assumes.

    A measurement offset (paper Case 2) and a true step of the arm (``state_step``) look
    alike where gravity does not couple; ``measurement_offset`` leaves the arm alone under a
    sensor offset, ``torque`` (the default) brings a displaced arm back.
    """
    ov = [f"control.mpc_ff.disturbance={prior}"]
    _, off = _case(ov, ["disturbance"], ("feedforward", "hierarchical-ff"))
    _, step = _case(ov, ["state_step"], ("feedforward", "hierarchical-ff"))
    sse = {k: {s: r.metrics["terminal_sse_mm2"] for s, r in v.items()} for k, v in (("off", off), ("step", step))}
    if prior == "torque":
        assert sse["step"]["hierarchical-ff"] < sse["step"]["feedforward"]
    else:
        assert sse["off"]["hierarchical-ff"] < 0.01 * sse["off"]["feedforward"]
        assert sse["off"]["hierarchical-ff"] < 0.56  # the paper hierarchy's Case 2
        assert sse["step"]["hierarchical-ff"] > 10 * sse["step"]["feedforward"]  # the wrong prior for a real step


CORNERS = list(itertools.product([0.5, 2.0], [0.8, 1.2], [0.7, 1.5], [0.0, 1.0]))


@pytest.mark.slow
@pytest.mark.parametrize("stiffness,mass,rotor,friction", CORNERS)
def test_bounded_on_the_corner_plants(stiffness, mass, rotor, friction):
    """Every corner of the box (stiffness 0.5-2x, link masses 0.8-1.2x, rotors 0.7-1.5x, friction 0-1 N m s/rad).

    The paper's hierarchy diverges at both stiffness ends; this one must stay within
    a degree of the target and below the feed-forward's SSE on the same arm.
    """
    ov = [f"plant.stiffness_scale={stiffness}", f"plant.link_mass_scale={mass}",
          f"plant.motor_inertia_scale={rotor}", f"plant.viscous_friction_nm_s_rad={friction}"]
    _, runs = _case(ov, [], ("feedforward", "hierarchical-ff"))
    hf, ff = runs["hierarchical-ff"], runs["feedforward"]
    assert np.max(np.abs(hf.q - hf.target)) < np.radians(1.0)
    assert hf.metrics["terminal_sse_mm2"] < ff.metrics["terminal_sse_mm2"]


SINGLE = [("plant.stiffness_scale", 0.5), ("plant.stiffness_scale", 2.0), ("plant.link_mass_scale", 0.8),
          ("plant.link_mass_scale", 1.2), ("plant.motor_inertia_scale", 0.7), ("plant.motor_inertia_scale", 1.5),
          ("plant.viscous_friction_nm_s_rad", 1.0)]


@pytest.mark.slow
@pytest.mark.parametrize("key,value", SINGLE)
def test_each_single_perturbation_within_1_2x_of_the_best_baseline(key, value):
    """Terminal SSE at most 1.2x the best of ``pd-gravity`` and ``feedforward`` on the same wrong plant.

    The rotor-inertia cases are the tight ones (the feed-forward PD is nearly blind to a
    rotor error: a sub-micron terminal error); measured 0.46x at 1.5x and 1.09x at 0.7x.
    """
    _, runs = _case([f"{key}={value}"], [], ("pd-gravity", "feedforward", "hierarchical-ff"))
    sse = {s: r.metrics["terminal_sse_mm2"] for s, r in runs.items()}
    assert sse["hierarchical-ff"] <= 1.2 * min(sse["pd-gravity"], sse["feedforward"]), sse


@pytest.mark.slow
def test_under_measurement_noise_the_mean_over_ten_seeds_is_no_higher_than_the_feedforward():
    """Paper Case 1 (uniform +-1e-3 rad on every measured angle), seeds 0-9, as ``flexctl noise`` runs it."""
    cfg = load_config(PAPER_CFG)
    sc = scenario_from_config(cfg)
    sse = {"feedforward": [], "hierarchical-ff": []}
    for seed in range(10):
        setup = case_setup(cfg, ["noise"], sc.model.n, noise_seed=seed)
        for s in sse:
            r = run_strategy(sc, make_strategy(s, sc), setup.corruption(), None, setup.conditions)
            sse[s].append(r.metrics["terminal_sse_mm2"])
    assert np.mean(sse["hierarchical-ff"]) <= np.mean(sse["feedforward"]), sse


def _kalman(n=2, **kw):
    from flexctl.control.tracking import DeviationKalman, TrackingSettings
    E = np.zeros((4 * n, 2 * n))
    return DeviationKalman(TrackingSettings(**kw), n, 0.02, E, np.ones(n), np.zeros(n))


@pytest.mark.parametrize("speed_offsets", [False, True])
def test_an_update_after_a_jump_is_the_textbook_kalman_update_with_the_raised_covariance(speed_offsets):
    """A jump raises the covariance before the gain is formed: the update must then be
    ``K = P H^T (H P H^T + R)^-1``, ``z+ = z + K nu``, ``P+ = (I - K H) P`` with that raised ``P``
    and the full measurement map ``H`` (with speed offsets ``H`` is not ``[I 0]``: the measured
    speeds are the true ones plus the offsets), computed here from scratch."""
    n = 2
    kf = _kalman(n, speed_offsets=speed_offsets, adapt_noise=False, gate_sigma=1e9)
    kf.correct(np.zeros(4 * n))
    A = np.eye(4 * n)
    A[:2 * n, 2 * n:] = 0.02 * np.eye(2 * n)
    kf.predict(np.zeros(4 * n), (A, np.zeros((4 * n, n))))
    z0 = kf.z.copy()
    raised = {}
    adapt = kf._adapt

    def spy(nu, S):
        jumped = adapt(nu, S)
        raised["P"], raised["jumped"] = kf.P.copy(), jumped
        return jumped

    kf._adapt = spy
    y = np.r_[0.05, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]  # joint 1 displaced by 50 mrad: a jump
    z = kf.correct(y)
    assert raised["jumped"]
    P, H, R = raised["P"], kf.Hm, kf.R_filter
    assert speed_offsets == bool(np.any(H[:, 4 * n:]))
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(z, z0 + K @ (y - H @ z0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(kf.P, (np.eye(kf.N) - K @ H) @ P, rtol=1e-7, atol=1e-15)


def test_the_assumed_angle_noise_follows_the_measured_roughness_within_the_stated_bounds():
    """White noise of std s has second differences of variance 6 s^2 (closed form); a smooth signal has ~none.

    Below the stated sensor noise the filter believes the measured level, above it it keeps
    the stated one, and it never goes below ``noise_floor_rel`` of it.
    """
    rng = np.random.default_rng(3)
    stated = 5.8e-4
    for true_std, expect in ((0.3 * stated, 0.3 * stated), (3.0 * stated, stated)):
        kf = _kalman()
        for _ in range(400):
            R = kf._noise(np.r_[rng.normal(0.0, true_std, 4), np.zeros(4)])
        assert np.allclose(np.sqrt(np.diag(R)[:4]), expect, rtol=0.3), (true_std, np.sqrt(np.diag(R)[:4]))
        assert np.allclose(np.diag(R)[4:], np.diag(kf.R)[4:])  # quiet speeds keep the stated noise
    kf = _kalman()
    t = np.arange(400) * 0.02
    for tk in t:  # a slow 0.5 Hz motion of 1 mrad: second differences ~4e-6 rad, far below the floor
        R = kf._noise(np.r_[np.full(4, 1e-3 * np.sin(np.pi * tk)), np.zeros(4)])
    assert np.allclose(np.sqrt(np.diag(R)[:4]), 0.01 * stated)
    # speeds: 5x rougher than stated (a shaken arm) keep the stated noise, 300x (differenced encoder
    # counts) are taken at their roughness
    speed = np.sqrt(np.diag(kf.R)[4:])
    for factor, expect in ((5.0, speed), (300.0, 300.0 * speed)):
        kf = _kalman()
        for _ in range(400):
            R = kf._noise(np.r_[np.zeros(4), rng.normal(0.0, factor * speed)])
        assert np.allclose(np.sqrt(np.diag(R)[4:]), expect, rtol=0.3), (factor, np.sqrt(np.diag(R)[4:]))
    fixed = _kalman(adapt_noise=False)
    assert np.array_equal(fixed._noise(np.full(8, 1e-6)), fixed.R)  # switched off: the stated noise


def test_the_rotor_states_learn_an_inertia_error_from_the_planned_acceleration():
    """A motor torque ``-dJ a`` along a known acceleration ``a`` is a regression the filter must solve.

    Data from a one-joint double integrator per motor (``x+ = A x + E (-dJ a)``, no noise):
    the rotor state converges to ``dJ`` while the constant torque states stay near zero.
    """
    from flexctl.control.tracking import DeviationKalman, TrackingSettings
    n, T = 1, 0.02
    A = np.eye(4)
    A[0, 2] = A[1, 3] = T
    E = np.zeros((4, 2))
    E[1, 1], E[3, 1] = T * T / 2, T  # a motor torque (per unit rotor inertia) moves the motor
    E[0, 0], E[2, 0] = T * T / 2, T  # a link torque the link
    kf = DeviationKalman(TrackingSettings(adaptive=False, adapt_noise=False, angle_noise_std_rad=1e-6,
                                          velocity_noise_std_rad_s=1e-5), n, T, E, np.ones(n), np.zeros(n),
                         np.array([1.0]))
    dJ = 0.3
    x = np.zeros(4)
    z = kf.correct(x)
    for k in range(300):
        a = np.array([np.sin(2 * np.pi * k * T)])  # the planned motor acceleration of sample k
        x = A @ x + E[:, 1] * (-dJ * a[0])
        kf.predict(np.zeros(4), (A, np.zeros((4, n)), a))
        z = kf.correct(x)
    assert z[6] == pytest.approx(dJ, rel=0.02)
    assert abs(z[5]) < 0.02 * dJ


@pytest.mark.slow
def test_encoder_feedback_with_differenced_speeds():
    """4096-count encoders, speeds differenced over one PD update (``cases.encoder``).

    Told the encoder's noise (angle q / sqrt(12), speed q / (sqrt(6) dt) for a count q and
    PD period dt: the difference of two uniform rounding errors) the hierarchy is within
    1.2x of the feed-forward, whose PD suffers the same speeds; left at the default sensor
    it must notice the 100x rougher speeds itself and stay bounded (before: 1.3e5 mm^2).
    """
    sc0 = scenario_from_config(load_config(PAPER_CFG))
    q = 2 * np.pi / sc0.cfg.cases.encoder.counts_per_rev
    dt = sc0.cfg.sim.dt_s / sc0.cfg.sim.pd_substeps
    told = [f"control.mpc_ff.angle_noise_std_rad={q / np.sqrt(12)}",
            f"control.mpc_ff.velocity_noise_std_rad_s={q / (np.sqrt(6) * dt)}"]
    _, runs = _case(told, ["encoder"], ("feedforward", "hierarchical-ff"))
    ff = runs["feedforward"].metrics["terminal_sse_mm2"]
    assert runs["hierarchical-ff"].metrics["terminal_sse_mm2"] <= 1.2 * ff
    _, runs = _case([], ["encoder"], ("hierarchical-ff",))
    hf = runs["hierarchical-ff"]
    assert hf.metrics["terminal_sse_mm2"] < 10 * ff  # measured 5.4x
    assert np.max(np.abs(hf.q - hf.target)) < np.radians(3.0)  # measured 1.46 deg (wrist), feedforward 0.78
