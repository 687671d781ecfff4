"""End to end: the real CLI, real pyserial, the emulator's pseudo-terminals.

Tolerances (stated, and why):

* hierarchical: ``|steady-state error| <= 0.6 deg`` on the sensed joints 2-4 (sensor
  noise 0.05 deg, servo deadband 0.3 deg; the bias is learned from the sensors);
* pd: ``<= 3.0 deg`` (the target goes straight to the servos, so the emulator's
  calibration error and gravity sag, up to ~2.2 deg on joint 2, stay);
* overshoot (past the settled value, ``flexctl.hw.metrics``): hierarchical below PD on
  each of joints 2-4. PD overshoots because the emulated servo has motor/load inertia
  its first-order model lacks; the MPC's speed penalty plans a deceleration instead.
* overruns: a loaded machine may overrun a few 20 ms periods; we require < 10 %.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from flexctl.hw.emulator import Faults

from hw_bench_helpers import ROOT, cli, port_args, read_log, read_summary, start_emulator

SENSED = (2, 3, 4)


def _run(bench_config, tmp_path_factory, strategy, faults=None, extra=()):
    out = tmp_path_factory.mktemp(f"run-{strategy}")
    em = start_emulator(bench_config, faults)
    try:
        res = cli(["hw", str(bench_config), *port_args(em), "--strategy", strategy,
                   "--out", str(out), "--overwrite", *extra])
    finally:
        em.stop()
    return res, out, em


@pytest.fixture(scope="module")
def runs(bench_config, tmp_path_factory):
    return {s: _run(bench_config, tmp_path_factory, s) for s in ("pd", "hierarchical")}


def _joints(summary):
    return {j["joint"]: j for j in summary["joints"]}


@pytest.mark.realtime
@pytest.mark.parametrize("strategy, tol_deg", [("pd", 3.0), ("hierarchical", 0.6)])
def test_both_strategies_reach_the_targets(runs, strategy, tol_deg):
    res, out, em = runs[strategy]
    assert res.returncode == 0, res.stderr
    s = read_summary(out)
    assert s["status"] == "completed" and s["strategy"] == strategy
    assert s["overruns"] < 0.1 * s["periods"]
    for j in SENSED:
        jj = _joints(s)[j]
        assert jj["measured"]
        assert jj["steady_state_error_deg_max_abs"] <= tol_deg, (strategy, j, jj)
        assert len(jj["segments"]) == 2 and all(seg["complete"] for seg in jj["segments"])
    # the emulator's ground truth agrees with the sensor-based estimate at the end
    header, rows = read_log(out / "log.csv")
    assert len(rows) == s["periods"] == s["log_rows"]
    q_end = [float(rows[-1][f"q{j}_est_deg"]) for j in SENSED]
    assert np.allclose(q_end, [5, 0, -5], atol=tol_deg + 0.3)
    assert em.counts["moves"] > 0 and em.counts["action_stops"] == 0
    assert "bench summary" in res.stdout and "overshoot" in res.stdout


@pytest.mark.realtime
def test_both_strategies_run_through_the_shared_strategy_interface(runs):
    """pd is the simulation's PDStrategy (set point = target), hierarchical the simulation's SetpointMPC."""
    _, rows = read_log(runs["pd"][1] / "log.csv")
    half_pulse_deg = 0.5 / 11.111  # the set point logged is the whole-microsecond pulse's angle
    for r in rows:
        for j in range(1, 7):
            assert abs(float(r[f"set{j}_deg"]) - float(r[f"target{j}_deg"])) <= half_pulse_deg + 1e-9
    assert read_summary(runs["pd"][1])["strategy_stats"] == {}
    s = read_summary(runs["hierarchical"][1])
    mpc = s["strategy_stats"]["mpc"]
    assert mpc["steps"] == s["periods"] == sum(mpc["qp_method_counts"].values())
    assert mpc["fallbacks"] == 0 == s["mpc_failures"]
    _, rows = read_log(runs["hierarchical"][1] / "log.csv")
    assert {r["mpc_ok"] for r in rows} == {"1.0"}
    moving = [r for r in rows if r["segment"] != "0"]
    assert any(abs(float(r["set2_deg"]) - float(r["target2_deg"])) > 1.0 for r in moving)  # not the target


@pytest.mark.realtime
def test_hierarchical_overshoots_less_than_pd_on_joints_2_to_4(runs):
    pd = _joints(read_summary(runs["pd"][1]))
    hi = _joints(read_summary(runs["hierarchical"][1]))
    for j in SENSED:
        assert hi[j]["overshoot_pct_max"] < pd[j]["overshoot_pct_max"], (j, hi[j], pd[j])
    # and the servo really did overshoot under PD (not a sensor artefact): > 2 % on each joint
    assert all(pd[j]["overshoot_pct_max"] > 2.0 for j in SENSED)


@pytest.mark.realtime
def test_log_has_every_documented_column(runs):
    header, rows = read_log(runs["hierarchical"][1] / "log.csv")
    for col in ["t_s", "target2_deg", "set2_deg", "pulse2_us", "sent2",
                "sensor_forearm_deg", "q3_est_deg", "sensor_hand_dropped_bytes", "sensor_hand_bad_checksums",
                "arm_dropped_bytes", "overruns", "x_mm", "bias2_deg"]:
        assert col in header
    pulses = np.array([[float(r[f"pulse{j}_us"]) for j in range(1, 7)] for r in rows])
    assert pulses.min() >= 500 and pulses.max() <= 2500
    assert (ROOT / "configs" / "learm.yaml").exists()
    manifest = (runs["hierarchical"][1] / "manifest.json").read_text()
    assert '"command": "hw"' in manifest


@pytest.mark.realtime
def test_stream_faults_are_skipped_counted_and_survived(bench_config, tmp_path_factory):
    res, out, em = _run(bench_config, tmp_path_factory, "hierarchical",
                        Faults(boot_text=True, garbage=True, bad_checksum=True))
    assert res.returncode == 0, res.stderr
    s = read_summary(out)
    for name, st in s["sensors"].items():
        assert st["dropped_bytes"] > 0 and st["bad_checksums"] > 0, name
        assert st["angle_packets"] > 100
    assert s["arm_dropped_bytes"] > 0  # boot text + garbage before the board's replies
    # The 0.6 deg of a run on time. A period late (measured: overruns, deferred servo updates,
    # which a loaded machine causes) can miss a rest correction, leaving a joint anywhere within
    # the emulated servo's deadband: one more deadband then, derived from this run's timing.
    import yaml

    late = s["overruns"] > 0 or s["deferred_servo_updates"] > 0
    deadband = yaml.safe_load(bench_config.read_text())["hw"]["emulator"]["deadband_deg"]
    tol = 0.6 + (deadband if late else 0.0)
    for j in SENSED:
        assert _joints(s)[j]["steady_state_error_deg_max_abs"] <= tol, (j, tol, s["overruns"],
                                                                         s["deferred_servo_updates"])
    header, rows = read_log(out / "log.csv")
    assert int(rows[-1]["sensor_forearm_dropped_bytes"]) == s["sensors"]["forearm"]["dropped_bytes"]


def _assert_safe_stop(res, out, em, needle):
    assert res.returncode == 7, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr
    assert needle in res.stderr and "hold sent to the arm" in res.stderr
    assert em.counts["action_stops"] == 0  # Cmd 7 stops action groups, not moves: never sent
    s = read_summary(out)
    assert s["stop_sent"] and s["exit_code"] == 7
    assert s["hold"]["verified"] and s["hold"]["read_back_us"] == s["hold"]["pulse_us"]
    header, rows = read_log(out / "log.csv")
    assert len(rows) == s["periods"] > 10
    assert all(len(r) == len(header) and None not in r.values() for r in rows)  # intact rows


@pytest.mark.realtime
def test_silent_sensor_stops_the_arm(bench_config, tmp_path_factory):
    res, out, em = _run(bench_config, tmp_path_factory, "hierarchical",
                        Faults(silent_after_s=1.2, silent_sensor="forearm"))
    _assert_safe_stop(res, out, em, "sensor 'forearm'")
    s = read_summary(out)
    assert s["status"] == "sensor_timeout"
    header, rows = read_log(out / "log.csv")
    assert float(rows[-1]["sensor_forearm_age_ms"]) > 150.0  # it had gone quiet before the stop


@pytest.mark.realtime
def test_ctrl_c_stops_the_arm_and_keeps_the_log(bench_config, tmp_path):
    out = tmp_path / "run"
    em = start_emulator(bench_config)
    try:
        env = {**os.environ, "COLUMNS": "200"}
        proc = subprocess.Popen([sys.executable, "-m", "flexctl", "hw", str(bench_config),
                                 *port_args(em), "--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        log = out / "log.csv"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if log.exists() and log.read_text().count("\n") > 40:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        em.stop()
    res = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    _assert_safe_stop(res, out, em, "Ctrl-C")
    assert read_summary(out)["status"] == "interrupted"


@pytest.mark.realtime
@pytest.mark.parametrize("strategy", ["pd", "hierarchical"])
def test_ctrl_c_mid_move_holds_the_joints_where_they_are(bench_config, tmp_path, strategy):
    """Real time over ptys: SIGINT a few periods into the first move (the lead-in is 50 periods).

    The joints were heading 25-30 deg away; they must end near where they were at the
    signal (the emulator's ground truth), within 4 deg, not at the stale set point. On the
    way they coast: the signal is acted on at the next period's start, the hold needs its
    wire time, the board's ramp and a PWM frame, and the servo brakes through its lag; at
    220 deg/s that is 12-16 deg measured in real time (tests/hw/test_safe_stop.py compares
    the excursion with an ideal hold in simulated time).
    """
    out = tmp_path / "run"
    em = start_emulator(bench_config)
    try:
        env = {**os.environ, "COLUMNS": "200"}
        proc = subprocess.Popen([sys.executable, "-m", "flexctl", "hw", str(bench_config), *port_args(em),
                                 "--strategy", strategy, "--out", str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        log = out / "log.csv"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if log.exists() and log.read_text().count("\n") > 57:
                break
            time.sleep(0.005)
        t_sig = em.host_time_s()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
        time.sleep(1.0)  # the emulator runs on: the hold must keep the joints
    finally:
        em.stop()
    res = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    _assert_safe_stop(res, out, em, "Ctrl-C")
    truth = em.truth_array()
    at_sig = truth[np.searchsorted(truth[:, 0], t_sig), 1:]
    after = truth[truth[:, 0] >= t_sig, 1:]
    moved = np.degrees(np.abs(after - at_sig).max(axis=0))[1:4]
    final = np.degrees(np.abs(after[-1] - at_sig))[1:4]
    assert np.all(moved <= 20.0) and np.all(final <= 4.0), (moved, final)


def test_dry_run_never_writes_to_the_arm(bench_config, tmp_path):
    em = start_emulator(bench_config)
    try:
        res = cli(["hw", str(bench_config), *port_args(em, arm=False), "--dry-run",
                   "--out", str(tmp_path / "dry")])
    finally:
        em.stop()
    assert res.returncode == 0, res.stderr
    assert em.counts["moves"] == em.counts["version"] == em.counts["read_back"] == 0
    s = read_summary(tmp_path / "dry")
    assert s["dry_run"] and s["status"] == "completed"
    header, rows = read_log(tmp_path / "dry" / "log.csv")
    assert any(r["sent2"] == "1" for r in rows)  # what would have been sent is logged


@pytest.mark.realtime
def test_missing_arm_port_is_a_clear_exit_6(bench_config, tmp_path):
    em = start_emulator(bench_config)
    try:
        res = cli(["hw", str(bench_config), "--port", "/dev/flexctl-missing",
                   *port_args(em, arm=False), "--out", str(tmp_path / "x")])
    finally:
        em.stop()
    assert res.returncode == 6
    assert "does not exist" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x").exists()  # no run folder for a run that never started


@pytest.mark.realtime
def test_busy_sensor_port_is_a_clear_exit_6(bench_config, tmp_path):
    em = start_emulator(bench_config)
    holder = serial.Serial(em.ports["sensors"]["hand"], 115200, exclusive=True)
    try:
        res = cli(["hw", str(bench_config), *port_args(em), "--out", str(tmp_path / "x")])
    finally:
        holder.close()
        em.stop()
    assert res.returncode == 6
    assert "busy" in res.stderr and "sensor 'hand'" in res.stderr and "Traceback" not in res.stderr
    assert em.counts["moves"] == 0


def test_forbidden_port_is_a_clear_exit_6(bench_config, tmp_path, monkeypatch, capsys):
    import errno

    import flexctl.hw.transport as transport
    from flexctl.cli.app import main

    real = transport.open_port

    def denied():
        s = serial.Serial()
        s.open = lambda: (_ for _ in ()).throw(
            serial.SerialException(errno.EACCES, "could not open port: [Errno 13] Permission denied"))
        return s

    import flexctl.hw.session as session

    fake = lambda port, baud, **kw: real(port, baud, serial_factory=denied, **kw)  # noqa: E731
    monkeypatch.setattr(transport, "open_port", fake)
    monkeypatch.setattr(session, "open_port", fake)  # bound at import when another test imported it first
    with pytest.raises(SystemExit) as exc:
        main(["hw", str(bench_config), "--port", "/dev/ttyUSB0", "--sensor-port", "upper_arm=/a",
              "--sensor-port", "forearm=/b", "--sensor-port", "hand=/c", "--out", str(tmp_path / "x")])
    assert exc.value.code == 6
    err = capsys.readouterr().err
    assert "permission denied" in err and "dialout" in err


def test_bad_command_lines_exit_2(bench_config, tmp_path):
    from tests.conftest import invoke_cli  # the contract of the command line: in process

    res = invoke_cli("hw", str(bench_config), "--port", "/dev/null", "--sensor-port", "elbow=/dev/null")
    assert res.returncode == 2 and "unknown sensor(s) elbow" in res.stderr
    res = invoke_cli("hw", str(bench_config), "--port", "/dev/null")
    assert res.returncode == 2 and "--sensor-port" in res.stderr
    res = invoke_cli("hw", str(tmp_path / "nope.yaml"), "--port", "/dev/null")
    assert res.returncode == 2 and "file not found" in res.stderr
    res = invoke_cli("hw", "emulate", "--faults", "lightning")
    assert res.returncode == 2 and "unknown fault" in res.stderr


def test_hw_group_dispatches_run_and_emulate():
    from typer.testing import CliRunner

    from flexctl.cli.app import _register_commands, app

    _register_commands()
    r = CliRunner().invoke(app, ["hw", "--help"])
    assert r.exit_code == 0 and "emulate" in r.output and "run" in r.output
    r = CliRunner().invoke(app, ["hw", "emulate", "--help"])
    assert r.exit_code == 0 and "--faults" in r.output and "silent-after" in r.output
    r = CliRunner().invoke(app, ["hw", "run", "--help"])
    assert r.exit_code == 0 and "--sensor-port" in r.output and "--dry-run" in r.output


@pytest.mark.realtime
def test_emulate_prints_ports_first_and_speaks_the_protocol():
    import json

    from flexctl.hw import learm, witmotion
    from flexctl.hw.transport import open_port

    proc = subprocess.Popen([sys.executable, "-m", "flexctl", "hw", "emulate", "--faults", "garbage"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        ports = json.loads(proc.stdout.readline())
        assert set(ports) == {"arm", "sensors"} and os.path.exists(ports["arm"])
        assert set(ports["sensors"]) == {"upper_arm", "forearm", "hand"}
        arm = open_port(ports["arm"], 9600, label="arm")
        arm.write(learm.encode_version_query())
        parser = learm.FrameParser("to_host")
        data = arm.read_for(2.0, until=lambda b: bool(learm.FrameParser("to_host").feed(b)))
        assert learm.VersionReply(1, 3) in parser.feed(data)
        sensor = open_port(ports["sensors"]["hand"], 115200, label="sensor")
        sp = witmotion.StreamParser()
        pkts = sp.feed(sensor.read_for(0.5))
        assert any(isinstance(p, witmotion.Angle) for p in pkts)  # 10 Hz before configuration
        arm.close()
        sensor.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert '"event": "exit"' in out


@pytest.mark.realtime
def test_lsc6_board_generation_end_to_end(bench_config, tmp_path):
    """The older LSC-6 board: battery query instead of version/read-back (in-process run)."""
    import yaml

    from flexctl.config.schema import load_config
    from flexctl.hw.setup import make_bench
    from flexctl.hw.emulator import BenchEmulator
    from flexctl.hw.transport import open_port
    from flexctl.io.runlog import RunLog

    data = yaml.safe_load(bench_config.read_text())
    data["hw"]["board"] = "lsc6"
    data["hw"]["targets"] = data["hw"]["targets"][:1]
    cfg_path = tmp_path / "lsc6.yaml"
    cfg_path.write_text(yaml.safe_dump(data))
    hw = load_config(cfg_path).hw
    with BenchEmulator(hw) as em:
        arm = open_port(em.ports["arm"], hw.arm_baud, label="arm")
        sensors = {n: open_port(p, 115200, label=n) for n, p in em.ports["sensors"].items()}
        bench = make_bench(hw, "pd", arm, sensors)
        with RunLog(tmp_path / "log.csv", bench.columns()) as log:
            result = bench.run(log)
        counts = em.counts
        for p in [arm, *sensors.values()]:
            p.close()
    assert result.status == "completed", result.reason
    assert result.board["battery_mv"] == 7400 and "version" not in result.board
    assert counts["battery"] == 1 and counts["version"] == 0 and counts["moves"] > 0
    j2 = result.joints[1]
    assert abs(j2.segments[0].steady_state_error_deg) < 3.0
