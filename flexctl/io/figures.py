"""Figures (matplotlib, headless): the paper's Figures 3-18 and 20-22 plus sweep and convergence plots.

Every function takes arrays or run folders and writes one PNG atomically; axes
carry units. ``plot_run_dir`` draws whatever a result folder holds.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from flexctl.io.results import atomic_write_bytes, read_csv_columns

__all__ = ["plot_servo_fit", "plot_plan_curves", "plot_terminal", "plot_joint_angles", "plot_sweep",
           "plot_convergence", "plot_bench_joints", "plot_run_dir", "plot_seed_spread", "case_window", "STYLE", "style"]

STYLE = {"target": dict(color="k", lw=1.6, ls="--", label="target"),
         "pd": dict(color="tab:red", lw=1.3, label="PD"),
         "pd-gravity": dict(color="tab:orange", lw=1.3, label="PD + gravity"),
         "feedforward": dict(color="tab:green", lw=1.3, label="PD + flatness feed-forward"),
         "hierarchical": dict(color="tab:blue", lw=1.3, label="hierarchical (MPC + PD)")}
JOINT_COLORS = plt.cm.tab10(np.arange(10))
_EXTRA_COLORS = plt.cm.Dark2(np.arange(8))


def style(name: str) -> dict:
    """Line style of a strategy (registered strategies without a style get one from a palette)."""
    if name in STYLE:
        return STYLE[name]
    return dict(color=_EXTRA_COLORS[sum(map(ord, name)) % len(_EXTRA_COLORS)], lw=1.3, label=name)


def save_png(fig, path: Path) -> Path:
    """Write ``fig`` as a PNG atomically and close it."""
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})  # byte-stable PNGs
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _ts(folder: Path) -> dict[str, np.ndarray]:
    return read_csv_columns(Path(folder) / "timeseries.csv")


def plot_plan_curves(t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, label: str,
                     v_max: float | np.ndarray | None, out_dir: Path, numbers: Sequence[int] = (3, 4, 5),
                     junctions: Sequence[float] = ()) -> list[Path]:
    """Joint position, velocity and acceleration of a plan (paper Figures 3-5 / 6-8)."""
    paths = []
    for num, (arr, name, unit) in zip(numbers, ((q, "position", "deg"), (qd, "velocity", "rad/s"),
                                                (qdd, "acceleration", "rad/s^2"))):
        fig, ax = plt.subplots(figsize=(7, 4))
        vals = np.degrees(arr) if unit == "deg" else arr
        for j in range(arr.shape[1]):
            ax.plot(t, vals[:, j], color=JOINT_COLORS[j], label=f"joint {j + 1}")
        if name == "velocity" and v_max is not None:
            vm = float(np.max(v_max))
            ax.axhline(vm, color="k", ls=":", lw=1.2, label=f"V_max = {vm:g} rad/s")
            ax.axhline(-vm, color="k", ls=":", lw=1.2)
        for tj in junctions:
            ax.axvline(tj, color="0.7", lw=0.8)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"joint {name} ({unit})")
        ax.set_title(f"Fig. {num}: joint {name}, {label}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="best")
        paths.append(save_png(fig, out_dir / f"fig{num:02d}_{label.split()[0].lower()}_{name}.png"))
    return paths


def case_window(case: dict | None) -> tuple[float, float] | None:
    """The time window ``(start_s, end_s)`` of a case description, if it has one (searched recursively)."""
    if not isinstance(case, dict):
        return None
    if "start_s" in case and "duration_s" in case:
        return float(case["start_s"]), float(case["start_s"]) + float(case["duration_s"])
    for v in case.values():
        found = case_window(v) if isinstance(v, dict) else None
        if found is None and isinstance(v, list):
            found = next((w for w in map(case_window, v) if w is not None), None)
        if found is not None:
            return found
    return None


def _shade(ax, window: tuple[float, float] | None) -> None:
    if window is not None:
        ax.axvspan(*window, color="0.85", alpha=0.6, lw=0, label="case window")


def plot_terminal(runs: dict[str, Path], out_dir: Path, number_3d: int, number_xy: int | None,
                  title: str, window: tuple[float, float] | None = None) -> list[Path]:
    """Terminal (wrist-centre) trajectories, target vs strategies: 3-D and xy projection.

    ``window`` (s) is shaded on the error-over-time axes (a disturbance's duration).
    """
    data = {k: _ts(v) for k, v in runs.items()}
    first = next(iter(data.values()))
    paths = []
    fig = plt.figure(figsize=(6.5, 5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(first["target_x_mm"], first["target_y_mm"], first["target_z_mm"], **STYLE["target"])
    for k, ts in data.items():
        ax.plot(ts["x_mm"], ts["y_mm"], ts["z_mm"], **style(k))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"Fig. {number_3d}: {title}")
    ax.legend(fontsize=7)
    paths.append(save_png(fig, out_dir / f"fig{number_3d:02d}_terminal_3d.png"))
    if number_xy is not None:
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
        ax1.plot(first["target_x_mm"], first["target_y_mm"], **STYLE["target"])
        for k, ts in data.items():
            ax1.plot(ts["x_mm"], ts["y_mm"], **style(k))
        ax1.set_xlabel("x (mm)")
        ax1.set_ylabel("y (mm)")
        ax1.set_aspect("equal", adjustable="datalim")
        ax1.set_title(f"Fig. {number_xy}: {title}, xy plane")
        ax1.legend(fontsize=7)
        ax1.grid(alpha=0.3)
        for k, ts in data.items():
            err = np.sqrt(sum((ts[c] - ts["target_" + c]) ** 2 for c in ("x_mm", "y_mm", "z_mm")))
            ax2.semilogy(ts["t_s"], np.maximum(err, 1e-6), **style(k))
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("terminal error |p - p_d| (mm)")
        _shade(ax2, window)
        ax2.set_title("terminal tracking error (log scale)")
        ax2.grid(alpha=0.3, which="both")
        ax2.legend(fontsize=7)
        paths.append(save_png(fig, out_dir / f"fig{number_xy:02d}_terminal_xy.png"))
    return paths


def plot_joint_angles(runs: dict[str, Path], out_dir: Path, first_number: int = 11,
                      prefix: str = "", window: tuple[float, float] | None = None) -> list[Path]:
    """One figure per joint: target vs strategies, and the tracking error (paper Figures 11-16)."""
    data = {k: _ts(v) for k, v in runs.items()}
    first = next(iter(data.values()))
    n = sum(1 for c in first if c.startswith("q") and c.endswith("_rad"))
    paths = []
    for j in range(1, n + 1):
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True, height_ratios=[2, 1])
        ax1.plot(first["t_s"], np.degrees(first[f"target{j}_rad"]), **STYLE["target"])
        for k, ts in data.items():
            ax1.plot(ts["t_s"], np.degrees(ts[f"q{j}_rad"]), **style(k))
            ax2.plot(ts["t_s"], np.degrees(ts[f"q{j}_rad"] - ts[f"target{j}_rad"]), **style(k))
        ax1.set_ylabel(f"q{j} (deg)")
        ax1.set_title(f"Fig. {first_number + j - 1}: angle of joint {j}{prefix}")
        ax1.legend(fontsize=7)
        ax1.grid(alpha=0.3)
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("error (deg)")
        ax2.axhline(0, color="k", lw=0.6)
        _shade(ax2, window)
        ax2.grid(alpha=0.3)
        paths.append(save_png(fig, out_dir / f"fig{first_number + j - 1:02d}_joint{j}.png"))
    return paths


def plot_sweep(sweep: dict, out: Path) -> Path:
    """PD-gain sweep: terminal SSE of every strategy, and each one's improvement over the baseline."""
    w = np.array(sweep["w_rad_s"])
    base = sweep["baseline"]
    names = list(sweep["entries"][0]["strategies"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name in names:
        sse = [e["strategies"][name]["terminal_sse_mm2"] for e in sweep["entries"]]
        ax1.loglog(w, np.maximum(sse, 1e-12), "o-", **style(name))
        if name != base:
            ax2.semilogx(w, [e["strategies"][name]["improvement_pct"]["terminal"] for e in sweep["entries"]],
                         "o-", **style(name))
    for ax in (ax1, ax2):  # label the swept bandwidths themselves
        ax.set_xticks(w, [f"{x:g}" for x in w], minor=False)
        ax.set_xticks([], minor=True)
        ax.set_xlabel("PD bandwidth w (rad/s)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    ax1.set_ylabel("terminal SSE (mm^2)")
    ax1.set_title("PD-gain sweep: terminal SSE")
    ax2.set_ylabel(f"terminal improvement over {base} (%)")
    ax2.set_title(f"improvement over {base}")
    return save_png(fig, out)


def plot_convergence(histories: dict[str, list[list[float]]], optimum_s: float, out: Path) -> Path:
    """Gap of the best feasible total time to the exact optimum per generation/iteration (log scale)."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = {"GA, paper preset": "tab:green", "PSO, paper settings": "tab:purple", "GA, default": "tab:orange"}
    for (method, runs), color in zip(histories.items(), plt.cm.Dark2(np.arange(8))):
        for i, h in enumerate(runs):
            h = np.array([np.nan if x is None else x for x in h], dtype=float)
            gap = np.maximum(100.0 * (h - optimum_s) / optimum_s, 1e-10)
            ax.semilogy(np.arange(h.size), gap, color=colors.get(method, color), alpha=0.6, lw=1,
                        label=method if i == 0 else None)
    ax.axhline(0.1, color="k", ls=":", lw=1, label="0.1 %")
    ax.set_xlabel("generation / iteration")
    ax.set_ylabel("gap to the exact optimum (%)")
    ax.set_title(f"convergence (one line per seed), optimum {optimum_s:.4f} s")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save_png(fig, out)


def plot_bench_joints(logs: dict[str, Path], joints: Sequence[int], out_dir: Path,
                      first_number: int = 20) -> list[Path]:
    """Bench joint curves (paper Figures 20-22): target, PD and hierarchical from hw log CSVs."""
    data = {}
    for k, p in logs.items():
        data[k] = read_csv_columns(p)
    paths = []
    for num, j in enumerate(joints, start=first_number):
        fig, ax = plt.subplots(figsize=(7, 4))
        ref = next(iter(data.values()))
        ax.plot(ref["t_s"], ref[f"target{j}_deg"], **STYLE["target"])
        for k, d in data.items():
            ax.plot(d["t_s"], d[f"q{j}_est_deg"], **style(k))
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"joint {j} angle (deg)")
        ax.set_title(f"Fig. {num}: joint {j} position on the bench")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(save_png(fig, out_dir / f"fig{num:02d}_bench_joint{j}.png"))
    return paths


def plot_servo_fit(fit_csv: Path, out: Path) -> Path:
    """``hw identify``: measured against predicted joint angle per joint, from its ``fit.csv``."""
    cols = read_csv_columns(fit_csv)
    joints = sorted(int(k[1:-2]) for k in cols if k.startswith("t") and k.endswith("_s") and k[1:-2].isdigit())
    fig, axes = plt.subplots(len(joints), 1, figsize=(8, 2.6 * len(joints)), squeeze=False)
    for ax, j in zip(axes[:, 0], joints):
        t = cols[f"t{j}_s"]
        ax.plot(t, cols[f"command{j}_deg"], color="0.6", lw=1, label="command")
        ax.plot(t, cols[f"measured{j}_deg"], ".", ms=2, label="measured")
        ax.plot(t, cols[f"predicted{j}_deg"], lw=1, label="predicted (fitted model)")
        ax.set_ylabel(f"joint {j} (deg)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    return save_png(fig, out)


def plot_seed_spread(noise: dict, out: Path, title: str = "Case 1, noise") -> Path:
    """Terminal SSE of every strategy on every seed (one dot per seed, the mean as a bar), log scale."""
    names = list(noise["strategies"])
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, name in enumerate(names):
        vals = np.array([e["strategies"][name]["terminal_sse_mm2"] for e in noise["seeds"]])
        st = style(name)
        jitter = np.linspace(-0.15, 0.15, vals.size) if vals.size > 1 else np.zeros(1)
        ax.scatter(i + jitter, np.maximum(vals, 1e-12), color=st["color"], s=18, zorder=3)
        ax.hlines(np.mean(vals), i - 0.3, i + 0.3, color=st["color"], lw=2)
    ax.set_yscale("log")
    ax.set_xticks(range(len(names)), names, rotation=15)
    ax.set_ylabel("terminal SSE (mm^2)")
    ax.set_title(f"{title}: spread over {len(noise['seeds'])} seeds (bar = mean)")
    ax.grid(alpha=0.3, which="both", axis="y")
    return save_png(fig, out)


def _run_title(folder: Path, what: str) -> tuple[str, tuple[float, float] | None]:
    """A figure title naming the case and the config of a result folder, and the case's window."""
    case, cfg = None, None
    if (folder / "compare.json").exists():
        case = json.loads((folder / "compare.json").read_text()).get("case")
    if (folder / "manifest.json").exists():
        cfg = json.loads((folder / "manifest.json").read_text()).get("config_file")
    kind = None
    if isinstance(case, dict):
        kind = case.get("kind") or ", ".join(case.get("cases", [])) or None
    parts = [what] + ([kind] if kind else []) + ([Path(cfg).name] if cfg else [])
    return ", ".join(parts), case_window(case)


def plot_run_dir(folder: Path, out_dir: Path | None = None) -> list[Path]:
    """Draw the figures a result folder supports (simulate, compare, noise, disturb, plan, study)."""
    folder = Path(folder)
    out_dir = Path(out_dir or folder / "figures")
    paths: list[Path] = []
    if (folder / "timeseries.csv").exists():
        name = json.loads((folder / "summary.json").read_text()).get("strategy", "run") \
            if (folder / "summary.json").exists() else "run"
        runs = {name: folder}
        title, _ = _run_title(folder, f"terminal trajectory ({name})")
        paths += plot_terminal(runs, out_dir, 9, 10, title)
        paths += plot_joint_angles(runs, out_dir, prefix=f" ({name})")
    names = []
    if (folder / "compare.json").exists():
        names = list(json.loads((folder / "compare.json").read_text()).get("strategies", {}))
    pairs = [folder] + sorted(p for p in folder.glob("seed*") if p.is_dir())
    for base in pairs:
        runs = {n: base / n for n in names if (base / n / "timeseries.csv").exists()}
        if runs:
            sub = out_dir if base == folder else out_dir / base.name
            title, window = _run_title(folder, "terminal trajectories" + ("" if base == folder else f", {base.name}"))
            paths += plot_terminal(runs, sub, 9, 10, title, window)
            paths += plot_joint_angles(runs, sub, window=window)
    if (folder / "compare.json").exists():
        d = json.loads((folder / "compare.json").read_text())
        if d.get("seeds"):
            paths.append(plot_seed_spread(d, out_dir / "noise_seed_spread.png", _run_title(folder, "noise")[0]))
    if (folder / "sweep" / "sweep.json").exists():
        paths.append(plot_sweep(json.loads((folder / "sweep" / "sweep.json").read_text()),
                                out_dir / "pd_gain_sweep.png"))
    if (folder / "plan.json").exists() and (folder / "trajectory.csv").exists():
        d = json.loads((folder / "plan.json").read_text())
        cols = read_csv_columns(folder / "trajectory.csv")
        n = len(d["waypoints_rad"][0])
        q, qd, qdd = (np.column_stack([cols[f"{name}{i + 1}_{unit}"] for i in range(n)])
                      for name, unit in (("q", "rad"), ("qd", "rad_s"), ("qdd", "rad_s2")))
        paths += plot_plan_curves(cols["t_s"], q, qd, qdd,
                                  f"{d['method'].upper()} ({d['mode']} mode)", d["problem"]["v_max_rad_s"], out_dir,
                                  junctions=np.cumsum(d["times_s"])[:2])
    if (folder / "study.json").exists():
        d = json.loads((folder / "study.json").read_text())
        hist: dict[str, list] = {}
        for r in d["runs"]:
            hist.setdefault(r["label"], []).append(r["history_best_total_s"])
        paths.append(plot_convergence(hist, d["optimum"]["total_time_s"], out_dir / "convergence.png"))
    if (folder / "log.csv").exists() and (folder / "summary.json").exists():
        strat = json.loads((folder / "summary.json").read_text()).get("strategy", "hierarchical")
        paths += plot_bench_joints({strat: folder / "log.csv"}, (2, 3, 4),
                                   out_dir)
    return paths
