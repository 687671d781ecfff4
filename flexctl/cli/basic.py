"""Config and kinematics commands: ``init``, ``check``, ``schema``, ``fk``, ``ik``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import ConfigArg, SetOpt, compile_notice, load, print_json, table
from flexctl.errors import InputError

RobotOpt = typer.Option("paper-arm", "--robot", "-r",
                        help="Robot name (looked up in ./robots, $FLEXCTL_ROBOT_PATH, then the robots "
                             "shipped with flexctl) or path to a robot YAML.")
JsonOpt = typer.Option(False, "--json", help="Print one JSON object instead of a table.")


@app.command()
def init(
    folder: Path = typer.Argument(Path("."), help="Folder to put the example configs in (created if absent).",
                                  show_default=True),
) -> None:
    """Copy the example configs (paper.yaml, learm.yaml, panda.yaml, ur5.yaml) and robot files into DIR, ready to edit and run.

    An existing file is never overwritten. Then, for example: `flexctl simulate paper.yaml`,
    `flexctl plan paper.yaml`, `flexctl compare paper.yaml --no-sweep`.
    """
    from flexctl.resources import init_folder

    if folder.exists() and not folder.is_dir():
        raise InputError(f"DIR: {folder} exists and is not a folder")
    try:
        written, skipped = init_folder(folder)
    except OSError as exc:
        raise InputError(f"DIR: cannot write into {folder}: {exc.strerror or exc}") from None
    for p in written:
        say(f"wrote {p}")
    for p in skipped:
        say(f"kept {p} (exists; not overwritten)")
    cfg = folder / "paper.yaml"
    say(f"next: flexctl check {cfg}  |  flexctl simulate {cfg}  |  flexctl plan {cfg}")


@app.command()
def check(config: Path = ConfigArg, sets: list[str] = SetOpt) -> None:
    """Validate CONFIG with every check a run makes, and print the resolved config (robot inline, defaults filled).

    Beyond the file's schema: the robot's physical validity, waypoints within the joint
    limits, a feasible plan, the run's size against its bounds, and the simulation's
    strategies built and run for their first samples; exit code 2 names the field otherwise.
    """
    from flexctl.experiments.validate import check_config

    cfg = load(config, sets)
    if cfg.sim is not None:
        compile_notice()
    done = check_config(cfg)
    console.print_json(json.dumps(cfg.resolved()))
    for line in done:
        say(f"checked {line}", err=True)
    say(f"ok: {config} is a valid flexctl config", "green")


@app.command()
def schema(out: Path = typer.Option(None, "--out", "-o", help="Write the schema to this file.")) -> None:
    """Print the JSON Schema of config files (for editor completion and checking)."""
    from flexctl.config.schema import json_schema
    from flexctl.io.results import atomic_write_text

    text = json.dumps(json_schema(), indent=2)
    if out is None:
        typer.echo(text)
    else:
        atomic_write_text(out, text + "\n")
        say(f"wrote {out}")


def _angles(model_n: int, deg: tuple[float, ...]):
    import numpy as np

    q = np.radians(np.asarray(deg, dtype=float))
    if q.size != model_n or not np.all(np.isfinite(q)):
        raise InputError(f"--deg: expected {model_n} finite joint angles in degrees, got {list(deg)}")
    return q


@app.command(name="fk")
def fk_cmd(
    deg: tuple[float, float, float, float, float, float] = typer.Option(
        ..., "--deg", help="Six joint angles q1..q6 in degrees.", show_default=False),
    robot: str = RobotOpt,
    as_json: bool = JsonOpt,
) -> None:
    """Forward kinematics: terminal point (mm) and orientation for joint angles (deg).

    For the paper arm the terminal point is the wrist centre (origin of frame 6).
    """
    from flexctl.config.schema import load_robot
    from flexctl.core.kinematics import fk

    model = load_robot(robot, base=Path.cwd()).to_model()
    q = _angles(model.n, deg)
    p, R = fk(model, q)
    if as_json:
        print_json({"robot": model.name, "q_deg": list(deg), "position_mm": (p * 1e3).tolist(),
                    "rotation": R.tolist()})
        return
    console.print(table(f"FK of {model.name}", ["", "x", "y", "z"],
                        [["position (mm)", *(p * 1e3).tolist()],
                         *[[f"R row {i + 1}", *R[i].tolist()] for i in range(3)]]))


@app.command(name="ik")
def ik_cmd(
    mm: tuple[float, float, float] = typer.Option(..., "--mm", help="Target point X Y Z in mm.",
                                                  show_default=False),
    robot: str = RobotOpt,
    q0_deg: tuple[float, float, float, float, float, float] = typer.Option(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), "--q0-deg", help="Start guess; joints not moved keep these."),
    joints: list[int] = typer.Option(None, "--joint", "-j",
                                     help="1-based joint to move (repeatable); default 1 2 3."),
    tol_mm: float = typer.Option(1e-5, "--tol-mm", help="Success threshold on the residual (mm)."),
    as_json: bool = JsonOpt,
) -> None:
    """Position inverse kinematics by damped least squares (joints not used are held)."""
    import numpy as np

    from flexctl.config.schema import load_robot
    from flexctl.core.kinematics import ik_position

    model = load_robot(robot, base=Path.cwd()).to_model()
    target = np.asarray(mm, dtype=float) / 1e3
    if not np.all(np.isfinite(target)):
        raise InputError(f"--mm: expected three finite numbers, got {list(mm)}")
    idx = [0, 1, 2] if not joints else [j - 1 for j in joints]
    if any(not 0 <= j < model.n for j in idx):
        raise InputError(f"--joint: expected joint numbers 1..{model.n}, got {joints}")
    if not (np.isfinite(tol_mm) and tol_mm > 0):
        raise InputError(f"--tol-mm: expected a positive number, got {tol_mm}")
    res = ik_position(model, target, _angles(model.n, q0_deg), joints=idx, tol_m=tol_mm / 1e3,
                      rng=np.random.default_rng(0))
    if as_json:
        print_json(res.to_dict())
    else:
        console.print(table(f"IK of {model.name} to {list(mm)} mm",
                            ["joint", *[f"q{i + 1}" for i in range(model.n)]],
                            [["q (deg)", *np.degrees(res.q).tolist()]],
                            caption=f"success: {res.success}, residual {res.residual_m * 1e3:.3g} mm"
                                    + (f" ({res.reason})" if res.reason else "")))
    if not res.success:
        raise typer.Exit(code=InputError.exit_code)  # unreachable point: bad input
