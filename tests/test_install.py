"""Packaging and start-up: packaged configs, `flexctl init`, robot lookup, the public API
example, the command table, and a `--help` that imports nothing heavy."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.conftest import ROOT, invoke_cli

EXAMPLE = ROOT / "docs" / "api_example.py"


def _env(**extra: str) -> dict:
    env = {**os.environ, "COLUMNS": "120", "FLEXCTL_DEBUG": "", **extra}
    env.pop("FLEXCTL_ROBOT_PATH", None) if "FLEXCTL_ROBOT_PATH" not in extra else None
    return env


def test_repository_configs_are_the_packaged_ones():
    """configs/ in the checkout is the packaged folder itself (one copy, no drift)."""
    from flexctl.resources import configs_dir

    assert (ROOT / "configs").resolve() == configs_dir().resolve()
    assert configs_dir().resolve().is_relative_to((ROOT / "flexctl").resolve())


def test_pyproject_ships_every_packaged_resource():
    """Every file under flexctl/resources/ (configs, robots, the integrator reference) and py.typed."""
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    globs = data["tool"]["setuptools"]["package-data"]["flexctl"]
    pkg = ROOT / "flexctl"
    shipped = {p for g in globs for p in pkg.glob(g)}
    resources = {p for p in (pkg / "resources").rglob("*") if p.is_file() and "__pycache__" not in p.parts
                 and p.suffix != ".py"}
    assert (pkg / "resources" / "reference" / "paper_pd_reference.npz") in resources
    assert resources | {pkg / "py.typed"} <= shipped


def test_the_version_is_written_once():
    """pyproject.toml takes the version from flexctl.__version__ (setuptools' dynamic version)."""
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in data["project"] and "version" in data["project"]["dynamic"]
    assert data["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "flexctl.__version__"}


def test_init_copies_examples_and_never_overwrites(tmp_path):
    target = tmp_path / "demo"
    r = invoke_cli("init", str(target))
    assert r.returncode == 0, r.stderr
    src = ROOT / "flexctl" / "resources" / "configs"
    for rel in ("paper.yaml", "learm.yaml", "robots/paper-arm.yaml", "robots/learm.yaml"):
        assert (target / rel).read_bytes() == (src / rel).read_bytes()
    (target / "paper.yaml").write_text("# my edits\n")
    r = invoke_cli("init", str(target))
    assert r.returncode == 0 and "kept" in r.stdout
    assert (target / "paper.yaml").read_text() == "# my edits\n"
    (tmp_path / "afile").write_text("x")
    r = invoke_cli("init", str(tmp_path / "afile"))
    assert r.returncode == 2 and "not a folder" in r.stderr


def test_initialised_folder_runs_from_anywhere(tmp_path):
    """After `flexctl init`, the example configs work from their folder, robots from ./robots."""
    invoke_cli("init", str(tmp_path))
    r = invoke_cli("check", "paper.yaml", "--set", "sim.k_max=20", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = invoke_cli("plan", "paper.yaml", "--method", "exact", "--out", "p", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "p" / "manifest.json").read_text())["config_file"] == "paper.yaml"


def _edited_robot(path: Path, name: str, mass: float) -> None:
    robot = yaml.safe_load((ROOT / "configs" / "robots" / "paper-arm.yaml").read_text())
    robot["name"] = name
    robot["joints"][1]["mass_kg"] = mass
    path.write_text(yaml.safe_dump(robot))


def test_robot_lookup_order(tmp_path):
    """<config dir>/robots, then FLEXCTL_ROBOT_PATH, then the packaged robots; a config is never a robot."""
    from flexctl.config.schema import load_config

    env_dir = tmp_path / "env"
    env_dir.mkdir()
    _edited_robot(env_dir / "paper-arm.yaml", "from-env", 11.0)
    cfg_dir = tmp_path / "cfg"
    (cfg_dir / "robots").mkdir(parents=True)
    cfg = cfg_dir / "c.yaml"
    cfg.write_text("robot: paper-arm\n")
    old = os.environ.get("FLEXCTL_ROBOT_PATH")
    try:
        os.environ.pop("FLEXCTL_ROBOT_PATH", None)
        assert load_config(cfg).robot.name == "paper-arm"  # packaged
        os.environ["FLEXCTL_ROBOT_PATH"] = str(env_dir)
        assert load_config(cfg).robot.name == "from-env"
        _edited_robot(cfg_dir / "robots" / "paper-arm.yaml", "beside-config", 12.0)
        assert load_config(cfg).robot.name == "beside-config"
        # a config file named like the robot, beside the config, is not taken for the robot
        (cfg_dir / "robots" / "paper-arm.yaml").unlink()
        (cfg_dir / "paper-arm.yaml").write_text("robot: learm\n")
        assert load_config(cfg).robot.name == "from-env"
    finally:
        if old is None:
            os.environ.pop("FLEXCTL_ROBOT_PATH", None)
        else:
            os.environ["FLEXCTL_ROBOT_PATH"] = old
    cfg.write_text(f"robot: {ROOT / 'configs' / 'paper.yaml'}\n")
    r = invoke_cli("check", str(cfg))
    assert r.returncode == 2 and "is a flexctl config, not a robot model" in r.stderr


@pytest.mark.slow
def test_api_example_runs_as_a_user_would(tmp_path):
    """The README's first Python example (docs/api_example.py), in a folder after `flexctl init`."""
    assert invoke_cli("init", str(tmp_path)).returncode == 0
    script = tmp_path / "api_example.py"
    script.write_text(EXAMPLE.read_text())
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600, env=_env())
    assert r.returncode == 0, r.stderr
    assert "MPC horizon np = 30" in r.stdout
    assert "PD: 101 samples of 6 joint angles" in r.stdout  # k_max = 100 from the override: K + 1 rows
    # the exact optimum printed equals the planner's own, found independently here
    from flexctl.api import load_config, plan

    ref = plan(load_config(tmp_path / "paper.yaml"), method="exact")
    assert f"total {ref.total_time_s:.4f} s" in r.stdout


def test_api_results_are_arrays_and_dicts():
    import numpy as np

    import flexctl

    cfg = flexctl.load_config(ROOT / "configs" / "paper.yaml", overrides=["sim.k_max=30"])
    assert cfg.control.mpc.np == cfg.control.mpc.np_ == 30
    assert cfg.to_dict()["control"]["mpc"]["np"] == 30 and "np_" not in cfg.to_dict()["control"]["mpc"]
    assert cfg.overrides == ("sim.k_max=30",)
    cmp = flexctl.compare(cfg, strategies=["pd", "hierarchical"])
    pd = cmp.runs["pd"]
    assert isinstance(pd.q, np.ndarray) and pd.q.shape == (31, 6)
    d = cmp.to_dict()
    json.dumps(d, allow_nan=True)
    base, hier = d["runs"]["pd"]["terminal_sse_mm2"], d["runs"]["hierarchical"]["terminal_sse_mm2"]
    assert d["improvement_pct"]["hierarchical"]["terminal"] == pytest.approx(100 * (base - hier) / base)
    with pytest.raises(flexctl.errors.InputError):
        flexctl.simulate(cfg, strategy="nope")


def test_import_flexctl_is_light():
    code = "import sys, flexctl; print(sorted(m for m in ('numpy', 'scipy', 'pydantic') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), cwd=ROOT)
    assert r.stdout.strip() == "[]", r.stdout + r.stderr


def test_help_and_version_import_nothing_heavy():
    code = ("import sys, contextlib, io\n"
            "from flexctl.cli.app import main\n"
            "for argv in (['--help'], ['--version']):\n"
            "    with contextlib.redirect_stdout(io.StringIO()):\n"
            "        try:\n"
            "            main(argv)\n"
            "        except SystemExit:\n"
            "            pass\n"
            "heavy = ('scipy', 'matplotlib', 'clarabel', 'numpy', 'pydantic', 'flexctl.experiments', 'serial')\n"
            "print(sorted(m for m in heavy if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]", r.stdout + r.stderr


def _first_sentence(text: str) -> str:
    para = " ".join(text.strip().split("\n\n")[0].split())
    return para.split(". ")[0].rstrip(".")


def test_command_table_matches_the_commands():
    """The one-line help `flexctl --help` shows (without importing) is each command's own."""
    import typer

    from flexctl.cli.app import _register_commands, app, available_commands

    _register_commands()
    group = typer.main.get_command(app)
    rows = available_commands()
    assert {"init", "plan", "simulate", "compare", "hw", "reproduce", "check"} <= {r[0] for r in rows}
    for name, module, short in rows:
        module = module.split(",")[0]
        cmd = group.get_command(None, name)
        assert cmd is not None and cmd.callback is not None or name == "hw", name
        assert _first_sentence(cmd.help) == short.rstrip("."), name
        assert cmd.callback is None or cmd.callback.__module__ == module or name == "hw", name


def test_reproduce_sections_match():
    from flexctl.cli.reproduce import SECTIONS
    from flexctl.experiments.reproduce import SECTIONS as REAL

    assert SECTIONS == REAL


def test_cli_modules_import_heavy_modules_inside_functions():
    """Module-level imports of the command modules stay light (numpy & co. inside commands)."""
    heavy = {"numpy", "scipy", "matplotlib", "clarabel", "pydantic", "flexctl.experiments", "flexctl.sim",
             "flexctl.planning", "flexctl.core", "flexctl.io", "flexctl.config"}
    mine = ["app", "common", "basic", "planning", "reproduce", "bench", "commands"]
    bad = []
    for m in mine:
        tree = ast.parse((ROOT / "flexctl" / "cli" / f"{m}.py").read_text())
        for node in tree.body:
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
            bad += [f"{m}: {n}" for n in names if any(n == h or n.startswith(h + ".") for h in heavy)]
    assert not bad, bad


def test_readme_first_python_example_is_the_tested_file():
    """The README's first ```python block is docs/api_example.py (what the test above and CI run)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    example = (ROOT / "docs" / "api_example.py").read_text(encoding="utf-8").split('"""', 2)[2]
    assert block.strip() == example.strip()
