"""The deadband-aware landing (flexctl.hw.landing) against the emulator's servo and closed forms."""

from __future__ import annotations

import math

import numpy as np

from flexctl.control.servo_model import ServoModel
from flexctl.hw.landing import Landing, simulate_servo
from flexctl.hw.servo import EmulatedServos

GAIN, RATE, LAG, DB = 13.0, math.radians(220.0), 0.045, math.radians(0.3)
STEP = math.radians(1.0 / 11.111)  # one pulse microsecond on the LeArm


def _truth(p0: float) -> EmulatedServos:
    return EmulatedServos(np.full(6, GAIN), np.full(6, RATE), LAG, DB, np.full(6, p0))


def _run_truth(servo: EmulatedServos, c: float, seconds: float) -> float:
    for _ in range(int(round(seconds / 0.001))):
        servo.step(np.full(6, c), 0.001)
    return float(servo.p[0])


def _model() -> ServoModel:
    return ServoModel.from_params(1.0 / GAIN, math.degrees(RATE), 0.02, motor_lag_s=LAG, deadband_deg=math.degrees(DB))


def test_the_simulation_is_the_emulators_servo():
    """Same equations, independent code: the emulator's servo at 1 ms against simulate_servo at 1 ms."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        p0, c = rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)
        servo = _truth(p0)
        p_true = _run_truth(servo, c, 0.3)
        p, v = simulate_servo(p0, 0.0, c, GAIN, RATE, LAG, DB, 0.001, 300)
        assert abs(p - p_true) < 1e-12 and abs(v - servo.v[0]) < 1e-12


def test_a_step_just_past_the_band_lands_by_the_closed_form():
    """From rest at the band's edge, a command eps further fires briefly; the lag carries the joint on.

    Drive g db over the fire (short against the lag): p = g db t^2 / (2 L) reaches eps at
    t1 = sqrt(2 L eps / (g db)) with speed sqrt(2 g db eps / L), which coasts L times that:
    displacement eps + sqrt(2 g db L eps).
    """
    for eps in (2e-6, 1e-5, 3e-5):
        c = DB + eps  # the joint at 0, the command just past the band
        p, v = simulate_servo(0.0, 0.0, c, GAIN, RATE, LAG, DB, 2e-5, 25000)
        expected = eps + math.sqrt(2 * GAIN * DB * LAG * eps)
        assert abs(v) < 1e-6 and abs(p - expected) < 0.05 * expected, (eps, p, expected)


def test_the_landing_set_point_is_the_best_one_the_emulators_servo_has():
    """A joint resting off its target: the chosen set point against every candidate run on the truth."""
    for c0, p_start, r in ((0.0, math.radians(-0.1), math.radians(0.35)), (0.0, math.radians(0.2), math.radians(-0.4)),
                           (0.01, 0.01 + math.radians(0.25), 0.01 - math.radians(0.2))):
        servo = _truth(p_start)
        p_rest = _run_truth(servo, c0, 0.5)  # at rest inside the band (nothing moves)
        lan = Landing(_model(), np.full(6, STEP), np.full(6, p_rest), tol_rad=math.radians(0.05))
        lan.o[:] = 0.0
        lan.p[:] = p_rest
        rest = np.array([True] + [False] * 5)
        moved = lan.at_rest(rest, np.full(6, p_rest), np.full(6, r), np.full(6, c0))
        assert moved[0]
        chosen = _run_truth(_truth(p_rest), lan.hold[0], 0.6)
        outcomes = [abs(_run_truth(_truth(p_rest), c0 + n * STEP, 0.6) - r) for n in range(-12, 13)]
        assert abs(chosen - r) <= min(outcomes) + math.radians(0.01), (np.degrees(chosen - r), np.degrees(min(outcomes)))
        assert abs(chosen - r) < abs(p_rest - r)


def test_a_landing_move_shows_where_the_joint_sat_in_its_band():
    """The simulation's offset wrong by 0.12 deg: after one move, its in-band position is the truth's."""
    c0 = 0.0
    p_rest = _run_truth(_truth(math.radians(0.05)), c0, 0.3)  # truth: e = c0 - p = -0.05 deg
    lan = Landing(_model(), np.full(6, STEP), np.full(6, p_rest), tol_rad=math.radians(0.05))
    lan.o[:] = math.radians(0.12)  # believes e = +0.07 deg
    lan.p[:] = p_rest
    rest = np.array([True] + [False] * 5)
    target = np.full(6, p_rest + math.radians(0.45))
    lan.at_rest(rest, np.full(6, p_rest), target, np.full(6, c0))
    servo = _truth(p_rest)
    p1 = _run_truth(servo, lan.hold[0], 0.6)
    held = float(lan.hold[0])
    lan.at_rest(rest, np.full(6, p1), np.full(6, p1), np.full(6, held))  # at rest again, now on target
    e_sim = held + lan.o[0] - lan.p[0]
    e_true = held - p1
    assert abs(lan.p[0] - p1) < 1e-12
    assert abs(e_sim - e_true) < math.radians(0.02), (math.degrees(e_sim), math.degrees(e_true))
