"""``flexctl sweep``: every strategy over a grid of config values, locally or on a Dask cluster."""

from __future__ import annotations

from pathlib import Path

import typer

from flexctl.cli.app import app, console, err_console, interrupt_reported
from flexctl.cli.common import (ConfigArg, ExecutorName, ExecutorOpt, OutOpt, OverwriteOpt, SchedulerOpt, SetOpt,
                                WorkersOpt, progress_bar, resolve_out, shown_text, table)
from flexctl.errors import InputError


@app.command()
def sweep(
    config: Path = ConfigArg,
    grid: list[str] = typer.Option(
        None, "--grid", "-g", show_default=False,
        help="A swept config value: KEY=V1,V2,... with a dotted KEY (as --set) and comma-separated YAML "
             "values (repeatable; every combination runs), e.g. --grid control.pd.w_rad_s=15,30,60. "
             "Added to the config's sweep.grid."),
    sets: list[str] = SetOpt,
    strategies: str = typer.Option(None, "--strategies",
                                   help="Comma-separated strategies (default: all, e.g. pd,hierarchical)."),
    seeds: int = typer.Option(1, "--seeds", min=1,
                              help="1: the nominal case; N > 1: Case 1 noise on seeds cases.noise.seed .. +N-1."),
    executor: ExecutorName = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    resume: bool = typer.Option(False, "--resume",
                                help="Continue the sweep in --out: skip the runs already in its sweep.csv."),
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar or table."),
) -> None:
    """Sweep config values: every grid point x strategy (x seed) -> sweep.csv, sweep.json, figures.

    Rows are appended to sweep.csv as runs finish; after an interruption, the same
    command with --resume runs only what is missing. A diverged or failed run is a
    row with that status and the reason.
    """
    from flexctl.config.schema import config_mapping  # keep `flexctl --help` fast
    from flexctl.experiments.executor import ExecutorSpec, check_executor
    from flexctl.experiments.sweep import plan_sweep, row_key, run_sweep, summarize
    from flexctl.io.results import Manifest
    from flexctl.io.sweep import (SWEEP_CSV, SweepTable, done_keys, open_sweep_dir, plot_sweep_study,
                                  read_sweep_csv, write_sweep_json)

    if resume and out is None:
        raise InputError("--resume needs --out: the folder of the sweep to continue")
    spec = ExecutorSpec(executor.value, workers, scheduler)
    names = [s.strip() for s in strategies.split(",")] if strategies else None
    plan = plan_sweep(config_mapping(config), grid or (), sets or (), strategies=names, seeds=seeds,
                      source_file=str(config))
    check_executor(spec)
    folder = resolve_out(out, "sweep")
    folder, old_rows = open_sweep_dir(folder, plan.header, resume=resume, overwrite=overwrite,
                                      config=plan.base)
    skip = done_keys(old_rows, plan.keys) & {t.row_key for t in plan.tasks}
    man = Manifest("sweep", plan.base, str(config),
                   extra={"sweep": plan.to_dict(), **spec.describe(), "set": list(sets or ()),
                          "status": "running", "resumed": resume})
    man.write(folder)
    n_todo = len(plan.tasks) - len(skip)
    if not quiet:
        console.print(f"{plan.n_points} points x {len(plan.strategies)} strategies x {len(plan.seeds)} seeds: "
                      f"{len(plan.tasks)} runs, {len(skip)} already done, {n_todo} to run on {spec.kind}")
    new = not resume
    try:
        with SweepTable(folder / SWEEP_CSV, plan.header, new=new) as tab, \
                progress_bar("sweep", n_todo, enabled=not quiet) as upd:
            run_sweep(plan, spec, skip=skip, on_row=lambda r: tab.append(plan.row_cells(r)), progress=upd)
    except BaseException as exc:  # Ctrl-C, an unreachable cluster, ...: the table so far stays valid
        stopped = isinstance(exc, KeyboardInterrupt)
        man.extra["status"] = "interrupted" if stopped else "failed"
        man.finish().write(folder)
        err_console.print(f"sweep {'interrupted' if stopped else 'stopped'}; the finished runs are in "
                          f"{shown_text(str(folder / SWEEP_CSV))}; the same command with --resume completes it")
        interrupt_reported()
        raise
    wanted = {t.row_key for t in plan.tasks}
    rows = [r for r in read_sweep_csv(folder / SWEEP_CSV)[1] if row_key(r, plan.keys) in wanted]
    summary = summarize(rows, plan.keys, plan.strategies, plan.grid)
    write_sweep_json(folder, {**plan.to_dict(), "summary": summary})
    plot_sweep_study(folder, rows, plan.value_texts(), plan.strategies)
    man.extra["status"] = "complete"
    man.finish().write(folder)
    if not quiet:
        _render(summary)
    errors = sum(e["status"]["error"] for e in summary["strategies"].values())
    if errors:
        err_console.print(f"warning: {errors} runs raised an unexpected error (status 'error' in {SWEEP_CSV}); "
                          "this is a bug in flexctl, please report it with the reason column")
    console.print(f"results in {shown_text(str(folder))}")


def short_keys(keys: list[str]) -> dict[str, str]:
    """Each dotted key by its shortest dotted suffix that no other key ends with (``w_rad_s`` for
    ``control.pd.w_rad_s``): a narrow table keeps the value and abbreviates the key."""
    out = {}
    for k in keys:
        parts = k.split(".")
        for n in range(1, len(parts) + 1):
            cand = ".".join(parts[-n:])
            if not any(o != k and (o == cand or o.endswith("." + cand)) for o in keys):
                break
        out[k] = cand
    return out


def _render(summary: dict) -> None:
    rows = []
    for s, e in summary["strategies"].items():
        st = e["status"]
        best = e.get("best")
        short = short_keys(list(best["point"])) if best else {}
        point = "\n".join(f"{short[k]}={v}" for k, v in best["point"].items()) if best else "-"
        rows.append([s, str(e["runs"]), str(st["ok"]), str(st["diverged"]), str(st["failed"] + st["error"]),
                     best["terminal_sse_mm2"] if best else None, point])
    console.print(table("sweep: terminal SSE (mm^2)", ["strategy", "runs", "ok", "diverged", "failed",
                                                        "best SSE", "best point"], rows,
                        caption="best point: swept keys shortened to their last parts (full keys in sweep.json)"))
