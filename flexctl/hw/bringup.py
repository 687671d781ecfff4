"""Bench bring-up (docs/hardware.md): ``hw probe``, ``hw calibrate``, ``hw identify``.

:func:`probe` finds out what is connected: which board generation answers, what each
sensor port streams, and (with ``move``) which link each sensor sits on. :func:`calibrate`
and :func:`identify` play a :mod:`flexctl.hw.script` program through the ordinary bench
session (:func:`flexctl.hw.session.run_session`: limits, a hold on any fault, incremental
``log.csv``), then fit the log (:mod:`flexctl.hw.fit`) and write ``calibration.yaml`` /
``servo_model.yaml`` that ``hw run`` takes. A run that stopped for safety writes its log
and summary but no fit and no result file.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from flexctl.config.hw import CalibrationFile, HwConfig, ServoModelConfig, TargetConfig, apply_bringup
from flexctl.config.schema import FlexctlConfig, require
from flexctl.errors import HardwareError
from flexctl.hw import witmotion
from flexctl.hw.loop import BenchResult, BoardLink
from flexctl.hw.calibration import Calibration
from flexctl.hw.fit import fit_calibration, fit_servo_model
from flexctl.hw.settings import CalibrateSettings, IdentifySettings
from flexctl.hw.script import Program, ProgramStrategy, calibration_program, identification_program
from flexctl.hw.session import BenchSession, resolved_config, run_session
from flexctl.hw.transport import open_port
from flexctl.io.results import atomic_write_text, read_csv_columns, write_csv, write_json
from flexctl.hw.setup import calibration, make_bench, rig, sensor_chain

__all__ = ["sensed_joints", "ProbeResult", "probe", "BringupResult", "calibrate", "identify",
           "calibration_content", "servo_model_content", "simulated_bringup"]


def sensed_joints(hw: HwConfig) -> list[int]:
    """Joints (1-based, increasing) whose link carries a sensor."""
    return sorted(s.link for s in hw.sensors.values())


# --- probe -----------------------------------------------------------------------------


@dataclass
class ProbeResult:
    """What ``hw probe`` found (``to_dict`` is the ``--json`` output).

    ``ready`` is True when the board answered as ``hw.board``, every configured sensor
    streams angle packets at no less than half of ``hw.sensor_rate_hz`` (or 5 Hz without
    sensor configuration), and, with ``move``, every sensor sits on its configured link.
    """

    board: dict
    sensors: dict
    links: dict | None
    problems: list[str] = field(default_factory=list)

    @property
    def ready(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        return {"ready": self.ready, "problems": self.problems, "board": self.board,
                "sensors": self.sensors, "links": self.links}


def _probe_board(arm, hw: HwConfig) -> dict:
    link = BoardLink(arm, rig(hw))
    servo_id = calibration(hw).servo_id
    errors = []
    for board in (hw.board, "lsc6" if hw.board == "esp32" else "esp32"):
        try:
            info, _ = link.handshake(board, servo_id)
        except HardwareError as exc:
            errors.append(str(exc))
            continue
        return {**info, "answers": True, "matches_config": board == hw.board,
                "dropped_bytes": link.parser.dropped_bytes}
    return {"answers": False, "error": errors[0], "dropped_bytes": link.parser.dropped_bytes}


def _probe_sensors(ports: dict, hw: HwConfig, listen_s: float) -> dict:
    est = sensor_chain(hw)
    parsers = {n: witmotion.StreamParser() for n in ports}
    if hw.configure_sensors:
        for p in ports.values():
            p.write(witmotion.UNLOCK_FRAME)
        time.sleep(0.1)
        for p in ports.values():
            p.write(witmotion.rate_frame(hw.sensor_rate_hz))
        time.sleep(0.2)  # let the new rate take over before counting
        for p in ports.values():
            p.read_available()
    last: dict[str, witmotion.Angle | None] = {n: None for n in ports}
    angles = {n: 0 for n in ports}
    start = time.monotonic()
    while time.monotonic() - start < listen_s:
        for n, p in ports.items():
            for pkt in parsers[n].feed(p.read_available()):
                if isinstance(pkt, witmotion.Angle):
                    angles[n] += 1
                    last[n] = pkt
        time.sleep(0.005)
    elapsed = time.monotonic() - start
    out = {}
    for n, p in ports.items():
        a = last[n]
        entry = {"port": p.path, "configured_link": hw.sensors[n].link,
                 "angle_packets_per_s": angles[n] / elapsed, "packets": parsers[n].packets,
                 "bad_checksums": parsers[n].bad_checksums, "dropped_bytes": parsers[n].dropped_bytes}
        if a is not None:
            axis = est.sensor_axis_deg(n, a.roll_deg, a.pitch_deg, a.yaw_deg)
            entry.update(roll_deg=a.roll_deg, pitch_deg=a.pitch_deg, yaw_deg=a.yaw_deg,
                         axis=hw.sensors[n].axis, axis_deg=axis,
                         link_pitch_deg=math.degrees(est.link_pitch(n, axis)))
        out[n] = entry
    return out


class _ListLog:
    """An in-memory log sink (``hw probe --move`` keeps no files)."""

    def __init__(self, columns: list[str]) -> None:
        self.columns = columns
        self.rows: list[list] = []

    def write(self, values) -> None:
        self.rows.append(list(values))

    def as_columns(self) -> dict[str, np.ndarray]:
        data = np.array(self.rows, dtype=float).reshape(-1, len(self.columns))
        return {c: data[:, i] for i, c in enumerate(self.columns)}


def diagnose_signs(observed: dict[tuple[str, int], int], sensors: list[str],
                   joints: list[int]) -> tuple[dict[int, bool], dict[str, bool], bool]:
    """Which servos and which sensors turn the other way than the config says.

    ``observed[(sensor, joint)]`` is +1 when the sensor's reading, read with its configured
    sign, moved the way joint ``joint`` was commanded (with its servo's configured sign),
    -1 otherwise: the product of a sensor flip and a servo flip. A sensor follows every
    joint up to its link, so a reversed servo flips the observations of every sensor above
    it and a reversed sensor those of every joint below it. The explanation with the fewest
    flips is returned (``servo_reversed`` by joint, ``sensor_reversed`` by name) and whether
    another explanation with as few flips exists (then the data cannot tell them apart:
    a sensor alone on one joint, or every sensor and servo flipped at once).
    """
    best: list[tuple[int, dict, dict]] = []
    n_s, n_j = len(sensors), len(joints)
    for mask in range(1 << (n_s + n_j)):
        f = {n: -1 if mask >> i & 1 else 1 for i, n in enumerate(sensors)}
        g = {j: -1 if mask >> (n_s + i) & 1 else 1 for i, j in enumerate(joints)}
        if all(f[n] * g[j] == o for (n, j), o in observed.items()):
            best.append((bin(mask).count("1"), f, g))
    if not best:
        return {j: False for j in joints}, {n: False for n in sensors}, True
    best.sort(key=lambda b: b[0])
    _, f, g = best[0]
    tie = len(best) > 1 and best[1][0] == best[0][0]
    return {j: g[j] < 0 for j in joints}, {n: f[n] < 0 for n in sensors}, tie


def _probe_links(hw: HwConfig, arm, sensors: dict, move_deg: float,
                 on_event: Callable[[str], None], clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> tuple[dict, BenchResult]:
    """Move each chain joint by ``move_deg`` and back; see which sensors follow, and which way.

    Every sensor a joint's move reaches is compared with the commanded direction, so a
    reversed servo (all sensors above it disagree) is told from a reversed sensor (it
    disagrees on every joint below it): :func:`diagnose_signs`.
    """
    chain = list(hw.planar_chain)
    calib = calibration(hw)
    step = math.radians(move_deg)

    def build(q0):
        prog = Program(hw.period_s).hold(0.3)
        for j in chain:
            e = np.zeros(6)
            room_up = calib.upper[j - 1] - q0[j - 1]
            e[j - 1] = step if room_up > step + math.radians(2.0) else -step
            prog.step(e).hold(0.25).hold(0.25, 10 * j + 1).step(np.zeros(6)).hold(0.25).hold(0.25, 10 * j)
        return prog.arrays()

    strat = ProgramStrategy("probe", build)
    short = hw.model_copy(update={"lead_in_s": 0.0,
                                  "targets": [TargetConfig(pose_deg=hw.start_pose_deg, hold_s=60.0)]})
    bench = make_bench(short, strat, arm, sensors, on_event=on_event, clock=clock, sleep=sleep)
    log = _ListLog(bench.columns())
    result = bench.run(log)
    links: dict = {}
    if result.status != "completed":
        return links, result
    cols = log.as_columns()
    label = cols["program_label"].astype(int)
    observed: dict[tuple[str, int], int] = {}
    for n in hw.sensors:
        r = cols[f"sensor_{n}_deg"]
        moves, commanded = {}, {}
        for j in chain:
            moved, back = label == 10 * j + 1, label == 10 * j
            if moved.any() and back.any():
                moves[j] = float(np.mean(r[moved]) - np.mean(r[back]))
                sp = cols[f"set{j}_deg"]
                commanded[j] = float(np.mean(sp[moved]) - np.mean(sp[back]))
        follows = [j for j, d in moves.items() if abs(d) >= 0.5 * move_deg]
        detected = max(follows) if follows else None
        for j in follows:
            observed[(n, j)] = int(np.sign(moves[j] * commanded[j])) * hw.sensors[n].sign
        links[n] = {"configured": hw.sensors[n].link, "detected": detected, "reading_change_deg": moves}
    servo_rev, sensor_rev, tie = diagnose_signs(observed, list(hw.sensors), chain)
    for n, lk in links.items():
        lk["sensor_reversed"] = sensor_rev[n]
        lk["suggested_sign"] = -hw.sensors[n].sign if sensor_rev[n] else hw.sensors[n].sign
    links["servos"] = {"reversed_joints": [j for j in chain if servo_rev[j]], "ambiguous": tie}
    return links, result


def probe(hw: HwConfig, arm_port: str | None, sensor_ports: dict[str, str], *, listen_s: float = 1.0,
          move: bool = False, move_deg: float = 5.0,
          on_event: Callable[[str], None] | None = None) -> ProbeResult:
    """Probe the bench (see :class:`ProbeResult`); ports that do not open are reported, not raised."""
    on_event = on_event or (lambda msg: None)
    problems: list[str] = []
    opened = []
    try:
        arm = None
        board: dict = {"answers": False, "error": "no --port given"}
        if arm_port is not None:
            try:
                arm = open_port(arm_port, hw.arm_baud, label="arm")
                opened.append(arm)
                board = _probe_board(arm, hw)
            except HardwareError as exc:
                board = {"answers": False, "error": str(exc)}
        board["port"] = arm_port
        if not board.get("answers"):
            problems.append(f"board: {board['error']}")
        elif not board["matches_config"]:
            problems.append(f"board: answers as the {board['generation']} generation, the config says "
                            f"hw.board: {hw.board}")
        ports, failed = {}, {}
        for n in hw.sensors:
            path = sensor_ports.get(n)
            if path is None:
                failed[n] = {"port": None, "error": f"no port (give --sensor-port {n}=PORT)"}
                continue
            try:
                ports[n] = open_port(path, hw.sensors[n].baud, label=f"sensor {n!r}")
                opened.append(ports[n])
            except HardwareError as exc:
                failed[n] = {"port": path, "error": str(exc)}
        sensors = _probe_sensors(ports, hw, listen_s) if ports else {}
        sensors.update(failed)
        need = 0.5 * hw.sensor_rate_hz if hw.configure_sensors else 5.0
        for n in hw.sensors:
            s = sensors[n]
            if "error" in s:
                problems.append(f"sensor {n!r}: {s['error']}")
            elif s["angle_packets_per_s"] < need:
                problems.append(f"sensor {n!r} on {s['port']}: {s['angle_packets_per_s']:.1f} angle "
                                f"packets/s, expected at least {need:g}")
        links = None
        if move:
            if problems:
                problems.append("--move skipped: the board and every sensor must answer first")
            else:
                links, run = _probe_links(hw, arm, ports, move_deg, on_event)
                if run.status != "completed":
                    problems.append(f"--move stopped: {run.reason}")
                servos = links.pop("servos", {"reversed_joints": [], "ambiguous": False})
                for n, lk in links.items():
                    if lk["detected"] != lk["configured"]:
                        problems.append(f"sensor {n!r}: follows link {lk['detected']}, the config says "
                                        f"link {lk['configured']}")
                    elif lk["sensor_reversed"]:
                        problems.append(f"sensor {n!r}: reads the wrong way for sign "
                                        f"{hw.sensors[n].sign}; set sign: {lk['suggested_sign']}")
                for j in servos["reversed_joints"]:
                    problems.append(f"joint {j}: the servo turns the other way than hw.servos sign "
                                    f"{hw.servo_for_joint(j).sign} says (the sensors above it all disagree); "
                                    f"set its sign: {-hw.servo_for_joint(j).sign} (or run hw calibrate), "
                                    "not the sensors' signs")
                if servos["ambiguous"] and (servos["reversed_joints"] or any(
                        lk["sensor_reversed"] for lk in links.values())):
                    problems.append("the probe cannot tell a reversed servo from a reversed sensor here "
                                    "(a sensor alone on its joint); check the joint's direction by eye")
                links["servos"] = servos
        return ProbeResult(board, sensors, links, problems)
    finally:
        for p in opened:
            p.close()


# --- calibrate / identify ---------------------------------------------------------------


@dataclass
class BringupResult:
    """Outcome of ``hw calibrate`` / ``hw identify`` (also ``report.json``).

    ``status`` is the bench run's (``completed``, ``sensor_timeout``, ...) or ``fit_failed``;
    ``fits`` the per-joint fits (empty unless completed); ``written`` the result file, if any.
    """

    command: str
    run: BenchResult
    folder: Path
    fits: list = field(default_factory=list)
    written: Path | None = None
    status: str = ""
    reason: str = ""
    result: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"command": self.command, "status": self.status, "reason": self.reason,
                "written": str(self.written) if self.written else None, "result": self.result,
                "fits": [f.to_dict() for f in self.fits],
                "run": {k: v for k, v in self.run.to_dict().items() if k != "joints"}}


def _program_config(cfg: FlexctlConfig, strat: ProgramStrategy) -> FlexctlConfig:
    """``cfg`` with the bench schedule long enough for the program (the program ends the run)."""
    hw = require(cfg, "hw", "hw")
    offsets, _ = strat.build(np.radians(hw.start_pose_deg))
    bound = 1.5 * len(offsets) * hw.period_s + 5.0
    short = hw.model_copy(update={"lead_in_s": 0.0,  # the programs step back and forth by design: no guard
                                  "guard": hw.guard.model_copy(update={"enabled": False}),
                                  "targets": [TargetConfig(pose_deg=hw.start_pose_deg, hold_s=bound)]})
    return cfg.model_copy(update={"hw": short})


def _run_program(cfg: FlexctlConfig, session: BenchSession, folder: Path, command: str,
                 strat: ProgramStrategy, **kw) -> tuple[BenchResult, Path, dict | None]:
    result, folder = run_session(_program_config(cfg, strat), session, folder, program=strat,
                                 command=command, **kw)
    cols = read_csv_columns(folder / "log.csv") if result.status == "completed" else None
    return result, folder, cols


def _limits(hw: HwConfig, cfg: FlexctlConfig) -> Calibration:
    model = cfg.robot.to_model()
    lim = np.degrees(model.limits)
    return calibration(hw, lim if lim.shape == (6, 2) else None)


def _finish(res: BringupResult) -> BringupResult:
    if not res.status:
        res.status, res.reason = res.run.status, res.run.reason
    write_json(res.folder / "report.json", res)
    return res


def _vec6(x) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(6, float(v)) if v.ndim == 0 else v.copy()


def calibration_content(hw: HwConfig, fits: list) -> dict:
    """``calibration.yaml``: per fitted joint an entry shaped like ``hw.servos[]``, per sensor its ``zero_deg``."""
    servos = []
    for f in fits:
        s = hw.servo_for_joint(f.joint)
        servos.append({"joint": f.joint, "servo_id": s.servo_id, "centre_us": round(f.centre_us, 2),
                       "sign": f.sign, "us_per_deg": round(f.us_per_deg, 5),
                       "gravity_sag_deg": round(f.gravity_sag_deg, 4)})
    return {"servos": servos, "sensors": {n: {"zero_deg": s.zero_deg} for n, s in hw.sensors.items()}}


def _fit_servo_model(hw: HwConfig, cols: dict, joints: list[int]) -> list:
    sm = hw.servo_model
    return fit_servo_model(cols, joints, calibration(hw), hw.period_s, _vec6(sm.time_constant_s),
                           _vec6(sm.rate_limit_deg_s))


def servo_model_content(hw: HwConfig, fits: list) -> dict:
    """``servo_model.yaml`` (the shape of ``hw.servo_model``): fitted joints replaced, the others kept."""
    sm = hw.servo_model
    tau, rate = _vec6(sm.time_constant_s), _vec6(sm.rate_limit_deg_s)
    lag, db, dead = _vec6(sm.motor_lag_s), _vec6(sm.deadband_deg), _vec6(sm.dead_time_s)
    play = _vec6(sm.backlash_deg)
    for f in fits:
        i = f.joint - 1
        tau[i], rate[i], lag[i] = f.time_constant_s, f.rate_limit_deg_s, f.motor_lag_s
        db[i], dead[i], play[i] = f.deadband_deg, f.dead_time_s, f.backlash_deg

    def r(v, nd):
        return [round(float(x), nd) for x in v]

    return {"time_constant_s": r(tau, 5), "rate_limit_deg_s": r(rate, 2), "motor_lag_s": r(lag, 5),
            "deadband_deg": r(db, 4), "dead_time_s": r(dead, 4), "backlash_deg": r(play, 4)}


def simulated_bringup(cfg: FlexctlConfig, rng: np.random.Generator) -> tuple[HwConfig, dict, dict]:
    """``hw calibrate`` then ``hw identify`` against the simulated-time emulator (``cfg.hw.emulator`` the truth).

    The same programs, bench loop and fits as the commands, on
    :class:`flexctl.hw.emulator.SimulatedBench` (deterministic, no ports, no files).
    Returns ``(hw with both results applied, calibration content, servo-model content)``;
    :class:`ValueError` if a run does not complete or a fit fails.
    """
    from flexctl.hw.emulator import SimulatedBench  # the emulator only when asked

    hw = require(cfg, "hw", "hw")
    cal = _limits(hw, cfg)
    joints = sensed_joints(hw)
    sim = SimulatedBench(hw, rng)

    def play(run_hw: HwConfig, name: str, program) -> dict:
        strat = ProgramStrategy(name, program)
        short = _program_config(cfg.model_copy(update={"hw": run_hw}), strat).hw
        bench = make_bench(short, strat, sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep)
        log = _ListLog(bench.columns())
        res = bench.run(log)
        if res.status != "completed":
            raise ValueError(f"simulated {name} stopped: {res.reason}")
        return log.as_columns()

    cols = play(hw, "calibrate", lambda q0: calibration_program(CalibrateSettings.of(hw.calibrate), hw.period_s, joints, q0,
                                                                cal.lower, cal.upper))
    cal_content = calibration_content(hw, fit_calibration(cols, joints, list(hw.planar_chain),
                                                          hw.calibrate.fit_sag))
    hw_cal = apply_bringup(hw, CalibrationFile.model_validate(cal_content))
    cols = play(hw_cal, "identify", lambda q0: identification_program(IdentifySettings.of(hw.identify), hw.period_s, joints, q0,
                                                                      cal.lower, cal.upper))
    sm_content = servo_model_content(hw_cal, _fit_servo_model(hw_cal, cols, joints))
    return apply_bringup(hw_cal, servo_model=ServoModelConfig.model_validate(sm_content)), cal_content, sm_content


def calibrate(cfg: FlexctlConfig, session: BenchSession, folder: Path, *, overwrite: bool = False,
              config_file: str | None = None,
              on_event: Callable[[str], None] | None = None) -> BringupResult:
    """Play the calibration program, fit each sensed joint, write ``calibration.yaml``.

    Writes ``log.csv``, ``summary.json``, ``manifest.json`` (the bench run), ``report.json``
    (the fits and residuals) and, if the run completed and the fit succeeded,
    ``calibration.yaml`` (per joint an entry shaped like ``hw.servos[]``; per sensor its
    ``zero_deg``, the reference the fit measured against).
    """
    cfg = resolved_config(cfg, session)
    hw = require(cfg, "hw", "hw calibrate")
    joints = sensed_joints(hw)
    cal = _limits(hw, cfg)
    strat = ProgramStrategy("calibrate", lambda q0: calibration_program(
        CalibrateSettings.of(hw.calibrate), hw.period_s, joints, q0, cal.lower, cal.upper))
    run, folder, cols = _run_program(cfg, session, folder, "hw calibrate", strat, overwrite=overwrite,
                                     config_file=config_file, on_event=on_event)
    res = BringupResult("hw calibrate", run, folder)
    if cols is None:
        return _finish(res)
    try:
        res.fits = fit_calibration(cols, joints, list(hw.planar_chain), hw.calibrate.fit_sag)
    except ValueError as exc:
        res.status, res.reason = "fit_failed", str(exc)
        return _finish(res)
    content = calibration_content(hw, res.fits)
    res.result = content
    header = ("# flexctl hw calibrate: servo calibration of the sensed joints, measured against the\n"
              "# sensors (their zero_deg is the reference, copied from the config, not estimated: it\n"
              "# cannot be told apart from the servo centre). Use it with `flexctl hw run CONFIG\n"
              "# --calibration calibration.yaml` or `hw.calibration_file` in the config.\n")
    res.written = atomic_write_text(folder / "calibration.yaml",
                                    header + yaml.safe_dump(content, sort_keys=False))
    return _finish(res)


def identify(cfg: FlexctlConfig, session: BenchSession, folder: Path, *, overwrite: bool = False,
             config_file: str | None = None,
             on_event: Callable[[str], None] | None = None) -> BringupResult:
    """Play the identification program, fit the servo model, write ``servo_model.yaml``.

    Writes the bench run's files, ``report.json`` (fits, residuals, both model orders),
    ``fit.csv`` (time, command, measured and predicted angle per joint) and, if the run
    completed, ``servo_model.yaml`` in the shape of ``hw.servo_model`` (per joint; joints
    without a sensor keep the config's values).
    """
    cfg = resolved_config(cfg, session)
    hw = require(cfg, "hw", "hw identify")
    joints = sensed_joints(hw)
    cal = _limits(hw, cfg)
    strat = ProgramStrategy("identify", lambda q0: identification_program(
        IdentifySettings.of(hw.identify), hw.period_s, joints, q0, cal.lower, cal.upper))
    run, folder, cols = _run_program(cfg, session, folder, "hw identify", strat, overwrite=overwrite,
                                     config_file=config_file, on_event=on_event)
    res = BringupResult("hw identify", run, folder)
    if cols is None:
        return _finish(res)
    try:
        res.fits = _fit_servo_model(hw, cols, joints)
    except ValueError as exc:
        res.status, res.reason = "fit_failed", str(exc)
        return _finish(res)
    content = servo_model_content(hw, res.fits)
    res.result = content
    n = max(len(f.time_s) for f in res.fits)
    rows = []
    for k in range(n):
        row = []
        for f in res.fits:
            row += ([f.time_s[k], f.command_deg[k], f.measured_deg[k], f.predicted_deg[k]]
                    if k < len(f.time_s) else [math.nan] * 4)
        rows.append(row)
    write_csv(folder / "fit.csv", [f"{c}{f.joint}_{unit}" for f in res.fits
                                   for c, unit in (("t", "s"), ("command", "deg"), ("measured", "deg"),
                                                   ("predicted", "deg"))], rows)
    header = ("# flexctl hw identify: the bench MPC's servo model fitted on this arm (per joint 1..6).\n"
              "# Use it with `flexctl hw run CONFIG --servo-model servo_model.yaml` or\n"
              "# `hw.servo_model_file` in the config.\n")
    res.written = atomic_write_text(folder / "servo_model.yaml",
                                    header + yaml.safe_dump(content, sort_keys=False,
                                                            default_flow_style=None))
    return _finish(res)
