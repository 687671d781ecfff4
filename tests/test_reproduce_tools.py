"""The reproduction tooling: --check comparison rules, figures, the report's tables, the QP's CSC input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import sparse

from flexctl.config.schema import load_config
from flexctl.core.qp import _box_matrix, _upper_csc
from flexctl.experiments.reproduce import reproduce
from flexctl.io.check import compare_trees
from flexctl.io.report import md_table
from flexctl.io.reproduction import write_reproduction
from tests.conftest import PAPER_CFG


def _tree(root, files: dict) -> None:
    for rel, obj in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(obj))


def test_check_accepts_equal_and_ignores_timing(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _tree(a, {"table6/compare.json": {"x": 1.0, "wall_time_s": 3.0, "v": [1, 2]}})
    _tree(b, {"table6/compare.json": {"x": 1.0 + 1e-9, "wall_time_s": 99.0, "v": [1, 2]}})
    problems, n = compare_trees(a, b)
    assert n == 1 and problems == []


def test_check_reports_a_changed_number_and_a_missing_file(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _tree(a, {"table6/compare.json": {"pd": {"terminal_sse_mm2": 100.0}}, "noise/compare.json": {"k": 1}})
    _tree(b, {"table6/compare.json": {"pd": {"terminal_sse_mm2": 100.01}}})
    problems, _ = compare_trees(a, b)
    whys = {(p.file, p.path): p.why for p in problems}
    assert ("table6/compare.json", "$.pd.terminal_sse_mm2") in whys
    assert any(f == "noise/compare.json" for f, _ in whys)


def test_check_bench_is_coarse(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _tree(a, {"bench/pd_summary.json": {"overshoot": 6.0, "status": "completed"}})
    _tree(b, {"bench/pd_summary.json": {"overshoot": 6.8, "status": "completed"}})
    assert compare_trees(a, b)[0] == []
    _tree(b, {"bench/pd_summary.json": {"overshoot": 6.8, "status": "sensor_timeout"}})
    assert compare_trees(a, b)[0]


def test_check_of_the_suites_is_statistical_but_their_scenarios_and_tuned_values_are_exact(tmp_path):
    """Held-out suites: a statistic within 25 %, sizes of 1e3 and more (or diverged: null) within
    a factor 10, the plan (scenarios, tuned values) to the default tolerance."""
    a, b = tmp_path / "a", tmp_path / "b"
    committed = {"plan": {"w": 42.25}, "summary": {"median": 0.93, "share": 0.66, "worst": 2.0e5, "p90": None}}
    _tree(a, {"generalisation/x/suite.json": committed})
    _tree(b, {"generalisation/x/suite.json": {"plan": {"w": 42.25}, "summary": {
        "median": 1.1, "share": 0.68, "worst": 9.0e5, "p90": 3.0e4}}})
    assert compare_trees(a, b)[0] == []
    for change in ({"summary": {**committed["summary"], "median": 1.3}},
                   {"summary": {**committed["summary"], "worst": 1.0e2}},
                   {"summary": {**committed["summary"], "worst": 3.0e6}},
                   {"plan": {"w": 42.26}}):
        _tree(b, {"generalisation/x/suite.json": {**committed, **change}})
        assert compare_trees(a, b)[0], change


def test_check_only_restricts_sections(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _tree(a, {"table6/compare.json": {"x": 1}, "noise/compare.json": {"x": 1}})
    _tree(b, {"table6/compare.json": {"x": 1}})
    assert compare_trees(a, b, only={"table6"})[0] == []
    assert compare_trees(a, b)[0]


def test_markdown_table_shape():
    t = md_table(["a", "b"], [[1.0, "x"], [1e-6, None]])
    lines = t.strip().splitlines()
    assert len(lines) == 4 and all(line.count("|") == 3 for line in lines)


def test_upper_csc_is_what_clarabel_expects():
    rng = np.random.default_rng(0)
    M = rng.standard_normal((7, 7))
    P = M @ M.T
    U = _upper_csc(P)
    assert U.format == "csc"
    assert np.allclose(U.toarray(), np.triu(P))
    assert np.allclose(U.toarray(), sparse.triu(sparse.csc_matrix(P)).toarray())
    B = _box_matrix(4).toarray()
    assert np.array_equal(B, np.vstack([np.eye(4), -np.eye(4)]))


@pytest.mark.slow
def test_plot_command(tmp_path, cli):
    out = tmp_path / "sim"
    r = cli("simulate", "configs/paper.yaml", "--out", str(out), "-q")
    assert r.returncode == 0, r.stderr
    r = cli("plot", str(out))
    assert r.returncode == 0, r.stderr
    pngs = sorted((out / "figures").glob("*.png"))
    assert len(pngs) == 8  # terminal 3-D, xy, and six joints
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    empty = tmp_path / "empty"
    empty.mkdir()
    r = cli("plot", str(empty))
    assert r.returncode == 2 and "nothing flexctl can plot" in r.stderr


@pytest.mark.slow
def test_plot_plan_study_and_bench_folders(tmp_path, cli):
    plan_dir, study_dir = tmp_path / "plan", tmp_path / "study"
    assert cli("plan", "configs/paper.yaml", "--out", str(plan_dir)).returncode == 0
    assert cli("plan", "configs/paper.yaml", "--study", "table5", "--runs", "2", "--out", str(study_dir)).returncode == 0
    r = cli("plot", str(plan_dir))
    assert r.returncode == 0 and len(list((plan_dir / "figures").glob("*.png"))) == 3
    r = cli("plot", str(study_dir))
    assert r.returncode == 0 and (study_dir / "figures" / "convergence.png").exists()


@pytest.mark.slow
def test_a_partial_reproduction_writes_each_case_section_on_its_own(tmp_path):
    """``--section noise`` (or ``disturbance``) alone writes its own files; the report sets them side by side only with both."""
    cfg = load_config(PAPER_CFG, ["sim.k_max=20", "cases.noise.seeds=1", "compare.strategies=[pd, feedforward]"])
    for section, other in (("noise", "disturbance"), ("disturbance", "noise")):
        stage = tmp_path / section
        write_reproduction(stage, reproduce(cfg, (section,), workers=1), meta={"flexctl_version": "test",
                                                                              "git_commit": None})
        assert (stage / section / "compare.json").is_file()
        assert not (stage / other).exists()


def test_the_integrator_reference_is_package_data_and_its_section_checks(tmp_path):
    """``reproduce`` reads the solve_ivp reference from the package (what a wheel installs), and the
    integrator section it gives matches the committed ``results/paper/integrator`` within ``--check``'s
    tolerance; a partial ``--check --section table6`` compares that folder too (table6's PD run makes it)."""
    import flexctl
    from flexctl.cli.reproduce import _reference
    from flexctl.experiments.reproduce import integrator_accuracy
    from flexctl.experiments.runs import run_strategy
    from flexctl.experiments.scenario import build_scenario
    from flexctl.io.ivp_reference import packaged_reference_path
    from flexctl.io.reproduction import section_folders
    from flexctl.io.results import write_json
    from flexctl.sim.runner import PDStrategy
    from tests.conftest import ROOT

    assert packaged_reference_path().resolve().is_relative_to(Path(flexctl.__file__).resolve().parent)
    ref = _reference()
    assert ref is not None and ref["method"] == "DOP853"
    sc = build_scenario(load_config(PAPER_CFG))
    acc = integrator_accuracy(sc, run_strategy(sc, PDStrategy()), ref)
    assert acc is not None  # the stored run's fingerprint is this scenario's
    write_json(tmp_path / "integrator" / "accuracy.json", acc)
    problems, n = compare_trees(ROOT / "results" / "paper", tmp_path, only={"integrator"})
    assert n == 1 and problems == [], problems
    assert section_folders(("table6",)) == {"table6", "integrator"}
    assert section_folders(("planning", "noise")) == {"planning", "noise"}


def test_committed_results_name_no_path_of_the_machine_they_were_made_on() -> None:
    """A committed result compared by ``reproduce --check`` must not hold an absolute file path (it
    would differ on every other machine); the manifests, which are not compared, may, and so may
    the emulated bench's pseudo-terminal names (/dev/pts/N, compared coarsely with the bench)."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "results" / "paper"
    found = []

    def walk(v, where):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{where}.{k}")
        elif isinstance(v, list):
            for i, x in enumerate(v):
                walk(x, f"{where}[{i}]")
        elif isinstance(v, str) and v.startswith("/") and "/" in v[1:] and not v.startswith("/dev/"):
            found.append(f"{where}: {v}")

    files = [f for f in root.rglob("*.json") if f.name != "manifest.json"]
    assert len(files) >= 20
    for f in files:
        walk(json.loads(f.read_text(encoding="utf-8")), str(f.relative_to(root)))
    assert not found, found
