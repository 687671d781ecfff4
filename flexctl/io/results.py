"""Result folders: atomic file writes, CSV/JSON helpers and the run manifest.

Every file is written to a temporary sibling and renamed into place, so an
interrupted run never leaves a half-written file that looks complete. A run
folder is staged with :func:`staged_run_dir` (or claimed with :func:`prepare_run_dir`
for a log written in place); neither ever deletes a file flexctl did not write:
``--overwrite`` replaces only an earlier run, known by its ``manifest.json``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

import flexctl
from flexctl.errors import OutputError, as_interrupt

__all__ = [
    "DEFAULT_RESULTS_DIR",
    "atomic_write_text",
    "atomic_write_bytes",
    "write_json",
    "write_csv",
    "read_csv",
    "read_csv_columns",
    "read_csv_text",
    "to_jsonable",
    "prepare_run_dir",
    "staged_run_dir",
    "stale_partials",
    "flexctl_files",
    "partials_near",
    "clean_partials",
    "read_marker",
    "PARTIAL_MARKER",
    "default_out_dir",
    "Manifest",
    "git_commit",
    "commit_text",
    "NO_COMMIT",
]

DEFAULT_RESULTS_DIR = Path("results") / "runs"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()


def to_jsonable(obj: Any) -> Any:
    """Convert numpy types, dataclasses with ``to_dict`` and paths into JSON-ready values.

    Non-finite floats become ``None`` (JSON has no NaN); callers that need them keep
    them out of JSON on purpose.
    """
    if hasattr(obj, "to_dict") and callable(obj.to_dict):
        return to_jsonable(obj.to_dict())
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; results are ordinary files
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=2, sort_keys=False) + "\n")


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return str(v)


def write_csv(path: str | os.PathLike, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a CSV with ``header`` and ``rows`` atomically (floats at full precision).

    ``rows`` may be a 2-D float array (a run's time series): it is written row by row
    through ``repr`` of each value, the same text as the general path, in a fraction of
    its time.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    if isinstance(rows, np.ndarray) and rows.ndim == 2 and rows.dtype.kind == "f":
        buf.writelines(",".join(map(repr, r)) + "\n" for r in rows.astype(float).tolist())
    else:
        for row in rows:
            w.writerow([_fmt(v) for v in row])
    return atomic_write_text(path, buf.getvalue())


def read_csv(path: str | os.PathLike) -> tuple[list[str], np.ndarray]:
    """Read a numeric CSV written by :func:`write_csv`: (header, array (n_rows, n_cols))."""
    with open(path, newline="", encoding="utf-8") as fh:
        r = csv.reader(fh)
        header = next(r)
        data = [[float(x) for x in row] for row in r if row]
    return header, np.asarray(data, dtype=float).reshape(-1, len(header))


def read_csv_text(path: str | os.PathLike) -> tuple[list[str], list[list[str]]]:
    """Read a CSV as text: (header, rows of cells)."""
    with open(path, newline="", encoding="utf-8") as fh:
        r = csv.reader(fh)
        header = next(r)
        return header, [row for row in r if row]


def read_csv_columns(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns of a numeric CSV by header name."""
    header, data = read_csv(path)
    return {h: data[:, i] for i, h in enumerate(header)}


MANIFEST = "manifest.json"
STAGE_PREFIX = ".flexctl-stage-"
STAGE_SUFFIX = ".partial"
PARTIAL_MARKER = ".flexctl-partial.json"
"""Written into every staging folder when it is made (who stages it, for which folder); removed
before the folder moves into place. A ``*.partial`` folder with it is flexctl's own: one left by a
killed run is named by the next run and removed by ``flexctl clean``."""
_MAX_MANIFEST_BYTES = 50_000_000
_MAX_MARKER_BYTES = 100_000


def _refuse_special(out: Path) -> None:
    """Refuse ``/``, the home folder, the current folder and its parents (``.``, ``..``)."""
    try:
        real = out.resolve()
        cwd = Path.cwd().resolve()
        home = Path.home().resolve()
    except (OSError, RuntimeError):
        return
    if real == Path(real.anchor) or real == home or real == cwd or real in cwd.parents:
        raise OutputError(f"output folder {out} is {'the root folder' if real == Path(real.anchor) else 'the home folder' if real == home else 'the current folder' if real == cwd else 'a parent of the current folder'}; "
                          "a run needs a folder of its own: choose a new --out (for example results/runs/NAME)")


def _walk_files(folder: Path) -> list[str]:
    """Relative paths (POSIX) of every file and symlink under ``folder``, skipping run stages."""
    out: list[str] = []
    for dirpath, dirnames, filenames in os.walk(folder):
        rel = Path(dirpath).relative_to(folder)
        if rel == Path("."):
            dirnames[:] = [d for d in dirnames if not d.startswith(STAGE_PREFIX)]
        for d in list(dirnames):
            if (Path(dirpath) / d).is_symlink():  # a symlink to a folder: listed, not followed
                out.append((rel / d).as_posix())
                dirnames.remove(d)
        out += [(rel / f).as_posix() for f in filenames]
    return sorted(out)


def _entries(folder: Path) -> list[str]:
    """Top-level entries of ``folder`` other than run stages."""
    return sorted(e.name for e in folder.iterdir() if not e.name.startswith(STAGE_PREFIX))


def flexctl_files(folder: str | os.PathLike) -> set[str] | None:
    """The files of ``folder`` that flexctl wrote (relative POSIX paths, from its ``manifest.json``),
    or None when it holds no flexctl manifest."""
    return _flexctl_files(Path(folder))


def _flexctl_files(folder: Path) -> set[str] | None:
    """The files of ``folder`` that flexctl wrote, from its ``manifest.json``; None when
    the folder holds no flexctl manifest (so flexctl may not replace anything in it)."""
    m = folder / MANIFEST
    try:
        if not m.is_file() or m.is_symlink() or m.stat().st_size > _MAX_MANIFEST_BYTES:
            return None
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or "flexctl_version" not in data or "command" not in data:
        return None
    files = data.get("files")
    if files is None:  # a manifest from before file lists: everything but new arrivals is ours
        return set(_walk_files(folder))
    if not isinstance(files, list):
        return None
    return {str(f) for f in files} | {MANIFEST}


def _check_replaceable(out: Path, overwrite: bool) -> None:
    """Raise unless ``out`` is absent, empty, or (with ``overwrite``) holds only flexctl's files."""
    if out.is_symlink() and not out.exists():
        raise OutputError(f"output folder {out} is a dangling symbolic link")
    if out.exists() and not out.is_dir():
        raise OutputError(f"output path {out} exists and is not a folder")
    if not out.is_dir() or not _entries(out):
        return
    if not overwrite:
        hint = ""
        try:
            m = out / MANIFEST
            if m.is_file() and m.stat().st_size < _MAX_MANIFEST_BYTES and \
                    json.loads(m.read_text(encoding="utf-8")).get("status") == "interrupted":
                hint = " (it holds an interrupted run: the same command with --resume completes it)"
        except (OSError, ValueError, AttributeError, RecursionError):
            pass
        raise OutputError(f"output folder {out} is not empty{hint}; choose another --out or pass "
                          "--overwrite to replace an earlier flexctl run there")
    ours = _flexctl_files(out)
    if ours is None:
        raise OutputError(f"output folder {out} is not empty and holds no flexctl manifest.json: "
                          "--overwrite only replaces a folder written by flexctl; nothing was deleted. "
                          "Choose another --out")
    foreign = [f for f in _walk_files(out) if f not in ours]
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise OutputError(f"output folder {out} holds files flexctl did not write ({shown}); "
                          "--overwrite only replaces a flexctl run; nothing was deleted. Move them "
                          "away or choose another --out")


def _remove_flexctl_files(out: Path) -> None:
    """Delete the files of an earlier flexctl run in ``out`` (after :func:`_check_replaceable`),
    then the folders they leave empty; never anything else."""
    ours = _flexctl_files(out) or set()
    for rel in _walk_files(out):
        if rel in ours:
            (out / rel).unlink(missing_ok=True)
    for dirpath, _dirnames, _files in sorted(os.walk(out), key=lambda t: -len(t[0])):
        d = Path(dirpath)
        if d != out and not d.name.startswith(STAGE_PREFIX) and STAGE_PREFIX not in str(d.relative_to(out)):
            with contextlib.suppress(OSError):
                d.rmdir()  # only succeeds when empty


def _state(out: Path) -> tuple | None:
    """What ``out`` looks like now: None (absent or empty) or an identity of its contents."""
    if not out.is_dir() or not _entries(out):
        return None
    try:
        st = (out / MANIFEST).stat()
        return ("manifest", st.st_ino, st.st_mtime_ns, tuple(_entries(out)))
    except OSError:
        return ("other", tuple(_entries(out)))


def prepare_run_dir(out: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Create (or claim) the output folder of a run written in place (the bench log).

    ``overwrite`` replaces only an earlier flexctl run (a folder with a flexctl
    ``manifest.json`` and nothing else); its files are deleted, nothing else is.

    Raises
    ------
    OutputError
        ``out`` is a file, ``/``, the home or current folder or a parent of it, a
        non-empty folder without ``overwrite``, a folder holding files flexctl did not
        write, or cannot be created.
    """
    out = Path(out)
    _refuse_special(out)
    _check_replaceable(out, overwrite)
    if out.is_dir() and _entries(out):
        _remove_flexctl_files(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK):
        raise OutputError(f"output folder {out} is not writable")
    return out


def _listed(folder: Path) -> list[str]:
    """The files a manifest of ``folder`` lists: everything in it but the manifest and the stage marker."""
    return [f for f in _walk_files(folder) if f not in (MANIFEST, PARTIAL_MARKER)]


def _list_in_manifest(stage: Path) -> None:
    m = stage / MANIFEST
    if m.is_file():
        data = json.loads(m.read_text(encoding="utf-8"))
        data["files"] = _listed(stage)
        write_json(m, data)


def _write_marker(stage: Path, out: Path) -> None:
    write_json(stage / PARTIAL_MARKER, {"flexctl_partial": 1, "pid": os.getpid(), "host": platform.node(),
                                        "out": str(out.absolute()), "started": _iso(time.time())})


def read_marker(folder: Path) -> dict | None:
    """The stage marker of ``folder`` (a dict) or None when it has none (not flexctl's stage)."""
    m = Path(folder) / PARTIAL_MARKER
    try:
        if m.is_symlink() or not m.is_file():
            return None
        with m.open("rb") as fh:
            data = json.loads(fh.read(_MAX_MARKER_BYTES + 1)[:_MAX_MARKER_BYTES + 1].decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) and data.get("flexctl_partial") == 1 else None


def _alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def stale_partials(folder: str | os.PathLike) -> list[Path]:
    """The staging folders directly in ``folder`` left by a flexctl run that is no longer running
    (killed, or its machine lost power): hidden ``*.partial`` folders holding flexctl's marker, whose
    process, on this machine, is gone. Nothing else is ever listed."""
    folder = Path(folder)
    try:
        entries = sorted(folder.iterdir())
    except OSError:
        return []
    found = []
    for e in entries:
        if not (e.name.startswith(".") and e.name.endswith(STAGE_SUFFIX)) or e.is_symlink() or not e.is_dir():
            continue
        marker = read_marker(e)
        if marker is not None and marker.get("host") == platform.node() and not _alive(marker.get("pid")):
            found.append(e)
    return found


def partials_near(out: str | os.PathLike) -> list[Path]:
    """Stale staging folders (see :func:`stale_partials`) beside ``out`` and inside it."""
    out = Path(out)
    return stale_partials(out.parent) + (stale_partials(out) if out.is_dir() else [])


def clean_partials(root: str | os.PathLike, max_depth: int = 4) -> list[Path]:
    """Remove the stale staging folders under ``root`` (``root`` and folders below it, down to
    ``max_depth`` levels, symbolic links not followed); return what was removed.

    Only folders :func:`stale_partials` lists are removed: hidden ``*.partial`` folders with
    flexctl's marker whose run is gone. A user's file or folder is never touched.
    """
    root = Path(root)
    removed: list[Path] = []
    for dirpath, dirnames, _files in os.walk(root):
        depth = len(Path(dirpath).relative_to(root).parts)
        for stage in stale_partials(dirpath):
            shutil.rmtree(stage)
            removed.append(stage)
        dirnames[:] = [d for d in dirnames if not d.endswith(STAGE_SUFFIX) and depth < max_depth
                       and not (Path(dirpath) / d).is_symlink()]
    return removed


def _keep(stage: Path, out: Path, why: str) -> OutputError:
    """Move a finished stage to a clearly named sibling of ``out``; the error says where."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S-%f")
    for dest in (out.parent / f"{out.name}.flexctl-kept-{stamp}", out / f"flexctl-kept-{stamp}"):
        try:
            os.rename(stage, dest)
        except OSError:
            continue
        return OutputError(f"{why}; nothing there was changed. The finished results are kept in {dest}")
    return OutputError(f"{why}; nothing there was changed. The finished results are kept in {stage}")


@contextlib.contextmanager
def staged_run_dir(out: str | os.PathLike, *, overwrite: bool = False,
                   keep: "Callable[[Path, BaseException], bool] | None" = None) -> Iterator[Path]:
    """Write a whole run folder safely: stage it, then move it into place.

    Yields a temporary folder (a hidden sibling of ``out``, or a hidden folder inside an
    existing ``out`` so that a mount point or a symbolic link to a folder works), marked
    as flexctl's (:data:`PARTIAL_MARKER`). On normal exit the run moves into ``out``; on an
    exception the stage is deleted, so a failed run leaves nothing that looks complete.
    On an interrupt (Ctrl-C, SIGTERM: a ``KeyboardInterrupt``) ``keep(stage, exc)`` may
    say to keep what finished: it writes a manifest saying so and returns True; the stage
    then moves into ``out`` like a finished one and the interrupt goes on.

    ``out`` must be absent or empty, or (with ``overwrite``) hold an earlier flexctl run:
    a flexctl ``manifest.json`` and only the files it lists. Nothing else is ever
    deleted. The check is repeated when the run ends: if ``out`` was changed meanwhile
    (a file dropped in, another run finished there), the results are kept in a sibling
    ``<out>.flexctl-kept-<time>`` and :class:`OutputError` says where.

    Raises
    ------
    OutputError
        ``out`` is a file, ``/``, the home or current folder or a parent of it, a non-empty
        folder without ``overwrite``, a folder with files flexctl did not write, or not writable.
    """
    out = Path(out)
    _refuse_special(out)
    _check_replaceable(out, overwrite)
    before = _state(out)
    try:
        if out.is_dir():
            stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, suffix=STAGE_SUFFIX, dir=out))
        else:
            out.parent.mkdir(parents=True, exist_ok=True)
            stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=STAGE_SUFFIX, dir=out.parent))
        os.chmod(stage, 0o777 & ~_UMASK)
        _write_marker(stage, out)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {out}: {exc.strerror}") from None
    try:
        yield stage
    except BaseException as exc:
        interrupt = as_interrupt(exc)
        if not (interrupt is not None and keep is not None and keep(stage, interrupt)):
            shutil.rmtree(stage, ignore_errors=True)
            raise
        _publish(stage, out, overwrite, before)
        raise interrupt from None
    _publish(stage, out, overwrite, before)


def _publish(stage: Path, out: Path, overwrite: bool, before: tuple | None) -> None:
    """Move a finished ``stage`` into ``out`` (see :func:`staged_run_dir`)."""
    try:
        (stage / PARTIAL_MARKER).unlink(missing_ok=True)
        _list_in_manifest(stage)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if _state(out) != before:
        raise _keep(stage, out, f"output folder {out} changed while this run was computing (another "
                                "run or a new file)")
    if not out.exists():
        try:
            os.rename(stage, out)  # atomic; fails if another run created out meanwhile
            return
        except OSError:
            raise _keep(stage, out, f"output folder {out} appeared while this run was computing") from None
    try:
        _check_replaceable(out, overwrite)
    except OutputError as exc:
        raise _keep(stage, out, str(exc).split(";")[0]) from None
    if before is not None:
        _remove_flexctl_files(out)
    entries = [e for e in sorted(stage.iterdir()) if e.name != MANIFEST]
    for e in entries + ([stage / MANIFEST] if (stage / MANIFEST).exists() else []):  # the manifest last
        dest = out / e.name
        if dest.exists() or dest.is_symlink():
            raise _keep(stage, out, f"output folder {out} gained {e.name} while this run was computing")
        os.rename(e, dest)
    stage.rmdir()


def default_out_dir(command: str) -> Path:
    """``results/runs/<command>/<UTC timestamp>``: a fresh folder per run."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S-%f")[:-3]
    return DEFAULT_RESULTS_DIR / command / stamp


NO_COMMIT = "unknown (not a git checkout)"
"""What a manifest or report says for the commit of an installed flexctl (a wheel has no checkout)."""


def commit_text() -> str:
    """The commit of this flexctl for a manifest or a report: :func:`git_commit` or :data:`NO_COMMIT`."""
    return git_commit() or NO_COMMIT


def git_commit(cwd: Path | None = None) -> str | None:
    """The git commit of the flexctl source checkout, or None when unavailable."""
    root = cwd or Path(flexctl.__file__).resolve().parents[1]
    if cwd is None and not (root / ".git").exists():  # an installed flexctl: no checkout of its own
        return None
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    sha = res.stdout.strip()
    if res.returncode != 0 or len(sha) != 40:
        return None
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                           capture_output=True, text=True, timeout=5, check=False)
    return sha + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, tz=timezone.utc).isoformat(timespec="milliseconds")


@dataclass
class Manifest:
    """What produced a result folder: written as ``manifest.json``.

    Create it at the start of a run, call :meth:`finish` at the end, then
    :meth:`write`. ``config`` is the resolved config (a JSON-ready dict).
    """

    command: str
    config: Any = None
    config_file: str | None = None
    seed: int | None = None
    start_time: float = field(default_factory=time.time)
    end_time: float | None = None
    extra: dict = field(default_factory=dict)
    overrides: list[str] = field(default_factory=list)

    @classmethod
    def for_config(cls, command: str, cfg: Any, **kw: Any) -> "Manifest":
        """The manifest of a run of ``cfg`` (a loaded config): its resolved form, its file
        and the ``--set`` overrides applied to it."""
        return cls(command, cfg.resolved(), cfg.source_file, overrides=list(cfg.overrides), **kw)

    def finish(self) -> "Manifest":
        self.end_time = time.time()
        return self

    def to_dict(self) -> dict:
        end = self.end_time if self.end_time is not None else time.time()
        return {
            "flexctl_version": flexctl.__version__,
            "git_commit": commit_text(),
            "command": self.command,
            "config_file": self.config_file,
            "overrides": list(self.overrides),
            "seed": self.seed,
            "start_time": _iso(self.start_time),
            "end_time": _iso(end),
            "duration_s": end - self.start_time,
            "python": sys.version.split()[0],
            "numpy": np.__version__,
            "platform": platform.platform(),
            "machine": platform.machine(),
            "processor": platform.processor() or None,
            "cpu_count": os.cpu_count(),
            **self.extra,
            "config": self.config,
        }

    def write(self, folder: str | os.PathLike) -> Path:
        """Write ``manifest.json`` listing the files already in ``folder`` (what flexctl wrote:
        ``--overwrite`` later replaces those and nothing else)."""
        folder = Path(folder)
        files = _listed(folder) if folder.is_dir() else []
        return write_json(folder / MANIFEST, {**self.to_dict(), "files": files})
