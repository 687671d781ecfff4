"""Calibration, estimator, servo models, metrics, config validation, strategies (no I/O)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexctl.config.hw import HwConfig
from flexctl.config.loader import validate
from flexctl.config.schema import load_config
from flexctl.errors import ConfigError
from flexctl.hw.sensor_chain import Unwrapper
from flexctl.hw.metrics import step_metrics
from flexctl.control.servo_model import ServoModel
from flexctl.control.strategy import PDStrategy
from flexctl.hw.servo import EmulatedServos
from flexctl.hw.settings import BenchMPCSettings
from flexctl.hw.strategies import BenchContext, BenchObservation, ServoHierarchicalStrategy
from flexctl.hw.loop import max_servos_per_move
from flexctl.hw.setup import calibration, sensor_chain

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def test_learm_config_loads_with_spec_servo_ids():
    cfg = load_config(ROOT / "configs" / "learm.yaml")
    assert cfg.robot.name == "learm"
    assert [cfg.hw.servo_for_joint(j).servo_id for j in range(1, 7)] == [6, 5, 4, 3, 2, 1]
    assert set(cfg.hw.sensors) == {"upper_arm", "forearm", "hand"}
    assert HwConfig().servo_for_joint(1).servo_id == 6  # defaults follow docs/hardware.md too


@pytest.mark.parametrize("patch, needle", [
    ({"sensors": {"x": {"link": 1}}}, "not in planar_chain"),
    ({"sensors": {"a": {"link": 2}, "b": {"link": 2}}}, "both on link 2"),
    ({"sensors": {"bad name": {"link": 2}}}, "sensor name"),
    ({"targets": [{"pose_deg": [0, 95, 0, 0, 0, 0]}]}, "outside the servo limits"),
    ({"servos": [{"joint": 1, "servo_id": 6}] * 6}, "joints 1..6 once"),
    ({"arm_baud": 1200, "period_s": 0.02}, "longer than period_s"),
    ({"sensor_rate_hz": 33}, "sensor_rate_hz"),
    ({"bogus": 1}, "unknown key"),
])
def test_hw_config_errors_are_precise(patch, needle):
    with pytest.raises(ConfigError) as exc:
        validate(patch, HwConfig, "x.yaml", prefix="hw")
    assert needle in str(exc.value)


def test_calibration_maps_and_clamps_in_both_spaces():
    hw = validate({"servos": [{"joint": j, "servo_id": 7 - j, "sign": -1 if j == 3 else 1,
                               "centre_us": 1510, "min_us": 700, "max_us": 2300,
                               "limits_deg": [-60, 80]} for j in range(1, 7)]}, HwConfig, "x")
    cal = calibration(hw, np.tile([-90.0, 70.0], (6, 1)))
    assert np.allclose(np.degrees(cal.upper), 70.0) and np.allclose(np.degrees(cal.lower), -60.0)
    cmd = cal.command(np.radians([10, 0, 10, -100, 75, math.nan]))
    assert cmd.pulse_us.tolist()[:3] == [1621, 1510, 1399]
    assert cmd.pulse_us[3] == 1510 - round(60 * 2000 / 180)
    assert cmd.clamped.tolist() == [False, False, False, True, True, True]
    assert np.all(cmd.pulse_us >= 700) and np.all(cmd.pulse_us <= 2300)
    # a tight pulse limit wins over the joint limit
    hw2 = validate({"servos": [{"joint": j, "servo_id": 7 - j, "max_us": 1600} for j in range(1, 7)]},
                   HwConfig, "x")
    c2 = calibration(hw2).command(np.radians([30.0] * 6))
    assert c2.pulse_us.tolist() == [1600] * 6 and c2.clamped.all()
    assert np.allclose(np.degrees(c2.angle), 9.0, atol=0.01)


def test_estimator_differences_link_pitches_and_uses_model_for_gaps():
    hw = validate({"sensors": {"a": {"link": 2}, "c": {"link": 4, "sign": -1, "zero_deg": 5.0}}},
                  HwConfig, "x")
    est = sensor_chain(hw)
    assert est.measured.tolist() == [False, True, False, True, False, False]
    q_true = np.radians([5, 20, -10, 15, 3, 1])
    pitch = est.pitches_from_joints(q_true)
    model = np.radians([4, 0, -9, 0, 3, 2])  # joint 3 unsensed: the model says -9
    q = est.estimate(pitch, model)
    assert np.allclose(np.degrees(q), [4, 20, -9, 14, 3, 2])
    # sensor reading -> link pitch honours sign and zero
    assert math.degrees(est.link_pitch("c", 5.0 - 25.0)) == pytest.approx(25.0)


def test_unwrapper_follows_through_180():
    u = Unwrapper()
    vals = [u(v) for v in [170.0, 179.0, -179.0, -170.0, 175.0]]
    assert vals == pytest.approx([170.0, 179.0, 181.0, 190.0, 175.0])


def test_servo_model_lag_and_rate_limit():
    m = ServoModel.from_params(0.08, 100.0, 0.02)
    x = m.step(np.zeros(6), np.full(6, math.radians(1.0)))
    assert np.allclose(x, math.radians(1.0) * (1 - math.exp(-0.25)))
    x = m.step(np.zeros(6), np.full(6, 1.0))
    assert np.allclose(x, math.radians(100.0) * 0.02)  # rate limited


@pytest.mark.parametrize(("lag", "dead"), [(0.04, 0.043), (0.0, 0.027), (0.03, 0.005), (0.035, 0.03)])
def test_servo_model_with_a_fractional_dead_time_is_the_continuous_servo_sampled(lag, dead):
    """Independent reference: the linear servo integrated at 0.1 ms, each set point switched in
    exactly ``dead + T/2`` after it was sent (the model's convention); the model advanced period
    by period must match it at the sampling instants (to integration error)."""
    T, tau = 0.02, 0.08
    model = ServoModel.from_params(tau, 1.0e4, T, n=1, motor_lag_s=lag, dead_time_s=dead)
    assert model.delay[0] + model.frac[0] == pytest.approx((dead + T / 2) / T)
    rng = np.random.default_rng(1)
    u = np.radians(rng.uniform(-20, 20, 40))
    z = model.initial(np.zeros(1))
    h, x, v, t = 1e-4, 0.0, 0.0, 0.0
    switch = dead + T / 2
    for k in range(40):
        z = model.advance(z, u[k:k + 1], np.zeros(1))
        for _ in range(int(round(T / h))):
            m = int(np.floor((t + 0.5 * h - switch) / T))  # the set point in force at mid-step
            c = u[m] if m >= 0 else 0.0
            if lag > 0.0:
                v += h * ((c - x) / tau - v) / lag
                x += h * v
            else:
                x += h * (c - x) / tau
            t += h
        assert abs(model.position(z)[0] - x) < 2e-3 * np.max(np.abs(u)), k


def test_emulated_servo_overshoots_only_because_of_its_inertia():
    def peak(lag):
        s = EmulatedServos(np.full(6, 13.0), np.full(6, math.radians(220)), lag, 0.0, np.zeros(6))
        r = math.radians(30)
        p = []
        for _ in range(1500):
            s.step(np.full(6, r), 0.001)
            p.append(s.p[0])
        return (max(p) - r) / r * 100

    assert peak(0.045) > 3.0       # a loaded hobby servo overshoots a step
    assert peak(0.0) <= 1e-9  # the controller's model never does


def test_step_metrics_definitions():
    from flexctl.hw.settings import MetricsSettings
    t = np.arange(0, 1.0, 0.01)
    y = 10 * (1 - np.exp(-t / 0.05) * (np.cos(40 * t) + 1.25 * np.sin(40 * t)))  # underdamped
    y = y + 0.5  # settles 0.5 deg past the target: an offset, not overshoot
    m = step_metrics(t, y, r=10.0, r_prev=0.0, y_start=0.0, segment=1, cfg=MetricsSettings())
    peak = float(np.max(y))
    assert m.overshoot_pct == pytest.approx(100 * (peak - m.step_deg) / m.step_deg, rel=0.01)
    assert m.overshoot_past_target_deg == pytest.approx(peak - 10.0)
    assert m.steady_state_error_deg == pytest.approx(0.5, abs=0.01)
    assert 0.0 < m.rise_time_s < 0.1 and 0.0 < m.settling_time_s < 0.5
    flat = step_metrics(t, np.full_like(t, 3.0), 3.5, 3.0, 3.0, 2, MetricsSettings())
    assert flat.overshoot_pct is None and flat.sse_deg2 == pytest.approx(0.25 * t.size)


def test_max_servos_per_move_fits_the_wire():
    assert max_servos_per_move(0.02, 9600) == 4  # 3*4+7 = 19 bytes <= 19.2 bytes per 20 ms
    assert max_servos_per_move(0.02, 115200) == 6


MEASURED = np.array([False, True, True, True, False, False])


class _Drive:
    """A bench strategy through the shared interface, fed by hand (no ports, no bench loop)."""

    def __init__(self, strategy, model, targets: np.ndarray, period_s: float = 0.02) -> None:
        lim = np.full(6, np.radians(80.0))
        pad = np.repeat(targets[-1:], 100, axis=0)
        self.s, self.T = strategy, period_s
        strategy.reset(BenchContext(period_s, len(targets) - 1, np.vstack([targets, pad]), np.zeros(6), model,
                                    -lim, lim, MEASURED))
        self.k, self.applied = 0, np.zeros(6)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        obs = BenchObservation(self.k, self.k * self.T, q.copy(), np.zeros(6), q.copy(), np.zeros(6), MEASURED,
                               self.applied)
        cmd = self.s.command(obs)
        assert cmd.tau_ff is None
        self.applied = np.array(cmd.theta_set, dtype=float)
        self.k += 1
        return self.applied


def _targets(steps_deg, n_each: int) -> np.ndarray:
    rows = np.zeros((n_each * len(steps_deg), 6))
    for i, st in enumerate(steps_deg):
        rows[i * n_each:(i + 1) * n_each, 1:4] = np.radians(st)
    return rows


def _simulate(strategy, hw: HwConfig, steps_deg, hold_s=1.0, lag=None):
    """Strategy against the emulator's servo physics in simulated time (no ports)."""
    em = hw.emulator
    T = hw.period_s
    servo = EmulatedServos(np.full(6, em.servo_gain_1_s), np.full(6, math.radians(em.rate_limit_deg_s)),
                           em.motor_lag_s if lag is None else lag, 0.0, np.zeros(6))
    offset = np.radians([0, 1.0, -0.7, 0.5, 0, 0])  # a calibration error the host does not know
    drive = _Drive(strategy, ServoModel.from_params(0.08, 200.0, T), _targets(steps_deg, int(hold_s / T)), T)
    rows = []
    for _ in range(int(hold_s / T) * len(steps_deg)):
        u = drive(servo.p.copy())
        for _ in range(20):
            servo.step(u + offset, T / 20)
        rows.append(servo.p.copy())
    return np.degrees(np.array(rows))


def test_hierarchical_is_offset_free_and_respects_the_rate_limit():
    hw = HwConfig()
    h = ServoHierarchicalStrategy(BenchMPCSettings.of(hw.mpc))
    q = _simulate(h, hw, [[0, 0, 0], [30, -30, 25]])
    assert np.allclose(q[-1, 1:4], [30, -30, 25], atol=0.3)
    assert h.stats()["mpc"]["fallbacks"] == 0
    pd = _simulate(PDStrategy(), hw, [[0, 0, 0], [30, -30, 25]])
    assert np.allclose(pd[-1, 1:4] - [30, -30, 25], [1.0, -0.7, 0.5], atol=0.3)  # PD keeps the offset


def test_overshoot_reduction_needs_the_unmodelled_inertia():
    """Ablation: with a servo that IS the first-order model, PD does not overshoot at all."""
    hw = HwConfig()
    pd = _simulate(PDStrategy(), hw, [[0, 0, 0], [30, 30, 30]], lag=0.0)
    assert pd[:, 1].max() <= 30.0 + 1.0 + 1e-6  # + the 1 deg calibration offset
    pd_real = _simulate(PDStrategy(), hw, [[0, 0, 0], [30, 30, 30]])
    h = _simulate(ServoHierarchicalStrategy(BenchMPCSettings.of(hw.mpc)), hw, [[0, 0, 0], [30, 30, 30]])

    def ov(q, off):
        return (q[50:, 1].max() - (30 + off)) / 30 * 100

    assert ov(h, 0.0) < ov(pd_real, 1.0)


def test_bench_pd_is_the_simulations_pd():
    from flexctl.sim.runner import PDStrategy as SimPD

    assert SimPD is PDStrategy
    t = _targets([[0, 0, 0], [10, -5, 3]], 3)
    drive = _Drive(PDStrategy(), ServoModel.from_params(0.08, 200.0, 0.02), t)
    assert np.array_equal(np.array([drive(np.zeros(6)) for _ in range(6)]), t)


def test_bias_waits_for_the_measured_joint_and_restarts_from_its_persistent_part():
    hw = HwConfig()
    model = ServoModel.from_params(0.08, 200.0, hw.period_s)
    n = 150
    new_target = _targets([[0, 0, 0], [5, 0, 0]], n)

    def strategy(**mpc):
        h = ServoHierarchicalStrategy(BenchMPCSettings.of(hw.mpc.model_copy(update=mpc)))
        return h, _Drive(h, model, new_target)

    # a servo that is the model plus a 1 deg offset, at rest: the bias learns the offset ...
    off = np.zeros(6)
    off[1:4] = np.radians(1.0)

    def settle(drive):
        q = np.zeros(6)
        for _ in range(n):
            q = model.step(q, drive(q), off)
        return q

    h, drive = strategy(bias_carry=0.0)
    q = settle(drive)
    assert np.allclose(np.degrees(h.estimator.bias[1:4]), 1.0, atol=0.05) and np.allclose(q[1:4], 0.0, atol=1e-3)
    # ... and a new target with bias_carry 0 restarts it from the persistent part (still 0)
    drive(q)
    assert np.degrees(np.abs(h.estimator.bias[1:4])).max() < 0.11  # at most one learning step
    keep, drive = strategy()
    q = settle(drive)
    drive(q)
    assert np.allclose(np.degrees(keep.estimator.bias[1:4]), 1.0, atol=0.05)  # default: kept
    # a joint measured moving (20 deg/s) does not feed the bias when the gate is set
    g, drive = strategy(bias_rest_measured_deg_s=4.0)
    q = np.zeros(6)
    for k in range(40):
        q[1:4] = np.radians(20.0 * hw.period_s * k)
        drive(q)
    assert np.all(g.estimator.bias == 0.0)
