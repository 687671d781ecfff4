"""Writing simulation run folders: ``timeseries.csv`` + ``summary.json`` (+ the manifest)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flexctl.io.results import read_csv, write_csv, write_json
from flexctl.sim.runner import SimResult

__all__ = ["write_sim_run", "read_timeseries"]


def write_sim_run(folder: Path, result: SimResult, extra: dict[str, Any] | None = None) -> None:
    """Write ``timeseries.csv`` (one row per sample) and ``summary.json`` into ``folder``."""
    header, rows = result.timeseries()
    write_csv(Path(folder) / "timeseries.csv", header, rows)
    write_json(Path(folder) / "summary.json", {**result.to_dict(), **(extra or {})})


def read_timeseries(folder: Path) -> dict[str, np.ndarray]:
    """Columns of a run's ``timeseries.csv`` by name."""
    header, data = read_csv(Path(folder) / "timeseries.csv")
    return {h: data[:, i] for i, h in enumerate(header)}
