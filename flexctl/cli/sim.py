"""Simulation commands: ``simulate`` (more in later layers)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from flexctl.cli.app import app, console
from flexctl.cli.targets import resolve_target
from flexctl.cli.common import ConfigArg, OutOpt, OverwriteOpt, fmt, load, progress_bar, resolve_out, table
from flexctl.experiments.scenario import build_scenario
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.io.results import Manifest, staged_run_dir
from flexctl.io.runs import write_sim_run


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
