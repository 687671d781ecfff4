"""Where independent tasks run: in this process, a local process pool, or a Dask cluster.

One abstraction serves every study that repeats a pure function over many inputs
(``sweep``, the noise seeds, the PD-bandwidth sweep of ``compare``):

* ``local`` (default): a pool of ``workers`` processes on this machine
  (``workers=1`` runs the tasks one after the other in this process);
* ``dask``: Dask distributed, on the cluster whose scheduler is at ``scheduler``
  (``tcp://host:8786``) or, without it, on a ``LocalCluster`` of ``workers``
  single-threaded processes started for the call. Dask is an optional extra
  (``pip install 'flexctl[dask]'``) and is imported only here, only when chosen.

A task function must be a module-level (picklable) function of one picklable
argument whose result depends on that argument alone; then the results are the
same for every executor, worker count and completion order. :func:`iter_tasks`
yields ``(index, result)`` as tasks finish (to write them as they come);
:func:`run_tasks` returns the results in task order.

Local pool workers die with the process that started them, even when it is
killed with SIGKILL: on Linux each worker asks the kernel for SIGKILL at its
parent's death (``prctl(PR_SET_PDEATHSIG)``), and on every platform a watchdog
thread exits the worker once its parent is gone. Workers ignore SIGINT; on
Ctrl-C (or any exception, or when the caller stops iterating) the parent
cancels what has not started and terminates the workers.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Protocol, Sequence, TypeVar

from flexctl.errors import InputError

__all__ = ["run_rows", "EXECUTORS", "ExecutorSpec", "TaskLog", "iter_tasks", "run_tasks", "task_pool",
           "check_executor", "DASK_MISSING"]

EXECUTORS = ("local", "dask")

DASK_MISSING = ("--executor dask needs Dask distributed, which is not installed; "
                "install it with: pip install 'flexctl[dask]'")

WATCHDOG_PERIOD_S = 0.5
"""How often a pool worker checks that its parent is still alive."""

_PR_SET_PDEATHSIG = 1

T = TypeVar("T")
R = TypeVar("R")
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class ExecutorSpec:
    """Where to run: ``kind`` in :data:`EXECUTORS`, pool/LocalCluster size, Dask scheduler address."""

    kind: str = "local"
    workers: int | None = None
    scheduler: str | None = None

    def describe(self) -> dict:
        return {"executor": self.kind, "workers": self.workers, "scheduler": self.scheduler}


def check_executor(spec: ExecutorSpec) -> None:
    """Check ``spec`` before any task runs (Dask importable, options that fit the kind).

    Raises
    ------
    InputError
        Unknown kind, ``workers < 1``, ``scheduler`` with ``local``, or Dask missing.
    """
    if spec.kind not in EXECUTORS:
        raise InputError(f"--executor: got {spec.kind!r}; expected one of {', '.join(EXECUTORS)}")
    if spec.workers is not None and spec.workers < 1:
        raise InputError(f"--workers: got {spec.workers}; expected a whole number >= 1")
    if spec.kind == "local" and spec.scheduler:
        raise InputError("--scheduler: only used with --executor dask")
    if spec.kind == "dask":
        _import_dask()


def _import_dask():
    try:
        import distributed  # optional dependency, loaded only when chosen
    except ImportError:
        raise InputError(DASK_MISSING) from None
    return distributed


# -- local process pool -----------------------------------------------------------------------
def _die_with_parent(parent_pid: int) -> None:
    """Make this process exit when ``parent_pid`` (its parent) dies, however it dies."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: the watchdog below still applies
            pass
    if os.getppid() != parent_pid:  # the parent died before we asked
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_PERIOD_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="flexctl-parent-watchdog", daemon=True).start()


def _worker_init(parent_pid: int) -> None:
    # Ctrl-C and SIGTERM (sent to the whole process group by a terminal, `timeout` or a batch
    # scheduler) are the parent's to handle: it keeps the finished results and stops the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent(parent_pid)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now (SIGKILL: they ignore SIGINT and SIGTERM, and hold nothing to save),
    join them and then the pool, so that its queues and semaphores are released."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.kill()
    for p in procs:
        p.join(5.0)
    pool.shutdown(wait=True)  # the pool's manager thread sees the dead workers and closes its queues


class _LocalPool:
    """``workers`` processes, started at the first call of :meth:`iter` and kept until :meth:`close`."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def iter(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        if self.workers == 1:
            for i, t in enumerate(tasks):
                yield i, fn(t)
            return
        if self._pool is None:  # spawn: fresh interpreters (no inherited threads or locks), on every platform
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_worker_init, initargs=(os.getpid(),))
        try:
            pending: dict[Future, int] = {self._pool.submit(fn, t): i for i, t in enumerate(tasks)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=pending.__getitem__):
                    yield pending.pop(fut), fut.result()
        except BaseException:  # Ctrl-C, a task's exception, or the caller closed the generator
            _stop_pool(self._pool)
            self._pool = None
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


# -- Dask ---------------------------------------------------------------------------------------
class _DaskPool:
    """A Dask client (and a ``LocalCluster`` without ``scheduler``), made at the first :meth:`iter`."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        self.workers, self.scheduler = workers, scheduler
        self._client = self._cluster = None

    def _connect(self):
        distributed = _import_dask()
        import logging

        try:
            if self.scheduler:
                self._client = distributed.Client(self.scheduler, timeout="10s")
            else:
                self._cluster = distributed.LocalCluster(n_workers=self.workers or os.cpu_count() or 1,
                                                         threads_per_worker=1, processes=True, host="127.0.0.1",
                                                         dashboard_address=None, silence_logs=logging.ERROR)
                self._client = distributed.Client(self._cluster)
        except (OSError, TimeoutError) as exc:
            self.close()
            where = f"the Dask scheduler at {self.scheduler}" if self.scheduler else "a Dask LocalCluster"
            raise InputError(f"--scheduler: cannot reach {where}: {exc}") from None
        return distributed

    def iter(self, fn: Callable[[T], R], tasks: Sequence[T]) -> Iterator[tuple[int, R]]:
        distributed = _import_dask() if self._client is not None else self._connect()
        run = uuid.uuid4().hex[:12]
        futures = [self._client.submit(fn, t, key=f"flexctl-{run}-{i}", pure=False) for i, t in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in distributed.as_completed(futures):
                yield index[fut.key], fut.result()
        except BaseException:
            self._client.cancel(futures)
            self.close()
            raise

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None


@contextlib.contextmanager
def task_pool(executor: str | ExecutorSpec = "local", workers: int | None = None,
              scheduler: str | None = None) -> Iterator[_LocalPool | _DaskPool]:
    """Workers kept for several :func:`iter_tasks` calls (``pool=``), e.g. the batches of ``tune``.

    Its processes (or Dask cluster) start with the first call and stop when the ``with``
    block ends, or at once on Ctrl-C or a task's exception, as :func:`iter_tasks` alone does.
    """
    spec = executor if isinstance(executor, ExecutorSpec) else ExecutorSpec(executor, workers, scheduler)
    check_executor(spec)
    n = max(1, spec.workers or os.cpu_count() or 1)
    pool = _LocalPool(n) if spec.kind == "local" else _DaskPool(n, spec.scheduler)
    try:
        yield pool
    finally:
        pool.close()


# -- the one entry point --------------------------------------------------------------------
def iter_tasks(fn: Callable[[T], R], tasks: Sequence[T], *, executor: str | ExecutorSpec = "local",
               workers: int | None = None, scheduler: str | None = None,
               progress: Progress | None = None, pool: _LocalPool | _DaskPool | None = None
               ) -> Iterator[tuple[int, R]]:
    """Run ``fn`` on every task; yield ``(task index, result)`` in completion order.

    Parameters
    ----------
    fn : callable
        A module-level function of one argument (pickled by reference to the workers).
    tasks : sequence
        Picklable arguments, one per task.
    executor : {"local", "dask"} or ExecutorSpec
        Where to run (an :class:`ExecutorSpec` carries ``workers`` and ``scheduler`` too).
    workers : int, optional
        Local pool size or LocalCluster worker count (default: the CPU count, at most
        the number of tasks). Ignored with a ``scheduler``: the cluster has its workers.
    scheduler : str, optional
        Address of a running Dask scheduler (``dask`` only).
    progress : callable, optional
        ``progress(done, total)`` after every finished task (and ``(0, total)`` first).
    pool : optional
        Workers of a :func:`task_pool` to run on (its executor, not ``executor``);
        without it the call starts its own and stops them when it ends.

    Raises
    ------
    InputError
        A bad executor choice, Dask missing, or the scheduler unreachable.
    Exception
        Whatever a task raised (the remaining tasks are cancelled).
    """
    spec = executor if isinstance(executor, ExecutorSpec) else ExecutorSpec(executor, workers, scheduler)
    check_executor(spec)
    tasks = list(tasks)
    total = len(tasks)
    if progress:
        progress(0, total)
    if not tasks:
        return
    with contextlib.ExitStack() as stack:
        if pool is None:
            n = max(1, min(spec.workers or os.cpu_count() or 1, total))
            pool = stack.enter_context(task_pool(ExecutorSpec(spec.kind, n, spec.scheduler)))
        it = pool.iter(fn, tasks)
        try:
            for done, (i, res) in enumerate(it, start=1):
                yield i, res
                if progress:
                    progress(done, total)
        finally:
            it.close()  # stops the pool or the cluster when the caller stops early


def run_tasks(fn: Callable[[T], R], tasks: Sequence[T], *, executor: str | ExecutorSpec = "local",
              workers: int | None = None, scheduler: str | None = None,
              progress: Progress | None = None, log: "TaskLog | None" = None, part: str = "tasks",
              keys: Sequence[str] | None = None, encode: Callable[[R], Any] | None = None,
              decode: Callable[[Any], R] | None = None,
              on_result: Callable[[int, R], None] | None = None) -> list[R]:
    """:func:`iter_tasks`, collected: the results in task order (whatever order they finished in).

    With a ``log`` (:class:`TaskLog`, e.g. :class:`flexctl.io.multirun.TaskJournal`), a task
    whose key (``keys[i]``, default ``str(i)``) the log holds for ``part`` is not run: its
    result is ``decode(logged value)``; every task that finishes is logged at once as
    ``encode(result)`` (a JSON-ready value), so an interrupted study keeps what finished
    and a resumed one runs only the rest. ``on_result(i, result)`` is called for each task
    that runs as it finishes, before it is logged (to write its files first).
    ``progress`` counts the tasks that run.
    """
    keys = [str(i) for i in range(len(tasks))] if keys is None else list(keys)
    out: list[Any] = [None] * len(tasks)
    done = log.done(part) if log is not None else {}
    todo = [i for i, k in enumerate(keys) if k not in done]
    for i, k in enumerate(keys):
        if k in done:
            out[i] = decode(done[k]) if decode else done[k]
    if log is not None:
        log.expect(part, keys)
    for j, res in iter_tasks(fn, [tasks[i] for i in todo], executor=executor, workers=workers,
                             scheduler=scheduler, progress=progress):
        out[todo[j]] = res
        if on_result is not None:
            on_result(todo[j], res)
        if log is not None:
            log.record(part, keys[todo[j]], encode(res) if encode else res)
    return out


class TaskLog(Protocol):
    """Where a study logs its finished tasks (see :func:`run_tasks`); the IO lives in the implementation."""

    def done(self, part: str) -> dict[str, Any]:
        """The logged results of ``part`` by task key (from an interrupted run being resumed)."""

    def expect(self, part: str, keys: Sequence[str]) -> None:
        """The keys of every task of ``part`` (what an interruption reports as missing)."""

    def record(self, part: str, key: str, value: Any) -> None:
        """Log one finished task (durably, before the next is reported)."""


def run_rows(fn: Callable[[T], dict], tasks: Sequence[T], key: Callable[[T], tuple], *,
             executor: str | ExecutorSpec = "local", skip: Iterable[tuple] = (),
             on_row: Callable[[dict], None] | None = None, progress: Progress | None = None) -> list[dict]:
    """:func:`iter_tasks` of the tasks whose ``key(task)`` is not in ``skip`` (a resumed table's rows).

    ``on_row(row)`` is called as each finishes (completion order, to write it at once); the rows are
    returned in task order.
    """
    done = set(skip)
    todo = [t for t in tasks if key(t) not in done]
    out: list[dict | None] = [None] * len(todo)
    for i, row in iter_tasks(fn, todo, executor=executor, progress=progress):
        out[i] = row
        if on_row:
            on_row(row)
    return [r for r in out if r is not None]
