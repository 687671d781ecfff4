"""``flexctl robot``: show a robot model (the chain, units, sources) and export it as URDF or MJCF."""

from __future__ import annotations

from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import print_json, table
from flexctl.errors import InputError

__all__ = ["robot_app"]

robot_app = typer.Typer(
    name="robot",
    help=("Robot models: `flexctl robot show NAME|PATH` prints the chain, its units and where each value "
          "came from; `flexctl robot export NAME|PATH --urdf OUT` or `--mjcf OUT` writes it for other tools."),
    no_args_is_help=True,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(robot_app, name="robot")


@robot_app.callback()
def robot_group() -> None:
    """Robot models: show one or export it (subcommands show, export)."""

RobotArg = typer.Argument(..., help="Robot name (./robots, $FLEXCTL_ROBOT_PATH, then the robots shipped with "
                                    "flexctl: paper-arm, learm, panda, ur5) or path to a robot YAML.",
                          show_default=False)


def _load(ref: str):
    from flexctl.config.schema import load_robot

    robot = load_robot(ref, base=Path.cwd(), field="ROBOT")
    return robot


def _num(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, (list, tuple)):
        return ", ".join(f"{x:.6g}" for x in v)
    return f"{v:.6g}"


@robot_app.command()
def show(robot: str = RobotArg,
         as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables.")) -> None:
    """Print a robot's chain (SI units, angles in deg), its elastic-joint data and the source of each value."""
    from flexctl.config.robot import describe_robot

    info = describe_robot(_load(robot), robot)
    if as_json:
        print_json(info)
        return
    urdf = info["from_urdf"]
    say(f"robot {info['name']}: {info['joints']} revolute joints, {info['form']}; gravity "
        f"{_num(info['gravity_m_s2'])} m/s^2 (base frame); "
        + ("simulable (every joint elastic with a rotor)" if info["simulable"] else "kinematics only (no "
           "stiffness or rotor inertia: not simulable)"))
    if urdf:
        say(f"from URDF {urdf['path']} (sha256 {urdf['sha256'][:16]}), robot {urdf['robot']!r}, chain "
            f"{urdf['base_link']} -> {urdf['tip_link']} (terminal point: origin of {urdf['tip_link']})")
    rows = info["chain"]
    if info["form"] == "URDF chain":
        geo_cols = ["origin xyz (m)", "origin rpy (deg)", "axis"]
        geo = [[_num(r["origin_xyz_m"]), _num(r["origin_rpy_deg"]), _num(r["axis"])] for r in rows]
    else:
        geo_cols = ["alpha (deg)", "a (m)", "d (m)", "offset (deg)"]
        geo = [[_num(r["alpha_deg"]), _num(r["a_m"]), _num(r["d_m"]), _num(r["offset_deg"])] for r in rows]
    console.print(table("geometry and limits", ["joint", "name", *geo_cols, "limits (deg)"],
                        [[str(r["joint"]), r["name"], *g, _num(r["limits_deg"])] for r, g in zip(rows, geo)]))
    console.print(table("link inertia (link frame, about the COM)", ["joint", "mass (kg)", "COM (m)",
                                                                      "Ixx, Iyy, Izz[, Ixy, Iyz, Ixz] (kg m^2)"],
                        [[str(r["joint"]), _num(r["mass_kg"]), _num(r["com_m"]), _num(r["inertia_kg_m2"])]
                         for r in rows]))
    console.print(table("drive and spring", ["joint", "K (N m/rad)", "Jm (kg m^2)", "G", "J = Jm G^2 (kg m^2)",
                                             "D spring (N m s/rad)", "F link (N m s/rad)"],
                        [[str(r["joint"]), _num(r["stiffness_nm_rad"]), _num(r["motor_inertia_kg_m2"]),
                          _num(r["gear_ratio"]), _num(r["reflected_inertia_kg_m2"]),
                          _num(r["spring_damping_nms_rad"]), _num(r["viscous_friction_nms_rad"])] for r in rows]))
    say("sources:")
    for k, v in info["sources"].items():
        say(f"  {k}: {' '.join(str(v).split())}")
    if urdf and urdf["notes"]:
        say("URDF reading:")
        for note in urdf["notes"]:
            say(f"  {note}")


def _write_new(path: Path, text: str) -> None:
    try:
        with open(path, "x", encoding="utf-8") as fh:  # exclusive create: never replaces a file
            fh.write(text)
    except FileExistsError:
        raise InputError(f"{path} exists; flexctl robot export does not replace files (choose another OUT)") from None
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror or exc}") from None


@robot_app.command()
def export(
    robot: str = RobotArg,
    urdf: Path = typer.Option(None, "--urdf", help="Write the rigid chain as URDF to this file, and the "
                              "elastic data in a robot file beside it (same name, .yaml) that reads it back."),
    mjcf: Path = typer.Option(None, "--mjcf", help="Write MJCF (MuJoCo): each elastic joint as a rotor hinge "
                              "(armature = J) and a link hinge with the spring (stiffness = K)."),
) -> None:
    """Export a robot as URDF (plus its elastic data) or MJCF; an existing file is never replaced."""
    from flexctl.io.robot_export import mjcf_text, urdf_robot_yaml, urdf_text

    if urdf is None and mjcf is None:
        raise InputError("give --urdf OUT and/or --mjcf OUT")
    rc = _load(robot)
    model = rc.to_model()
    names = [j.name for j in rc.joints]
    if urdf is not None:
        side = urdf.with_suffix(".yaml")
        if side == urdf:
            raise InputError(f"--urdf: {urdf} ends in .yaml; name the URDF file *.urdf")
        for p in (urdf, side):
            if p.exists():
                raise InputError(f"{p} exists; flexctl robot export does not replace files (choose another OUT)")
        _write_new(urdf, urdf_text(model, names))
        say(f"wrote {urdf}")
        if model.stiffness is None:
            say(f"robot {rc.name} has no joint stiffness: no elastic robot file written beside the URDF")
        else:
            _write_new(side, urdf_robot_yaml(model, urdf.name, [j.motor_inertia_kg_m2 for j in rc.joints],
                                             [j.gear_ratio for j in rc.joints], dict(rc.sources), rc.description))
            say(f"wrote {side} (the robot file: `robot: {side}` in a config)")
    if mjcf is not None:
        try:
            text, notes = mjcf_text(model, names)
        except ValueError as exc:
            raise InputError(f"--mjcf: {exc}") from None
        _write_new(mjcf, text)
        say(f"wrote {mjcf}")
        for note in notes:
            say(f"  note: {note}")
