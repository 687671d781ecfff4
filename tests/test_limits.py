"""Bounded input through the CLI: oversized, deep, hostile or physically impossible
configs exit 2 with a message naming the field, fast, without a traceback; messages print
user text literally (no rich markup). In process through the app's entry point, except the
warnings test, which is about what a user's terminal shows (a real process)."""

from __future__ import annotations

import time

import pytest
import yaml

from tests.conftest import PAPER_CFG, invoke_cli, run_cli


def _paper() -> dict:
    return yaml.safe_load(PAPER_CFG.read_text())


def _write(tmp_path, text: str, name: str = "cfg.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _exit2(r, *needles: str) -> str:
    text = r.stdout + r.stderr
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "Traceback" not in text and "internal error" not in text, text[-3000:]
    for n in needles:
        assert n in r.stderr, (n, r.stderr)
    return r.stderr


def _robot_line() -> str:
    return f"robot: {PAPER_CFG.parent / 'robots' / 'paper-arm.yaml'}\n"


def test_alias_bomb_is_refused_fast(tmp_path):
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    for i in range(1, 12):  # 10**12 values once expanded
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    p = _write(tmp_path, _robot_line() + "\n".join(lines) + "\n")
    t0 = time.perf_counter()
    for cmd in ("check", "simulate"):
        _exit2(invoke_cli(cmd, str(p)), "alias", "values once aliases are expanded")
    assert time.perf_counter() - t0 < 60  # a hang guard, not a speed measurement


def test_deep_nesting_and_a_huge_integer(tmp_path):
    deep = _write(tmp_path, _robot_line() + "plan: " + "[" * 5000 + "]" * 5000 + "\n", "deep.yaml")
    _exit2(invoke_cli("check", str(deep)), "nested deeper than")
    big = _write(tmp_path, _robot_line() + "sim: {k_max: " + "7" * 5001 + "}\n", "big.yaml")
    err = _exit2(invoke_cli("check", str(big)), "an integer of 5001 digits")
    assert "7777777777" * 10 not in err  # the value is not echoed whole


def test_huge_run_is_refused_by_check_with_a_memory_estimate(tmp_path):
    r = invoke_cli("check", str(PAPER_CFG), "--set", "sim.k_max=1000000000")
    _exit2(r, "sim.k_max", "1000000000", "GB")


@pytest.mark.parametrize("key,value,needles", [
    ("plan.ga.population", "100000", ["plan.ga.population"]),
    ("plan.ga.generations", "100000", ["population x generations"]),
    ("plan.pso.iterations", "10000000", ["plan.pso.iterations"]),
    ("cases.noise.seeds", "100000", ["cases.noise.seeds"]),
    ("plan.seed", str(2**64), ["plan.seed"]),
    ("sweep.w_rad_s", str([30.0] * 101), ["sweep.w_rad_s"]),
    ("cases.disturbance.duration_s", "1e9", ["cases.disturbance.duration_s"]),
    ("sim.target.times_s", "[1e9, 1, 1]", ["sim.target.times_s"]),
    ("sim", "{dt_s: 1.0e-9, target: {kind: times, times_s: [7.3, 2.5, 4.25]}}", ["sim.k_max", "samples"]),
])
def test_every_length_and_count_is_bounded(key, value, needles):
    _exit2(invoke_cli("check", str(PAPER_CFG), "--set", f"{key}={value}"), *needles)


def _robot_variant(tmp_path, mutate) -> str:
    robot = yaml.safe_load((PAPER_CFG.parent / "robots" / "paper-arm.yaml").read_text())
    mutate(robot)
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "robots" / "bad-arm.yaml").write_text(yaml.safe_dump(robot))
    cfg = _paper()
    cfg["robot"] = "bad-arm"
    return str(_write(tmp_path, yaml.safe_dump(cfg)))


@pytest.mark.parametrize("what,mutate,needles", [
    ("negative link inertia", lambda r: r["joints"][1].__setitem__("inertia_kg_m2", [-0.13, 0.524, 0.539]),
     ["joints[1]", "inertia_kg_m2", "positive semi-definite"]),
    ("indefinite inertia tensor", lambda r: r["joints"][2].__setitem__("inertia_kg_m2", [0.1, 0.1, 0.1, 0.5, 0, 0]),
     ["joints[2]", "inertia_kg_m2", "principal moments"]),
    ("negative mass", lambda r: r["joints"][2].__setitem__("mass_kg", -4.8), ["joints[2].mass_kg"]),
    ("zero stiffness", lambda r: r["joints"][0].__setitem__("stiffness_nm_rad", 0.0), ["joints[0].stiffness_nm_rad"]),
    ("negative motor inertia", lambda r: r["joints"][0].__setitem__("motor_inertia_kg_m2", -1e-4),
     ["joints[0].motor_inertia_kg_m2"]),
    ("no motor inertia", lambda r: r["joints"][3].__setitem__("motor_inertia_kg_m2", 0.0), ["motor inertia"]),
    ("zero gear ratio", lambda r: r["joints"][3].__setitem__("gear_ratio", 0.0), ["gear_ratio"]),
    ("massless arm", lambda r: [j.update(mass_kg=0.0, inertia_kg_m2=[0.0, 0.0, 0.0]) for j in r["joints"]],
     ["mass matrix", "positive"]),
])
def test_check_rejects_what_simulate_rejects(tmp_path, what, mutate, needles):
    p = _robot_variant(tmp_path, mutate)
    _exit2(invoke_cli("check", p), *needles)
    _exit2(invoke_cli("simulate", p, "--out", str(tmp_path / "run")))
    assert not (tmp_path / "run").exists()


def test_waypoints_outside_the_joint_limits(tmp_path):
    cfg = _paper()
    cfg["plan"]["waypoints_deg"][2][3] = 200.0  # paper-arm joint 4 is limited to [-180, 180]
    p = _write(tmp_path, yaml.safe_dump(cfg))
    for cmd in ("check", "simulate", "plan"):
        _exit2(invoke_cli(cmd, str(p), "--out", str(tmp_path / cmd)) if cmd != "check" else invoke_cli(cmd, str(p)),
               "waypoints_deg[2] joint 4 = 200.0 deg", "limits_deg")


@pytest.mark.parametrize("args,literal", [
    (["check", "[/red]missing[/].yaml"], "[/red]missing[/].yaml"),
    (["check", str(PAPER_CFG), "--set", "robot=[/bold]arm"], "[/bold]arm"),
    (["check", str(PAPER_CFG), "--set", "plan.method='[/x]'"], "[/x]"),
    (["plan", str(PAPER_CFG), "--set", "plan.time_bounds_s=[2, 1]"], "[low, high]"),
    (["hw", "run", "configs/learm.yaml", "--port", "/dev/[/]nothing", "--sensor-port", "upper_arm=[/]a",
      "--sensor-port", "forearm=[/]b", "--sensor-port", "hand=[/]c"], "/dev/[/]nothing"),
])
def test_messages_print_user_text_literally(args, literal):
    r = invoke_cli(*args)
    assert r.returncode in (2, 6), (r.returncode, r.stderr)
    assert "Traceback" not in r.stdout + r.stderr and "MarkupError" not in r.stderr
    assert literal in r.stderr, r.stderr


@pytest.mark.slow
def test_numpy_warnings_do_not_leak(tmp_path):
    # PD gains far beyond what the integrator can follow: the state overflows at once (numpy
    # would warn "overflow encountered"); the user sees the divergence error only. A real process:
    # in this one pytest records warnings instead of printing them, so the test could not fail
    cfg = _paper()
    cfg["robot"] = str(PAPER_CFG.parent / "robots" / "paper-arm.yaml")
    cfg["control"]["pd"]["w_rad_s"] = 1e5
    cfg["sim"]["k_max"] = 50
    p = _write(tmp_path, yaml.safe_dump(cfg))
    r = run_cli("simulate", str(p), "--quiet", "--out", str(tmp_path / "run"))
    assert r.returncode == 4, (r.returncode, r.stderr)
    assert "simulation diverged" in r.stderr
    assert "Warning" not in r.stderr, r.stderr
    assert not (tmp_path / "run").exists()


def test_parsed_documents_are_fresh_objects_and_refusals_are_not_remembered():
    """A parsed text is kept per process (suite tasks re-read the same files): callers still own what they get."""
    from flexctl.config.loader import parse_yaml_text
    from flexctl.errors import ConfigError

    first = parse_yaml_text("joints: [{k: 1.0}, {k: 2.0}]\n", "a.yaml")
    first["joints"][0]["k"] = 99.0
    first["joints"].append({})
    assert parse_yaml_text("joints: [{k: 1.0}, {k: 2.0}]\n", "a.yaml") == {"joints": [{"k": 1.0}, {"k": 2.0}]}
    for name in ("b.yaml", "c.yaml"):  # the same bad text names each file it came from
        with pytest.raises(ConfigError) as err:
            parse_yaml_text("a: 1\na: 2\n", name)
        assert name in str(err.value)
