"""Files and figures of ``flexctl robust``: robust.json, samples.csv and two PNGs (matplotlib loaded lazily)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexctl.io.results import write_csv, write_json

__all__ = ["write_robust", "read_robust", "plot_robust", "write_robustness_study"]


def write_robust(folder: Path, study, extra: dict | None = None, figures: bool = True) -> list[Path]:
    """Write ``robust.json`` (summary), ``samples.csv`` (one row per draw and strategy) and the figures."""
    folder = Path(folder)
    paths = [write_json(folder / "robust.json", {**study.to_dict(), **(extra or {})})]
    header, rows = study.table()
    paths.append(write_csv(folder / "samples.csv", header, rows))
    if figures:
        paths += plot_robust(study, folder / "figures")
    return paths


def read_robust(folder: Path):
    """The :class:`~flexctl.experiments.robust.RobustStudy` of a ``flexctl robust`` folder (robust.json +
    samples.csv), for its figures; the drawn parameters are the columns of samples.csv."""
    import json

    from flexctl.experiments.robust import RobustStudy
    from flexctl.io.results import read_csv_text

    folder = Path(folder)
    d = json.loads((folder / "robust.json").read_text(encoding="utf-8"))
    header, cells = read_csv_text(folder / "samples.csv")
    i_sse = header.index("terminal_sse_mm2")
    columns = header[3:i_sse]
    joints = [h for h in header if h.startswith("joint") and h.endswith("_sse_deg2")]

    def num(x: str) -> float:
        return float(x) if x not in ("", None) else float("nan")

    rows = []
    for c in cells:
        r = dict(zip(header, c))
        row = {"draw": int(r["draw"]), "strategy": r["strategy"], "status": r["status"],
               "params": {k: num(r[k]) for k in columns}}
        if r["status"] == "ok":
            row.update(terminal_sse_mm2=num(r["terminal_sse_mm2"]), joint_sse_deg2=[num(r[j]) for j in joints])
        rows.append(row)
    return RobustStudy(list(d["strategies"]), columns, rows, d["seed"], d["samples"], d.get("distributions", {}),
                       list(d.get("cases", [])), d.get("diverged_above_mm"))


def write_robustness_study(folder: Path, study, figures: bool = True) -> list[Path]:
    """The report study: ``robustness.json``, ``robustness.csv`` and the Monte-Carlo under ``monte_carlo/``."""
    folder = Path(folder)
    header, rows = study.rows()
    return [write_json(folder / "robustness.json", study.to_dict()),
            write_csv(folder / "robustness.csv", header, rows),
            *write_robust(folder / "monte_carlo", study.monte_carlo, figures=figures)]


def plot_robust(study, out_dir: Path) -> list[Path]:
    """Terminal SSE per strategy (box + strip plot, log scale) and SSE against the most influential parameter.

    Diverged runs are drawn as crosses above the finished ones and counted in the labels.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexctl.io.figures import save_png

    out_dir = Path(out_dir)
    rows = study.rows
    finished = {s: np.array([r["terminal_sse_mm2"] for r in rows if r["strategy"] == s and r["status"] == "ok"])
                for s in study.strategies}
    failed = {s: sum(r["strategy"] == s and r["status"] != "ok" for r in rows) for s in study.strategies}
    top = max([float(v.max()) for v in finished.values() if v.size] + [1.0]) * 3
    paths = []

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    data = [finished[s] if finished[s].size else np.array([np.nan]) for s in study.strategies]
    ax.boxplot(data, showfliers=False)
    for i, s in enumerate(study.strategies):
        v = finished[s]
        jitter = np.linspace(-0.15, 0.15, v.size) if v.size > 1 else np.zeros(v.size)
        ax.plot(np.full(v.size, i + 1.0) + jitter, v, "o", ms=3, alpha=0.6)
        if failed[s]:
            ax.plot([i + 1], [top], "x", color="tab:red", ms=9)
    ax.set_xticks(range(1, len(study.strategies) + 1),
                  [f"{s}\n({failed[s]} diverged)" if failed[s] else s for s in study.strategies])
    ax.set_yscale("log")
    ax.set_ylabel("terminal SSE (mm$^2$)")
    ax.set_title(f"Monte-Carlo over the plant: {study.samples} draws, seed {study.seed}")
    paths.append(save_png(fig, out_dir / "robust_sse.png"))

    col = study.most_influential()
    if col is not None:
        c = study.columns.index(col)
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for s in study.strategies:
            mine = [r for r in rows if r["strategy"] == s]
            x = np.array([_param(r["params"], c) for r in mine])
            y = np.array([r["terminal_sse_mm2"] if r["status"] == "ok" else np.nan for r in mine])
            ok = np.isfinite(y)
            line, = ax.plot(x[ok], y[ok], "o", ms=4, label=s)
            if (~ok).any():
                ax.plot(x[~ok], np.full((~ok).sum(), top), "x", color=line.get_color(), ms=8)
        ax.set_yscale("log")
        ax.set_xlabel(col)
        ax.set_ylabel("terminal SSE (mm$^2$); x = diverged")
        ax.set_title(f"SSE against the most influential parameter ({col})")
        ax.legend()
        paths.append(save_png(fig, out_dir / "robust_sse_vs_parameter.png"))
    return paths


def _param(params: dict, c: int) -> float:
    flat: list[float] = []
    for v in params.values():
        flat += list(v) if isinstance(v, list) else [v]
    return flat[c]
