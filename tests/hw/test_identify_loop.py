"""``hw identify`` tells the servo's motor lag from the bench's dead time (docs/hardware.md, servo families).

References: the emulator's servo (:class:`flexctl.hw.servo.EmulatedServos`, independent code)
for the fit's compiled servo simulation; a synthetic bench built here from that servo, a
board ramp, a PWM frame hold and a sensor delay for the fit; and, in simulated time, the
hidden parameters of emulated servo families drawn from the issue's ranges with seeds that
were not used while the fit was developed (0-9 were).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexctl.core.kernels import servo_response
from flexctl.hw.emulator import draw_servo_family
from flexctl.hw.fit import fit_servo_model
from flexctl.hw.servo import EmulatedServos

from test_identify_deadband import _emulator_config, identify_log_columns, identify_program_joint2


def _emulated(c: np.ndarray, dt: float, gain, rate, lag, db, play, p0: float, shift_at=None, shift=0.0):
    servo = EmulatedServos(gain, rate, lag, db, np.full(6, p0), backlash_rad=play)
    out = np.empty(c.size)
    for m, cm in enumerate(c):
        if m == shift_at:  # the link moved by hand: the output keeps its place in the play
            servo.p += shift
            servo.m += shift
        out[m] = servo.p[0]
        servo.step(np.full(6, cm), dt)
    return out


def test_the_fits_servo_simulation_is_the_emulators_servo():
    dt = 0.002
    t = np.arange(0.0, 3.0, dt)
    c = math.radians(4.0) * np.sin(2 * math.pi * (0.5 * t + 0.6 * t ** 2)) + math.radians(20.0) * (t > 1.5)
    gain, rate, lag, db, play = 14.0, math.radians(160.0), 0.035, math.radians(0.25), math.radians(0.2)
    shift_at, shift = 900, math.radians(0.3)
    want = _emulated(c, dt, gain, rate, lag, db, play, 0.1, shift_at, shift)
    one = np.ones(1)
    got = servo_response(c[None, :], gain * one, rate * one, np.array([dt / lag]), db * one, 0.5 * play * one, dt,
                         np.array([0.1]), np.array([shift_at], np.int64), np.array([want[shift_at]]))[0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.ptp(want) > math.radians(20.0)  # the command was followed, not a resting servo


def _bench_log(rng, *, gain, rate_deg_s, lag_s, deadband_deg, play_deg, frame_s, latency_s, noise_deg):
    """An identify log of joint 2 from a synthetic bench around the emulator's servo.

    The host sends the program's pulses once a period, each arriving 5 ms after its
    period starts; the board ramps to it over one period; the servo reads that ramp once
    per PWM frame of ``frame_s`` (not a multiple of the period, so the phase drifts and a
    step reaches the servo between 0 and a frame later) and holds it; the sensor reports
    the link ``latency_s`` late, plus noise. The servo runs at 1 ms.
    """
    prog = identify_program_joint2()
    cmd, t, period = prog["cmd"], prog["t"], prog["period"]
    dt = 0.001
    fine = np.arange(0.0, t[-1] + period, dt)
    ramp = np.interp(fine, t + 0.005 + period, cmd)
    frames = np.floor(fine / frame_s) * frame_s
    held = np.interp(frames, fine, ramp)
    link = _emulated(held, dt, gain, math.radians(rate_deg_s), lag_s, math.radians(deadband_deg),
                     math.radians(play_deg), cmd[0])
    y = np.degrees(np.interp(t - latency_s, fine, link)) + rng.normal(0.0, noise_deg, t.size)
    return identify_log_columns(prog, y), prog["cal"], period


@pytest.mark.parametrize("gain, lag_s", [(6.0, 0.06), (12.0, 0.03), (22.0, 0.045)])
def test_the_fit_separates_the_motor_lag_from_the_dead_time(gain, lag_s):
    """A synthetic bench with a PWM frame that drifts against the period, 0.1 deg of play."""
    latency = 0.012
    cols, cal, period = _bench_log(np.random.default_rng(3), gain=gain, rate_deg_s=170.0, lag_s=lag_s,
                                   deadband_deg=0.2, play_deg=0.1, frame_s=0.0197, latency_s=latency,
                                   noise_deg=0.05)
    (f,) = fit_servo_model(cols, [2], cal, period, np.full(6, 0.08), np.full(6, 200.0))
    assert f.lag_kept and f.motor_lag_s == pytest.approx(lag_s, abs=0.010), f
    assert f.time_constant_s == pytest.approx(1.0 / gain, rel=0.10), f
    assert f.rate_limit_reached and f.rate_limit_deg_s == pytest.approx(170.0, rel=0.10), f
    # the delay between command and measurement: arrival 5 ms, half a frame on average, the sensor's
    pipeline = 0.005 + 0.5 * 0.0197 + latency
    assert f.dead_time_s == pytest.approx(pipeline, abs=0.010), f
    assert 0.0 < f.dead_time_spread_s <= 0.03, f  # the frame moves a step's start by up to a frame
    # the play is told from the band by the sweep's reversals, not by the rest angles
    assert f.backlash_deg == pytest.approx(0.1, abs=0.05), f
    assert f.deadband_deg == pytest.approx(0.2, abs=0.05), f


def _bench_delay_s(cfg) -> float:
    """The emulated bench's own delay, measured without any fit (s).

    A servo without lag or deadband and with a loop of 400 /s runs at its 100 deg/s rate
    limit after a 20 deg step; the delay is how much later than the step's log row the
    joint estimate shows that ramp. Averaged over four phases of the run against the 20 ms
    PWM frame (the emulator's delay is 37 or 47 ms, by phase).
    """
    from flexctl.hw.bringup import _program_config
    from flexctl.hw.emulator import SimulatedBench
    from flexctl.hw.script import Program, ProgramStrategy
    from flexctl.hw.setup import make_bench

    em = cfg.hw.emulator.model_copy(update={"motor_lag_s": 0.0, "servo_gain_1_s": 400.0, "deadband_deg": 0.0,
                                            "rate_limit_deg_s": 100.0, "sensor_noise_deg": 0.0,
                                            "backlash_deg": 0.0})
    hw = cfg.hw.model_copy(update={"emulator": em})
    step = np.zeros(6)
    step[1] = math.radians(20.0)

    def build(q0):
        return Program(hw.period_s).hold(0.5, 0).step(step).hold(0.6, 1).arrays()

    delays = []
    for phase_s in (0.0, 0.005, 0.010, 0.015):
        sim = SimulatedBench(hw, np.random.default_rng(0))
        strat = ProgramStrategy("identify", build)
        bench = make_bench(_program_config(cfg.model_copy(update={"hw": hw}), strat).hw, strat, sim.arm,
                           sim.sensors, clock=sim.clock, sleep=sim.sleep)
        ix = {c: i for i, c in enumerate(bench.columns())}
        rows = []

        class Sink:
            def write(self, values):
                rows.append([values[ix["t_s"]], values[ix["q2_est_deg"]], values[ix["program_label"]]])

        sim.sleep(phase_s)
        bench.run(Sink())
        t, est, lab = np.array(rows, dtype=float).T
        k = int(np.flatnonzero(lab == 1)[0])
        moved = est - est[k - 1]
        mid = (moved > 5.0) & (moved < 15.0)
        delays.append(float(np.median(t[mid] - t[k] - moved[mid] / 100.0)))
    return float(np.mean(delays))


@pytest.mark.slow
@pytest.mark.parametrize("family", [11, 12])
def test_identify_finds_the_loop_of_servos_it_was_not_developed_on(family):
    """Simulated time: calibrate + identify on a drawn family (per joint: gain 5-25 /s, lag 10-70 ms,
    deadband 0.05-0.5 deg, rate 100-300 deg/s, backlash up to 0.3 deg).

    Per joint 2-4: the time constant within 10 %, the rate limit within 10 % where the large
    step reaches it, the lag within 10 ms (a lag of 15 ms or less may be left in the dead
    time: it is then not kept), and lag plus dead time within 10 ms of the true lag plus
    the bench's own delay (measured without a fit, :func:`_bench_delay_s`); the play and the
    deadband within 0.05 deg of the truth (measured with the staircase in 1 us steps on these
    two families: 0.02 and 0.013 deg at worst; on families 6-9, 0.086 and 0.048).
    """
    from flexctl.hw.bringup import simulated_bringup

    cfg = _emulator_config(draw_servo_family(np.random.default_rng(family)))
    em = cfg.hw.emulator
    _, _, sm = simulated_bringup(cfg, np.random.default_rng(0))
    delay = _bench_delay_s(cfg)
    assert 0.02 < delay < 0.08, delay  # the measurement saw the ramp
    for j in (2, 3, 4):
        i = j - 1
        gain, lag, rate = em.servo_gain_1_s[i], em.motor_lag_s[i], em.rate_limit_deg_s[i]
        assert sm["time_constant_s"][i] == pytest.approx(1.0 / gain, rel=0.10), (j, sm)
        if gain * 35.0 >= 1.2 * rate:
            assert sm["rate_limit_deg_s"][i] == pytest.approx(rate, rel=0.10), (j, sm)
        if lag > 0.015 or sm["motor_lag_s"][i] > 0.0:
            assert sm["motor_lag_s"][i] == pytest.approx(lag, abs=0.010), (j, sm)
        assert sm["motor_lag_s"][i] + sm["dead_time_s"][i] == pytest.approx(lag + delay, abs=0.010), (j, delay, sm)
        assert sm["backlash_deg"][i] == pytest.approx(em.backlash_deg[i], abs=0.05), (j, sm)
        assert sm["deadband_deg"][i] == pytest.approx(em.deadband_deg[i], abs=0.05), (j, sm)
