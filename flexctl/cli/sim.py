"""Simulation commands: ``simulate``, ``compare``, ``noise``, ``disturb``."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from flexctl.cli.app import app, console
from flexctl.cli.common import ConfigArg, OutOpt, OverwriteOpt, fmt, load, progress_bar, resolve_out, table
from flexctl.errors import InputError
from flexctl.experiments.scenario import build_scenario, resolve_target
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.compare import compare as compare_runs
from flexctl.experiments.compare import disturbance_case, noise_study, pd_sweep
from flexctl.io.results import Manifest, staged_run_dir, write_csv, write_json
from flexctl.io.runs import write_comparison, write_sim_run


class StrategyName(str, Enum):
    pd = "pd"
    hierarchical = "hierarchical"


def _render_summary(res) -> None:
    m = res.metrics
    n = len(m["joint_sse_deg2"])
    rows = [["terminal (mm^2)", m["terminal_sse_mm2"], m["terminal_sse_motor_mm2"]]]
    rows += [[f"joint {i + 1} (deg^2)", m["joint_sse_deg2"][i], m["joint_sse_motor_deg2"][i]] for i in range(n)]
    console.print(table(f"{res.strategy}: SSE over {m['samples']} samples",
                        ["", "link angles q", "motor angles theta"], rows,
                        caption=f"wall {res.wall_time_s:.2f} s, {fmt(res.realtime_factor)}x real time"))


@app.command()
def simulate(
    config: Path = ConfigArg,
    strategy: StrategyName = typer.Option(StrategyName.pd, "--strategy", "-s",
                                          help="pd: set point = target; hierarchical: MPC set points."),
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar or table."),
) -> None:
    """Simulate one strategy on the flexible-joint arm; write timeseries.csv and summary.json."""
    cfg = load(config)
    folder = resolve_out(out, "simulate")
    man = Manifest("simulate", cfg.resolved(), str(config), extra={"strategy": strategy.value})
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        sc = build_scenario(cfg, **resolve_target(cfg))
        strat = make_strategy(strategy.value, sc)
        with progress_bar(f"simulate {strategy.value}", sc.settings.k_max, enabled=not quiet) as upd:
            res = run_strategy(sc, strat, progress=upd)
        write_sim_run(stage, res, {"scenario": sc.describe()})
        man.finish().write(stage)
    if not quiet:
        _render_summary(res)
    console.print(f"results in {folder}")


def _render_comparison(title: str, table_obj, spread: dict | None = None) -> None:
    d = table_obj.to_dict()
    n = len(d["pd"]["joint_sse_deg2"])
    paper6 = d["paper_table6"]
    rows = [["terminal (mm^2)", d["pd"]["terminal_sse_mm2"], d["hierarchical"]["terminal_sse_mm2"],
             f"{d['improvement_pct']['terminal']:.3f} %", f"{paper6['improvement_pct']['terminal']:.2f} %"]]
    for i in range(n):
        rows.append([f"joint {i + 1} (deg^2)", d["pd"]["joint_sse_deg2"][i], d["hierarchical"]["joint_sse_deg2"][i],
                     f"{d['improvement_pct']['joints'][i]:.3f} %", f"{paper6['improvement_pct']['joints'][i]:.2f} %"])
    caption = "paper Table 6 units unstated; ours: link angles q, wrist-centre terminal point"
    if spread is not None:
        imp = spread["improvement_terminal_pct"]
        caption += (f"; terminal improvement over seeds: min {imp['min']:.2f} %, "
                    f"mean {imp['mean']:.2f} %, max {imp['max']:.2f} %")
    console.print(table(title, ["", "PD SSE", "hierarchical SSE", "improvement", "paper"], rows, caption=caption))


def _write_comparison(stage: Path, table_obj, runs: dict | None, sc) -> None:
    write_comparison(stage, table_obj, sc.describe())
    for name, res in (runs or {}).items():
        write_sim_run(stage / name, res, {"scenario": sc.describe()})


@app.command()
def compare(
    config: Path = ConfigArg,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    sweep: bool = typer.Option(True, "--sweep/--no-sweep",
                               help="Also repeat the comparison over the PD bandwidths of `sweep.w_rad_s`."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """PD vs hierarchical on the same scenario: SSE table (paper Table 6) and a PD-gain sweep."""
    cfg = load(config)
    folder = resolve_out(out, "compare")
    man = Manifest("compare", cfg.resolved(), str(config))
    tgt = resolve_target(cfg)
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        sc = build_scenario(cfg, **tgt)
        with progress_bar("compare", 2 * sc.settings.k_max, enabled=not quiet) as upd:
            offset = {"pd": 0, "hierarchical": sc.settings.k_max}
            table_obj, runs = compare_runs(sc, progress=lambda name, k, K: upd(offset[name] + k, 2 * K))
        _write_comparison(stage, table_obj, runs, sc)
        if sweep:
            with progress_bar("PD-gain sweep", 1, enabled=not quiet) as upd:
                sw = pd_sweep(cfg, tgt.get("target"), tgt.get("target_source"))
                upd(1, 1)
            write_json(stage / "sweep" / "sweep.json", sw.to_dict())
            h, r = sw.rows()
            write_csv(stage / "sweep" / "sweep.csv", h, r)
        man.finish().write(stage)
    if not quiet:
        _render_comparison("PD vs hierarchical (nominal)", table_obj)
        if sweep:
            h, r = sw.rows()
            console.print(table("PD-gain sweep (same MPC)", ["w (rad/s)", "PD terminal", "hier terminal",
                                                             "improvement %"], [x[:4] for x in r]))
    console.print(f"results in {folder}")


@app.command()
def noise(
    config: Path = ConfigArg,
    seeds: int = typer.Option(None, "--seeds", min=1, help="Number of seeds (default cases.noise.seeds)."),
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    workers: int = typer.Option(None, "--workers", min=1, help="Parallel processes (default: CPU count)."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Case 1: uniform noise on every measured angle, PD vs hierarchical over several seeds."""
    cfg = load(config)
    folder = resolve_out(out, "noise")
    tgt = resolve_target(cfg)
    n = seeds or cfg.cases.noise.seeds
    man = Manifest("noise", cfg.resolved(), str(config), seed=cfg.cases.noise.seed, extra={"seeds": n})
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        sc = build_scenario(cfg, **tgt)
        with progress_bar("noise seeds", n, enabled=not quiet) as upd:
            study, first = noise_study(cfg, tgt.get("target"), tgt.get("target_source"), seeds=n,
                                       workers=workers, progress=upd)
        write_json(stage / "compare.json", {**study.to_dict(), "scenario": sc.describe()})
        header, rows = study.mean_table().rows()
        write_csv(stage / "compare.csv", header, rows)
        per_seed = [[s, t.pd["terminal_sse_mm2"], t.hierarchical["terminal_sse_mm2"], t.improvement["terminal"],
                     *t.improvement["joints"]] for s, t in zip(study.seeds, study.tables)]
        write_csv(stage / "seeds.csv", ["seed", "pd_terminal_sse_mm2", "hierarchical_terminal_sse_mm2",
                                        "improvement_terminal_pct",
                                        *[f"improvement_joint{i + 1}_pct" for i in range(sc.model.n)]], per_seed)
        for name, res in (first or {}).items():
            write_sim_run(stage / f"seed{study.seeds[0]}" / name, res, {"scenario": sc.describe()})
        man.finish().write(stage)
    if not quiet:
        _render_comparison(f"Case 1, noise: mean over {n} seeds", study.mean_table(), study.spread())
    console.print(f"results in {folder}")


@app.command()
def disturb(
    config: Path = ConfigArg,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Case 2: a constant offset on the measured angles for a window (cases.disturbance)."""
    cfg = load(config)
    folder = resolve_out(out, "disturb")
    man = Manifest("disturb", cfg.resolved(), str(config))
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        sc = build_scenario(cfg, **resolve_target(cfg))
        with progress_bar("disturb", 2 * sc.settings.k_max, enabled=not quiet) as upd:
            offset = {"pd": 0, "hierarchical": sc.settings.k_max}
            table_obj, runs = disturbance_case(sc, cfg.cases.disturbance,
                                               progress=lambda name, k, K: upd(offset[name] + k, 2 * K))
        _write_comparison(stage, table_obj, runs, sc)
        man.finish().write(stage)
    if not quiet:
        _render_comparison("Case 2, disturbance", table_obj)
    console.print(f"results in {folder}")


@app.command()
def plot(
    run_dir: Path = typer.Argument(..., help="A result folder written by flexctl (simulate, compare, noise, ...)."),
    out: Path = typer.Option(None, "--out", "-o", help="Where to put the PNGs (default RUN_DIR/figures)."),
) -> None:
    """Draw the figures of a result folder (terminal trajectories, joint angles, sweep)."""
    from flexctl.io.figures import plot_run_dir  # noqa: PLC0415 - matplotlib import is slow

    if not run_dir.is_dir():
        raise InputError(f"RUN_DIR: {run_dir} is not a folder")
    paths = plot_run_dir(run_dir, out)
    if not paths:
        raise InputError(f"RUN_DIR: {run_dir} holds nothing flexctl can plot (no timeseries.csv, "
                         "pd/ and hierarchical/ runs, or sweep/)")
    for p in paths:
        console.print(str(p))
