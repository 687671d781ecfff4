"""``flexctl hw probe | calibrate | identify``: bench bring-up (docs/hardware.md).

Registered on the ``hw`` sub-app of :mod:`flexctl.cli.hw` (the command table loads both modules;
this one imports that one, never the other way). Heavy modules are imported
inside the commands so ``flexctl --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from flexctl.cli.app import console, say
from flexctl.cli.common import OverwriteOpt, SetOpt, load, print_json, resolve_out, table
from flexctl.cli.hw import parse_sensor_ports, hw_app
from flexctl.errors import HardwareError, SafetyStop

__all__ = ["probe", "calibrate", "identify"]

PortOpt = typer.Option(None, "--port", help="LeArm board serial port (default: hw.arm_port).")
SensorPortOpt = typer.Option(
    [], "--sensor-port", help="NAME=PORT for a BWT901CL named in hw.sensors; repeat per sensor "
                              "(default: hw.sensors.NAME.port).")
BringupOutOpt = typer.Option(None, "--out", "-o", help="Output folder (default: a new folder under "
                                                       "results/runs/<command>/).")


def _event(msg: str) -> None:
    say(msg, "dim", err=True)


def _session(cfg, port, sensor_port, calibration=None):
    from flexctl.config.schema import require
    from flexctl.hw.session import BenchSession, sensor_ports

    hw = require(cfg, "hw", "hw")
    return BenchSession("pd", port or hw.arm_port, sensor_ports(cfg, parse_sensor_ports(sensor_port)),
                        calibration=calibration)


def _raise_for(res) -> None:
    log = res.folder / "log.csv"
    if res.status in ("sensor_timeout", "interrupted"):
        raise SafetyStop(f"{res.reason}. Nothing fitted; log written to {log}.")
    if res.status == "hardware_error":
        raise HardwareError(f"{res.reason}. Nothing fitted; log written to {log}.")
    if res.status == "fit_failed":
        raise HardwareError(f"the fit failed: {res.reason}. Log written to {log}.")


@hw_app.command("probe")
def probe(
    port: Optional[str] = PortOpt,
    sensor_port: list[str] = SensorPortOpt,
    config: Optional[Path] = typer.Option(None, "--config", help="Root config with an hw: section "
                                          "(default: the built-in LeArm description)."),
    move: bool = typer.Option(False, "--move", help="Move each planar-chain joint by --move-deg and "
                                                    "back to see which link each sensor sits on."),
    move_deg: float = typer.Option(5.0, "--move-deg", min=1.0, max=15.0, help="Size of the --move steps."),
    listen_s: float = typer.Option(1.0, "--listen-s", min=0.2, max=30.0,
                                   help="How long to count sensor packets."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as one JSON object."),
) -> None:
    """Find out what is connected: board generation and version (battery on the LSC-6),
    per sensor port the angle packets per second, checksum failures and current angles,
    and with --move which link each sensor follows.

    Exit 0 only when everything the config needs answers (exit 6 otherwise).
    """
    from flexctl.config.hw import HwConfig
    from flexctl.config.schema import require
    from flexctl.hw.bringup import probe as run_probe

    hw = require(load(config), "hw", "hw probe") if config is not None else HwConfig()
    given = parse_sensor_ports(sensor_port)
    ports = {n: s.port for n, s in hw.sensors.items() if s.port}
    ports.update(given)
    unknown = sorted(set(given) - set(hw.sensors))
    if unknown:
        from flexctl.errors import InputError

        raise InputError(f"--sensor-port: unknown sensor(s) {', '.join(unknown)}; the config names "
                         f"{', '.join(hw.sensors)}")
    res = run_probe(hw, port or hw.arm_port, ports, listen_s=listen_s, move=move, move_deg=move_deg,
                    on_event=_event)
    if as_json:
        print_json(res)
    else:
        b = res.board
        what = (f"{b['generation']}, firmware {b['version']}, servo type {b['servo_type']}"
                if b.get("generation") == "esp32" else
                f"lsc6, battery {b['battery_mv'] / 1000:.2f} V" if b.get("answers") else b.get("error", ""))
        rows = [["board", b.get("port") or "-", "yes" if b.get("answers") else "no", what]]
        for n, s in res.sensors.items():
            if "error" in s:
                rows.append([f"sensor {n}", s.get("port") or "-", "no", s["error"]])
                continue
            detail = (f"{s['angle_packets_per_s']:.0f} angle pkt/s, {s['bad_checksums']} bad checksums, "
                      f"{s['dropped_bytes']} bytes dropped")
            if "axis_deg" in s:
                detail += f"; {s['axis']} {s['axis_deg']:.2f} deg (link pitch {s['link_pitch_deg']:.2f})"
            if res.links and n in res.links:
                detail += f"; follows link {res.links[n]['detected']} (config {s['configured_link']})"
            rows.append([f"sensor {n}", s["port"], "yes" if s["angle_packets_per_s"] > 0 else "no", detail])
        console.print(table("bench readiness", ["device", "port", "answers", "details"], rows))
        console.print("ready" if res.ready else "NOT ready:\n  " + "\n  ".join(res.problems))
    if not res.ready:
        raise HardwareError("the bench is not ready: " + "; ".join(res.problems))


@hw_app.command("calibrate")
def calibrate(
    config: Path = typer.Argument(..., help="Root config with an `hw:` section (e.g. configs/learm.yaml)."),
    port: Optional[str] = PortOpt,
    sensor_port: list[str] = SensorPortOpt,
    out: Optional[Path] = BringupOutOpt,
    overwrite: bool = OverwriteOpt,
    sets: Optional[list[str]] = SetOpt,
) -> None:
    """Calibrate the sensed joints' servos against the sensors.

    Bounded moves around the start pose (hw.calibrate), then a fit per joint of
    centre_us, sign, us_per_deg and the gravity sag.

    Writes calibration.yaml (for `hw run --calibration`), report.json (fits and
    residuals), log.csv, summary.json and manifest.json. A sensor timeout or Ctrl-C
    holds the servos where they are, keeps the log and exits 7; nothing is fitted then.
    """
    from flexctl.hw.bringup import calibrate as run_calibrate

    cfg = load(config, sets)
    folder = resolve_out(out, "hw-calibrate")
    say(f"calibrate: log {folder / 'log.csv'}", "dim", err=True)
    res = run_calibrate(cfg, _session(cfg, port, sensor_port), folder, overwrite=overwrite,
                        config_file=str(config), on_event=_event)
    _raise_for(res)
    console.print(table("servo calibration (against the sensors)",
                        ["joint", "centre us", "sign", "us/deg", "sag deg", "rms deg", "windows"],
                        [[str(f.joint), f.centre_us, str(f.sign), f.us_per_deg, f.gravity_sag_deg,
                          f.rms_deg, str(f.windows)] for f in res.fits]))
    console.print("sensor zero_deg: not estimated, copied from the config (with the sensors as the "
                  "reference it cannot be told apart from the servo centre; set it with each link level, "
                  "`hw probe` shows the reading)")
    console.print(f"wrote {res.written}")


@hw_app.command("identify")
def identify(
    config: Path = typer.Argument(..., help="Root config with an `hw:` section (e.g. configs/learm.yaml)."),
    port: Optional[str] = PortOpt,
    sensor_port: list[str] = SensorPortOpt,
    calibration: Optional[Path] = typer.Option(
        None, "--calibration", help="calibration.yaml from `hw calibrate` (default: hw.calibration_file)."),
    out: Optional[Path] = BringupOutOpt,
    overwrite: bool = OverwriteOpt,
    sets: Optional[list[str]] = SetOpt,
) -> None:
    """Identify the bench MPC's servo model of the sensed joints.

    Steps and a ramp per joint (hw.identify), then a fit of time constant, rate limit,
    motor lag (if the data need it), deadband and dead time.

    Writes servo_model.yaml (for `hw run --servo-model`), report.json, fit.csv (command,
    measured and predicted angle), fit.png, log.csv, summary.json and manifest.json.
    A sensor timeout or Ctrl-C holds the servos where they are, keeps the log and exits 7.
    """
    from flexctl.hw.bringup import identify as run_identify

    cfg = load(config, sets)
    folder = resolve_out(out, "hw-identify")
    say(f"identify: log {folder / 'log.csv'}", "dim", err=True)
    res = run_identify(cfg, _session(cfg, port, sensor_port, str(calibration) if calibration else None),
                       folder, overwrite=overwrite, config_file=str(config), on_event=_event)
    _raise_for(res)
    from flexctl.io.figures import plot_servo_fit

    plot_servo_fit(folder / "fit.csv", folder / "fit.png")
    console.print(table("servo model (the bench MPC's)",
                        ["joint", "time const s", "rate deg/s", "motor lag s", "deadband deg",
                         "play deg", "dead time s", "rms deg", "rms 1st order"],
                        [[str(f.joint), f.time_constant_s,
                          f.rate_limit_deg_s if f.rate_limit_reached else f"<= {f.rate_limit_deg_s:.0f} (not reached)",
                          f.motor_lag_s, f.deadband_deg, f.backlash_deg, f.dead_time_s, f.rms_deg,
                          f.rms_first_order_deg]
                         for f in res.fits]))
    console.print(f"wrote {res.written}")
