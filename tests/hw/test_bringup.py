"""Bench bring-up: probe, calibrate, identify (fits on synthetic data, then end to end over ptys).

The end-to-end runs use an emulator whose hidden parameters differ from the config's
defaults (and from the emulator's own defaults); the truth the fits are checked against
is that emulator section, never a number computed by the code under test.
Tolerances are the targets of docs/hardware.md: centre within 2 us, scale within 0.5 %,
time constant and rate limit within 10 %.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from flexctl.config.hw import HwConfig, apply_bringup_files
from flexctl.config.loader import validate
from flexctl.config.schema import load_config
from flexctl.errors import ConfigError
from flexctl.hw.emulator import Faults
from flexctl.hw.fit import fit_calibration
from flexctl.hw.setup import calibration

from hw_bench_helpers import ROOT, SHORT_TARGETS, cli, port_args, read_log, start_emulator

TRUTH = {"servo_gain_1_s": 10.0, "rate_limit_deg_s": 170.0, "motor_lag_s": 0.035, "deadband_deg": 0.2,
         "centre_error_us": [0, -6, 5, -9, 0, 0], "scale_error": [0, 0.015, -0.02, 0.01, 0, 0],
         "gravity_sag_deg": [0, 0.8, 0.5, 0.4, 0, 0], "seed": 7}


def test_calibration_fit_recovers_a_synthetic_servo_exactly():
    # rest windows generated from the model itself: y = (p - c)/(s k) - g cos P + delta * side
    rng = np.random.default_rng(1)
    n = 12
    q = np.zeros((n, 6))
    q[:, 1:4] = rng.uniform(-0.6, 0.6, (n, 3))
    pitch = np.cumsum(q[:, 1:4], axis=1)
    c, k, g, s = np.array([1491.0, 1507.0, 1503.0]), np.array([620.0, 650.0, 640.0]), \
        np.radians([1.0, 0.5, 0.3]), np.array([1, -1, 1])
    side = np.where(np.arange(1, n + 1) % 2 == 1, -1.0, 1.0)
    p = c + s * k * (q[:, 1:4] + g * np.cos(pitch) - np.radians(0.1) * side[:, None])
    cols = {"program_label": np.arange(1, n + 1, dtype=float)}
    for j in range(1, 7):
        cols[f"q{j}_est_deg"] = np.degrees(q[:, j - 1])
        cols[f"pulse{j}_us"] = p[:, j - 2] if 2 <= j <= 4 else np.full(n, 1500.0)
    fits = fit_calibration(cols, [2, 3, 4], [2, 3, 4])
    for f, ci, ki, gi, si in zip(fits, c, k, g, s):
        assert f.centre_us == pytest.approx(ci, abs=1e-6) and f.sign == si
        assert f.us_per_deg == pytest.approx(math.radians(ki), rel=1e-9)
        assert f.gravity_sag_deg == pytest.approx(math.degrees(gi), abs=1e-9)
        assert f.approach_offset_deg == pytest.approx(0.1, abs=1e-9) and f.rms_deg < 1e-9


def test_calibration_with_sag_round_trips_and_matches_the_formula():
    hw = validate({"servos": [{"joint": j, "servo_id": 7 - j, "gravity_sag_deg": 1.0 if j == 3 else 0.0}
                              for j in range(1, 7)]}, HwConfig, "x")
    cal = calibration(hw)
    a = np.radians([10, 20, -30, 5, 0, 0])
    p = cal.to_pulse(a)
    k = 2000.0 / 180.0
    assert p[2] == pytest.approx(1500 + k * (-30 + 1.0 * math.cos(math.radians(20 - 30))))
    assert p[1] == pytest.approx(1500 + k * 20) and p[0] == pytest.approx(1500 + k * 10)
    assert np.allclose(cal.to_angle(p), a, atol=1e-12)


def test_bringup_files_apply_and_bad_ones_are_named(tmp_path):
    cal = tmp_path / "calibration.yaml"
    cal.write_text(yaml.safe_dump({"servos": [{"joint": 2, "servo_id": 5, "centre_us": 1511.5, "sign": -1,
                                               "us_per_deg": 11.0}],
                                   "sensors": {"hand": {"zero_deg": 1.25}}}))
    sm = tmp_path / "servo_model.yaml"
    sm.write_text(yaml.safe_dump({"time_constant_s": 0.07, "rate_limit_deg_s": 210, "deadband_deg": 0.3}))
    hw = apply_bringup_files(HwConfig(), tmp_path, cal, sm)
    s2 = hw.servo_for_joint(2)
    assert (s2.centre_us, s2.sign, s2.us_per_deg, s2.servo_id) == (1511.5, -1, 11.0, 5)
    assert hw.servo_for_joint(3).centre_us == 1500.0 and hw.sensors["hand"].zero_deg == 1.25
    assert hw.servo_model.time_constant_s == 0.07 and hw.servo_model.deadband_deg == 0.3
    # by reference in the config, relative to the config's folder
    ref = HwConfig.model_validate({"calibration_file": "calibration.yaml"})
    assert apply_bringup_files(ref, tmp_path).servo_for_joint(2).centre_us == 1511.5
    cal.write_text(yaml.safe_dump({"servos": [{"joint": 2, "servo_id": 3, "centre_us": 1500, "sign": 1,
                                               "us_per_deg": 11}], "sensors": {"elbow": {"zero_deg": 0}}}))
    with pytest.raises(ConfigError) as exc:
        apply_bringup_files(HwConfig(), tmp_path, cal)
    msg = str(exc.value)
    assert str(cal) in msg and "servos[0].servo_id: got 3; expected 5" in msg and "sensors.elbow" in msg
    with pytest.raises(ConfigError, match="file not found"):
        apply_bringup_files(HwConfig(), tmp_path, tmp_path / "nope.yaml")


@pytest.fixture(scope="module")
def truth_config(tmp_path_factory):
    """configs/learm.yaml with a non-default emulator and fast bring-up settings."""
    data = yaml.safe_load((ROOT / "configs" / "learm.yaml").read_text())
    data["hw"]["targets"] = SHORT_TARGETS
    data["hw"]["emulator"].update(TRUTH)
    data["hw"]["calibrate"] = {"settle_s": 0.3, "average_s": 0.15, "speed_deg_s": 90.0}
    data["hw"]["identify"] = {"hold_s": 0.5}
    path = tmp_path_factory.mktemp("truth") / "bench.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def pipeline(truth_config, tmp_path_factory):
    """probe --move, calibrate, identify, run with both files: one emulator, the real CLI."""
    out = tmp_path_factory.mktemp("pipeline")
    em = start_emulator(truth_config)
    try:
        ports = port_args(em)
        probe = cli(["hw", "probe", "--config", str(truth_config), *ports, "--move", "--json"])
        cal = cli(["hw", "calibrate", str(truth_config), *ports, "-o", str(out / "cal")])
        ident = cli(["hw", "identify", str(truth_config), *ports, "--calibration",
                     str(out / "cal" / "calibration.yaml"), "-o", str(out / "id")], timeout=120)
        run = cli(["hw", "run", str(truth_config), *ports,
                   "--calibration", str(out / "cal" / "calibration.yaml"),
                   "--servo-model", str(out / "id" / "servo_model.yaml"), "--out", str(out / "run")])
    finally:
        em.stop()
    return {"probe": probe, "cal": cal, "id": ident, "run": run, "out": out, "em": em}


@pytest.mark.realtime
def test_probe_finds_board_sensors_and_links(pipeline):
    import json

    res = pipeline["probe"]
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["ready"] and d["board"]["generation"] == "esp32" and d["board"]["version"] == 3
    for name, link in (("upper_arm", 2), ("forearm", 3), ("hand", 4)):
        assert d["sensors"][name]["angle_packets_per_s"] > 50
        assert d["links"][name]["detected"] == link and d["links"][name]["suggested_sign"] == 1


@pytest.mark.realtime
def test_calibrate_recovers_the_hidden_servo_calibration(pipeline):
    res = pipeline["cal"]
    assert res.returncode == 0, res.stderr
    cal = yaml.safe_load((pipeline["out"] / "cal" / "calibration.yaml").read_text())
    by_joint = {s["joint"]: s for s in cal["servos"]}
    assert sorted(by_joint) == [2, 3, 4]
    for j in (2, 3, 4):
        s = by_joint[j]
        assert s["centre_us"] - 1500.0 == pytest.approx(TRUTH["centre_error_us"][j - 1], abs=2.0), s
        assert s["us_per_deg"] / (11.111 * (1 + TRUTH["scale_error"][j - 1])) == pytest.approx(1.0, abs=0.005)
        assert s["sign"] == 1 and s["servo_id"] == 7 - j
    assert set(cal["sensors"]) == {"upper_arm", "forearm", "hand"}
    assert (pipeline["out"] / "cal" / "report.json").exists()
    assert pipeline["em"].counts["action_stops"] == 0


@pytest.mark.realtime
def test_identify_recovers_time_constant_and_rate_limit(pipeline):
    res = pipeline["id"]
    assert res.returncode == 0, res.stderr
    sm = yaml.safe_load((pipeline["out"] / "id" / "servo_model.yaml").read_text())
    # target: within 10 %. Every joint is held to 15 % and the median over joints to 10 %:
    # on a loaded shared machine a stalled host or emulator thread delays single steps by
    # tens of ms, which the real-time fit cannot see (measured: 2-7 % when idle, up to 12 %
    # on one joint under load)
    tau = [sm["time_constant_s"][j - 1] for j in (2, 3, 4)]
    rate = [sm["rate_limit_deg_s"][j - 1] for j in (2, 3, 4)]
    assert np.median(tau) == pytest.approx(1.0 / TRUTH["servo_gain_1_s"], rel=0.10), tau
    assert np.median(rate) == pytest.approx(TRUTH["rate_limit_deg_s"], rel=0.10), rate
    assert tau == pytest.approx([1.0 / TRUTH["servo_gain_1_s"]] * 3, rel=0.15), tau
    assert rate == pytest.approx([TRUTH["rate_limit_deg_s"]] * 3, rel=0.15), rate
    assert sm["time_constant_s"][0] == 0.08  # unsensed joints keep the config's model
    assert (pipeline["out"] / "id" / "fit.png").stat().st_size > 1000
    header, rows = read_log(pipeline["out"] / "id" / "fit.csv")
    assert "predicted3_deg" in header and len(rows) > 50


@pytest.mark.realtime
def test_run_uses_calibration_and_identified_model(pipeline):
    import json

    res = pipeline["run"]
    assert res.returncode == 0, res.stderr
    s = json.loads((pipeline["out"] / "run" / "summary.json").read_text())
    assert s["status"] == "completed"
    for j in s["joints"][1:4]:
        assert j["steady_state_error_deg_max_abs"] <= 0.6
    m = json.loads((pipeline["out"] / "run" / "manifest.json").read_text())
    assert m["calibration"].endswith("calibration.yaml")
    cal = yaml.safe_load((pipeline["out"] / "cal" / "calibration.yaml").read_text())
    assert m["config"]["hw"]["servos"][1]["centre_us"] == cal["servos"][0]["centre_us"]


@pytest.mark.realtime
@pytest.mark.parametrize("command", ["calibrate", "identify"])
def test_silent_sensor_stops_calibrate_and_identify(truth_config, tmp_path, command):
    em = start_emulator(truth_config, Faults(silent_after_s=1.5, silent_sensor="hand"))
    try:
        res = cli(["hw", command, str(truth_config), *port_args(em), "-o", str(tmp_path / "x")])
    finally:
        em.stop()
    assert res.returncode == 7, res.stderr
    assert "sensor 'hand'" in res.stderr and "hold sent to the arm" in res.stderr
    assert "Traceback" not in res.stderr
    assert em.counts["action_stops"] == 0
    assert not (tmp_path / "x" / "calibration.yaml").exists()
    assert not (tmp_path / "x" / "servo_model.yaml").exists()
    header, rows = read_log(tmp_path / "x" / "log.csv")
    assert len(rows) > 20 and all(None not in r.values() for r in rows)


@pytest.mark.realtime
def test_vanished_port_stops_calibrate_safely(truth_config, tmp_path):
    em = start_emulator(truth_config)
    out = tmp_path / "x"
    proc = subprocess.Popen([sys.executable, "-m", "flexctl", "hw", "calibrate", str(truth_config),
                             *port_args(em), "-o", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if (out / "log.csv").exists() and (out / "log.csv").read_text().count("\n") > 40:
                break
            time.sleep(0.05)
        moves_before = em.counts["moves"]
        em.stop()  # the ptys close: every port vanishes mid-run
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert moves_before > 0
    assert proc.returncode in (6, 7), stderr
    assert "Traceback" not in stderr and "Nothing fitted" in stderr
    assert not (out / "calibration.yaml").exists()
    header, rows = read_log(out / "log.csv")
    assert len(rows) >= 40 and all(None not in r.values() for r in rows)


def test_bringup_command_lines_exit_2(truth_config, tmp_path):
    from tests.conftest import invoke_cli  # the contract of the command line: in process

    res = invoke_cli("hw", "calibrate", str(truth_config), "--port", "/dev/null",
                     "--sensor-port", "elbow=/dev/null")
    assert res.returncode == 2 and "unknown sensor(s) elbow" in res.stderr
    res = invoke_cli("hw", "identify", str(truth_config), "--port", "/dev/null", "--sensor-port", "hand=/x",
                     "--sensor-port", "forearm=/y", "--sensor-port", "upper_arm=/z",
                     "--calibration", str(tmp_path / "none.yaml"))
    assert res.returncode == 2 and "file not found" in res.stderr
    res = invoke_cli("hw", "probe", "--port", "/dev/flexctl-missing", "--sensor-port", "hand=/dev/flexctl-missing")
    assert res.returncode == 6 and "does not exist" in res.stdout + res.stderr and "NOT ready" in res.stdout
    assert load_config(truth_config).hw.emulator.servo_gain_1_s == TRUTH["servo_gain_1_s"]


def test_programs_stay_inside_the_limits_and_visit_each_pose_from_both_sides():
    import math as m

    from flexctl.hw.script import calibration_program, identification_program

    hw = HwConfig()
    lower, upper = np.full(6, m.radians(-80.0)), np.full(6, m.radians(80.0))
    q0 = np.radians([0, 60, -10, 0, 0, 0])  # joint 2 near its upper limit
    off, lab = calibration_program(hw.calibrate, hw.period_s, [2, 3, 4], q0, lower, upper)
    pose = q0 + off
    assert np.all(pose <= upper - m.radians(2.0) + 1e-12) and np.all(pose >= lower + m.radians(2.0) - 1e-12)
    assert np.all(off[:, [0, 4, 5]] == 0.0)  # unsensed joints hold
    visits = sorted(set(lab.tolist()) - {0})
    assert visits == list(range(1, 2 * hw.calibrate.poses + 1))
    for v in range(1, len(visits), 2):  # each pose twice: once from below, then from above
        a, b = np.flatnonzero(lab == v), np.flatnonzero(lab == v + 1)
        assert np.allclose(off[a[0]], off[b[0]])
        before_a, before_b = off[a[0] - 20], off[b[0] - 20]
        assert np.all(before_a[1:4] <= off[a[0]][1:4] + 1e-12)
        assert np.all(before_b[1:4] >= off[b[0]][1:4] - 1e-12)
    off, lab = identification_program(hw.identify, hw.period_s, [2, 3, 4], q0, lower, upper)
    j2 = off[lab // 10 == 2, 1]
    assert j2.min() < m.radians(-30.0) and j2.max() <= 0.0  # no room above: the large step goes down
    assert np.all(q0[1] + j2 >= lower[1] + m.radians(2.0) - 1e-12)


TUNED = ["hw.mpc.speed_weight=50", "hw.mpc.bias_gain=0.2", "hw.mpc.bias_rest_measured_deg_s=4",
         "hw.mpc.bias_carry=0.3"]


def _simulated_run(run_hw, truth_hw, seed, rms=False):
    from flexctl.hw.setup import make_bench
    from flexctl.hw.emulator import SimulatedBench

    class Sink:
        def write(self, values):
            pass

    sim = SimulatedBench(truth_hw, np.random.default_rng(seed))
    res = make_bench(run_hw, "hierarchical", sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep).run(Sink())
    assert res.status == "completed" and res.overruns == 0
    if rms:
        errors = [s.steady_state_error_deg for j in (2, 3, 4) for s in res.joints[j - 1].segments]
        return float(np.sqrt(np.mean(np.square(errors)))), max(res.joints[j - 1].overshoot_pct_max for j in (2, 3, 4))
    return ([res.joints[j - 1].steady_state_error_deg_max_abs for j in (2, 3, 4)],
            [res.joints[j - 1].overshoot_pct_max for j in (2, 3, 4)])


@pytest.mark.slow
def test_with_the_true_calibration_and_model_the_tuned_hierarchy_settles_closer_and_overshoots_less():
    """Simulated time (deterministic): the emulator's own hidden parameters as calibration and model.

    Measured: worst steady-state error 0.04-0.14 deg and overshoot 0.5-1.5 % on joints 2-4
    (seeds 0, 1), against 0.22-0.30 deg and 1.7-5.0 % without bring-up and tuning.
    """
    from flexctl.config.hw import ServoModelConfig

    cfg = load_config(ROOT / "configs" / "learm.yaml", TUNED)
    truth = cfg.hw
    em = truth.emulator
    servos = [s.model_copy(update={"centre_us": s.centre_us + em.centre_error_us[s.joint - 1],
                                   "us_per_deg": s.us_per_deg * (1 + em.scale_error[s.joint - 1]),
                                   "gravity_sag_deg": em.gravity_sag_deg[s.joint - 1]}) for s in truth.servos]
    run_hw = truth.model_copy(update={"servos": servos, "servo_model": ServoModelConfig(
        time_constant_s=1.0 / em.servo_gain_1_s, rate_limit_deg_s=em.rate_limit_deg_s)})
    nominal = load_config(ROOT / "configs" / "learm.yaml").hw
    for seed in (0, 1):
        sse, ov = _simulated_run(run_hw, truth, seed)
        assert max(sse) <= 0.15 and max(ov) <= 1.6, (seed, sse, ov)
        sse0, ov0 = _simulated_run(nominal, nominal, seed)  # no bring-up, default MPC
        assert max(sse0) > 0.2 and max(ov0) > 2.0, (seed, sse0, ov0)


@pytest.mark.slow
def test_the_identified_servo_model_beats_the_first_order_one_after_bring_up():
    """Simulated time: calibrate + identify on emulator TRUTH, then the default hierarchy twice.

    Once with the identified servo model as written (lag, dead time, deadband: the MPC predicts
    with the identified servo, the sensed joints are landed) and once with its first-order part
    only. Measured (seed 0): worst steady-state error 0.065 / 0.049 / 0.072 deg against
    0.131 / 0.199 / 0.196, overshoot 0.51 / 0.45 / 0.93 % against 0.55 / 1.30 / 1.46 %.
    """
    from flexctl.config.hw import ServoModelConfig
    from flexctl.hw.bringup import simulated_bringup

    cfg = load_config(ROOT / "configs" / "learm.yaml")
    truth = cfg.hw.model_copy(update={"emulator": cfg.hw.emulator.model_copy(update=TRUTH)})
    cfg = cfg.model_copy(update={"hw": truth})
    hw, cal, sm = simulated_bringup(cfg, np.random.default_rng(0))
    assert min(sm["motor_lag_s"][1:4]) > 0.02 and min(sm["dead_time_s"][1:4]) > 0.0  # the data need them
    first = hw.model_copy(update={"servo_model": ServoModelConfig(time_constant_s=sm["time_constant_s"],
                                                                  rate_limit_deg_s=sm["rate_limit_deg_s"])})
    sse, ov = _simulated_run(hw, truth, 1000)
    sse1, ov1 = _simulated_run(first, truth, 1000)
    assert max(sse) < max(sse1) and max(ov) < max(ov1), (sse, ov, sse1, ov1)
    assert max(ov) <= 1.0 and max(sse) <= 0.1, (sse, ov)


def _emulator_a_config():
    cfg = load_config(ROOT / "configs" / "learm.yaml")
    truth = cfg.hw.model_copy(update={"emulator": cfg.hw.emulator.model_copy(update=TRUTH)})
    return cfg.model_copy(update={"hw": truth})


def _mpc(hw, **update):
    return hw.model_copy(update={"mpc": hw.mpc.model_copy(update=update)})


@pytest.mark.slow
def test_run_target_after_bring_up():
    """Simulated time: calibrate + identify on the emulator, then the default hierarchy (landing on).

    The run target of docs/hardware.md over every documented seed (0-4 on emulators A, the
    emulator TRUTH, and B, the config's own section: 0.3 deg deadband, 45 ms lag): at least 95 %
    of the segments of joints 2-4 settle within 0.1 deg with at most 1 % overshoot, and none is
    far off (0.12 deg, 1.2 %). Ten runs of 6-11 s here, so ``slow``. Measured with the set-point
    path box: 119 of 120 segments, the one outside emulator B seed 3 joint 4 at 0.1018 deg.
    """
    from flexctl.hw.setup import make_bench
    from flexctl.hw.bringup import simulated_bringup
    from flexctl.hw.emulator import SimulatedBench

    class Sink:
        def write(self, values):
            pass

    segments = []
    for emulator in ("A", "B"):
        cfg = _emulator_a_config() if emulator == "A" else load_config(ROOT / "configs" / "learm.yaml")
        for seed in range(5):
            hw, _, _ = simulated_bringup(cfg, np.random.default_rng(seed))
            sim = SimulatedBench(cfg.hw, np.random.default_rng(1000 + seed))
            res = make_bench(hw, "hierarchical", sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep).run(Sink())
            assert res.status == "completed" and res.overruns == 0
            segments += [(emulator, seed, j, abs(sg.steady_state_error_deg), sg.overshoot_pct or 0.0)
                         for j in (2, 3, 4) for sg in res.joints[j - 1].segments]
    within = [e <= 0.1 and o <= 1.0 for *_, e, o in segments]
    assert np.mean(within) >= 0.95, [s for s, ok in zip(segments, within) if not ok]
    assert max(e for *_, e, _ in segments) <= 0.12 and max(o for *_, o in segments) <= 1.2


@pytest.mark.slow
def test_the_landing_beats_the_deadband_re_signing_and_the_rest_steps_on_emulator_b():
    """Simulated time, emulator B (the config's own section: 0.3 deg deadband, 45 ms lag).

    The same bring-up, three bias logics: the landing (default), the rest steps (landing
    off), the per-period gain with deadband re-signing (both off). Root mean square of
    the steady-state errors over the segments of joints 2-4, averaged over seeds 0-7, and
    the largest overshoot. A seed's numbers depend on the processor: the deadband and the
    1 us pulse steps turn a last-bit difference into another decision. Measured on the
    machine of 2026-12-24 (stop 36; seeds 0-7): landing 0.036 / 0.043 / 0.047 / 0.035 /
    0.037 / 0.042 / 0.044 / 0.028 deg (mean 0.039), largest overshoot 0.86 %; rest steps
    0.043 / 0.054 / 0.040 / 0.054 / 0.037 / 0.049 / 0.055 / 0.056 (mean 0.049, 1.24x the
    landing); re-signing 0.053-0.063 (mean 0.060, 1.54x). On another machine (stop 33, seeds
    0-4) the rest steps were 0.063 / 0.054 / 0.044 / 0.034 / 0.042, 1.17x the landing. On
    one seed in five or eight the rest steps beat the landing; over seeds the landing leads.
    Three seeds were too few for that claim: on seeds 0-2 the lead over the rest steps was
    1.26x on one machine and 1.09x on the other. The overshoot is held to the 1.2 % of the
    run target: on the bench's estimate 1 % of a 15 deg step is 0.15 deg, about the largest
    excursion of the noise of a difference of two 0.05 deg sensors over a segment.
    """
    from flexctl.hw.bringup import simulated_bringup

    cfg = load_config(ROOT / "configs" / "learm.yaml")
    land, steps, gain = [], [], []
    for seed in range(8):
        hw, _, _ = simulated_bringup(cfg, np.random.default_rng(seed))
        rms, overshoot = _simulated_run(hw, cfg.hw, 1000 + seed, rms=True)
        assert overshoot <= 1.2, (seed, overshoot)
        land.append(rms)
        steps.append(_simulated_run(_mpc(hw, landing=False), cfg.hw, 1000 + seed, rms=True)[0])
        gain.append(_simulated_run(_mpc(hw, landing=False, rest_step=False), cfg.hw, 1000 + seed, rms=True)[0])
    assert np.mean(land) < 0.9 * np.mean(steps), (land, steps)
    assert np.mean(land) < 0.75 * np.mean(gain), (land, gain)


def test_a_rest_step_takes_the_whole_offset_once_then_waits_for_the_servo():
    """The estimator alone: a joint at rest off the model by a known offset (the reference)."""
    from flexctl.hw.settings import BenchMPCSettings
    from flexctl.hw.strategies import REST_WINDOW, BiasEstimator
    from flexctl.control.servo_model import ServoModel

    model = ServoModel.from_params(0.1, 170.0, 0.02, motor_lag_s=0.035, dead_time_s=0.03)
    cfg = BenchMPCSettings()
    q0 = np.radians([0, 20, -10, 5, 0, 0])
    offset = np.radians([0, 0.25, -0.15, 0.02, 0, 0])  # joint 4: below the tolerance
    measured = np.array([False, True, True, True, False, False])
    est = BiasEstimator(model, cfg, q0, measured)
    biases = []
    for _ in range(60):
        est.predict(q0)
        est.retarget(q0)
        est.correct(q0 + offset)
        biases.append(est.bias.copy())
    b = np.degrees(np.array(biases))
    changes = np.count_nonzero(np.abs(np.diff(b, axis=0)) > 1e-12, axis=0)
    assert changes[1] == 1 and changes[2] == 1  # one step each, then nothing left to learn
    assert changes[0] == changes[3] == changes[4] == changes[5] == 0
    assert np.allclose(b[-1], np.degrees(offset) * [0, 1, 1, 0, 0, 0], atol=1e-9)
    first = int(np.flatnonzero(np.abs(b[:, 1]) > 0)[0])
    assert first >= REST_WINDOW - 1  # only after the rest window has seen the joint still
    # with the model held at the wrong place, a second step waits for the servo's answer
    est = BiasEstimator(model, cfg, q0, measured)
    steps = []
    for k in range(80):
        est.predict(q0 - est.bias)  # the MPC's steady command: the model stays at q0
        before = est.bias.copy()
        est.retarget(q0)
        est.correct(q0 + offset + est.bias)  # a servo that never answers
        if abs(est.bias[1] - before[1]) > 0:
            steps.append(k)
    assert len(steps) >= 2 and min(np.diff(steps)) >= est._settle[1]
