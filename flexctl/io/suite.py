"""The files of a ``flexctl suite`` folder: ``scenarios.csv`` row by row, ``suite.json``, figures.

``scenarios.csv`` has one row per scenario and strategy (status, metrics, the drawn
values) and is appended and synced as each run finishes, like ``sweep.csv``, so
``--resume`` continues an interrupted suite. ``suite.json`` holds the summary of
:func:`flexctl.experiments.suite.summarize_suite`, recomputable from the table.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from flexctl.io.results import write_json

__all__ = ["SCENARIOS_CSV", "SUITE_JSON", "write_suite_json", "plot_suite", "numeric_rows"]

SCENARIOS_CSV = "scenarios.csv"
SUITE_JSON = "suite.json"


def write_suite_json(folder: Path, obj: Any) -> Path:
    return write_json(Path(folder) / SUITE_JSON, obj)


def numeric_rows(rows: Sequence[Mapping[str, str]]) -> list[dict[str, Any]]:
    """Rows of ``scenarios.csv`` as read (text) with the metric cells as floats (None if empty)."""
    from flexctl.experiments.suite import METRICS

    out = []
    for r in rows:
        d: dict[str, Any] = dict(r)
        for m in METRICS:
            d[m] = float(r[m]) if r.get(m) not in (None, "") else None
        out.append(d)
    return out


def plot_suite(folder: Path, summary: Mapping[str, Any], by_tag: Mapping[str, Mapping[str, float | None]],
               title: str) -> list[Path]:
    """Performance profiles (share of scenarios within tau of the best, log tau) and the median
    ratio to the best per scenario family."""
    import matplotlib  # slow import, only when drawing

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from flexctl.io.figures import save_png, style

    out_dir = Path(folder) / "figures"
    taus = summary["taus"]
    paths = []
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (label, e) in enumerate(summary["strategies"].items()):
        st = {k: v for k, v in style(e["strategy"]).items() if k == "color"} or {"color": colors[i % len(colors)]}
        ls = "--" if label != e["strategy"] else "-"
        ax.step(taus, e["profile"], where="post", ls=ls, label=label, **st)
    ax.set_xscale("log")
    ax.set_xlim(1, taus[-1])
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("tau (ratio of terminal SSE to the best strategy's on the scenario)")
    ax.set_ylabel("share of scenarios within tau")
    ax.set_title(f"performance profiles: {title} ({summary['scenarios']} scenarios)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower right")
    paths.append(save_png(fig, out_dir / "suite_profiles.png"))
    if by_tag:
        tags = list(by_tag)
        labels = list(summary["strategies"])
        fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * len(tags) * max(1, len(labels)) / 3), 4.6))
        width = 0.8 / max(1, len(labels))
        for k, label in enumerate(labels):
            vals = [by_tag[t].get(label) for t in tags]
            ys = [v if v is not None and math.isfinite(v) else np.nan for v in vals]
            e = summary["strategies"][label]
            st = {k2: v for k2, v in style(e["strategy"]).items() if k2 == "color"} or \
                {"color": colors[k % len(colors)]}
            ax.bar(np.arange(len(tags)) + (k - (len(labels) - 1) / 2) * width, ys, width, label=label,
                   hatch="//" if label != e["strategy"] else None, **st)
        ax.set_yscale("log")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xticks(range(len(tags)), tags)
        ax.set_ylabel("median ratio to the best (terminal SSE)")
        ax.set_title(f"ratio to the best by scenario family: {title}")
        ax.grid(alpha=0.3, axis="y", which="both")
        ax.legend(fontsize=7, ncol=2)
        paths.append(save_png(fig, out_dir / "suite_families.png"))
    return paths
