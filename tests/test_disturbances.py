"""Physical disturbances, encoder sensing and compute delay each do what they say (closed-form checks)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexctl.config.schema import load_config
from flexctl.core.perturb import add_point_mass, perturbed_model
from flexctl.core.plant import FlexibleJointPlant
from flexctl.experiments.cases import case_setup
from flexctl.experiments.scenario import scenario_from_config
from flexctl.sim.disturbances import CommandHold, ExternalTorque, PayloadChange, RunConditions, StateStep
from flexctl.core import integrator
from flexctl.sim.feedback import EncoderSensing, UniformNoise
from flexctl.sim.runner import Command, PDStrategy, SimSettings, simulate
from tests.conftest import PAPER_CFG

T, M = 0.02, 30
H_PD = T / M


@pytest.fixture(scope="module")
def sc():
    return scenario_from_config(load_config(PAPER_CFG))


def hold(q0):
    """A target that stays at q0."""
    def target(t):
        t = np.asarray(t)
        return np.tile(q0, (t.size, 1)), np.zeros((t.size, q0.size)), np.zeros((t.size, q0.size))
    return target


class Recorder(PDStrategy):
    name = "recorder"

    def reset(self, ctx):
        super().reset(ctx)
        self.obs = []

    def command(self, obs):
        self.obs.append(obs)
        return super().command(obs)


def test_external_torque_shifts_static_deflection_by_tau_over_k(sc, paper_model):
    """Joint 1 turns about the vertical, so gravity does not care where it is: at rest under a constant set
    point, tau_ext on link 1 gives theta1 - q1 = -tau/K1 (link eq.) and theta1 = set + tau/Kp1 (motor eq.)."""
    plant = FlexibleJointPlant(perturbed_model(paper_model, spring_damping_nm_s_rad=5.0))  # settles faster
    q0 = np.zeros(6)
    tau = np.array([20.0, 0, 0, 0, 0, 0])
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=150)
    ev = RunConditions((ExternalTorque(tau, 0.505, 100.0),))  # starts mid-sample (update 758)
    base = simulate(plant, sc.gains, hold(q0), PDStrategy(), st)
    push = simulate(plant, sc.gains, hold(q0), PDStrategy(), st, conditions=ev)
    assert np.array_equal(push.q[:26], base.q[:26]) and not np.allclose(push.q[26], base.q[26], atol=1e-9)
    d_defl = (push.theta[-1] - push.q[-1]) - (base.theta[-1] - base.q[-1])
    assert d_defl[0] == pytest.approx(-tau[0] / plant.K[0], rel=1e-4)
    assert push.theta[-1, 0] - base.theta[-1, 0] == pytest.approx(tau[0] / sc.gains.kp[0], rel=1e-3)
    assert np.max(np.abs(d_defl[1:])) < 1e-8
    assert abs(push.qd[-1, 0]) < 1e-6  # at rest again
    assert np.array_equal(plant.tau_ext, np.zeros(6))  # the run used its own copy of the plant


def test_state_step_moves_link_and_motor_at_the_instant(sc):
    q0 = sc.target.evaluate(np.zeros(1))[0][0]
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=14)
    step = np.array([0.0, 0.005, 0.0, 0.0, 0.0, -0.002])
    base = simulate(sc.plant, sc.gains, hold(q0), PDStrategy(), st)
    both = simulate(sc.plant, sc.gains, hold(q0), PDStrategy(), st,
                    conditions=RunConditions((StateStep(step, step, 0.2),)))
    link = simulate(sc.plant, sc.gains, hold(q0), PDStrategy(), st,
                    conditions=RunConditions((StateStep(step, np.zeros(6), 0.2),)))
    k = 10  # t = 0.2 s
    assert np.array_equal(both.q[:k], base.q[:k])
    assert np.allclose(both.q[k] - base.q[k], step, atol=1e-15) and np.allclose(both.theta[k] - base.theta[k], step,
                                                                                 atol=1e-15)
    assert np.array_equal(both.qd[k], base.qd[k]) and np.array_equal(both.thetad[k], base.thetad[k])
    assert np.allclose(link.q[k] - base.q[k], step, atol=1e-15) and np.array_equal(link.theta[k], base.theta[k])


def test_payload_change_switches_the_plant(sc, paper_model):
    """Dropping 1.5 kg at t = 0.3 s: before, the loaded arm; after, the unloaded arm from the same state."""
    q0 = sc.target.evaluate(np.zeros(1))[0][0]
    loaded = FlexibleJointPlant(add_point_mass(paper_model, 1.5))
    bare = FlexibleJointPlant(paper_model)
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=30)
    drop = simulate(loaded, sc.gains, hold(q0), PDStrategy(), st,
                    conditions=RunConditions((PayloadChange(-1.5, 0.3),)))
    keep = simulate(loaded, sc.gains, hold(q0), PDStrategy(), st)
    s15 = np.concatenate([drop.q[15], drop.theta[15], drop.qd[15], drop.thetad[15]])
    after = simulate(bare, sc.gains, hold(q0), PDStrategy(), dataclasses.replace(st, k_max=15), s0=s15)
    assert np.array_equal(drop.q[:16], keep.q[:16])
    assert np.allclose(drop.q[15:], after.q, rtol=0, atol=1e-12)
    assert np.allclose(drop.theta[15:], after.theta, rtol=0, atol=1e-12)
    assert np.max(np.abs(drop.q[-1] - keep.q[-1])) > 1e-5
    # the config path: plant.payload_kg with a drop of all of it
    cfg = load_config(PAPER_CFG, ["plant.payload_kg=1.5", "cases.payload.delta_kg=-1.5"])
    assert case_setup(cfg, ["payload"]).conditions.events == (PayloadChange(-1.5, 5.0),)


def test_encoder_angles_are_whole_counts_and_velocities_differences(sc):
    counts = 4096
    c = 2 * np.pi / counts
    rec = Recorder()
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=8)
    res = simulate(sc.plant, sc.gains, sc.target.evaluate, rec, st,
                   conditions=RunConditions(encoder_counts_per_rev=counts))
    for o in rec.obs:
        for a in (o.q, o.theta):
            assert np.allclose(a / c, np.round(a / c), rtol=0, atol=1e-9)
        for v in (o.qd, o.thetad):  # (a_j - a_{j-1}) / h: a whole number of counts per update
            assert np.allclose(v * H_PD / c, np.round(v * H_PD / c), rtol=0, atol=1e-6)
    assert np.all(rec.obs[0].thetad == 0)
    # the PD used the quantised measurements: tau = Kp (set - theta_q) - Kd thetad_q
    for k, o in enumerate(rec.obs):
        assert np.allclose(res.tau[k], sc.gains.kp * (res.set_points[k] - o.theta) - sc.gains.kd * o.thetad)
    # and the true state is not quantised
    assert not np.allclose(res.theta[1:] / c, np.round(res.theta[1:] / c), atol=1e-6)


@pytest.mark.parametrize("limit", [None, 8.0])
def test_the_compiled_encoder_window_is_the_python_loop_bit_for_bit(sc, monkeypatch, limit):
    """Encoder runs integrate update by update; the kernel must give exactly the loop's numbers.

    With a torque pulse starting mid-sample and a payload change (sub-windows, a changed
    plant), a compute delay (set points changing within a sample), noise-free quantisation,
    and with and without a torque limit (the saturated PD).
    """
    from flexctl.sim import disturbances

    tau = np.zeros(sc.model.n)
    tau[1] = 3.0
    cond = RunConditions((ExternalTorque(tau, 0.305, 0.2), PayloadChange(0.5, 0.5)), encoder_counts_per_rev=1024,
                         compute_delay_s=0.005)
    gains = dataclasses.replace(sc.gains, torque_limit=None if limit is None else np.full(sc.model.n, limit))
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=60)
    runs = []
    for compiled in (True, False):  # the reference: every window in Python
        monkeypatch.setattr(disturbances, "ENCODER_KERNEL", compiled)
        monkeypatch.setattr(integrator, "WINDOW_KERNEL", compiled)
        runs.append(simulate(sc.plant, gains, sc.target.evaluate, PDStrategy(), st, conditions=cond))
    _assert_same_runs(*runs)


def _assert_same_runs(a, b):
    for name in ("q", "theta", "qd", "thetad", "tau", "set_points"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.integrator == b.integrator  # the same Picard passes
    assert np.isfinite(a.q).all() and not np.array_equal(a.q[-1], a.q[0])  # it moved


@pytest.mark.parametrize("limit", [None, 8.0])
def test_the_compiled_window_is_the_integrators_loop_bit_for_bit(sc, monkeypatch, limit):
    """Plain windows (the PD on the true angles) run their Picard passes compiled: exactly the loop's numbers.

    With a torque pulse from mid-sample (``tau_ext`` in the rigid-body terms, sub-windows), a
    payload change (the plant's dynamics replaced), a compute delay, measurement noise, and
    with and without a torque limit.
    """
    tau = np.zeros(sc.model.n)
    tau[1] = 3.0
    cond = RunConditions((ExternalTorque(tau, 0.305, 0.2), PayloadChange(0.5, 0.5)), compute_delay_s=0.005)
    gains = dataclasses.replace(sc.gains, torque_limit=None if limit is None else np.full(sc.model.n, limit))
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=60)
    runs = []
    for compiled in (True, False):
        monkeypatch.setattr(integrator, "WINDOW_KERNEL", compiled)
        noise = UniformNoise(2e-4, np.random.default_rng(3))
        runs.append(simulate(sc.plant, gains, sc.target.evaluate, PDStrategy(), st, noise, conditions=cond))
    _assert_same_runs(*runs)


def test_encoder_sensing_backward_difference():
    enc = EncoderSensing(1, 8, 0.5)  # count = pi/4 rad
    c = np.pi / 4
    s = lambda a: np.array([a, a, 0.0, 0.0])  # noqa: E731
    z = np.zeros((2, 1))
    q0, _, th0, thd0 = enc.measure(0, s(0.3), z)
    assert th0[0] == 0.0 and thd0[0] == 0.0
    _, _, th1, thd1 = enc.measure(1, s(0.5), z)
    assert th1[0] == pytest.approx(c) and thd1[0] == pytest.approx(c / 0.5)
    assert enc.measure(1, s(99.0), z)[2][0] == pytest.approx(c)  # the same update is measured once
    _, _, th2, thd2 = enc.measure(2, s(-0.5), z)
    assert th2[0] == pytest.approx(-c) and thd2[0] == pytest.approx(-2 * c / 0.5)


def test_command_hold_delays_by_whole_pd_updates(sc):
    h = CommandHold(8, 30)
    a, b, c = np.ones(2), 2 * np.ones(2), 3 * np.ones(2)
    sp0, _ = h.push(0, a, 0 * a)
    sp1, ff1 = h.push(1, b, b)
    assert np.all(sp0 == 1) and np.all(sp1[:8] == 1) and np.all(sp1[8:] == 2) and np.all(ff1[:8] == 0)
    h40 = CommandHold(40, 30)  # longer than a sample: commands queue up
    rows = [h40.push(k, v, v)[0][:, 0] for k, v in enumerate((a, b, c))]
    assert np.all(rows[0] == 1) and np.all(rows[1][:10] == 1) and np.all(rows[1][10:] == 1)
    assert np.all(rows[2][:10] == 1) and np.all(rows[2][10:] == 2)
    # 0.005 s at h = T/30 is 7.5 updates: rounded up to 8
    cfg = load_config(PAPER_CFG, ["cases.compute_delay.delay_s=0.005"])
    hooks = case_setup(cfg, ["compute_delay"]).conditions.start(sc.plant, sc.gains, H_PD, M)
    assert hooks.hold.d == 8


class StepAt5(PDStrategy):
    name = "step"

    def command(self, obs):
        return Command(self._q[obs.k] + (0.01 if obs.k >= 5 else 0.0))


def test_compute_delay_of_one_sample_shifts_the_response(paper_model, sc):
    """Without gravity the arm rests at q0 until the step command acts: a delay of T shifts everything by one sample."""
    plant = FlexibleJointPlant(dataclasses.replace(paper_model, gravity=np.zeros(3)))
    q0 = np.zeros(6)
    st = SimSettings(dt_s=T, pd_substeps=M, k_max=20)
    now = simulate(plant, sc.gains, hold(q0), StepAt5(), st)
    late = simulate(plant, sc.gains, hold(q0), StepAt5(), st, conditions=RunConditions(compute_delay_s=T))
    assert np.all(now.q[:6] == 0) and np.any(now.q[6] != 0)
    assert np.allclose(late.q[1:], now.q[:-1], rtol=0, atol=1e-13)
    assert np.allclose(late.theta[1:], now.theta[:-1], rtol=0, atol=1e-13)
