"""``flexctl hw``: run the LeArm bench (``flexctl hw CONFIG --port ...``) and ``flexctl hw emulate``.

``hw`` is a group whose default command is ``run``: ``flexctl hw CONFIG ...`` is the
same as ``flexctl hw run CONFIG ...`` (a group callback with a positional CONFIG would
swallow ``emulate``, so :class:`_HwGroup` inserts ``run`` unless the first argument
names a subcommand or asks for help).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table
from typer.core import TyperGroup

from flexctl.cli.app import app, console, say
from flexctl.cli.common import OutOpt, OverwriteOpt, SetOpt, announce_bench, load, resolve_out
from flexctl.errors import HardwareError, InputError, SafetyStop, SetpointGuardStop
from flexctl.hw.emulator import FAULTS_HELP  # the option's help text (this module loads only for `hw`)

__all__ = ["hw_app", "parse_sensor_ports"]


class _HwGroup(TyperGroup):
    """Group that treats anything but a subcommand name (or help) as ``run``'s arguments."""

    def parse_args(self, ctx, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ctx.help_option_names:
            args = ["run", *args]
        return super().parse_args(ctx, args)


hw_app = typer.Typer(
    cls=_HwGroup,
    name="hw",
    help=("LeArm bench over serial with BWT901CL sensor feedback (docs/hardware.md). "
          "`flexctl hw CONFIG --port ARM_PORT --sensor-port upper_arm=PORT --sensor-port forearm=PORT "
          "--sensor-port hand=PORT` (one --sensor-port per sensor) runs the bench "
          "(same as `flexctl hw run ...`; see `flexctl hw run --help`); "
          "`flexctl hw emulate` starts a bench emulator on pseudo-terminals."),
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(hw_app, name="hw")


def parse_sensor_ports(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        name, sep, port = item.partition("=")
        if not sep or not name or not port:
            raise InputError(f"--sensor-port: got {item!r}; expected NAME=PORT, once per sensor "
                             "(--sensor-port upper_arm=/dev/rfcomm0 --sensor-port forearm=/dev/rfcomm1 ...)")
        if name in out:
            raise InputError(f"--sensor-port: sensor {name!r} given twice")
        out[name] = port
    return out


def _bench_strategies_help() -> str:
    from flexctl.experiments.strategies import strategy_specs

    return "; ".join(f"{s.name}: {s.summary}" for s in strategy_specs("bench"))


def _summary_table(result) -> Table:
    t = Table(title=f"bench summary: {result.strategy}, {result.status}", title_justify="left")
    if result.dry_run:  # the arm did not move: step metrics would describe nothing
        t.caption = "dry run: the arm port was not used, so no step metrics"
        for col in ("joint", "fed back"):
            t.add_column(col, justify="right")
        for j in result.joints:
            t.add_row(str(j.joint), "sensor" if j.measured else "model")
        return t
    for col in ("joint", "fed back", "rise s", "overshoot %", "settling s", "|steady err| deg",
                "SSE deg²"):
        t.add_column(col, justify="right")

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    for j in result.joints:
        if not j.measured:  # no sensor: the model's estimate is not a measured error
            t.add_row(str(j.joint), "model", *(["not measured"] + ["-"] * 4))
            continue
        t.add_row(str(j.joint), "sensor", f(j.rise_time_s_mean, ".3f"),
                  f(j.overshoot_pct_max, ".2f"), f(j.settling_time_s_max, ".3f"),
                  f(j.steady_state_error_deg_max_abs, ".2f"), f"{j.sse_deg2:.1f}")
    t.caption = ("joints fed back by the model have no sensor: their figures (the model's, not measured) "
                 "are under 'estimated' in summary.json")
    g = result.setpoints
    t.caption += (f"; set points: largest reversal {g['largest_reversal_deg']:.2f} deg, largest excursion "
                  f"beyond the path {g['largest_excursion_deg']:.2f} deg")
    return t


@hw_app.command("run")
def run(
    config: Path = typer.Argument(..., help="Root config with an `hw:` section (e.g. configs/learm.yaml)."),
    port: Optional[str] = typer.Option(None, "--port", help="LeArm board serial port (default: hw.arm_port)."),
    sensor_port: list[str] = typer.Option(
        [], "--sensor-port", help="NAME=PORT for a BWT901CL named in hw.sensors; repeat per sensor "
                                  "(default: hw.sensors.NAME.port)."),
    strategy: Optional[str] = typer.Option(
        None, "--strategy", help=f"A strategy that runs on the bench ({_bench_strategies_help()}); "
                                 "default hw.strategy."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Run the loop on the sensors but never "
                                                          "open or write the arm port."),
    out: Optional[Path] = OutOpt,
    overwrite: bool = OverwriteOpt,
    sets: list[str] = SetOpt,
    calibration: Optional[Path] = typer.Option(
        None, "--calibration", help="calibration.yaml from `hw calibrate` (default: hw.calibration_file)."),
    servo_model: Optional[Path] = typer.Option(
        None, "--servo-model", help="servo_model.yaml from `hw identify` (default: hw.servo_model_file)."),
) -> None:
    """Drive the LeArm through the configured target poses and log every period.

    Writes log.csv (one flushed row per period: targets, set points, pulses
    sent, sensor angles, joint estimates, dropped-byte counters), summary.json
    (per joint: rise time, overshoot past the settled value, settling time,
    steady-state error, SSE against the target) and manifest.json.

    Safety: joint and pulse limits clamp every command. A sensor silent for
    longer than hw.sensor_timeout_s, Ctrl-C or SIGTERM holds every servo where
    its joint is (a move frame, verified by read-back), keeps the log and exits
    with code 7. A missing, busy or forbidden port exits with 6.
    """
    from flexctl.config.schema import require
    from flexctl.experiments.strategies import check_strategy_names
    from flexctl.hw.session import BenchSession, run_session, sensor_ports

    cfg = load(config, sets)
    hw = require(cfg, "hw", "hw")
    strat = strategy if strategy is not None else hw.strategy
    check_strategy_names([strat], "--strategy" if strategy is not None else f"{config}: hw.strategy", "bench")
    session = BenchSession(strat, port or hw.arm_port, sensor_ports(cfg, parse_sensor_ports(sensor_port)),
                           dry_run, str(calibration) if calibration else None,
                           str(servo_model) if servo_model else None)
    folder = resolve_out(out, "hw")
    announce_bench(session, len(hw.targets))  # checks the port paths first; names the log only once it exists
    result, folder = run_session(cfg, session, folder, overwrite=overwrite, config_file=str(config),
                                 overrides=list(cfg.overrides),
                                 on_event=lambda msg: say(msg, "dim", err=True))
    console.print(_summary_table(result))
    say(f"periods {result.periods}, overruns {result.overruns} "
                  f"({100.0 * result.overruns / max(result.periods, 1):.1f} %), max loop "
                  f"{result.max_loop_ms:.1f} ms, deferred servo updates {result.deferred_servo_updates}, "
                  f"clamped {result.clamped_commands}, MPC failures {result.mpc_failures}; "
                  + ", ".join(f"{n}: {s['dropped_bytes']} bytes dropped / {s['bad_checksums']} bad "
                              "checksums" for n, s in result.sensors.items()))
    say(f"results in {folder}")
    if result.status == "setpoint_guard":
        raise SetpointGuardStop(f"{result.reason}. Log written to {folder / 'log.csv'}.")
    if result.status in ("sensor_timeout", "interrupted"):
        raise SafetyStop(f"{result.reason}. Log written to {folder / 'log.csv'}.")
    if result.status == "hardware_error":
        raise HardwareError(f"{result.reason}. Log written to {folder / 'log.csv'}.")


@hw_app.command("emulate")
def emulate(
    config: Optional[Path] = typer.Option(None, "--config", help="Root config whose hw: section "
                                          "(sensors, board, emulator) to emulate; default: built-in LeArm."),
    faults: str = typer.Option("", "--faults", help=FAULTS_HELP),
    seed: Optional[int] = typer.Option(None, "--seed", help="Noise seed (default hw.emulator.seed)."),
) -> None:
    """Emulate the bench on pseudo-terminals until interrupted.

    Prints one JSON line with the ports first, e.g. {"arm": "/dev/pts/3",
    "sensors": {"upper_arm": "/dev/pts/4", ...}}, then one JSON line per
    notable event (host connected, sensor rate set, stop received, fault).

    It speaks the LeArm protocol of hw.board, emulates the servos (position
    loop with deadband, top speed, motor lag, true calibration error, gravity
    sag: deliberately not the controller's model) and streams BWT901CL packets
    computed from the emulated joints, with noise and latency.
    """
    import numpy as np

    from flexctl.config.hw import HwConfig
    from flexctl.config.schema import require
    from flexctl.hw.emulator import BenchEmulator, parse_faults

    hw = require(load(config), "hw", "hw emulate") if config is not None else HwConfig()
    fl = parse_faults(faults, list(hw.sensors))
    rng = np.random.default_rng(hw.emulator.seed if seed is None else seed)

    def emit(ev: dict) -> None:
        sys.stdout.write(json.dumps(ev) + "\n")
        sys.stdout.flush()

    em = BenchEmulator(hw, fl, rng=rng, on_event=emit)
    sys.stdout.write(json.dumps(em.ports) + "\n")
    sys.stdout.flush()
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda s, f: stop.set())
    em.start()
    try:
        while not stop.wait(0.2):
            if em.error is not None:
                raise HardwareError(f"emulator failed: {em.error}")
    except KeyboardInterrupt:
        pass
    finally:
        em.stop()
        signal.signal(signal.SIGTERM, previous)
    emit({"event": "exit", "counts": em.counts})

