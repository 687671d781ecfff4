"""Output folders through the CLI: flexctl never deletes a file it did not write.

Each case of issue 10's list: a user's file in --out (with and without --overwrite),
--overwrite of an earlier run, a file added to an earlier run, `.`/`..`/home/`/`,
a symlinked --out, concurrent runs on one --out and a file dropped in during a run.
The commands run in process through the app's entry point, except the concurrent ones
(separate processes are the point there).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import PAPER_CFG, ROOT, invoke_cli

PLAN = ("plan", str(PAPER_CFG), "--method", "exact")  # a full command that runs in well under a second


def _ok(r: subprocess.CompletedProcess) -> None:
    assert r.returncode == 0, (r.returncode, r.stdout, r.stderr)


def _refused(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stdout + r.stderr
    for n in needles:
        assert n in r.stderr, (n, r.stderr)


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


def test_a_users_file_survives_with_and_without_overwrite(tmp_path):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "thesis.tex").write_text("\\chapter{Results}\n")
    _refused(invoke_cli(*PLAN, "--out", str(out)), "not empty")
    _refused(invoke_cli(*PLAN, "--out", str(out), "--overwrite"), "no flexctl manifest.json", "nothing was deleted")
    _refused(invoke_cli("reproduce", "--out", str(out), "--section", "planning"), "not empty")
    _refused(invoke_cli("reproduce", "--out", str(out), "--section", "planning", "--overwrite"), "no flexctl manifest")
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    assert (out / "thesis.tex").read_text() == "\\chapter{Results}\n"
    assert not list(tmp_path.glob(".thesis*")), "no stage left behind"


def test_overwrite_replaces_an_earlier_run_but_not_a_file_added_to_it(tmp_path):
    out = tmp_path / "run"
    _ok(invoke_cli(*PLAN, "--out", str(out)))
    first = _manifest(out)
    assert set(first["files"]) == {"plan.json", "trajectory.csv"}
    _refused(invoke_cli(*PLAN, "--out", str(out)), "not empty", "--overwrite")
    _ok(invoke_cli(*PLAN, "--out", str(out), "--overwrite", "--set", "plan.seed=7"))
    second = _manifest(out)
    assert second["start_time"] != first["start_time"]
    assert second["overrides"] == ["plan.seed=7"]
    (out / "notes.txt").write_text("my notes")
    (out / "sub").mkdir()
    (out / "sub" / "data.csv").write_text("1,2\n")
    _refused(invoke_cli(*PLAN, "--out", str(out), "--overwrite"), "did not write", "notes.txt", "sub/data.csv")
    assert (out / "notes.txt").read_text() == "my notes"
    assert (out / "sub" / "data.csv").read_text() == "1,2\n"
    assert _manifest(out)["start_time"] == second["start_time"]


@pytest.mark.parametrize("where", [".", "..", "home", "/"])
def test_current_parent_home_and_root_are_refused(tmp_path, where):
    cwd = tmp_path / "work" / "here"
    cwd.mkdir(parents=True)
    keep = cwd / "keep.txt"
    keep.write_text("x")
    env_home = tmp_path / "work"
    out = {"home": str(env_home), ".": ".", "..": "..", "/": "/"}[where]
    r = invoke_cli(*PLAN, "--out", out, "--overwrite", cwd=cwd, env={"HOME": str(env_home)})
    _refused(r, "a run needs a folder of its own")
    assert keep.read_text() == "x"
    assert sorted(p.name for p in cwd.iterdir()) == ["keep.txt"]
    assert sorted(p.name for p in env_home.iterdir()) == ["here"]


def test_symlinked_out_folder_is_written_inside(tmp_path):
    real = tmp_path / "disk"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    _ok(invoke_cli(*PLAN, "--out", str(link)))
    assert link.is_symlink() and link.resolve() == real.resolve()
    assert {"plan.json", "trajectory.csv", "manifest.json"} <= {p.name for p in real.iterdir()}
    _ok(invoke_cli(*PLAN, "--out", str(link), "--overwrite"))  # an earlier run behind the link is replaced
    assert link.is_symlink()
    assert not [p for p in real.iterdir() if p.name.startswith(".")], "no stage left inside"


def _popen(*args: str) -> subprocess.Popen:
    env = {**os.environ, "COLUMNS": "120", "FLEXCTL_DEBUG": ""}
    return subprocess.Popen([sys.executable, "-m", "flexctl", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


SIM = ("plan", str(PAPER_CFG), "--study", "table5", "--runs", "2")


@pytest.mark.slow
def test_concurrent_runs_on_one_out_keep_every_result(tmp_path):
    out = tmp_path / "shared"
    procs = [_popen(*SIM, "--out", str(out)) for _ in range(3)]
    results = [(p.wait(timeout=300), *p.communicate()) for p in procs]
    codes = [c for c, _, _ in results]
    assert codes.count(0) == 1, results
    assert codes.count(2) == 2, results
    assert _manifest(out)["command"] == "plan"
    for code, _, err in results:
        assert "Traceback" not in err
        if code == 2 and "kept in" in err:  # finished after the winner: its results are kept aside
            kept = Path(err.split("kept in", 1)[1].split()[0])
            assert kept.parent == tmp_path and (kept / "manifest.json").is_file()
        elif code == 2:
            assert "not empty" in err  # started after the winner finished
    assert not list(tmp_path.glob(".shared*")), "no stage left behind"


@pytest.mark.slow
def test_file_dropped_in_during_a_run_survives_and_results_are_kept(tmp_path):
    out = tmp_path / "run"
    proc = _popen("simulate", str(PAPER_CFG), "--quiet", "--strategy", "hierarchical", "--out", str(out))
    deadline = time.time() + 120
    while not list(tmp_path.glob(".run.*.partial")):  # the run has claimed its stage
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.05)
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    code = proc.wait(timeout=300)
    _, err = proc.communicate()
    assert code == 2, err
    assert "changed while this run was computing" in err and "kept in" in err
    kept = Path(err.split("kept in", 1)[1].split()[0])
    assert kept.name.startswith("run.flexctl-kept-") and (kept / "summary.json").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    assert (out / "thesis.tex").read_text() == "precious"


def test_an_existing_out_is_never_renamed_or_replaced(tmp_path, monkeypatch):
    """A mount point (or any existing folder) is written inside: the stage lives in it, on the same
    filesystem, and no rename ever targets or moves the folder itself."""
    from flexctl.io import results

    out = tmp_path / "mnt"
    out.mkdir()
    calls = []
    real_rename = os.rename

    def rename(src, dst):
        calls.append((Path(src), Path(dst)))
        return real_rename(src, dst)

    monkeypatch.setattr(results.os, "rename", rename)
    for overwrite in (False, True):
        with results.staged_run_dir(out, overwrite=overwrite) as stage:
            assert stage.parent == out  # same filesystem as the folder's contents
            (stage / "a.txt").write_text("a")
            results.Manifest("test").finish().write(stage)
    assert calls and all(out not in (src, dst) for src, dst in calls)
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "manifest.json"]


def test_prepare_run_dir_follows_the_same_rule(tmp_path):
    """The bench log's folder (written in place): a user's file is never deleted."""
    from flexctl.errors import OutputError
    from flexctl.io import results

    out = tmp_path / "hw"
    out.mkdir()
    (out / "thesis.tex").write_text("keep")
    for overwrite in (False, True):
        with pytest.raises(OutputError):
            results.prepare_run_dir(out, overwrite=overwrite)
    assert (out / "thesis.tex").read_text() == "keep"
    (out / "thesis.tex").unlink()
    results.prepare_run_dir(out)
    (out / "log.csv").write_text("t\n0\n")
    results.Manifest("hw").finish().write(out)
    results.prepare_run_dir(out, overwrite=True)  # an earlier bench run is replaced
    assert list(out.iterdir()) == []
