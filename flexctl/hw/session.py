"""One bench session end to end: open the ports, run :class:`Bench` with an incremental log, write the summary.

Shared by ``flexctl hw`` and ``flexctl reproduce`` (which runs it against the emulator).
"""

from __future__ import annotations

import signal
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from flexctl.config.hw import apply_bringup_files
from flexctl.config.schema import FlexctlConfig, require
from flexctl.core.kinematics import fk
from flexctl.errors import InputError
from flexctl.hw.loop import BenchResult
from flexctl.hw.setup import make_bench
from flexctl.experiments.strategies import check_strategy_names, strategy_settings
from flexctl.hw.transport import open_port
from flexctl.io.results import Manifest, prepare_run_dir, write_json
from flexctl.io.runlog import RunLog

__all__ = ["BenchSession", "resolved_config", "sensor_ports", "run_session", "emulated_runs"]


@dataclass(frozen=True)
class BenchSession:
    """What a session needs besides the config: the strategy and where everything is connected."""

    strategy: str
    arm_port: str | None
    sensor_ports: dict[str, str]
    dry_run: bool = False
    calibration: str | None = None
    servo_model: str | None = None


def resolved_config(cfg: FlexctlConfig, session: BenchSession) -> FlexctlConfig:
    """``cfg`` with the session's (or the config's) calibration and servo-model files applied."""
    hw = require(cfg, "hw", "hw")
    new = apply_bringup_files(hw, cfg.base_dir, session.calibration, session.servo_model)
    return cfg if new is hw else cfg.model_copy(update={"hw": new})


def sensor_ports(cfg: FlexctlConfig, given: dict[str, str]) -> dict[str, str]:
    """Ports per configured sensor: ``given`` overrides ``hw.sensors.NAME.port``; all must be known."""
    hw = require(cfg, "hw", "hw")
    unknown = sorted(set(given) - set(hw.sensors))
    if unknown:
        raise InputError(f"--sensor-port: unknown sensor(s) {', '.join(unknown)}; the config names "
                         f"{', '.join(hw.sensors) or 'no sensors'}")
    ports = {n: s.port for n, s in hw.sensors.items() if s.port}
    ports.update(given)
    missing = [n for n in hw.sensors if n not in ports]
    if missing:
        raise InputError("no port for sensor(s) " + ", ".join(missing) + "; give "
                         + " ".join(f"--sensor-port {n}=PORT" for n in missing)
                         + " (one --sensor-port per sensor) or set hw.sensors.NAME.port")
    return ports


def run_session(cfg: FlexctlConfig, session: BenchSession, folder: Path, *, overwrite: bool = False,
                config_file: str | None = None, overrides: list[str] | None = None,
                on_event: Callable[[str], None] | None = None, program=None,
                command: str = "hw") -> tuple[BenchResult, Path]:
    """Run the bench and write ``log.csv`` (incrementally), ``summary.json`` and ``manifest.json``.

    A bad port raises :class:`~flexctl.errors.HardwareError` before any folder is made. A stop
    for safety is a result (``status`` not ``completed``), written like any other: the caller
    turns it into an exit code. ``program`` (a strategy object, e.g. a
    :class:`flexctl.hw.script.ProgramStrategy`) replaces the named strategy; ``command``
    names the run in the manifest.
    """
    cfg = resolved_config(cfg, session)
    hw = require(cfg, "hw", "hw")
    if program is None:
        check_strategy_names([session.strategy], "--strategy", "bench")
    strategy_settings(hw.strategies, "bench", session.strategy if program is None else None, config_file)
    if session.arm_port is None and not session.dry_run:
        raise InputError("--port: the LeArm board's serial port is required (or set hw.arm_port, "
                         "or use --dry-run)")
    opened = []
    try:
        arm = None
        if not session.dry_run:
            arm = open_port(session.arm_port, hw.arm_baud, label="arm")
            opened.append(arm)
        sensors = {}
        for n in hw.sensors:
            sensors[n] = open_port(session.sensor_ports[n], hw.sensors[n].baud, label=f"sensor {n!r}")
            opened.append(sensors[n])
        folder = prepare_run_dir(folder, overwrite=overwrite)
        manifest = Manifest(command=command, config=cfg.resolved(), config_file=config_file,
                            overrides=list(overrides or []),
                            extra={"strategy": session.strategy if program is None else program.name,
                                   "dry_run": session.dry_run, "arm_port": session.arm_port,
                                   "sensor_ports": session.sensor_ports,
                                   "calibration": session.calibration or hw.calibration_file,
                                   "servo_model": session.servo_model or hw.servo_model_file})
        model = cfg.robot.to_model()
        limits = np.degrees(model.limits)
        stop = threading.Event()
        bench = make_bench(hw, session.strategy if program is None else program, arm, sensors,
                           robot_limits_deg=limits if limits.shape == (6, 2) else None,
                           fk=(lambda q: fk(model, np.asarray(q, dtype=float))[0]) if model.n == 6 else None,
                           dry_run=session.dry_run, on_event=on_event, stop_requested=stop.is_set)
        main = threading.current_thread() is threading.main_thread()
        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)} if main else {}
        for sig in previous:  # Ctrl-C / SIGTERM finish the current period, then stop safely
            signal.signal(sig, lambda _s, _f: stop.set())
        try:
            with RunLog(folder / "log.csv", bench.columns()) as log:
                result = bench.run(log)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        write_json(folder / "summary.json", result)
        manifest.extra["terminal_point_logged"] = model.n == 6
        manifest.finish().write(folder)
    finally:
        for p in opened:
            p.close()
    return result, folder


def emulated_runs(cfg: FlexctlConfig, out_dir: Path, strategies: tuple[str, ...] = ("pd", "hierarchical"),
                  on_event: Callable[[str], None] | None = None) -> dict[str, tuple[BenchResult, Path]]:
    """The bench experiment (paper 5.3) against the emulator: one session per strategy.

    Each strategy gets a fresh emulator (same seed) so both start from the same state;
    the sessions go through real pyserial on the emulator's pseudo-terminals.
    """
    from flexctl.hw.emulator import BenchEmulator  # pty machinery only when asked

    hw = require(cfg, "hw", "reproduce")
    out: dict[str, tuple[BenchResult, Path]] = {}
    for strat in strategies:
        em = BenchEmulator(hw, None).start()
        try:
            session = BenchSession(strat, em.ports["arm"], dict(em.ports["sensors"]))
            out[strat] = run_session(cfg, session, Path(out_dir) / strat, overwrite=True, on_event=on_event)
        finally:
            em.stop()
    return out
