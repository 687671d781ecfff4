"""`flexctl robust`: reproducible draws, identical files for 1 and 2 workers, divergence counted, bad input exits 2."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml

from flexctl.config.schema import load_config
from flexctl.experiments.robust import draw_parameters
from tests.conftest import CONFIGS, PAPER_CFG

ROBUST = {"samples": 3, "seed": 11, "parameters": {
    "stiffness_scale": {"uniform": [0.8, 1.25]},
    "link_mass_scale": {"normal": {"mean": 1.0, "std": 0.05}, "per_joint": True},
    "viscous_friction_nm_s_rad": {"uniform": [0.0, 1.0]}}}


def _cfg(tmp_path, k_max=25, **sections):
    d = yaml.safe_load(PAPER_CFG.read_text())
    d["robot"] = str(CONFIGS / "robots" / "paper-arm.yaml")
    d["sim"]["k_max"] = k_max
    d["robust"] = ROBUST
    d.update(sections)
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_draws_come_from_the_seed_and_draw_index_only(tmp_path):
    rob = load_config(_cfg(tmp_path)).robust
    a = [draw_parameters(rob, i) for i in range(4)]
    assert draw_parameters(rob, 2) == a[2]  # independent of what was drawn before
    assert a[0] != a[1]
    expect = np.random.default_rng(np.random.SeedSequence(11, spawn_key=(1,)))
    assert a[1]["stiffness_scale"] == expect.uniform(0.8, 1.25)
    assert len(a[1]["link_mass_scale"]) == 6 and isinstance(a[1]["viscous_friction_nm_s_rad"], float)
    assert all(0.8 <= d["stiffness_scale"] <= 1.25 for d in a)


@pytest.mark.slow
def test_robust_files_identical_for_one_and_two_workers(tmp_path, cli):
    cfg = _cfg(tmp_path)
    outs = []
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        r = cli("robust", str(cfg), "--samples", "3", "--seed", "5", "--strategies", "pd,hierarchical",
                "--workers", str(w), "--out", str(out), "-q")
        assert r.returncode == 0, r.stderr
        outs.append(out)
    for name in ("robust.json", "samples.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    assert (outs[0] / "figures" / "robust_sse.png").stat().st_size > 0
    assert (outs[0] / "figures" / "robust_sse_vs_parameter.png").stat().st_size > 0
    rows = _rows(outs[0] / "samples.csv")
    assert len(rows) == 6
    params = [k for k in rows[0] if k.startswith(("stiffness", "link_mass", "viscous"))]
    assert len(params) == 8
    for d in range(3):  # every strategy saw the same arm
        pd, hi = (r for r in rows if r["draw"] == str(d))
        assert [pd[k] for k in params] == [hi[k] for k in params]
    # the summary is the samples' statistics (recomputed independently from the CSV)
    js = json.loads((outs[0] / "robust.json").read_text())
    for s in ("pd", "hierarchical"):
        sse = np.array([float(r["terminal_sse_mm2"]) for r in rows if r["strategy"] == s])
        st = js["strategies"][s]
        assert st["diverged"] == 0
        assert st["terminal_sse_mm2"]["median"] == pytest.approx(np.median(sse), rel=1e-12)
        assert st["terminal_sse_mm2"]["max"] == pytest.approx(sse.max(), rel=1e-12)
        assert st["terminal_sse_mm2"]["p90"] == pytest.approx(np.percentile(sse, 90), rel=1e-12)
        j2 = np.array([float(r["joint2_sse_deg2"]) for r in rows if r["strategy"] == s])
        assert st["joint_sse_deg2"]["median"][1] == pytest.approx(np.median(j2), rel=1e-12)
    # the seed is the draw's: pd with seed 5 draw 0 used SeedSequence(5, spawn_key=(0,))
    first = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(0,))).uniform(0.8, 1.25)
    assert float(rows[0]["stiffness_scale"]) == first


def test_divergence_is_a_result(tmp_path, cli):
    """Every draw leaves the angle bound: counted as diverged with its parameters, exit 0."""
    d = yaml.safe_load(_cfg(tmp_path, k_max=300).read_text())
    d["sim"]["angle_bound_deg"] = 5.0
    p = tmp_path / "div.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    out = tmp_path / "div"
    r = cli("robust", str(p), "--samples", "2", "--strategies", "pd", "--workers", "1", "--out", str(out), "-q")
    assert r.returncode == 0, r.stderr
    js = json.loads((out / "robust.json").read_text())
    st = js["strategies"]["pd"]
    assert st["diverged"] == 2 and st["terminal_sse_mm2"] is None
    assert "stiffness_scale" in st["diverged_draws"][0]["params"]
    assert "diverged at sample" in st["diverged_draws"][0]["reason"]
    assert [row["status"] for row in _rows(out / "samples.csv")] == ["diverged", "diverged"]


def test_a_run_straying_beyond_the_limit_counts_as_diverged(tmp_path):
    from flexctl.experiments.robust import robust_study

    study = robust_study(str(_cfg(tmp_path)), ["robust.diverged_above_mm=0.001"], samples=2, strategies=["pd"],
                         workers=1)
    st = study.to_dict()["strategies"]["pd"]
    assert st["diverged"] == 2 and st["finished"] == 0 and st["terminal_sse_mm2"] is None
    assert "robust.diverged_above_mm" in st["diverged_draws"][0]["reason"]
    assert all(r["terminal_sse_mm2"] > 0 for r in study.rows)  # still recorded


BAD = [
    ("plant.stiffness_scale=-1", ["plant.stiffness_scale", "greater than 0"]),
    ("plant.link_mass_scale=[1, 2]", ["plant.link_mass_scale", "got 2 values", "has 6 joints"]),
    ("plant.coulomb_velocity_rad_s=0", ["plant.coulomb_velocity_rad_s"]),
    ("robust.parameters.stiffness_scale={uniform: [0, 1]}", ["robust.parameters", "stiffness_scale", "> 0"]),
    ("robust.parameters.link_mass_scale={uniform: [1, 2], normal: {mean: 1, std: 0.1}}",
     ["robust.parameters.link_mass_scale", "exactly one"]),
    ("robust.parameters.payload_kg={uniform: [0, 1], per_joint: true}", ["payload_kg", "per_joint"]),
    ("robust.parameters.damping={uniform: [0, 1]}", ["robust.parameters.damping", "unknown key"]),
    ("cases.apply=[bogus]", ["cases.apply[0]", "'bogus'"]),
    ("cases.encoder.counts_per_rev=1", ["cases.encoder.counts_per_rev"]),
    ("cases.external_torque.start_s=-1", ["cases.external_torque.start_s"]),
    ("cases.state_step.move=sideways", ["cases.state_step.move", "'sideways'"]),
]


@pytest.mark.parametrize("override,needles", BAD, ids=[b[0].split("=")[0] for b in BAD])
def test_bad_values_exit_2_naming_the_field(tmp_path, cli, override, needles):
    cfg = _cfg(tmp_path)
    out = tmp_path / "out"
    r = cli("robust", str(cfg), "--set", override, "--out", str(out), "-q")
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    for n in needles:
        assert n in r.stderr, (n, r.stderr)
    assert not out.exists()


def test_payload_drop_beyond_the_carried_mass_and_unknown_strategy_exit_2(tmp_path, cli):
    cfg = _cfg(tmp_path)
    r = cli("robust", str(cfg), "--set", "robust.cases=[payload]", "--set", "cases.payload.delta_kg=-1",
            "--samples", "1", "--strategies", "pd", "--out", str(tmp_path / "o1"), "-q")
    assert r.returncode == 2 and "cases.payload.delta_kg" in r.stderr and "Traceback" not in r.stderr
    r = cli("robust", str(cfg), "--strategies", "nonsense", "--out", str(tmp_path / "o2"), "-q")
    assert r.returncode == 2 and "--strategies" in r.stderr and "nonsense" in r.stderr
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()
