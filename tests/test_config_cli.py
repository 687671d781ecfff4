"""Bad configs through the real CLI: exit code 2, the file and field named, no traceback, no output."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from tests.conftest import PAPER_CFG, ROOT


def _paper() -> dict:
    return yaml.safe_load(PAPER_CFG.read_text())


def _write(tmp_path: Path, data, name: str = "cfg.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def _bad(result, *needles: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    text = result.stderr
    assert "Traceback" not in text + result.stdout
    for n in needles:
        assert n in text, f"{n!r} not in: {text}"


def _with(path: tuple, value) -> dict:
    d = _paper()
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    d["robot"] = str(ROOT / "configs" / "robots" / "paper-arm.yaml")
    return d


BAD_CASES = [
    ("unknown key", ("sim", "dt_seconds"), 0.02, ["sim.dt_seconds", "unknown key"]),
    ("wrong type", ("sim", "dt_s"), "fast", ["sim.dt_s", "'fast'"]),
    ("nan", ("sim", "dt_s"), float("nan"), ["sim.dt_s", "nan"]),
    ("inf", ("control", "pd", "w_rad_s"), float("inf"), ["control.pd.w_rad_s", "inf"]),
    ("negative time", ("sim", "dt_s"), -0.02, ["sim.dt_s", "-0.02", "greater than 0"]),
    ("zero time", ("sim", "target", "times_s"), [7.3, 0.0, 4.25], ["sim.target.times_s[1]", "greater than 0"]),
    ("wrong-length vector", ("plan", "waypoints_deg", 1), [1.0, 2.0, 3.0], ["plan.waypoints_deg[1]", "6"]),
    ("three waypoints", ("plan", "waypoints_deg"), [[0.0] * 6] * 3, ["plan.waypoints_deg", "4"]),
    ("v_max zero", ("plan", "v_max_rad_s"), 0.0, ["plan.v_max_rad_s", "greater than 0"]),
    ("nc > np", ("control", "mpc", "nc"), 40, ["control.mpc", "nc (40) must not exceed np (30)"]),
]


@pytest.mark.parametrize("label,path,value,needles", BAD_CASES, ids=[c[0] for c in BAD_CASES])
@pytest.mark.parametrize("command", ["check", "simulate"])
def test_bad_config_exits_2(tmp_path, cli, label, path, value, needles, command):
    cfg = _write(tmp_path, _with(path, value))
    out = tmp_path / "out"
    args = [command, str(cfg)] + (["--out", str(out)] if command == "simulate" else [])
    r = cli(*args)
    _bad(r, str(cfg), *needles)
    assert not out.exists(), "a failed run must not leave an output folder"


def test_missing_field(tmp_path, cli):
    d = _with(("sim", "target"), {"kind": "times"})
    r = cli("check", str(_write(tmp_path, d)))
    _bad(r, "sim.target", "times_s")


def test_missing_required_section_field(tmp_path, cli):
    d = _paper()
    del d["robot"]
    r = cli("check", str(_write(tmp_path, d)))
    _bad(r, "robot", "missing")


def test_yaml_syntax_error(tmp_path, cli):
    p = _write(tmp_path, "robot: paper-arm\nsim:\n  dt_s: [0.02\n")
    _bad(cli("check", str(p)), str(p), "YAML syntax error", "line")


def test_duplicate_key(tmp_path, cli):
    p = _write(tmp_path, "robot: paper-arm\nrobot: learm\n")
    _bad(cli("check", str(p)), "duplicate key 'robot'")


def test_missing_file(tmp_path, cli):
    p = tmp_path / "nope.yaml"
    _bad(cli("check", str(p)), str(p), "file not found")


def test_unreadable_file(tmp_path, monkeypatch, capsys):
    """A file we may not read (simulated: tests may run as root, who reads everything)."""
    from flexctl.cli.app import main

    p = _write(tmp_path, _paper())
    real = Path.open

    def deny(self, *a, **k):
        if self == p:
            raise PermissionError(13, "Permission denied", str(p))
        return real(self, *a, **k)

    monkeypatch.setattr(Path, "open", deny)
    with pytest.raises(SystemExit) as exc:
        main(["check", str(p)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert str(p) in err and "permission denied" in err and "Traceback" not in err


def test_unreadable_as_text(tmp_path, cli):
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00robot")
    _bad(cli("check", str(p)), str(p), "cannot read")


def test_unknown_robot_name(tmp_path, cli):
    d = _paper()
    d["robot"] = "no-such-arm"
    _bad(cli("check", str(_write(tmp_path, d))), "robot", "no-such-arm", "searched")


def test_bad_robot_file_names_the_robot_file(tmp_path, cli):
    robot = yaml.safe_load((ROOT / "configs" / "robots" / "paper-arm.yaml").read_text())
    robot["joints"][2]["mass_kg"] = -1.0
    rp = _write(tmp_path, robot, "arm.yaml")
    d = _paper()
    d["robot"] = str(rp)
    _bad(cli("check", str(_write(tmp_path, d))), str(rp), "joints[2].mass_kg")


def test_top_level_not_mapping(tmp_path, cli):
    _bad(cli("check", str(_write(tmp_path, "- 1\n- 2\n"))), "expected a YAML mapping")


def test_check_prints_resolved_config(cli):
    r = cli("check", str(PAPER_CFG))
    assert r.returncode == 0, r.stderr
    text = r.stdout[: r.stdout.rindex("}") + 1]
    resolved = json.loads(text)
    assert resolved["robot"]["name"] == "paper-arm"
    assert len(resolved["robot"]["joints"]) == 6
    assert resolved["control"]["mpc"]["np"] == 30


def test_schema_is_json_schema(cli, tmp_path):
    r = cli("schema")
    assert r.returncode == 0
    s = json.loads(r.stdout)
    assert s["type"] == "object" and "sim" in s["properties"] and "robot" in s["properties"]
    assert s["additionalProperties"] is False


def test_every_builtin_config_is_valid(cli):
    for p in sorted((ROOT / "configs").glob("*.yaml")):
        r = cli("check", str(p))
        assert r.returncode == 0, (p, r.stderr)


def test_nonempty_out_folder_is_refused(tmp_path, cli):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = cli("simulate", str(PAPER_CFG), "--out", str(out), "-q")
    assert r.returncode == 2 and "not empty" in r.stderr and "Traceback" not in r.stderr
    assert (out / "keep.txt").read_text() == "mine"
