"""Closed-loop runs: outputs, divergence handling, determinism and the issue's targets via the CLI."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from flexctl.config.schema import load_config
from flexctl.errors import SimulationError
from flexctl.experiments.compare import noise_study
from flexctl.experiments.scenario import build_scenario
from flexctl.sim.feedback import StepDisturbance, UniformNoise
from flexctl.sim.runner import PDStrategy, SimSettings, simulate
from tests.conftest import PAPER_CFG, invoke_cli


def test_divergence_names_sample_and_joint():
    sc = build_scenario(load_config(PAPER_CFG))
    gains = type(sc.gains)(-sc.gains.kp, sc.gains.kd, "destabilising")  # positive feedback on theta
    with pytest.raises(SimulationError, match=r"sample \d+ .*joint|sample \d+ .*(q|theta)\d"):
        simulate(sc.plant, gains, sc.target.evaluate, PDStrategy(),
                 SimSettings(k_max=705, angle_bound_rad=np.radians(720)))


def test_divergence_through_cli_leaves_no_result(tmp_path):
    """An angle beyond sim.angle_bound_deg stops the run: exit 4, sample and joint named, no folder."""
    cfg = PAPER_CFG.read_text().replace("k_max: 705", "k_max: 705\n  angle_bound_deg: 20.0")
    cfg = cfg.replace("robot: paper-arm", f"robot: {PAPER_CFG.parent / 'robots' / 'paper-arm.yaml'}")
    p = tmp_path / "bad.yaml"
    p.write_text(cfg)
    out = tmp_path / "run"
    r = invoke_cli("simulate", str(p), "--out", str(out), "-q")
    assert r.returncode == 4, r.stderr
    assert "diverged at sample" in r.stderr and "q4" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists() and not any(tmp_path.glob(".run.*"))


def test_noise_and_disturbance_corrupt_measurement_only():
    t = np.arange(30) * (0.02 / 30)
    n1 = UniformNoise(1e-3, np.random.default_rng(5)).offsets(t, 6)
    n2 = UniformNoise(1e-3, np.random.default_rng(5)).offsets(t, 6)
    assert np.array_equal(n1, n2) and np.all(np.abs(n1) <= 1e-3) and n1.shape == (30, 2, 6)
    d = StepDisturbance(0.005, 5.0, 1.0, (2, 3)).offsets(np.array([4.99, 5.0, 5.5, 5.999, 6.0]), 6)
    assert np.allclose(d[:, 0, 1], [0, 0.005, 0.005, 0.005, 0]) and np.all(d[:, :, 0] == 0)


@pytest.mark.slow
def test_same_seed_same_table_different_seed_different():
    cfg = load_config(PAPER_CFG)
    cfg = cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"k_max": 60})})
    a, _ = noise_study(cfg, seeds=2, workers=1, keep_first=False)
    b, _ = noise_study(cfg, seeds=2, workers=2, keep_first=False)
    assert a.to_dict()["seeds"] == b.to_dict()["seeds"]  # bit-identical, whatever the worker count
    ta, tb = a.tables
    assert ta.scores["pd"].joint_sse_deg2 != tb.scores["pd"].joint_sse_deg2


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name, args in (("simulate", ["simulate", str(PAPER_CFG), "--strategy", "hierarchical"]),
                       ("compare", ["compare", str(PAPER_CFG), "--no-sweep"]),
                       ("noise", ["noise", str(PAPER_CFG), "--seeds", "3"]),
                       ("disturb", ["disturb", str(PAPER_CFG)])):
        folder = base / name
        r = invoke_cli(*args, "--out", str(folder), "-q")
        assert r.returncode == 0, (name, r.stderr)
        out[name] = folder
    return out


@pytest.mark.slow
def test_simulate_outputs(cli_runs):
    folder = cli_runs["simulate"]
    with open(folder / "timeseries.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for i in range(1, 7):
        for col in (f"target{i}_rad", f"set{i}_rad", f"theta{i}_rad", f"q{i}_rad", f"thetadot{i}_rad_s",
                    f"qdot{i}_rad_s", f"tau{i}_nm"):
            assert col in header
    for col in ("t_s", "x_mm", "y_mm", "z_mm", "target_x_mm", "target_y_mm", "target_z_mm"):
        assert col in header
    assert len(rows) == 1 + 706  # samples 0..k_max
    summary = json.loads((folder / "summary.json").read_text())
    assert len(summary["joint_sse_deg2"]) == 6 and summary["terminal_sse_mm2"] >= 0
    assert "joint_sse_motor_deg2" in summary and "terminal_sse_motor_mm2" in summary
    mpc = summary["strategy_stats"]["mpc"]
    for key in ("step_time_median_ms", "step_time_p99_ms", "clarabel_share_of_step", "status_counts"):
        assert key in mpc
    assert mpc["status_counts"].get("Solved", 0) == 706
    man = json.loads((folder / "manifest.json").read_text())
    for key in ("flexctl_version", "git_commit", "config", "start_time", "end_time", "duration_s",
                "python", "numpy", "platform"):
        assert key in man


@pytest.mark.slow
def test_sse_recomputed_from_timeseries(cli_runs):
    """summary.json's SSE equals eq. 15 recomputed from the written time series."""
    from flexctl.io.runs import read_timeseries

    folder = cli_runs["compare"] / "pd"
    ts = read_timeseries(folder)
    summary = json.loads((folder / "summary.json").read_text())
    for i in range(6):
        e = np.degrees(ts[f"q{i + 1}_rad"][1:] - ts[f"target{i + 1}_rad"][1:])
        assert np.isclose(np.sum(e ** 2), summary["joint_sse_deg2"][i], rtol=1e-12)
    d = np.stack([ts[c][1:] - ts["target_" + c][1:] for c in ("x_mm", "y_mm", "z_mm")])
    assert np.isclose(np.sum(d ** 2), summary["terminal_sse_mm2"], rtol=1e-12)


STRATEGIES = ["pd", "pd-gravity", "feedforward", "hierarchical", "hierarchical-ff"]  # configs/paper.yaml's compare section


def _check_compare_shape(d: dict) -> dict:
    """compare.json holds the baseline and one entry per strategy; returns the hierarchy's improvement."""
    assert d["baseline"] == "pd"
    assert list(d["strategies"]) == STRATEGIES
    for e in d["strategies"].values():
        assert len(e["joint_sse_deg2"]) == 6 and e["terminal_sse_mm2"] > 0
        assert len(e["improvement_pct"]["joints"]) == 6
    base = d["strategies"]["pd"]
    for e in d["strategies"].values():  # improvement_pct is recomputable from the SSEs it sits beside
        assert np.isclose(e["improvement_pct"]["terminal"],
                          100 * (base["terminal_sse_mm2"] - e["terminal_sse_mm2"]) / base["terminal_sse_mm2"])
    # the paper's Table 6 as carried: its printed improvements follow from its printed SSEs (to its rounding)
    paper = d["paper_table6"]
    pd, hier = (paper["strategies"][s] for s in ("pd", "hierarchical"))
    assert paper["improvement_pct"]["terminal"] == pytest.approx(
        100 * (pd["terminal_sse"] - hier["terminal_sse"]) / pd["terminal_sse"], abs=0.01)
    assert paper["improvement_pct"]["joints"] == pytest.approx(
        [100 * (p - h) / p for p, h in zip(pd["joint_sse"], hier["joint_sse"])], abs=0.01)
    return d["strategies"]["hierarchical"]["improvement_pct"]


@pytest.mark.slow
def test_nominal_targets(cli_runs):
    """Terminal SSE >= 99 % lower with the hierarchy than with plain PD, every joint >= 95 % lower."""
    d = json.loads((cli_runs["compare"] / "compare.json").read_text())
    imp = _check_compare_shape(d)
    assert imp["terminal"] >= 99.0
    assert min(imp["joints"]) >= 95.0
    for s in STRATEGIES:
        assert (cli_runs["compare"] / s / "timeseries.csv").exists()
        assert (cli_runs["compare"] / s / "summary.json").exists()


@pytest.mark.slow
def test_compare_csv_is_long_form_with_units(cli_runs):
    with open(cli_runs["compare"] / "compare.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    d = json.loads((cli_runs["compare"] / "compare.json").read_text())
    ours = {(r["strategy"], r["quantity"], r["location"]): (float(r["value"]), r["unit"])
            for r in rows if r["source"] == "ours"}
    for s in STRATEGIES:
        assert ours[(s, "sse", "terminal")] == (d["strategies"][s]["terminal_sse_mm2"], "mm2")
        assert ours[(s, "sse", "joint3")] == (d["strategies"][s]["joint_sse_deg2"][2], "deg2")
    assert ours[("feedforward", "improvement_pct", "terminal")][1] == "pct"
    assert ("pd", "improvement_pct", "terminal") not in ours  # the baseline has no improvement over itself


@pytest.mark.slow
def test_noise_targets_every_seed(cli_runs):
    d = json.loads((cli_runs["noise"] / "compare.json").read_text())
    _check_compare_shape(d)
    assert len(d["seeds"]) == 3
    for entry in d["seeds"]:
        imp = entry["strategies"]["hierarchical"]["improvement_pct"]
        assert imp["terminal"] >= 95.0
        assert min(imp["joints"]) > 0.0  # better than PD on every joint
    sp = d["spread"]["hierarchical"]
    assert sp["improvement_terminal_pct"]["min"] >= 95.0
    terms = [e["strategies"]["feedforward"]["terminal_sse_mm2"] for e in d["seeds"]]
    assert np.isclose(d["spread"]["feedforward"]["terminal_sse_mm2"]["mean"], np.mean(terms))
    with open(cli_runs["noise"] / "seeds.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 3 * len(STRATEGIES)


@pytest.mark.slow
def test_disturbance_targets(cli_runs):
    d = json.loads((cli_runs["disturb"] / "compare.json").read_text())
    imp = _check_compare_shape(d)
    assert imp["terminal"] >= 95.0
    assert min(imp["joints"]) > 0.0
    assert d["case"]["cases"] == ["disturbance"]  # the default: the paper's Case 2
    assert d["case"]["measurement"]["kind"] == "step_disturbance"
