"""Incremental CSV run log: one row per bench period, flushed as it is written.

Unlike the atomic result files of :mod:`flexctl.io.results`, a log must survive a
crash or a safety stop with everything recorded so far, so rows are appended and
flushed to the OS at once (and ``fsync``-ed about once a second and on close).
A reader may see a partial last line only if the machine itself dies mid-write.
"""

from __future__ import annotations

import csv
import math
import os
import time
from pathlib import Path
from typing import Sequence

__all__ = ["RunLog"]


def _cell(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else "nan"
    return str(v)


class RunLog:
    """Append-only CSV writer with a fixed header.

    Parameters
    ----------
    path : path-like
        File to create (an existing file is replaced).
    columns : sequence of str
        The header.
    fsync_interval_s : float
        How often rows are forced to disk (they are flushed to the OS every row).
    """

    def __init__(self, path: str | os.PathLike, columns: Sequence[str], *,
                 fsync_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        self.rows = 0
        self._fh = open(self.path, "w", newline="", encoding="utf-8")
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(self.columns)
        self._fh.flush()
        self._fsync_every = fsync_interval_s
        self._last_sync = time.monotonic()

    def write(self, values: Sequence) -> None:
        """Append one row (same length as the header) and flush it."""
        if len(values) != len(self.columns):
            raise ValueError(f"row has {len(values)} values, header has {len(self.columns)}")
        self._w.writerow([_cell(v) for v in values])
        self._fh.flush()
        self.rows += 1
        now = time.monotonic()
        if now - self._last_sync >= self._fsync_every:
            os.fsync(self._fh.fileno())
            self._last_sync = now

    def close(self) -> None:
        """Flush, fsync and close (idempotent)."""
        if self._fh.closed:
            return
        self._fh.flush()
        try:
            os.fsync(self._fh.fileno())
        except OSError:
            pass
        self._fh.close()

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
