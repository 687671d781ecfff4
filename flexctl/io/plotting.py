"""``flexctl plot``: draw a result folder's figures without ever replacing a file flexctl did not write.

Figures are drawn into a temporary folder first, then placed: a file the folder's
``manifest.json`` lists (an earlier ``plot``, a figure the run wrote) is replaced; any
other file already at that path is left alone and the figure is written beside it
(``NAME.flexctl.png``, ``NAME.flexctl-2.png``, ...). Every figure written inside the
result folder is added to its manifest, so a later ``--overwrite`` of the folder
replaces it like the rest of the run.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from flexctl.errors import InputError, OutputError
from flexctl.io.results import MANIFEST, atomic_write_bytes, flexctl_files, write_json

__all__ = ["PlotOutcome", "plot_result_folder"]


@dataclass
class PlotOutcome:
    """What ``plot`` wrote: ``paths`` (every figure), ``beside`` ((wanted, written) pairs where a
    file flexctl did not write was in the way) and whether the folder's manifest lists them."""

    paths: list[Path] = field(default_factory=list)
    beside: list[tuple[Path, Path]] = field(default_factory=list)
    manifest_updated: bool = False


def _draw(folder: Path, tmp: Path) -> list[Path]:
    """Every figure ``folder`` supports, drawn under ``tmp / 'figures'``."""
    from flexctl.io.figures import plot_run_dir  # matplotlib

    out_dir = tmp / "figures"
    paths = plot_run_dir(folder, out_dir)
    if (folder / "sweep.json").is_file() and (folder / "sweep.csv").is_file():  # `flexctl sweep`
        from flexctl.experiments.sweep import value_text
        from flexctl.io.sweep import plot_sweep_study, read_sweep_csv

        d = json.loads((folder / "sweep.json").read_text(encoding="utf-8"))
        grid = {k: [value_text(k, v) for v in vals] for k, vals in d["grid"].items()}
        paths += plot_sweep_study(tmp, read_sweep_csv(folder / "sweep.csv")[1], grid, d["strategies"])
    if (folder / "robust.json").is_file() and (folder / "samples.csv").is_file():  # `flexctl robust`
        from flexctl.io.robust import plot_robust, read_robust

        paths += plot_robust(read_robust(folder), out_dir)
    return paths


def _beside(dest: Path, is_ours) -> Path:
    """The first free name beside ``dest`` (or one flexctl wrote there before: an earlier plot's)."""
    for i in range(1, 1000):
        cand = dest.with_name(f"{dest.stem}.flexctl{'' if i == 1 else f'-{i}'}{dest.suffix}")
        if (not cand.exists() and not cand.is_symlink()) or is_ours(cand):
            return cand
    raise OutputError(f"{dest}: too many files named {dest.stem}.flexctl-N{dest.suffix} beside it")


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def plot_result_folder(folder: str | Path, out_dir: str | Path | None = None) -> PlotOutcome:
    """Draw the figures of ``folder`` into ``out_dir`` (default ``folder/figures``), safely.

    Raises
    ------
    InputError
        ``folder`` holds nothing flexctl can plot, or (without ``out_dir``) is not a flexctl
        result folder (no flexctl ``manifest.json``: its figures could not be listed).
    OutputError
        A figure cannot be written (a file where a folder is needed, no permission).
    """
    folder = Path(folder)
    target = Path(out_dir) if out_dir is not None else folder / "figures"
    ours = flexctl_files(folder)
    inside = ours is not None and _inside(target, folder)
    outcome = PlotOutcome()
    with tempfile.TemporaryDirectory(prefix="flexctl-plot-") as tmp:
        drawn = _draw(folder, Path(tmp))
        if not drawn:
            raise InputError(f"RUN_DIR: {folder} holds nothing flexctl can plot (no timeseries.csv, strategy "
                             "runs, sweep, robust, plan or study results)")
        if out_dir is None and ours is None:
            raise InputError(f"RUN_DIR: {folder} holds no flexctl manifest.json, so its figures could not be "
                             "listed as flexctl's; give --out DIR for the figures")
        def is_ours(dest: Path) -> bool:
            return inside and not dest.is_symlink() and \
                dest.resolve().relative_to(folder.resolve()).as_posix() in ours

        for p in drawn:
            dest = target / p.relative_to(Path(tmp) / "figures")
            if (dest.exists() or dest.is_symlink()) and not is_ours(dest):
                wanted, dest = dest, _beside(dest, is_ours)
                outcome.beside.append((wanted, dest))
            if not _inside(dest.parent, target) and dest.parent.exists():
                raise OutputError(f"{dest.parent} leads out of {target} (a symbolic link); nothing written there")
            try:
                atomic_write_bytes(dest, p.read_bytes())
            except OSError as exc:
                raise OutputError(f"cannot write the figure {dest}: {exc.strerror or exc}") from None
            outcome.paths.append(dest)
    if inside and outcome.paths:
        man = folder / MANIFEST
        data = json.loads(man.read_text(encoding="utf-8"))
        if isinstance(data.get("files"), list):  # a manifest without a list: every file is flexctl's anyway
            rels = [p.resolve().relative_to(folder.resolve()).as_posix() for p in outcome.paths]
            data["files"] = sorted(set(data["files"]) | set(rels))
            write_json(man, data)
        outcome.manifest_updated = True
    return outcome
