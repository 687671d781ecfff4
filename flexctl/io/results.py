"""Result folders: atomic file writes, CSV/JSON helpers and the run manifest.

Every file is written to a temporary sibling and renamed into place, so an
interrupted run never leaves a half-written file that looks complete. A run
folder is claimed with :func:`prepare_run_dir`, which refuses to mix a new run
into an existing non-empty folder unless asked to overwrite.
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
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

import flexctl
from flexctl.errors import OutputError

__all__ = [
    "DEFAULT_RESULTS_DIR",
    "atomic_write_text",
    "atomic_write_bytes",
    "write_json",
    "write_csv",
    "read_csv",
    "read_csv_columns",
    "to_jsonable",
    "prepare_run_dir",
    "staged_run_dir",
    "default_out_dir",
    "Manifest",
    "git_commit",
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
    """Write a CSV with ``header`` and ``rows`` atomically (floats at full precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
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


def read_csv_columns(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns of a numeric CSV by header name."""
    header, data = read_csv(path)
    return {h: data[:, i] for i, h in enumerate(header)}


def prepare_run_dir(out: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Create (or claim) the output folder of a run.

    Raises
    ------
    OutputError
        ``out`` exists and is a file, or is a non-empty folder and ``overwrite``
        is False, or cannot be created.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"output path {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise OutputError(
                f"output folder {out} is not empty; choose another --out or pass --overwrite "
                "to replace its contents")
        for child in out.iterdir():
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK):
        raise OutputError(f"output folder {out} is not writable")
    return out


@contextlib.contextmanager
def staged_run_dir(out: str | os.PathLike, *, overwrite: bool = False) -> Iterator[Path]:
    """Write a whole run folder atomically: stage it, then move it into place.

    Yields a temporary sibling folder; on normal exit it replaces ``out`` (which
    must be absent, empty, or ``overwrite`` must be True); on an exception it is
    deleted, so a failed or interrupted run leaves nothing that looks complete.

    Raises
    ------
    OutputError
        ``out`` is a file, or a non-empty folder without ``overwrite``, or not writable.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"output path {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputError(f"output folder {out} is not empty; choose another --out or pass "
                          "--overwrite to replace its contents")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
        os.chmod(stage, 0o777 & ~_UMASK)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {out}: {exc.strerror}") from None
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    os.replace(stage, out)


def default_out_dir(command: str) -> Path:
    """``results/runs/<command>/<UTC timestamp>``: a fresh folder per run."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S-%f")[:-3]
    return DEFAULT_RESULTS_DIR / command / stamp


def git_commit(cwd: Path | None = None) -> str | None:
    """The git commit of the flexctl source checkout, or None when unavailable."""
    root = cwd or Path(flexctl.__file__).resolve().parents[1]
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

    def finish(self) -> "Manifest":
        self.end_time = time.time()
        return self

    def to_dict(self) -> dict:
        end = self.end_time if self.end_time is not None else time.time()
        return {
            "flexctl_version": flexctl.__version__,
            "git_commit": git_commit(),
            "command": self.command,
            "config_file": self.config_file,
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
        return write_json(Path(folder) / "manifest.json", self.to_dict())
