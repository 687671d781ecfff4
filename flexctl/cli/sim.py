"""Simulation commands: ``simulate``, ``compare``, ``noise``, ``disturb``.

Thin by design: parse, call the use case in :mod:`flexctl.experiments`, write
with :mod:`flexctl.io`, render. Heavy modules are imported inside the commands so
that ``flexctl --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import (ConfigArg, ExecutorName, ExecutorOpt, OutOpt, OverwriteOpt, ResumeOpt, SchedulerOpt,
                                SetOpt, WorkersOpt, compile_notice, fmt, load, multi_run, progress_bar, resolve_out,
                                shown_text, table)
from flexctl.errors import InputError
from flexctl.experiments.strategies import strategy_specs

_NAMES = ", ".join(f"{s.name} ({s.summary})" for s in strategy_specs())
StrategiesOpt = typer.Option(
    None, "--strategies", show_default=False,
    help=f"Comma-separated strategies to run (default: the config's compare.strategies). Registered: {_NAMES}.")
BaselineOpt = typer.Option(None, "--baseline", show_default=False,
                           help="Strategy the improvements are measured against (default: compare.baseline, pd).")
QuietOpt = typer.Option(False, "--quiet", "-q", help="No progress bar or table.")


def _split(text: str | None) -> list[str] | None:
    return None if text is None else [t.strip() for t in text.split(",") if t.strip()]


def _executor(kind: ExecutorName, workers: int | None, scheduler: str | None):
    """The checked executor choice (a missing Dask or a bad scheduler exits 2 before any run)."""
    from flexctl.experiments.executor import ExecutorSpec, check_executor

    spec = ExecutorSpec(kind.value, workers, scheduler)
    check_executor(spec)
    return spec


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
    strategy: str = typer.Option("pd", "--strategy", "-s", help=f"Strategy to run. Registered: {_NAMES}."),
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    quiet: bool = QuietOpt,
) -> None:
    """Simulate one strategy on the flexible-joint arm; write timeseries.csv and summary.json."""
    from flexctl.experiments.runs import make_strategy, run_strategy
    from flexctl.experiments.scenario import scenario_from_config
    from flexctl.experiments.strategies import check_strategy_names
    from flexctl.io.results import Manifest, staged_run_dir
    from flexctl.io.runs import write_sim_run

    check_strategy_names([strategy], "--strategy")
    cfg = load(config, sets)
    compile_notice()
    folder = resolve_out(out, "simulate")
    man = Manifest.for_config("simulate", cfg, extra={"strategy": strategy})
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        sc = scenario_from_config(cfg)
        strat = make_strategy(strategy, sc)
        with progress_bar(f"simulate {strategy}", sc.settings.k_max, enabled=not quiet) as upd:
            res = run_strategy(sc, strat, progress=upd)
        write_sim_run(stage, res, {"scenario": sc.describe()})
        man.finish().write(stage)
    if not quiet:
        _render_summary(res)
    typer.echo(f"results in {shown_text(str(folder))}")


def _render_comparison(title: str, cmp, spread: dict | None = None) -> None:
    """One row per strategy: terminal SSE, its improvement over the baseline, the worst joint."""
    rows = []
    for name in cmp.strategies:
        sc = cmp.scores[name]
        j = max(range(len(sc.joint_sse_deg2)), key=lambda i: sc.joint_sse_deg2[i])
        imp = "baseline" if name == cmp.baseline else f"{cmp.improvement(name)['terminal']:.3f} %"
        row = [name, sc.terminal_sse_mm2, imp, f"{fmt(sc.joint_sse_deg2[j])} (joint {j + 1})"]
        if spread is not None:
            sp = spread[name]["terminal_sse_mm2"]
            row.insert(2, f"{fmt(sp['min'])} .. {fmt(sp['max'])}")
        rows.append(row)
    cols = ["strategy", "terminal SSE (mm^2)", f"vs {cmp.baseline}", "worst joint SSE (deg^2)"]
    if spread is not None:
        cols.insert(2, "min .. max")
    console.print(table(title, cols, rows,
                        caption="link angles q; terminal point = wrist centre; every joint and the paper's "
                                "Table 6 in compare.json / compare.csv"))


def _run_all(label: str, names: list[str], k_max: int, quiet: bool, fn):
    """Run ``fn(progress)`` with one bar over every strategy's samples."""
    offset = {name: i * k_max for i, name in enumerate(names)}
    total = len(names) * k_max
    with progress_bar(label, total, enabled=not quiet) as upd:
        return fn(lambda name, k, K: upd(offset[name] + k, total))


@app.command()
def compare(
    config: Path = ConfigArg,
    strategies: str = StrategiesOpt,
    baseline: str = BaselineOpt,
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    sweep: bool = typer.Option(True, "--sweep/--no-sweep",
                               help="Also repeat the comparison over the PD bandwidths of `sweep.w_rad_s`."),
    executor: ExecutorName = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    resume: bool = ResumeOpt,
    quiet: bool = QuietOpt,
) -> None:
    """Strategies on the same scenario: SSE table against a baseline (paper Table 6) and a PD-gain sweep.

    Each strategy's run and each bandwidth of the sweep is kept as it finishes: after Ctrl-C
    or SIGTERM the folder holds them (manifest status interrupted) and --resume runs the rest.
    """
    from flexctl.experiments.compare import compare as compare_runs
    from flexctl.experiments.compare import pd_sweep, select_strategies
    from flexctl.experiments.scenario import resolve_target, build_scenario
    from flexctl.io.results import Manifest, write_csv, write_json
    from flexctl.io.runs import write_comparison, write_sim_run

    cfg = load(config, sets)
    compile_notice()
    names, base = select_strategies(cfg, _split(strategies), baseline)
    spec = _executor(executor, workers, scheduler)
    man = Manifest.for_config("compare", cfg, extra={"strategies": names, "baseline": base})
    with multi_run(out, man, overwrite=overwrite, resume=resume,
                   identity={"strategies": names, "baseline": base, "sweep": sweep}) as run:
        stage = run.stage
        tgt = resolve_target(cfg)
        sc = build_scenario(cfg, **tgt)
        cmp, _ = _run_all("compare", names, sc.settings.k_max, quiet,
                          lambda cb: compare_runs(sc, names, base, progress=cb, log=run.journal, part="nominal",
                                                  on_run=lambda n, r: write_sim_run(stage / n, r, {"scenario": sc.describe()})))
        write_comparison(stage, cmp, sc.describe())
        if sweep:
            with progress_bar("PD-gain sweep", len(cfg.sweep.w_rad_s), enabled=not quiet) as upd:
                sw = pd_sweep(cfg, tgt.get("target"), tgt.get("target_source"), workers=workers,
                              strategies=names, baseline=base, executor=spec, progress=upd, log=run.journal)
            write_json(stage / "sweep" / "sweep.json", sw.to_dict())
            write_csv(stage / "sweep" / "sweep.csv", *sw.rows())
        folder = run.out
    if not quiet:
        _render_comparison("nominal case", cmp)
        if sweep:
            h, r = sw.rows()
            console.print(table(f"PD-gain sweep (improvement over {base})", h[:4], [x[:4] for x in r]))
    typer.echo(f"results in {shown_text(str(folder))}")


@app.command()
def noise(
    config: Path = ConfigArg,
    seeds: int = typer.Option(None, "--seeds", min=1, help="Number of seeds (default cases.noise.seeds)."),
    strategies: str = StrategiesOpt,
    baseline: str = BaselineOpt,
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    executor: ExecutorName = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    resume: bool = ResumeOpt,
    quiet: bool = QuietOpt,
) -> None:
    """Case 1: uniform noise on every measured angle, every strategy over several seeds.

    Each seed is kept as it finishes: after Ctrl-C or SIGTERM the folder holds the finished
    seeds (manifest status interrupted) and --resume runs the rest.
    """
    from flexctl.experiments.compare import noise_study, select_strategies
    from flexctl.experiments.scenario import resolve_target, build_scenario
    from flexctl.io.results import Manifest, write_csv, write_json
    from flexctl.io.runs import write_sim_run

    cfg = load(config, sets)
    compile_notice()
    names, base = select_strategies(cfg, _split(strategies), baseline)
    spec = _executor(executor, workers, scheduler)
    n = seeds or cfg.cases.noise.seeds
    man = Manifest.for_config("noise", cfg, seed=cfg.cases.noise.seed,
                              extra={"seeds": n, "strategies": names, "baseline": base})
    with multi_run(out, man, overwrite=overwrite, resume=resume,
                   identity={"seeds": n, "strategies": names, "baseline": base}) as run:
        stage = run.stage
        tgt = resolve_target(cfg)
        sc = build_scenario(cfg, **tgt)

        def write_first(runs: dict) -> None:  # the first seed's runs, for the figures, as soon as they finish
            for name, res in runs.items():
                write_sim_run(stage / f"seed{cfg.cases.noise.seed}" / name, res, {"scenario": sc.describe()})

        with progress_bar("noise seeds", n, enabled=not quiet) as upd:
            study, _ = noise_study(cfg, tgt.get("target"), tgt.get("target_source"), seeds=n,
                                   workers=workers, strategies=names, baseline=base, executor=spec,
                                   progress=upd, log=run.journal, on_first=write_first)
        write_json(stage / "compare.json", {**study.to_dict(), "scenario": sc.describe()})
        write_csv(stage / "compare.csv", *study.mean_table().rows())
        write_csv(stage / "seeds.csv", *study.rows())
        folder = run.out
    if not quiet:
        _render_comparison(f"Case 1, noise: mean over {n} seeds", study.mean_table(), study.spread())
    typer.echo(f"results in {shown_text(str(folder))}")


@app.command()
def disturb(
    config: Path = ConfigArg,
    case: str = typer.Option(None, "--case", show_default=False,
                             help="Comma-separated cases to apply together (default: the config's cases.apply, "
                                  "the paper's Case 2 'disturbance'): disturbance, noise, external_torque, "
                                  "state_step, payload, encoder, compute_delay (docs/control.md)."),
    strategies: str = StrategiesOpt,
    baseline: str = BaselineOpt,
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    resume: bool = ResumeOpt,
    quiet: bool = QuietOpt,
) -> None:
    """Robustness cases: measurement offset (paper Case 2, default), physical torques, state steps, payload, sensing, delay.

    Each strategy's run is kept as it finishes: after Ctrl-C or SIGTERM the folder holds
    them (manifest status interrupted) and --resume runs the rest.
    """
    from flexctl.experiments.cases import case_setup, with_sensor
    from flexctl.experiments.compare import compare as compare_runs
    from flexctl.experiments.compare import select_strategies
    from flexctl.experiments.scenario import scenario_from_config
    from flexctl.io.results import Manifest
    from flexctl.io.runs import write_comparison, write_sim_run

    cfg = load(config, sets)
    compile_notice()
    names, base = select_strategies(cfg, _split(strategies), baseline)
    sc = scenario_from_config(cfg)
    setup = case_setup(cfg, _split(case), sc.model.n)
    sc = with_sensor(sc, setup)
    man = Manifest.for_config("disturb", cfg, extra={"strategies": names, "baseline": base,
                                                     "cases": list(setup.names)})
    with multi_run(out, man, overwrite=overwrite, resume=resume,
                   identity={"strategies": names, "baseline": base, "cases": list(setup.names)}) as run:
        stage = run.stage
        cmp, _ = _run_all("disturb", names, sc.settings.k_max, quiet,
                          lambda cb: compare_runs(sc, names, base, setup.corruption, setup.describe(), cb,
                                                  conditions=setup.conditions, log=run.journal,
                                                  on_run=lambda n, r: write_sim_run(stage / n, r, {"scenario": sc.describe()})))
        write_comparison(stage, cmp, sc.describe())
        folder = run.out
    if not quiet:
        _render_comparison(f"cases: {', '.join(setup.names)}", cmp)
    typer.echo(f"results in {shown_text(str(folder))}")


@app.command()
def plot(
    run_dir: Path = typer.Argument(..., help="A result folder written by flexctl (simulate, compare, noise, ...)."),
    out: Path = typer.Option(None, "--out", "-o", help="Where to put the PNGs (default RUN_DIR/figures)."),
) -> None:
    """Draw the figures of a result folder (terminal trajectories, joint angles, sweep).

    Every kind of result folder flexctl writes (simulate, compare, noise, disturb, plan,
    sweep, robust, hw). A file already there that flexctl did not write is never replaced:
    the figure goes beside it (NAME.flexctl.png) and the message says so. The figures
    written into RUN_DIR are added to its manifest.json.
    """
    from flexctl.io.plotting import plot_result_folder  # matplotlib import is slow

    if not run_dir.is_dir():
        raise InputError(f"RUN_DIR: {shown_text(str(run_dir))} is not a folder")
    outcome = plot_result_folder(run_dir, out)
    for p in outcome.paths:
        console.print(shown_text(str(p)))
    for wanted, written in outcome.beside:
        say(f"note: {shown_text(str(wanted))} is not a file flexctl wrote; kept it and wrote {shown_text(str(written))}",
            err=True)
