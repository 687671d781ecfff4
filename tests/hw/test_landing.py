"""The deadband-aware landing (flexctl.hw.landing) against the emulator's servo and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexctl.control.servo_model import ServoModel
from flexctl.hw.landing import Landing, simulate_servo
from flexctl.hw.servo import EmulatedServos

GAIN, RATE, LAG, DB = 13.0, math.radians(220.0), 0.045, math.radians(0.3)
STEP = math.radians(1.0 / 11.111)  # one pulse microsecond on the LeArm


PLAY = math.radians(0.3)


def _truth(p0: float, play: float = 0.0, gap: float = 0.0) -> EmulatedServos:
    """The emulator's servos at rest, link at ``p0`` (rad), output ``gap`` (rad) above it inside a play ``play``."""
    servo = EmulatedServos(np.full(6, GAIN), np.full(6, RATE), LAG, DB, np.full(6, p0), backlash_rad=play)
    servo.m[:] = p0 + gap
    return servo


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
        p, v, _ = simulate_servo(p0, 0.0, c, GAIN, RATE, LAG, DB, 0.001, 300)
        assert abs(p - p_true) < 1e-12 and abs(v - servo.v[0]) < 1e-12


def test_the_simulation_with_play_is_the_emulators_servo():
    """Same equations, independent code, with a play: output, speed and link against the emulator's at 1 ms."""
    rng = np.random.default_rng(4)
    for _ in range(8):
        p0, c = rng.uniform(-0.01, 0.01, 2)
        gap = rng.uniform(-0.5, 0.5) * PLAY
        servo = _truth(p0, PLAY, gap)
        link = _run_truth(servo, c, 0.3)
        m, v, x = simulate_servo(p0 + gap, 0.0, c, GAIN, RATE, LAG, DB, 0.001, 300, link=p0, backlash=PLAY)
        assert abs(x - link) < 1e-12 and abs(m - servo.m[0]) < 1e-12 and abs(v - servo.v[0]) < 1e-12


def test_the_link_follows_the_output_only_across_the_play():
    """Closed forms of a play: a reversal that moves the output by less than the play leaves the link
    where it was; after a longer one the link trails the output by half the play, on the side the
    output pushes from."""
    half = 0.5 * PLAY
    c_prev = half + DB  # at rest after a move up: the output half the play above the link, DB below its command
    for reversal, crosses in ((2 * DB + math.radians(0.05), False), (math.radians(3.0), True)):
        m, v, x = simulate_servo(half, 0.0, c_prev - reversal, GAIN, RATE, LAG, DB, 2e-4, 5000, link=0.0,
                                 backlash=PLAY)
        assert abs(v) < 1e-6 and m < half - math.radians(0.05)  # the output moved down and stopped
        assert (half - m > PLAY) == crosses
        assert x == (pytest.approx(m + half, abs=1e-12) if crosses else 0.0)


def test_a_step_just_past_the_band_lands_by_the_closed_form():
    """From rest at the band's edge, a command eps further fires briefly; the lag carries the joint on.

    Drive g db over the fire (short against the lag): p = g db t^2 / (2 L) reaches eps at
    t1 = sqrt(2 L eps / (g db)) with speed sqrt(2 g db eps / L), which coasts L times that:
    displacement eps + sqrt(2 g db L eps).
    """
    for eps in (2e-6, 1e-5, 3e-5):
        c = DB + eps  # the joint at 0, the command just past the band
        p, v, _ = simulate_servo(0.0, 0.0, c, GAIN, RATE, LAG, DB, 2e-5, 25000)
        expected = eps + math.sqrt(2 * GAIN * DB * LAG * eps)
        assert abs(v) < 1e-6 and abs(p - expected) < 0.05 * expected, (eps, p, expected)


def _landing(p_rest: float) -> Landing:
    return Landing(_model(), np.full(6, STEP), np.full(6, p_rest), tol_rad=math.radians(0.05),
                   rest_rad_s=math.radians(2.0), window=5)


REST = np.array([True] + [False] * 5)


@pytest.mark.slow
def test_the_landing_set_point_is_the_best_one_the_emulators_servo_has():
    """A joint resting off its target: the chosen set point against every candidate run on the truth."""
    for c0, p_start, r in ((0.0, math.radians(-0.1), math.radians(0.35)), (0.0, math.radians(0.2), math.radians(-0.4)),
                           (0.01, 0.01 + math.radians(0.25), 0.01 - math.radians(0.2))):
        p_rest = _run_truth(_truth(p_start), c0, 0.5)  # at rest inside the band (nothing moves)
        lan = _landing(p_rest)  # offset 0: the simulation is the truth
        moved = lan.at_rest(REST, np.full(6, p_rest), np.full(6, r), np.full(6, c0))
        assert moved[0]
        chosen = _run_truth(_truth(p_rest), lan.hold[0], 0.6)
        outcomes = [abs(_run_truth(_truth(p_rest), c0 + n * STEP, 0.6) - r) for n in range(-12, 13)]
        assert abs(chosen - r) <= min(outcomes) + math.radians(0.01), (np.degrees(chosen - r), np.degrees(min(outcomes)))
        assert abs(chosen - r) < abs(p_rest - r)


@pytest.mark.slow
def test_with_a_play_the_landing_set_point_is_the_best_one_the_emulators_servo_has():
    """As above on a servo with a 0.3 deg play, resting after a move up: a correction down must cross it."""
    c0, start = 0.0, math.radians(-0.1)
    servo = _truth(start - 0.5 * PLAY, PLAY, 0.5 * PLAY)  # the output pushed the link up last

    def outcome(c: float) -> float:
        twin = _truth(float(servo.p[0]), PLAY, float(servo.m[0] - servo.p[0]))
        twin.v[:] = servo.v
        return _run_truth(twin, c, 0.6)

    p_rest = _run_truth(servo, c0, 0.5)
    r = p_rest - math.radians(0.3)
    lan = Landing(_model(), np.full(6, STEP), np.full(6, p_rest), tol_rad=math.radians(0.05),
                  rest_rad_s=math.radians(2.0), window=5, backlash=np.full(6, PLAY))
    lan.m[:] = servo.m  # the simulation knows the truth's state (offset 0)
    moved = lan.at_rest(REST, np.full(6, p_rest), np.full(6, r), np.full(6, c0))
    assert moved[0]
    outcomes = [abs(outcome(c0 + n * STEP) - r) for n in range(-12, 13)]
    chosen = abs(outcome(lan.hold[0]) - r)
    assert chosen <= min(outcomes) + math.radians(0.01), (math.degrees(chosen), math.degrees(min(outcomes)))
    assert chosen < math.radians(0.05)


def test_a_landing_move_shows_where_the_joint_sat_in_its_band():
    """The simulation's offset wrong by 0.2 deg: after one move, its in-band position is the truth's.

    The bench's sequence: a rest event chooses a move, the simulation runs on the set point
    period by period while the servo (the emulator's) moves, the next rest event compares the
    measured angles over the window with the simulated ones.
    """
    c0 = 0.0
    servo = _truth(math.radians(0.05))
    p_rest = _run_truth(servo, c0, 0.3)  # truth: e = c0 - p = -0.05 deg
    lan = _landing(p_rest)
    lan.o[:] = math.radians(0.2)  # believes e = +0.15 deg
    lan.at_rest(REST, np.full(6, p_rest), np.full(6, p_rest + math.radians(0.45)), np.full(6, c0))
    held = float(lan.hold[0])
    seen = []
    for _ in range(30):  # 0.6 s of 20 ms periods
        p = _run_truth(servo, held, 0.02)
        lan.advance(np.full(6, held))
        lan.track(np.full(6, p), REST)
        seen.append(p)
    belief = held + lan.o[0] - lan.p[0]  # the in-band position the simulation had reached by itself
    lan.at_rest(REST, np.full(6, np.mean(seen[-5:])), np.full(6, seen[-1]), np.full(6, held))
    e_sim = held + lan.o[0] - lan.p[0]
    e_true = held - servo.p[0]
    assert abs(lan.p[0] - servo.p[0]) < math.radians(0.005)
    assert abs(e_sim - e_true) < math.radians(0.02), (math.degrees(e_sim), math.degrees(e_true))
    assert abs(belief - e_true) > math.radians(0.05)  # re-anchoring alone would have kept it wrong
