"""The files of a ``flexctl sweep`` folder: ``sweep.csv`` written row by row, ``sweep.json``, figures.

``sweep.csv`` is appended one complete line per finished run and flushed to disk
at once, so an interrupted sweep leaves a valid table of the runs that finished;
``--resume`` reads it back and skips them. A folder is only resumed when its
``manifest.json`` says flexctl's ``sweep`` wrote it and its table has the same
columns; nothing else in it is touched. Figures import matplotlib only when drawn.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from flexctl.errors import OutputError
from flexctl.experiments.sweep import point_means, row_key
from flexctl.io.results import prepare_run_dir, write_json

__all__ = ["SWEEP_CSV", "SWEEP_JSON", "SweepTable", "open_sweep_dir", "done_keys", "read_sweep_csv", "write_sweep_json",
           "plot_sweep_study"]

SWEEP_CSV = "sweep.csv"
SWEEP_JSON = "sweep.json"
MANIFEST = "manifest.json"


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def _line(cells: Sequence[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_cell(c) for c in cells])
    return buf.getvalue()


def read_sweep_csv(path: str | os.PathLike) -> tuple[list[str], list[dict[str, str]]]:
    """The header and the complete rows of a ``sweep.csv`` (cells as text).

    A last line cut short (a run killed mid-write) is not a row.

    Raises
    ------
    OutputError
        The file has no header, or a row with the wrong number of cells.
    """
    text = Path(path).read_text(encoding="utf-8")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = list(csv.reader(io.StringIO(text)))
    if not lines:
        raise OutputError(f"{path}: empty; not a sweep table")
    header, rows = lines[0], []
    for n, cells in enumerate(lines[1:], start=2):
        if len(cells) != len(header):
            raise OutputError(f"{path}, line {n}: {len(cells)} cells; the header has {len(header)}")
        rows.append(dict(zip(header, cells)))
    return header, rows


class SweepTable:
    """``sweep.csv`` open for appending: :meth:`append` writes one row and flushes it to disk."""

    def __init__(self, path: Path, header: Sequence[str], *, new: bool) -> None:
        self.path = Path(path)
        self.header = list(header)
        if not new:  # drop a line cut short by a kill, so appended rows start on a fresh line
            data = self.path.read_bytes()
            if data and not data.endswith(b"\n"):
                with open(self.path, "r+b") as fh:
                    fh.truncate(data.rfind(b"\n") + 1)
        self._fh = open(self.path, "a" if not new else "x", encoding="utf-8", newline="")
        if new:
            self._write(_line(self.header))

    def _write(self, line: str) -> None:
        self._fh.write(line)
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def append(self, cells: Sequence[Any]) -> None:
        if len(cells) != len(self.header):  # pragma: no cover - a programming error, not user input
            raise ValueError(f"{len(cells)} cells for {len(self.header)} columns")
        self._write(_line(cells))

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> "SweepTable":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_sweep_dir(out: str | os.PathLike, header: Sequence[str], *, resume: bool = False,
                   overwrite: bool = False, config: Mapping | None = None, command: str = "sweep",
                   table: str = SWEEP_CSV, free: Sequence[str] = ("sweep",)) -> tuple[Path, list[dict[str, str]]]:
    """Claim the folder of a sweep; return it and the rows already done (``resume`` only).

    A new sweep needs an absent or empty folder (or ``overwrite``, see
    :func:`flexctl.io.results.prepare_run_dir`). ``resume`` needs a folder written by
    ``flexctl sweep`` whose table has ``header`` and, when given, whose manifest has
    the same resolved ``config`` (the ``free`` sections aside, e.g. ``sweep``, so a grid may
    grow). ``command`` and ``table`` name the command and its row table (``flexctl suite``
    resumes its ``scenarios.csv`` the same way).

    Raises
    ------
    OutputError
        The folder cannot be claimed or resumed (the message says why).
    """
    out = Path(out)
    if not resume:
        return prepare_run_dir(out, overwrite=overwrite), []
    man_path, csv_path = out / MANIFEST, out / table
    try:
        man = json.loads(man_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise OutputError(f"--resume: {out} has no readable {MANIFEST}; it is not a flexctl {command} folder "
                          f"(drop --resume to start a new {command} in an empty folder)") from None
    if not isinstance(man, dict) or man.get("command") != command:
        raise OutputError(f"--resume: {out} was written by `flexctl {man.get('command') if isinstance(man, dict) else '?'}`, "
                          f"not `flexctl {command}`")
    if not csv_path.is_file():
        raise OutputError(f"--resume: {out} has no {table}")
    have, rows = read_sweep_csv(csv_path)
    if have != list(header):
        raise OutputError(f"--resume: {csv_path} has the columns {', '.join(have)}; this {command} writes "
                          f"{', '.join(header)}{' (same swept keys needed)' if command == 'sweep' else ''}; use another --out")
    if config is not None:
        def strip(c: Any) -> Any:
            return {k: v for k, v in c.items() if k not in free} if isinstance(c, dict) else c

        if strip(man.get("config")) != strip(json.loads(json.dumps(config))):
            raise OutputError(f"--resume: {out} was run with another config (see its {MANIFEST}); "
                              "resume with the same config and --set values, or use another --out")
    return out, rows


def done_keys(rows: Sequence[Mapping[str, str]], keys: Sequence[str]) -> set[tuple]:
    """The row keys (see :func:`flexctl.experiments.sweep.row_key`) of rows already in the table."""
    return {row_key(r, keys) for r in rows}


def write_sweep_json(folder: Path, obj: Any) -> Path:
    return write_json(Path(folder) / SWEEP_JSON, obj)


# -- figures -----------------------------------------------------------------------------------
def _axis(texts: Sequence[str]) -> tuple[list[float], bool]:
    """Numeric positions of grid values (their numbers, or 0, 1, ... when not all numeric)."""
    import yaml

    vals = [yaml.safe_load(t) for t in texts]
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return [float(v) for v in vals], True
    return [float(i) for i in range(len(vals))], False


def plot_sweep_study(folder: Path, rows: Sequence[Mapping[str, str]], grid: Mapping[str, Sequence[str]],
                     strategies: Sequence[str]) -> list[Path]:
    """Terminal SSE against each swept key per strategy; a heat map per strategy for two keys.

    ``grid`` maps each key to its value texts in grid order. With more than one key,
    the line is the median over the other keys' points and the band their range.
    Points that did not finish ``ok`` on every seed are left out (grey in heat maps).
    """
    import matplotlib  # slow import, only when drawing

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from flexctl.io.figures import STYLE, save_png

    keys = list(grid)
    out_dir = Path(folder) / "figures"
    means = {s: point_means(rows, keys, s) for s in strategies}
    paths = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ki, key in enumerate(keys):
        xs, numeric = _axis(grid[key])
        fig, ax = plt.subplots(figsize=(7, 4.2))
        positive = True
        for si, s in enumerate(strategies):
            by_x: list[list[float]] = [[] for _ in xs]
            for p, v in means[s].items():
                if not math.isnan(v) and p[ki] in grid[key]:
                    by_x[list(grid[key]).index(p[ki])].append(v)
            have = [i for i, b in enumerate(by_x) if b]
            if not have:
                continue
            style = {k: v for k, v in STYLE.get(s, {}).items() if k in ("color", "label")} or \
                {"color": colors[si % len(colors)], "label": s}
            med = [float(np.median(by_x[i])) for i in have]
            ax.plot([xs[i] for i in have], med, "o-", **style)
            positive &= min(min(by_x[i]) for i in have) > 0
            if len(keys) > 1:
                ax.fill_between([xs[i] for i in have], [min(by_x[i]) for i in have],
                                [max(by_x[i]) for i in have], color=style["color"], alpha=0.15, lw=0)
        if positive and ax.lines:
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(xs, list(grid[key]))
        ax.set_xlabel(key)
        ax.set_ylabel("terminal SSE (mm^2)")
        ax.set_title(f"terminal SSE against {key}" + ("\n(median; band: range over the other keys)"
                                                       if len(keys) > 1 else ""))
        ax.grid(alpha=0.3, which="both")
        if ax.lines:
            ax.legend(fontsize=8)
        paths.append(save_png(fig, out_dir / f"sweep_{key.replace('.', '_')}.png"))
    if len(keys) == 2:
        kx, ky = keys
        fig, axes = plt.subplots(1, len(strategies), figsize=(5.2 * len(strategies), 4.4), squeeze=False)
        for ax, s in zip(axes[0], strategies):
            z = np.full((len(grid[ky]), len(grid[kx])), np.nan)
            for (px, py), v in means[s].items():
                if px in grid[kx] and py in grid[ky] and not math.isnan(v) and v > 0:
                    z[list(grid[ky]).index(py), list(grid[kx]).index(px)] = math.log10(v)
            cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
            im = ax.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap)
            for (iy, ix), v in np.ndenumerate(z):
                ax.text(ix, iy, "x" if np.isnan(v) else f"{10 ** v:.3g}", ha="center", va="center", fontsize=7,
                        color="k" if np.isnan(v) else "w")
            ax.set_xticks(range(len(grid[kx])), list(grid[kx]))
            ax.set_yticks(range(len(grid[ky])), list(grid[ky]))
            ax.set_xlabel(kx)
            ax.set_ylabel(ky)
            ax.set_title(f"{s}: terminal SSE (mm^2)")
            fig.colorbar(im, ax=ax, label="log10 terminal SSE (mm^2)")
        paths.append(save_png(fig, out_dir / "sweep_heatmap.png"))
    return paths
