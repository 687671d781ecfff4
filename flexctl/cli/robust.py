"""``flexctl robust``: Monte-Carlo over the plant parameters of the ``robust:`` section."""

from __future__ import annotations

from pathlib import Path

import typer

from flexctl.cli.app import app, console
from flexctl.cli.common import (ConfigArg, ExecutorName, ExecutorOpt, OutOpt, OverwriteOpt, ResumeOpt, SchedulerOpt,
                                SetOpt, WorkersOpt, compile_notice, fmt, load, multi_run, progress_bar, shown_text,
                                table)


@app.command()
def robust(
    config: Path = ConfigArg,
    samples: int = typer.Option(None, "--samples", "-n", min=1, help="Number of draws (default robust.samples)."),
    seed: int = typer.Option(None, "--seed", min=0, help="Root seed (default robust.seed)."),
    strategies: str = typer.Option(None, "--strategies", show_default=False,
                                   help="Comma-separated strategies (default: the config's compare.strategies)."),
    executor: ExecutorName = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    resume: bool = ResumeOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar or table."),
) -> None:
    """Monte-Carlo over the simulated arm (robust: distributions of plant: parameters); every strategy sees the same draws.

    Each draw is kept as it finishes: after Ctrl-C or SIGTERM the folder holds the finished
    draws (manifest status interrupted) and --resume runs the rest.
    """
    from flexctl.experiments.executor import ExecutorSpec, check_executor
    from flexctl.experiments.robust import robust_study
    from flexctl.experiments.strategies import check_strategy_names
    from flexctl.io.results import Manifest
    from flexctl.io.robust import write_robust

    cfg = load(config, sets)
    compile_notice()
    given = None if strategies is None else [t.strip() for t in strategies.split(",") if t.strip()]
    names = check_strategy_names(given if given is not None else list(cfg.compare.strategies),
                                 "--strategies" if given is not None else "compare.strategies")
    spec = ExecutorSpec(executor.value, workers, scheduler)
    check_executor(spec)
    if not cfg.robust.parameters.items():
        console.print("note: robust.parameters is empty; every draw is the configured plant")
    n = samples or cfg.robust.samples
    used_seed = cfg.robust.seed if seed is None else seed
    man = Manifest("robust", cfg.resolved(), str(config), seed=used_seed,
                   extra={"samples": n, "strategies": names, **spec.describe(), "overrides": list(sets or [])})
    with multi_run(out, man, overwrite=overwrite, resume=resume,
                   identity={"samples": n, "seed": used_seed, "strategies": names}) as run:
        with progress_bar("robust", n * len(names), enabled=not quiet) as upd:
            study = robust_study(str(config), tuple(sets or ()), samples=n, seed=used_seed, strategies=names,
                                 executor=spec, progress=upd, log=run.journal)
        write_robust(run.stage, study)
        folder = run.out
    if not quiet:
        summ = study.summary()
        rows = []
        for s in names:
            t = summ[s]["terminal_sse_mm2"] or {}
            rows.append([s, summ[s]["finished"], summ[s]["diverged"] + summ[s]["solver_failed"],
                         fmt(t.get("median")), fmt(t.get("p90")), fmt(t.get("max"))])
        console.print(table(f"terminal SSE (mm^2) over {n} draws, seed {used_seed}",
                            ["strategy", "finished", "diverged", "median", "p90", "max"], rows,
                            caption=f"most influential parameter: {study.most_influential() or '-'}"))
    console.print(f"results in {shown_text(str(folder))}")
