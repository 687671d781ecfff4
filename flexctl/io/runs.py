"""Writing simulation run folders: ``timeseries.csv`` + ``summary.json`` (+ the manifest)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flexctl.io.results import read_csv_columns, write_csv, write_json
from flexctl.sim.runner import SimResult

__all__ = ["write_sim_run", "read_timeseries", "write_comparison"]


def write_sim_run(folder: Path, result: SimResult, extra: dict[str, Any] | None = None) -> None:
    """Write ``timeseries.csv`` (one row per sample) and ``summary.json`` into ``folder``."""
    header, rows = result.timeseries()
    write_csv(Path(folder) / "timeseries.csv", header, rows)
    write_json(Path(folder) / "summary.json", {**result.to_dict(), **(extra or {})})


def read_timeseries(folder: Path) -> dict[str, np.ndarray]:
    """Columns of a run's ``timeseries.csv`` by name."""
    return read_csv_columns(Path(folder) / "timeseries.csv")


def write_comparison(folder: Path, table, scenario: dict) -> None:
    """``compare.json`` (with the scenario) and ``compare.csv`` (long form) of a comparison table."""
    write_json(Path(folder) / "compare.json", {**table.to_dict(), "scenario": scenario})
    header, rows = table.rows()
    write_csv(Path(folder) / "compare.csv", header, rows)
