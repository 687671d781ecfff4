"""``flexctl sweep``: the same table on every executor, resumable, failures as rows, bad grids refused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from flexctl.config.schema import config_mapping, load_config
from flexctl.experiments.compare import noise_study
from flexctl.experiments.sweep import SweepTask, parse_grid, plan_sweep, run_sweep_task
from flexctl.errors import ConfigError
from flexctl.io.sweep import read_sweep_csv
from tests.conftest import PAPER_CFG, invoke_cli

SHORT = ("--set", "sim.k_max=20")
GRID = ("--grid", "control.pd.w_rad_s=15,30", "--grid", "control.mpc.np=5,10")
PAIR = ("--strategies", "pd,hierarchical")


def _sweep(out: Path, *extra: str) -> list[dict[str, str]]:
    res = invoke_cli("sweep", str(PAPER_CFG), *GRID, *SHORT, *PAIR, "--quiet", "--out", str(out), *extra)
    assert res.returncode == 0, res.stderr
    return read_sweep_csv(out / "sweep.csv")[1]


def _content(rows: list[dict[str, str]]) -> list[tuple]:
    """The table up to wall time and row order."""
    return sorted(tuple((k, v) for k, v in r.items() if k != "wall_s") for r in rows)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, list[dict[str, str]]]:
    out = tmp_path_factory.mktemp("sweep") / "one"
    return out, _sweep(out, "--workers", "1")


@pytest.mark.slow
def test_table_is_the_same_on_every_executor(reference, tmp_path: Path) -> None:
    _, one = reference
    two = _sweep(tmp_path / "two", "--workers", "2")
    dask = _sweep(tmp_path / "dask", "--executor", "dask", "--workers", "2")
    assert len(one) == 8 and all(r["status"] == "ok" for r in one)
    assert _content(two) == _content(one)
    assert _content(dask) == _content(one)


@pytest.mark.slow
def test_rows_are_the_runs_of_their_point(reference) -> None:
    """Each row equals a direct run at its point (the config with the point's values set)."""
    from flexctl.experiments.runs import make_strategy, run_strategy
    from flexctl.experiments.scenario import scenario_from_config

    _, rows = reference
    row = next(r for r in rows if r["control.pd.w_rad_s"] == "30" and r["control.mpc.np"] == "5"
               and r["strategy"] == "hierarchical")
    cfg = load_config(PAPER_CFG, ["sim.k_max=20", "control.pd.w_rad_s=30", "control.mpc.np=5"])
    sc = scenario_from_config(cfg)
    m = run_strategy(sc, make_strategy("hierarchical", sc)).metrics
    assert float(row["terminal_sse_mm2"]) == m["terminal_sse_mm2"]
    assert [float(row[f"joint{i + 1}_sse_deg2"]) for i in range(6)] == m["joint_sse_deg2"]
    assert row["seed"] == "" and row["reason"] == ""


@pytest.mark.slow
def test_summary_and_figures(reference) -> None:
    out, rows = reference
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["grid"] == {"control.pd.w_rad_s": [15, 30], "control.mpc.np": [5, 10]}
    for s in ("pd", "hierarchical"):
        mine = [r for r in rows if r["strategy"] == s]
        best = min(mine, key=lambda r: float(r["terminal_sse_mm2"]))
        entry = summary["summary"]["strategies"][s]
        assert entry["status"]["ok"] == 4
        assert entry["best"]["terminal_sse_mm2"] == float(best["terminal_sse_mm2"])
        assert entry["best"]["point"] == {"control.pd.w_rad_s": int(best["control.pd.w_rad_s"]),
                                          "control.mpc.np": int(best["control.mpc.np"])}
    overall = summary["summary"]["best"]
    assert overall["terminal_sse_mm2"] == min(float(r["terminal_sse_mm2"]) for r in rows)
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == ["sweep_control_mpc_np.png", "sweep_control_pd_w_rad_s.png", "sweep_heatmap.png"]
    assert all((out / "figures" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)
    man = json.loads((out / "manifest.json").read_text())
    assert man["command"] == "sweep" and man["status"] == "complete"


@pytest.mark.slow
def test_resume_runs_only_the_missing_rows(reference, tmp_path: Path) -> None:
    src, rows = reference
    out = tmp_path / "cut"
    out.mkdir()
    (out / "manifest.json").write_text((src / "manifest.json").read_text())
    lines = (src / "sweep.csv").read_text().splitlines(keepends=True)
    kept = "".join(lines[:4])  # header + 3 finished rows
    (out / "sweep.csv").write_text(kept + lines[4][:25])  # and a row cut short by a kill
    res = invoke_cli("sweep", str(PAPER_CFG), *GRID, *SHORT, *PAIR, "--out", str(out), "--resume", "--workers", "2")
    assert res.returncode == 0, res.stderr
    assert "3 already done, 5 to run" in res.stdout
    text = (out / "sweep.csv").read_text()
    assert text.startswith(kept)
    assert _content(read_sweep_csv(out / "sweep.csv")[1]) == _content(rows)
    again = invoke_cli("sweep", str(PAPER_CFG), *GRID, *SHORT, *PAIR, "--out", str(out), "--resume")
    assert again.returncode == 0 and "8 already done, 0 to run" in again.stdout
    assert (out / "sweep.csv").read_text() == text


@pytest.mark.slow
def test_resume_refuses_other_folders_and_configs(reference, tmp_path: Path) -> None:
    src, _ = reference
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("user file")
    res = invoke_cli("sweep", str(PAPER_CFG), *GRID, *SHORT, "--out", str(mine), "--resume")
    assert res.returncode == 2 and "not a flexctl sweep folder" in res.stderr
    res = invoke_cli("sweep", str(PAPER_CFG), *GRID, *SHORT, "--out", str(mine))
    assert res.returncode == 2 and "not empty" in res.stderr
    assert (mine / "notes.txt").read_text() == "user file"
    before = (src / "sweep.csv").read_text()
    res = invoke_cli("sweep", str(PAPER_CFG), *GRID, "--set", "sim.k_max=21", *PAIR, "--out", str(src), "--resume")
    assert res.returncode == 2 and "another config" in res.stderr
    res = invoke_cli("sweep", str(PAPER_CFG), "--grid", "control.pd.w_rad_s=15,30", *SHORT, *PAIR,
                  "--out", str(src), "--resume")
    assert res.returncode == 2 and "same swept keys" in res.stderr
    assert (src / "sweep.csv").read_text() == before


def test_failing_points_are_rows_with_their_status(tmp_path: Path) -> None:
    res = invoke_cli("sweep", str(PAPER_CFG), "--grid", "sim.angle_bound_deg=720,0.001",
                  "--grid", "robot.joints.0.stiffness_nm_rad=10000.0,null", *SHORT, "--strategies", "pd",
                  "--workers", "1", "--quiet", "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr
    rows = {(r["sim.angle_bound_deg"], r["robot.joints.0.stiffness_nm_rad"]): r
            for r in read_sweep_csv(tmp_path / "out" / "sweep.csv")[1]}
    assert rows["720", "10000.0"]["status"] == "ok"
    diverged = rows["0.001", "10000.0"]
    assert diverged["status"] == "diverged" and "sim.angle_bound_deg" in diverged["reason"]
    assert diverged["terminal_sse_mm2"] == ""
    for bound in ("720", "0.001"):  # a rigid joint: the scenario cannot be built
        assert rows[bound, "null"]["status"] == "failed"
        assert "stiffness" in rows[bound, "null"]["reason"]
    summary = json.loads((tmp_path / "out" / "sweep.json").read_text())["summary"]["strategies"]["pd"]
    assert summary["status"] == {"ok": 1, "diverged": 1, "failed": 2, "error": 0}


@pytest.mark.parametrize("grid,needles", [
    (["control.mpc.nq=1,2"], ["control.mpc.nq", "unknown key"]),
    (["sim.dt_s=0.01,-1"], ["--grid sim.dt_s=-1", "greater than 0"]),
    (["sim.dt_s="], ["sim.dt_s", "one or more values"]),
    (["sim.dt_s=[1,"], ["sim.dt_s", "cannot parse"]),
    (["control.mpc.np=10,10"], ["control.mpc.np", "more than once"]),
    (["sim.dt_s"], ["KEY=V1,V2"]),
    (["sim..dt_s=1"], ["dotted key"]),
    (["sim.dt_s=0.01", "sim.dt_s=0.02"], ["sim.dt_s", "given more than once"]),
    (["sim.k_max.x=1"], ["sim.k_max", "single value"]),
    # each value is valid alone, the combination np=4, nc=5 is not
    (["control.mpc.np=4,30", "control.mpc.nc=1,5"], ["control.mpc.np=4, control.mpc.nc=5", "must not exceed"]),
])
def test_bad_grids_are_refused_naming_them(grid: list[str], needles: list[str]) -> None:
    with pytest.raises(ConfigError) as exc:
        plan_sweep(config_mapping(PAPER_CFG), grid, ["control.mpc.nc=1"], source_file=str(PAPER_CFG))
    assert exc.value.exit_code == 2
    for n in needles:
        assert n in str(exc.value), str(exc.value)


@pytest.mark.parametrize("grid,needle", [("control.mpc.nq=1,2", "control.mpc.nq: unknown key"),
                                         ("sim.dt_s=0.01,-1", "--grid sim.dt_s=-1")])
def test_bad_grids_exit_2_before_any_run(tmp_path: Path, grid: str, needle: str) -> None:
    res = invoke_cli("sweep", str(PAPER_CFG), "--grid", grid, "--out", str(tmp_path / "out"))
    assert res.returncode == 2, res.stderr
    assert needle in res.stderr and "Traceback" not in res.stderr + res.stdout
    assert not (tmp_path / "out").exists()


def test_other_bad_options_exit_2(tmp_path: Path) -> None:
    out = ["--out", str(tmp_path / "o")]
    grid = ["--grid", "sim.dt_s=0.02"]
    for args, needle in ((["--strategies", "pd,mpc", *grid, *out], "'mpc'"),
                         (["--executor", "slurm", *grid, *out], "slurm"),
                         (["--scheduler", "tcp://127.0.0.1:1", *grid, *out], "--scheduler"),
                         (["--resume", *grid], "--resume needs --out"),
                         (out, "nothing to sweep")):
        res = invoke_cli("sweep", str(PAPER_CFG), *args)
        assert res.returncode == 2, (args, res.stderr)
        assert needle in res.stderr and "Traceback" not in res.stderr
        assert not (tmp_path / "o").exists()


def test_sweep_grid_config_section(tmp_path: Path) -> None:
    data = yaml.safe_load(PAPER_CFG.read_text())
    data["robot"] = str(PAPER_CFG.parent / "robots" / "paper-arm.yaml")
    data["sweep"] = {"w_rad_s": [30.0], "grid": {"control.pd.w_rad_s": [15, 30], "sim.dt_s": [0.02]}}
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(data))
    plan = plan_sweep(config_mapping(cfg), ["sim.dt_s=0.01,0.02"], ["sim.k_max=20"], strategies=["pd"],
                      source_file=str(cfg))
    assert plan.grid == {"control.pd.w_rad_s": [15, 30], "sim.dt_s": [0.01, 0.02]}  # --grid replaces a key
    assert [t.point for t in plan.tasks] == [(("control.pd.w_rad_s", "15"), ("sim.dt_s", "0.01")),
                                             (("control.pd.w_rad_s", "15"), ("sim.dt_s", "0.02")),
                                             (("control.pd.w_rad_s", "30"), ("sim.dt_s", "0.01")),
                                             (("control.pd.w_rad_s", "30"), ("sim.dt_s", "0.02"))]
    data["sweep"]["grid"] = {"control.pd.w_rad_s": []}
    cfg.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="sweep.grid.control.pd.w_rad_s"):
        load_config(cfg)


def test_parse_grid_values_are_yaml() -> None:
    assert parse_grid("control.mpc.on_failure=hold,zero") == ("control.mpc.on_failure", ["hold", "zero"])
    assert parse_grid("plan.waypoints_deg.0=[0,0,0,0,0,0],[1,1,1,1,1,1]")[1] == [[0] * 6, [1] * 6]
    assert parse_grid(" sim.dt_s = 0.01, 2.0e-2")[1] == [0.01, 0.02]


def test_noise_seeds_match_the_noise_study() -> None:
    """Seeds > 1 run Case 1; seed s of a point draws exactly what `flexctl noise` draws for seed s."""
    data = config_mapping(PAPER_CFG)
    plan = plan_sweep(data, ["control.pd.w_rad_s=30"], ["sim.k_max=20"], strategies=["pd", "hierarchical"],
                      seeds=2, source_file=str(PAPER_CFG))
    assert [t.seed for t in plan.tasks] == [0, 1, 0, 1]
    rows = {(r["strategy"], r["seed"]): r for r in map(run_sweep_task, plan.tasks)}
    study, _ = noise_study(load_config(PAPER_CFG, ["sim.k_max=20", "control.pd.w_rad_s=30"]), seeds=2,
                           workers=1, keep_first=False)
    for seed, table in zip(study.seeds, study.tables):
        assert rows["pd", str(seed)]["terminal_sse_mm2"] == table.scores["pd"].terminal_sse_mm2
        assert rows["hierarchical", str(seed)]["joint_sse_deg2"] == table.scores["hierarchical"].joint_sse_deg2
    assert rows["pd", "0"]["terminal_sse_mm2"] != rows["pd", "1"]["terminal_sse_mm2"]
    nominal = run_sweep_task(SweepTask(data, ("sim.k_max=20", "control.pd.w_rad_s=30"),
                                       (("control.pd.w_rad_s", "30"),), "pd", None, str(PAPER_CFG)))
    assert nominal["seed"] == "" and not math.isclose(nominal["terminal_sse_mm2"],
                                                       rows["pd", "0"]["terminal_sse_mm2"], rel_tol=1e-12)
