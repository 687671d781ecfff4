"""The executor: results in task order whatever the executor, workers and completion order; pool
workers never outlive their parent (SIGKILL or Ctrl-C of a real ``flexctl sweep``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flexctl.errors import InputError
from flexctl.experiments.executor import DASK_MISSING, ExecutorSpec, check_executor, iter_tasks, run_tasks, task_pool
from tests.conftest import PAPER_CFG, ROOT, sigint_as_at_a_terminal


def slow_square(x: int) -> tuple[int, int]:
    """Later tasks finish first (so completion order differs from task order), and say where they ran."""
    time.sleep(0.02 * (6 - x % 6))
    return x * x, os.getpid()


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ZeroDivisionError("task 3")
    time.sleep(0.5)
    return x


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc; zombies count as gone)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] != "Z":
            parent[int(d.name)] = int(fields[1])
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parent.items() if pp == p}
        todo += list(kids - out)
        out |= kids
    return out


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text()
        except OSError:
            continue
        if state[state.rindex(")") + 2] != "Z":
            alive.add(p)
    return alive


@pytest.mark.parametrize("executor,workers", [("local", 1), ("local", 2), pytest.param("dask", 2, marks=pytest.mark.slow)])
def test_results_in_task_order_on_every_executor(executor: str, workers: int) -> None:
    seen = []
    out = run_tasks(slow_square, list(range(12)), executor=executor, workers=workers,
                    progress=lambda done, total: seen.append((done, total)))
    assert [r for r, _ in out] == [x * x for x in range(12)]
    assert seen == [(i, 12) for i in range(13)]
    pids = {p for _, p in out}
    if executor == "local" and workers == 1:
        assert pids == {os.getpid()}  # one worker: run here, no pool
    else:
        assert os.getpid() not in pids and 1 <= len(pids) <= workers


@pytest.mark.slow
def test_completion_order_is_reported_with_the_task_index() -> None:
    order = [i for i, _ in iter_tasks(slow_square, list(range(6)), workers=2)]
    assert sorted(order) == list(range(6))


@pytest.mark.slow
def test_a_failing_task_raises_and_stops_the_pool() -> None:
    before = _children(os.getpid())
    with pytest.raises(ZeroDivisionError, match="task 3"):
        run_tasks(fail_on_three, list(range(8)), workers=2)
    deadline = time.time() + 10
    while _alive(_children(os.getpid()) - before) and time.time() < deadline:
        time.sleep(0.1)
    assert not _alive(_children(os.getpid()) - before)


@pytest.mark.parametrize("executor", ["local", pytest.param("dask", marks=pytest.mark.slow)])
def test_a_task_pool_keeps_its_workers_across_calls_and_stops_them_at_the_end(executor: str) -> None:
    """``tune`` runs many small batches: one set of workers serves them all, none outlives the block."""
    before = _children(os.getpid())
    with task_pool(executor, workers=2) as pool:
        first = dict(iter_tasks(slow_square, list(range(6)), pool=pool))
        second = dict(iter_tasks(slow_square, list(range(6, 12)), pool=pool))
        assert [first[i][0] for i in range(6)] == [x * x for x in range(6)]
        assert [second[i][0] for i in range(6)] == [x * x for x in range(6, 12)]
        pids = {p for _, p in [*first.values(), *second.values()]}
        assert os.getpid() not in pids and len(pids) <= 2
        if executor == "local":  # the same two processes both times
            assert pids <= _alive(_children(os.getpid()) - before)
    deadline = time.time() + 10
    while _alive(_children(os.getpid()) - before) and time.time() < deadline:
        time.sleep(0.1)
    assert not _alive(_children(os.getpid()) - before)


def test_a_failing_task_stops_the_pool_of_a_block_which_starts_afresh() -> None:
    before = _children(os.getpid())
    with task_pool("local", workers=2) as pool:
        with pytest.raises(ZeroDivisionError, match="task 3"):
            list(iter_tasks(fail_on_three, list(range(6)), pool=pool))
        deadline = time.time() + 10
        while _alive(_children(os.getpid()) - before) and time.time() < deadline:
            time.sleep(0.1)
        assert not _alive(_children(os.getpid()) - before)  # stopped at once, not at the block's end
        assert sorted(r for _, (r, _p) in iter_tasks(slow_square, [1, 2], pool=pool)) == [1, 4]


def test_bad_choices_are_input_errors(monkeypatch) -> None:
    with pytest.raises(InputError, match="--executor"):
        check_executor(ExecutorSpec("slurm"))
    with pytest.raises(InputError, match="--scheduler"):
        check_executor(ExecutorSpec("local", scheduler="tcp://127.0.0.1:8786"))
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    with pytest.raises(InputError) as exc:
        check_executor(ExecutorSpec("dask"))
    assert str(exc.value) == DASK_MISSING and "pip install 'flexctl[dask]'" in DASK_MISSING


def test_missing_dask_exits_2_before_running(tmp_path: Path, monkeypatch) -> None:
    from tests.conftest import invoke_cli

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed: import fails
    res = invoke_cli("sweep", str(PAPER_CFG), "--grid", "sim.dt_s=0.02", "--executor", "dask",
                     "--out", str(tmp_path / "out"))
    assert res.returncode == 2, res.stderr
    assert "pip install 'flexctl[dask]'" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


def _start_sweep(out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "COLUMNS": "120", "FLEXCTL_DEBUG": ""}
    return subprocess.Popen([sys.executable, "-m", "flexctl", "sweep", str(PAPER_CFG),
                             "--grid", "control.pd.w_rad_s=20,30,40", "--strategies", "pd,hierarchical",
                             "--workers", "2", "--quiet",
                             "--out", str(out), *extra], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=sigint_as_at_a_terminal)


def _wait_for_workers(proc: subprocess.Popen, n: int) -> set[int]:
    deadline = time.time() + 120
    while time.time() < deadline:
        kids = _children(proc.pid)
        workers = {p for p in kids if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()}
        if len(workers) >= n:
            return kids
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("the pool workers did not start")


@pytest.mark.slow
def test_sigkill_of_the_cli_leaves_no_worker(tmp_path: Path) -> None:
    proc = _start_sweep(tmp_path / "out")  # full-length runs: seconds each
    kids = _wait_for_workers(proc, 2)
    time.sleep(1.0)  # mid-run
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    deadline = time.time() + 10
    while _alive(kids) and time.time() < deadline:
        time.sleep(0.1)
    assert not _alive(kids), f"orphan workers: {_alive(kids)}"


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_and_resume_completes_without_recomputing(tmp_path: Path) -> None:
    from flexctl.io.sweep import read_sweep_csv

    out = tmp_path / "out"
    short = ("--set", "sim.k_max=150")
    proc = _start_sweep(out, *short)
    kids = _wait_for_workers(proc, 2)
    deadline = time.time() + 120
    while time.time() < deadline and (not (out / "sweep.csv").exists()
                                      or len((out / "sweep.csv").read_text().splitlines()) < 2):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    deadline = time.time() + 10
    while _alive(kids) and time.time() < deadline:
        time.sleep(0.1)
    assert not _alive(kids)
    partial = (out / "sweep.csv").read_text()
    _, rows = read_sweep_csv(out / "sweep.csv")
    assert 1 <= len(rows) < 6 and all(r["status"] == "ok" for r in rows)
    res = subprocess.run([sys.executable, "-m", "flexctl", "sweep", str(PAPER_CFG),
                          "--grid", "control.pd.w_rad_s=20,30,40", "--strategies", "pd,hierarchical",
                          "--workers", "2", *short,
                          "--out", str(out), "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"{len(rows)} already done, {6 - len(rows)} to run" in res.stdout
    final = (out / "sweep.csv").read_text()
    assert final.startswith(partial)  # appended only: the finished rows are kept, not rerun
    _, all_rows = read_sweep_csv(out / "sweep.csv")
    keys = [(r["control.pd.w_rad_s"], r["strategy"]) for r in all_rows]
    assert sorted(keys) == sorted((w, s) for w in ("20", "30", "40") for s in ("pd", "hierarchical"))
