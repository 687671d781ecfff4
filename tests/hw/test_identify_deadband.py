"""``hw identify`` measures the servo deadband (its staircase experiment and the fit of it).

References: the servo model's own simulation (:func:`flexctl.hw.fit.simulate_servo`) with
known parameters for the unit tests, and the emulator's hidden parameters (its ``hw.emulator``
section, never a number computed by the code under test) for the simulated-time bring-ups.
Target: the identified deadband within 15 % (or 0.03 deg, whichever is larger) of the truth
on joints 2-4.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexctl.config.hw import HwConfig
from flexctl.config.schema import load_config
from flexctl.hw.fit import fit_servo_model, simulate_servo
from flexctl.hw.script import identification_program
from flexctl.hw.setup import calibration

from hw_bench_helpers import ROOT
from test_bringup import TRUTH

#: A third plausible servo: a wider band, a softer loop, a shorter lag (joints 2-4 perturbed too).
EMULATOR_C = {"servo_gain_1_s": 9.0, "rate_limit_deg_s": 180.0, "motor_lag_s": 0.030, "deadband_deg": 0.45,
              "centre_error_us": [0, 5, -7, 3, 0, 0], "scale_error": [0, -0.01, 0.02, -0.015, 0, 0],
              "gravity_sag_deg": [0, 0.6, 0.4, 0.2, 0, 0], "seed": 3}


def _tolerance_deg(truth_deg: float) -> float:
    return max(0.15 * truth_deg, 0.03)


def _synthetic_log(rng, *, gain, rate_deg_s, lag_s, deadband_deg, dead_s, offset_deg, noise_deg):
    """An identify log of joint 2 whose angles come from ``simulate_servo`` with known parameters.

    The servo sees the logged command (whole-us pulses through the nominal calibration)
    shifted by ``offset_deg`` (a calibration error the fit must not mistake for the band),
    delayed by ``dead_s`` and ramped over one period (the board's move); angles sampled
    once a period plus noise.
    """
    prog = identify_program_joint2()
    cmd, t, period = prog["cmd"] + math.radians(offset_deg), prog["t"], prog["period"]
    fine = np.arange(0.0, t[-1] + period, 0.002)
    c = np.interp(fine, t + dead_s + period, cmd)
    p = simulate_servo(fine, c[None, :], np.array([gain]), np.radians([rate_deg_s]),
                       np.array([lag_s]), np.radians([deadband_deg]), cmd[0])[0]
    y = np.degrees(np.interp(t, fine, p)) + rng.normal(0.0, noise_deg, t.size)
    return identify_log_columns(prog, y), prog["cal"], period


def identify_program_joint2() -> dict:
    """The default identify program of joint 2 from a fixed start pose: its pulses (whole us),
    their command angles (rad) through the nominal calibration, the log times."""
    hw = HwConfig()
    cal = calibration(hw)
    q0 = np.radians([0.0, 10.0, -20.0, 15.0, 0.0, 0.0])
    off, lab = identification_program(hw.identify, hw.period_s, [2], q0, cal.lower, cal.upper)
    pulses = np.rint(np.array([cal.to_pulse(q0 + o) for o in off]))
    return {"cal": cal, "q0": q0, "off": off, "lab": lab, "pulses": pulses, "period": hw.period_s,
            "cmd": np.array([cal.to_angle(p)[1] for p in pulses]), "t": np.arange(len(lab)) * hw.period_s}


def identify_log_columns(prog: dict, y_deg: np.ndarray) -> dict:
    """The log columns ``fit_servo_model`` reads, with ``y_deg`` as joint 2's estimate."""
    cols = {"t_s": prog["t"], "program_label": prog["lab"].astype(float)}
    for j in range(1, 7):
        cols[f"pulse{j}_us"] = prog["pulses"][:, j - 1]
        cols[f"q{j}_est_deg"] = y_deg if j == 2 else np.degrees(prog["q0"][j - 1] + prog["off"][:, j - 1])
    return cols


@pytest.mark.slow
@pytest.mark.parametrize("deadband_deg, offset_deg", [(0.35, 0.25), (0.15, -0.2)])
def test_the_fit_recovers_a_synthetic_servos_deadband(deadband_deg, offset_deg):
    truth = {"gain": 11.0, "rate_deg_s": 190.0, "lag_s": 0.04, "deadband_deg": deadband_deg, "dead_s": 0.04}
    cols, cal, period = _synthetic_log(np.random.default_rng(5), offset_deg=offset_deg, noise_deg=0.08,
                                       **truth)
    (f,) = fit_servo_model(cols, [2], cal, period, np.full(6, 0.08), np.full(6, 200.0))
    assert f.deadband_deg == pytest.approx(deadband_deg, abs=max(0.1 * deadband_deg, 0.02)), f
    assert f.time_constant_s == pytest.approx(1.0 / truth["gain"], rel=0.05), f
    assert f.rate_limit_deg_s == pytest.approx(truth["rate_deg_s"], rel=0.05), f
    assert f.lag_kept and f.motor_lag_s == pytest.approx(truth["lag_s"], rel=0.2), f


def test_the_deadband_experiment_goes_up_and_down_slowly_inside_the_limits():
    hw = HwConfig()
    cfg = hw.identify
    span = math.radians(cfg.deadband_span_deg)
    lower, upper = np.full(6, math.radians(-80.0)), np.full(6, math.radians(80.0))
    q0 = np.radians([0, 77.5, -10, 0, 0, 0])  # joint 2: 0.5 deg of room above the 2 deg margin
    off, lab = identification_program(cfg, hw.period_s, [2, 3], q0, lower, upper)
    assert np.all(q0 + off <= upper - math.radians(2.0) + 1e-12)
    for j, top in ((2, 0.0), (3, 2.0 * span)):  # towards the side with more room, like the large step
        up, down = off[lab == 10 * j + 6, j - 1], off[lab == 10 * j + 7, j - 1]
        assert np.all(np.diff(up) >= 0.0) and np.all(np.diff(down) <= 0.0)
        steps = np.abs(np.diff(np.concatenate([up, down])))
        assert steps.max() <= math.radians(cfg.deadband_step_deg) * 1.05  # never a big jump
        # the full span, up and back down, from the start angle
        assert up.max() == pytest.approx(top) and down.min() == pytest.approx(top - 2.0 * span)
        assert up[0] < up.max() and down[0] > down.min()
        others = np.delete(off[lab // 10 == j], j - 1, axis=1)
        assert np.all(others == 0.0)  # the other joints hold
        assert off[np.flatnonzero(lab // 10 == j)[-1], j - 1] == 0.0  # ends back at the start angle


def _emulator_config(update: dict):
    cfg = load_config(ROOT / "configs" / "learm.yaml")
    hw = cfg.hw.model_copy(update={"emulator": cfg.hw.emulator.model_copy(update=update)})
    return cfg.model_copy(update={"hw": hw})


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("name, update", [("B", {}), ("A", TRUTH), ("C", EMULATOR_C)])
def test_identify_recovers_the_emulators_deadband(name, update, seed):
    """Simulated time: calibrate + identify on emulator B (the config's), A (``TRUTH``) and C.

    Measured (seeds 0 / 1, joints 2 / 3 / 4): B 0.301 / 0.301 / 0.285 and 0.303 / 0.309 /
    0.299 deg (truth 0.3); A 0.215 / 0.200 / 0.201 and 0.205 / 0.204 / 0.212 (0.2);
    C 0.457 / 0.443 / 0.455 and 0.451 / 0.443 / 0.439 (0.45).
    """
    from flexctl.hw.bringup import simulated_bringup

    cfg = _emulator_config(update)
    em = cfg.hw.emulator
    _, _, sm = simulated_bringup(cfg, np.random.default_rng(seed))
    db = sm["deadband_deg"][1:4]
    assert db == pytest.approx([em.deadband_deg] * 3, abs=_tolerance_deg(em.deadband_deg)), (name, db)
    tau, rate = sm["time_constant_s"][1:4], sm["rate_limit_deg_s"][1:4]
    assert tau == pytest.approx([1.0 / em.servo_gain_1_s] * 3, rel=0.10), (name, tau)
    assert rate == pytest.approx([em.rate_limit_deg_s] * 3, rel=0.10), (name, rate)


def test_a_play_rests_where_a_rigid_servo_with_half_of_it_more_band_rests():
    """Why ``hw identify``'s deadband is the band plus half the play (docs/hardware.md, servo families).

    A servo that stops at its band's edge is a play operator of width ``2 db`` from command
    to output, and a play ``b`` from output to link is another; in series they are one of
    width ``2 db + b``. So after any sequence of moves from rest the link rests where a rigid
    servo with band ``db + b / 2`` rests: no experiment that reads rest angles (the staircase's
    hysteresis, approaching a target from both sides) can tell the two apart. The emulator's
    servo without a motor lag (no coast), random steps: both rest alike to within one
    sub-step's move at the band's edge.
    """
    from flexctl.hw.servo import EmulatedServos

    rng = np.random.default_rng(11)
    db, play, gain, dt = math.radians(0.13), math.radians(0.29), 8.0, 5e-4
    with_play = EmulatedServos(gain, 10.0, 0.0, db, np.zeros(6), backlash_rad=play)
    rigid = EmulatedServos(gain, 10.0, 0.0, db + 0.5 * play, np.zeros(6))
    with_play.m[:] = 0.5 * play  # both links at 0 after a move up to the command db + b / 2
    c = db + 0.5 * play
    for _ in range(16):
        c += math.radians(rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 1.0))
        for _ in range(int(1.0 / dt)):
            with_play.step(np.full(6, c), dt)
            rigid.step(np.full(6, c), dt)
        assert with_play.p[0] == pytest.approx(rigid.p[0], abs=gain * (db + play) * dt), np.degrees(c)
