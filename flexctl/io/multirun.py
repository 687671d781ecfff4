"""The interrupt policy of every multi-run command: finished runs are kept, the rest can be resumed.

A study (``compare`` with its PD sweep, ``noise``, ``disturb``, ``robust``, ...) runs in a
folder staged by :func:`flexctl.io.results.staged_run_dir` and opened with
:func:`multi_run_dir`, which gives it a :class:`TaskJournal`: every task that finishes is
appended to ``tasks.jsonl`` as one JSON line and synced to disk before the next is
reported (:func:`flexctl.experiments.executor.run_tasks` takes the journal as its ``log``).
So:

* **Ctrl-C or SIGTERM**: the stage moves into ``--out`` with what finished, and its
  ``manifest.json`` says ``status: interrupted``, how many tasks ``finished`` and which are
  ``missing`` (by part and key). The command exits 130 / 143.
* **SIGKILL** (or a power cut): nothing can run, but the stage (a hidden
  ``.NAME.RANDOM.partial`` folder beside ``--out``) already holds the journal and a
  manifest with ``status: running``.
* **Complete**: the journal is deleted (every result is in the command's own files) and the
  manifest says ``status: complete``.
* **--resume** with the same ``--out``: the finished tasks are taken from the interrupted
  folder (or from the killed run's stage), their files copied, and only the missing tasks
  run. A resume is refused unless the command, its resolved config and its options
  (``identity``) are those of the interrupted run.

A new multi-run command adopts the policy with one call (the command line's
:func:`flexctl.cli.common.multi_run` wraps this with the messages).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

from flexctl.errors import OutputError, Terminated
from flexctl.io.results import (MANIFEST, PARTIAL_MARKER, Manifest, partials_near, read_marker, staged_run_dir,
                                to_jsonable)

__all__ = ["TASKS_FILE", "TaskJournal", "MultiRun", "multi_run_dir", "read_journal"]

TASKS_FILE = "tasks.jsonl"
MAX_JOURNAL_BYTES = 500_000_000
"""A ``tasks.jsonl`` read back by ``--resume`` is refused beyond this size."""

_OWN_FILES = (MANIFEST, TASKS_FILE, PARTIAL_MARKER)


def read_journal(path: Path) -> list[dict]:
    """The complete lines of a ``tasks.jsonl`` (a last line cut short by a kill is dropped).

    Raises
    ------
    OutputError
        Unreadable, too large, or a line that is not a journal entry.
    """
    from flexctl.config.loader import read_bounded

    if not path.exists():
        return []
    raw = read_bounded(path, MAX_JOURNAL_BYTES, lambda problem: OutputError(f"--resume: {path}: {problem}"),
                       what="a task journal")
    text = raw.decode("utf-8", errors="replace")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = []
    for n, line in enumerate(text.splitlines(), start=1):
        try:
            row = json.loads(line)
        except ValueError:
            raise OutputError(f"--resume: {path}, line {n}: not a JSON line; the journal is damaged") from None
        if not (isinstance(row, dict) and isinstance(row.get("part"), str) and isinstance(row.get("key"), str)):
            raise OutputError(f"--resume: {path}, line {n}: not a task entry (part, key, value)")
        rows.append(row)
    return rows


class TaskJournal:
    """The finished tasks of a study, appended to ``tasks.jsonl`` (one synced JSON line each).

    Implements :class:`flexctl.experiments.executor.TaskLog`. ``previous`` are the entries
    of the run being resumed: they are written first, so the new journal is complete.
    """

    def __init__(self, path: Path, previous: Sequence[dict] = ()) -> None:
        self.path = Path(path)
        self._done: dict[str, dict[str, Any]] = {}
        self._expected: dict[str, list[str]] = {}
        self._fh = open(self.path, "a", encoding="utf-8")
        for row in previous:
            self._append(row["part"], row["key"], row.get("value"))

    def _append(self, part: str, key: str, value: Any) -> None:
        value = to_jsonable(value)
        self._fh.write(json.dumps({"part": part, "key": key, "value": value}) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._done.setdefault(part, {})[key] = value

    def done(self, part: str) -> dict[str, Any]:
        return dict(self._done.get(part, {}))

    def expect(self, part: str, keys: Sequence[str]) -> None:
        self._expected[part] = list(keys)

    def record(self, part: str, key: str, value: Any) -> None:
        self._append(part, key, value)

    def finished(self) -> int:
        """Tasks logged (resumed ones included)."""
        return sum(len(v) for v in self._done.values())

    def missing(self) -> dict[str, list[str]]:
        """The expected tasks not logged yet, by part (only parts that have started)."""
        out = {p: [k for k in keys if k not in self._done.get(p, {})] for p, keys in self._expected.items()}
        return {p: keys for p, keys in out.items() if keys}

    def close(self) -> None:
        self._fh.close()

    def settle(self) -> None:
        """Close, and take the finished tasks from the file (what ``--resume`` will read).

        An interrupt can land between a task's line reaching the disk and its entry here;
        after this, :meth:`finished` and :meth:`missing` count exactly what is on disk.
        """
        self.close()
        try:
            rows = read_journal(self.path)
        except OutputError:  # unreadable now: keep what this process logged
            return
        self._done = {}
        for row in rows:
            self._done.setdefault(row["part"], {})[row["key"]] = row.get("value")


@dataclass
class MultiRun:
    """An open multi-run folder: write results into ``stage``, log tasks in ``journal``.

    ``resumed_from`` is the folder whose finished tasks were taken over (None for a new run),
    ``resumed`` how many tasks it had finished. ``kept`` is set when an interrupt kept the run:
    the folder, the tasks finished and the tasks missing.
    """

    stage: Path
    journal: TaskJournal
    manifest: Manifest
    out: Path
    resumed_from: Path | None = None
    resumed: int = 0
    kept: dict | None = field(default=None)


def _json(x: Any) -> Any:
    return json.loads(json.dumps(to_jsonable(x)))


def _manifest_of(folder: Path) -> dict | None:
    from flexctl.config.loader import read_bounded

    try:
        data = json.loads(read_bounded(folder / MANIFEST, 50_000_000, OutputError).decode("utf-8"))
    except (OutputError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _resume_source(out: Path, command: str) -> tuple[Path, dict]:
    """The interrupted run to take over: ``out`` itself, or the stage of a killed run of ``out``."""
    man = _manifest_of(out) if out.is_dir() else None
    if man is not None and man.get("command") == command:
        status = man.get("status")
        if status == "interrupted":
            return out, man
        if status == "complete":
            raise OutputError(f"--resume: {out} holds a complete `flexctl {command}` run; nothing to resume")
    killed = []
    for stage in partials_near(out):
        marker = read_marker(stage) or {}
        sman = _manifest_of(stage)
        if marker.get("out") == str(out.absolute()) and sman is not None and sman.get("command") == command:
            killed.append((stage.stat().st_mtime, stage, sman))
    if killed:
        _, stage, sman = max(killed, key=lambda t: t[0])
        return stage, sman
    if man is not None:
        raise OutputError(f"--resume: {out} was written by `flexctl {man.get('command')}` "
                          f"(status {man.get('status')!r}), not an interrupted `flexctl {command}` run")
    raise OutputError(f"--resume: no interrupted `flexctl {command}` run in {out} (nor the staging folder of a "
                      "killed one beside it); drop --resume to start a new run")


def _copy_files(src: Path, dest: Path) -> None:
    """Copy the result files of an interrupted run (not its manifest, journal or marker) into ``dest``."""
    for dirpath, dirnames, filenames in os.walk(src):
        rel = Path(dirpath).relative_to(src)
        dirnames[:] = [d for d in dirnames if not (Path(dirpath) / d).is_symlink() and not d.endswith(".partial")]
        for name in filenames:
            if rel == Path(".") and name in _OWN_FILES:
                continue
            s = Path(dirpath) / name
            if s.is_symlink() or not s.is_file():
                continue
            (dest / rel).mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, dest / rel / name)


@contextlib.contextmanager
def multi_run_dir(out: str | os.PathLike, manifest: Manifest, *, overwrite: bool = False, resume: bool = False,
                  identity: Any = None) -> Iterator[MultiRun]:
    """Open the folder of a multi-run command under the interrupt policy (see the module text).

    ``manifest`` is the run's manifest (its ``config`` and ``command`` identify the run);
    ``identity`` the command's options that decide its tasks (a JSON-ready value: strategies,
    seeds, samples, ...). The manifest is written at once (``status: running``), on an
    interrupt (``interrupted``, with ``finished`` and ``missing``) and at the end (``complete``).

    Raises
    ------
    OutputError
        ``out`` cannot be used (see :func:`flexctl.io.results.staged_run_dir`), or ``resume``
        finds no interrupted run of this command there, or one with another config or options.
    """
    out = Path(out)
    source, previous, rows = None, None, []
    if resume:
        source, previous = _resume_source(out, manifest.command)
        if _json(previous.get("config")) != _json(manifest.config) or \
                _json(previous.get("resume_identity")) != _json(identity):
            raise OutputError(f"--resume: {source} was run with another config, --set values or options (see "
                              f"its {MANIFEST}); resume with the same command line, or use another --out")
        rows = read_journal(source / TASKS_FILE)
    manifest.extra.update({"status": "running", "resume_identity": _json(identity),
                           "resumed_from": None if source is None else str(source)})
    manifest.extra.pop("missing", None)
    manifest.extra.pop("finished", None)
    run: MultiRun | None = None

    def keep(stage: Path, exc: BaseException) -> bool:
        if run is None:
            return False
        run.journal.settle()
        if run.journal.finished() == 0:
            return False  # nothing finished: nothing worth keeping
        missing = run.journal.missing()
        run.kept = {"folder": out, "finished": run.journal.finished(),
                    "missing": sum(len(v) for v in missing.values())}
        manifest.extra.update({"status": "interrupted", "signal": "SIGTERM" if isinstance(exc, Terminated)
                               else "SIGINT", "finished": run.journal.finished(), "missing": missing})
        manifest.finish().write(stage)
        exc.flexctl_kept = run.kept  # for the command line's message
        return True

    replace = overwrite or source == out
    with staged_run_dir(out, overwrite=replace, keep=keep) as stage:
        if source is not None:
            _copy_files(source, stage)
        manifest.write(stage)
        run = MultiRun(stage, TaskJournal(stage / TASKS_FILE, rows), manifest, out, source, len(rows))
        yield run
        run.journal.close()
        (stage / TASKS_FILE).unlink()  # complete: every result is in the command's own files
        manifest.extra.update({"status": "complete", "finished": run.journal.finished()})
        manifest.finish().write(stage)
    if source is not None and source != out and read_marker(source) is not None:
        shutil.rmtree(source, ignore_errors=True)  # the killed run's stage: taken over, now complete
