"""One interrupt policy for every multi-run command (issue 26): finished runs are kept and resumed.

Reproductions: SIGINT in `compare` or `robust` threw away what had finished; SIGTERM was not
handled (rc 143 from the default action, "leaked semaphore objects", a hidden
`.NAME.RANDOM.partial` folder); SIGKILL left the same and no later run mentioned or cleaned it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexctl.errors import Terminated
from flexctl.experiments.executor import run_tasks
from flexctl.io.multirun import TASKS_FILE, TaskJournal, read_journal
from flexctl.io.results import PARTIAL_MARKER, clean_partials, stale_partials, staged_run_dir
from tests.conftest import PAPER_CFG, sigint_as_at_a_terminal

FAST = ["--set", "sim.k_max=200"]
COMPARE = ["compare", str(PAPER_CFG), *FAST, "--set", "sweep.w_rad_s=[15, 20, 30, 45, 60]",
           "--strategies", "pd,hierarchical", "-j", "2", "-q"]
ROBUST = ["robust", str(PAPER_CFG), *FAST, "--set", "robust.parameters={stiffness_scale: {uniform: [0.8, 1.25]}}",
          "-n", "5", "--strategies", "pd,hierarchical", "-j", "2", "-q"]
TIMING = {"wall_time_s", "realtime_factor", "wall_s", "duration_s"}


def _start(args: list[str], out: Path) -> subprocess.Popen:
    env = {**os.environ, "FLEXCTL_DEBUG": "", "COLUMNS": "120"}
    return subprocess.Popen([sys.executable, "-m", "flexctl", *args, "-o", str(out)], cwd=out.parent, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=sigint_as_at_a_terminal)


def _run(args: list[str], out: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "FLEXCTL_DEBUG": "", "COLUMNS": "120"}
    return subprocess.run([sys.executable, "-m", "flexctl", *args, "-o", str(out), *extra], cwd=out.parent,
                          env=env, capture_output=True, text=True, timeout=600)


def _journal_lines(out: Path, part: str) -> int:
    n = 0
    for stage in out.parent.glob(f".{out.name}.*.partial"):
        try:
            n = max(n, sum(f'"part": "{part}"' in line for line in (stage / TASKS_FILE).read_text().splitlines()))
        except OSError:
            pass
    return n


def _interrupt_when(proc: subprocess.Popen, out: Path, part: str, n: int, sig: int) -> tuple[int, str]:
    deadline = time.monotonic() + 300
    while _journal_lines(out, part) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no task finished in time"
        time.sleep(0.1)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _session_processes(sid: int) -> list[int]:
    """Processes still alive in the session the run started (its pool workers included)."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                found.append(int(d.name))
    return found


def _wait_gone(sid: int) -> list[int]:
    for _ in range(100):
        left = _session_processes(sid)
        if not left:
            return []
        time.sleep(0.1)
    return left


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _manifest(folder: Path) -> dict:
    return json.loads((folder / "manifest.json").read_text())


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """Uninterrupted runs: what a resumed run must reproduce."""
    base = tmp_path_factory.mktemp("fresh")
    out = {}
    for name, args in (("compare", COMPARE), ("robust", ROBUST)):
        r = _run(args, base / name)
        assert r.returncode == 0, r.stderr
        out[name] = base / name
    return out


def _same_results(name: str, a: Path, b: Path) -> None:
    if name == "compare":
        assert _strip(json.loads((a / "sweep" / "sweep.json").read_text())) == \
            _strip(json.loads((b / "sweep" / "sweep.json").read_text()))
        assert _strip(json.loads((a / "compare.json").read_text())) == \
            _strip(json.loads((b / "compare.json").read_text()))
        assert (a / "hierarchical" / "timeseries.csv").read_bytes() == (b / "hierarchical" / "timeseries.csv").read_bytes()
    else:
        assert (a / "samples.csv").read_text() == (b / "samples.csv").read_text()


CASES = [("compare", COMPARE, "pd_sweep", 2), ("robust", ROBUST, "draws", 3)]


@pytest.mark.slow
@pytest.mark.parametrize("name,args,part,n", CASES, ids=[c[0] for c in CASES])
def test_sigterm_keeps_the_finished_runs_and_resume_completes_them(tmp_path, fresh, name, args, part, n):
    out = tmp_path / "run"
    proc = _start(args, out)
    rc, err = _interrupt_when(proc, out, part, n, signal.SIGTERM)
    assert rc == 143, err
    assert "leaked" not in err and "Traceback" not in err
    assert _wait_gone(proc.pid) == []  # the pool's workers are stopped too
    man = _manifest(out)
    assert man["status"] == "interrupted" and man["signal"] == "SIGTERM"
    assert man["finished"] >= n and man["missing"]
    kept = {(r["part"], r["key"]) for r in read_journal(out / TASKS_FILE)}
    assert not kept & {(p, k) for p, keys in man["missing"].items() for k in keys}
    assert f"kept in {out}" in err and "--resume" in err
    assert not list(tmp_path.glob(".run.*.partial"))  # nothing hidden left behind

    r = _run(args, out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "resuming" in r.stderr
    man = _manifest(out)
    assert man["status"] == "complete" and "missing" not in man
    _same_results(name, out, fresh[name])


@pytest.mark.slow
@pytest.mark.parametrize("name,args,part,n", CASES, ids=[c[0] for c in CASES])
def test_sigkill_leaves_a_stage_that_the_next_run_names_and_resume_takes_over(tmp_path, fresh, name, args,
                                                                              part, n):
    out = tmp_path / "run"
    proc = _start(args, out)
    rc, _ = _interrupt_when(proc, out, part, n, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert _wait_gone(proc.pid) == []  # workers die with their parent
    stages = stale_partials(tmp_path)
    assert len(stages) == 1 and (stages[0] / PARTIAL_MARKER).is_file()
    assert not out.exists()

    other = _run(["simulate", str(PAPER_CFG), "--set", "sim.k_max=5", "-q"], tmp_path / "other")
    assert other.returncode == 0 and stages[0].name in other.stderr and "flexctl clean" in other.stderr

    r = _run(args, out, "--resume")
    assert r.returncode == 0, r.stderr
    assert f"resuming {stages[0]}" in r.stderr
    assert not stages[0].exists()  # taken over, then removed
    _same_results(name, out, fresh[name])


@pytest.mark.slow
def test_sigint_exits_130_with_a_message(tmp_path):
    out = tmp_path / "run"
    proc = _start(ROBUST, out)
    rc, err = _interrupt_when(proc, out, "draws", 1, signal.SIGINT)
    assert rc == 130, err
    assert "robust interrupted" in err and _manifest(out)["signal"] == "SIGINT"


def test_resume_refuses_another_config_or_a_complete_run(tmp_path, cli):
    out = tmp_path / "run"
    r = cli("disturb", str(PAPER_CFG), "--set", "sim.k_max=5", "--strategies", "pd", "-q", "-o", str(out))
    assert r.returncode == 0, r.stderr
    r = cli("disturb", str(PAPER_CFG), "--set", "sim.k_max=5", "--strategies", "pd", "-q", "-o", str(out),
            "--resume")
    assert r.returncode == 2 and "complete" in r.stderr
    man = _manifest(out)
    man["status"] = "interrupted"
    (out / "manifest.json").write_text(json.dumps(man))
    r = cli("disturb", str(PAPER_CFG), "--set", "sim.k_max=6", "--strategies", "pd", "-q", "-o", str(out),
            "--resume")
    assert r.returncode == 2 and "another config" in r.stderr
    r = cli("noise", str(PAPER_CFG), "-q", "--resume")
    assert r.returncode == 2 and "--resume needs --out" in r.stderr


def test_clean_removes_only_flexctls_stale_stages(tmp_path, cli):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / "runs" / ".x.abc.partial"
    stale.mkdir(parents=True)
    (stale / "timeseries.csv").write_text("t_s\n")
    (stale / PARTIAL_MARKER).write_text(json.dumps({"flexctl_partial": 1, "pid": int(dead),
                                                    "host": os.uname().nodename, "out": "x"}))
    live = tmp_path / "runs" / ".y.abc.partial"  # a run still going (this process)
    live.mkdir()
    (live / PARTIAL_MARKER).write_text(json.dumps({"flexctl_partial": 1, "pid": os.getpid(),
                                                   "host": os.uname().nodename, "out": "y"}))
    user = tmp_path / "runs" / ".mine.partial"  # a user's folder of that shape, no marker
    user.mkdir()
    (user / "notes.txt").write_text("keep")
    r = cli("clean", str(tmp_path / "runs"), "--dry-run")
    assert r.returncode == 0 and str(stale) in r.stdout and stale.exists()
    r = cli("clean", str(tmp_path / "runs"))
    assert r.returncode == 0, r.stderr
    assert not stale.exists() and live.exists() and (user / "notes.txt").read_text() == "keep"
    assert "removed 1 staging folder" in r.stdout
    assert clean_partials(tmp_path) == []


def test_an_interrupt_in_a_plain_staged_run_leaves_nothing(tmp_path):
    with pytest.raises(Terminated):
        with staged_run_dir(tmp_path / "out") as stage:
            (stage / "a.csv").write_text("x")
            raise Terminated()
    assert list(tmp_path.iterdir()) == []


def _square(x: int) -> int:
    return x * x


def test_run_tasks_logs_each_task_and_skips_the_logged_ones(tmp_path):
    j = TaskJournal(tmp_path / TASKS_FILE)
    assert run_tasks(_square, [1, 2, 3], workers=1, log=j, part="sq") == [1, 4, 9]
    j.close()
    rows = read_journal(tmp_path / TASKS_FILE)
    assert [(r["key"], r["value"]) for r in rows] == [("0", 1), ("1", 4), ("2", 9)]
    # a kill mid-write leaves a cut line: it is not an entry
    with open(tmp_path / TASKS_FILE, "a") as fh:
        fh.write('{"part": "sq", "key": "3", "val')
    rows = read_journal(tmp_path / TASKS_FILE)
    assert len(rows) == 3
    resumed = TaskJournal(tmp_path / "again.jsonl", rows[:2])
    ran = []
    out = run_tasks(_square, [1, 2, 3], workers=1, log=resumed, part="sq",
                    on_result=lambda i, r: ran.append(i))
    assert out == [1, 4, 9] and ran == [2] and resumed.missing() == {}


def test_a_task_on_disk_counts_though_the_interrupt_came_before_its_entry(tmp_path):
    """A signal between a task's synced line and its in-memory entry: the kept run counts the line."""
    j = TaskJournal(tmp_path / TASKS_FILE)
    j.expect("draws", ["0", "1"])
    with open(tmp_path / TASKS_FILE, "a") as fh:  # the line is on disk, the entry is not
        fh.write(json.dumps({"part": "draws", "key": "0", "value": 7}) + "\n")
    assert j.finished() == 0
    j.settle()
    assert j.finished() == 1 and j.done("draws") == {"0": 7} and j.missing() == {"draws": ["1"]}


@pytest.mark.slow
def test_reproduce_keeps_finished_sections_and_resumes(tmp_path):
    out = tmp_path / "paper"
    args = ["reproduce", "--section", "table6", "--section", "disturbance", "--set", "sim.k_max=60", "-q"]
    proc = _start(args, out)
    rc, err = _interrupt_when(proc, out, "sections", 1, signal.SIGTERM)
    assert rc == 143, err
    man = _manifest(out)
    assert man["status"] == "interrupted" and man["missing"] == {"sections": ["disturbance"]}
    r = _run(args, out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "kept from the interrupted run" in r.stderr
    assert _manifest(out)["status"] == "complete" and not (out / TASKS_FILE).exists()
    assert (out / "REPORT.md").is_file() and (out / "disturbance" / "compare.json").is_file()
