"""``flexctl suite`` (every strategy on generated held-out scenarios) and ``flexctl tune`` (on train)."""

from __future__ import annotations

from pathlib import Path

import typer

from flexctl.cli.app import app, console, err_console, interrupt_reported
from flexctl.cli.common import (ConfigArg, ExecutorName, ExecutorOpt, OutOpt, OverwriteOpt, SchedulerOpt, SetOpt,
                                WorkersOpt, compile_notice, fmt, progress_bar, resolve_out, shown_text, table)
from flexctl.errors import InputError, OutputError

TUNED_YAML = "tuned.yaml"


def read_tuned(folder: Path) -> tuple[str, list[str]]:
    """(strategy, ``KEY=VALUE`` overrides) of a ``flexctl tune`` folder's ``tuned.yaml``."""
    from flexctl.config.loader import read_yaml
    from flexctl.config.overrides import Override
    from flexctl.errors import ConfigError

    path = folder / TUNED_YAML if folder.is_dir() else folder
    data = read_yaml(path)
    strategy, values = data.get("strategy"), data.get("overrides")
    if not isinstance(strategy, str) or not isinstance(values, dict) or not values:
        raise ConfigError(str(path), ["expected `strategy: NAME` and `overrides: {dotted.key: value, ...}` "
                                      "(a tuned.yaml written by flexctl tune)"])
    bad = [k for k in values if not str(k).startswith("control.")]
    if bad:
        raise ConfigError(str(path), [f"overrides.{bad[0]}: a tuned overlay may only set control.* values"])
    return strategy, [Override(tuple(str(k).split(".")), v).to_text() for k, v in values.items()]


@app.command()
def suite(
    config: Path = ConfigArg,
    split: str = typer.Option("test", "--split", help="train or test (judge on test; tune uses train)."),
    scenarios: int = typer.Option(None, "--scenarios", "-n", min=1,
                                  help="Scenarios of the split (default suite.test / suite.train)."),
    strategies: str = typer.Option(None, "--strategies", show_default=False,
                                   help="Comma-separated strategies (default: the config's compare.strategies)."),
    tuned: list[Path] = typer.Option(None, "--tuned", show_default=False,
                                     help="A `flexctl tune` folder (or its tuned.yaml): adds NAME+tuned with the "
                                          "tuned values (repeatable)."),
    executor: ExecutorName = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    resume: bool = typer.Option(False, "--resume", help="Continue the suite in --out: skip the runs in its "
                                                        "scenarios.csv."),
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar or table."),
) -> None:
    """Every strategy on generated held-out scenarios: ratios to the best, win rates, performance profiles.

    Rows are appended to scenarios.csv as runs finish; after an interruption the same
    command with --resume runs only what is missing. Results do not depend on the
    executor or the worker count.
    """
    from flexctl.config.schema import config_mapping  # keep `flexctl --help` fast
    from flexctl.errors import as_interrupt
    from flexctl.experiments.executor import ExecutorSpec, check_executor
    from flexctl.experiments.suite import plan_suite, row_cells, run_suite, summarize_suite, tag_ratios
    from flexctl.io.results import Manifest
    from flexctl.io.suite import SCENARIOS_CSV, numeric_rows, plot_suite, write_suite_json
    from flexctl.io.sweep import SweepTable, open_sweep_dir, read_sweep_csv

    if resume and out is None:
        raise InputError("--resume needs --out: the folder of the suite to continue")
    spec = ExecutorSpec(executor.value, workers, scheduler)
    names = [s.strip() for s in strategies.split(",") if s.strip()] if strategies else None
    overlays = [read_tuned(Path(t)) for t in tuned or ()]
    plan = plan_suite(config_mapping(config), sets or (), split=split, scenarios=scenarios, strategies=names,
                      tuned=overlays, source_file=str(config))
    check_executor(spec)
    compile_notice()
    folder = resolve_out(out, "suite")
    folder, old = open_sweep_dir(folder, plan.header, resume=resume, overwrite=overwrite, config=plan.base,
                                 command="suite", table=SCENARIOS_CSV, free=())
    wanted = {t.row_key for t in plan.tasks}
    skip = {(r["scenario"], r["strategy"]) for r in old} & wanted
    man = Manifest("suite", plan.base, str(config),
                   extra={"suite": plan.to_dict(), **spec.describe(), "set": list(sets or ()),
                          "tuned": [str(t) for t in tuned or ()], "status": "running", "resumed": resume})
    man.write(folder)
    todo = len(plan.tasks) - len(skip)
    if not quiet:
        console.print(f"{len(plan.scenarios)} {split} scenarios x {len(plan.strategies)} strategies: "
                      f"{len(plan.tasks)} runs, {len(skip)} already done, {todo} to run on {spec.kind}")
    by_name = {sc.name: sc for sc in plan.scenarios}
    finished = set(skip)

    def on_row(r: dict) -> None:
        tab.append(row_cells(r, by_name[r["scenario"]], plan.param_names))
        finished.add((r["scenario"], r["strategy"]))

    try:
        with SweepTable(folder / SCENARIOS_CSV, plan.header, new=not resume) as tab, \
                progress_bar("suite", todo, enabled=not quiet) as upd:
            run_suite(plan, spec, skip=skip, progress=upd, on_row=on_row)
    except BaseException as exc:  # Ctrl-C, SIGTERM, a lost cluster, ...: the table so far stays valid
        stopped = as_interrupt(exc) is not None
        try:  # the closed table is what --resume reads (a signal may land between a row and its count)
            finished = {(r["scenario"], r["strategy"]) for r in read_sweep_csv(folder / SCENARIOS_CSV)[1]} & wanted
        except (OSError, OutputError):
            pass
        man.extra.update(status="interrupted" if stopped else "failed", finished=len(finished),
                         missing=len(wanted - finished))
        man.finish().write(folder)
        err_console.print(f"suite {'interrupted' if stopped else 'stopped'}; the {len(finished)} finished runs are "
                          f"in {shown_text(str(folder / SCENARIOS_CSV))}; the same command with --resume runs the "
                          f"{len(wanted - finished)} missing")
        interrupt_reported()
        raise
    rows = [r for r in numeric_rows(read_sweep_csv(folder / SCENARIOS_CSV)[1])
            if (r["scenario"], r["strategy"]) in wanted]
    summary = summarize_suite(rows, plan.strategies, plan.eps_mm2)
    by_tag = tag_ratios(rows, [s.label for s in plan.strategies], plan.eps_mm2,
                        {sc.name: sc.tags for sc in plan.scenarios})
    write_suite_json(folder, {**plan.to_dict(), "summary": summary, "by_family": by_tag,
                              "scenario_list": [sc.to_dict() for sc in plan.scenarios]})
    plot_suite(folder, summary, by_tag, f"{split} split")
    man.extra["status"] = "complete"
    man.finish().write(folder)
    if not quiet:
        _render(summary, split)
    console.print(f"results in {folder}")


def _render(summary: dict, split: str) -> None:
    def ratio(x: float | None, n: int) -> str:
        return f"{x:.3g}" if x is not None else ("inf" if n else "-")

    rows = []
    for label, e in summary["strategies"].items():
        r, st, n = e["ratio"], e["status"], e["scenarios"]
        rows.append([label, f"{e['win_rate']:.2f}", f"{e['within_1_2']:.2f}", ratio(r["median"], n),
                     ratio(r["p90"], n), ratio(r["worst"], n), str(st["diverged"] + st["failed"] + st["error"])])
    t = table(f"{split} split, {summary['scenarios']} scenarios: terminal SSE / best strategy's",
              ["strategy", "wins", "<=1.2x", "median", "p90", "worst", "div."], rows)
    t.columns[0].no_wrap = True
    t.columns[0].min_width = max(len(r[0]) for r in rows)
    console.print(t)


@app.command()
def tune(
    config: Path = ConfigArg,
    strategy: str = typer.Option(..., "--strategy", "-s", help="The registered strategy to tune."),
    budget: int = typer.Option(50, "--budget", "-b", min=1, help="Trials (the defaults are the first)."),
    scenarios: int = typer.Option(None, "--scenarios", "-n", min=1, help="Train scenarios (default suite.train)."),
    seed: int = typer.Option(0, "--seed", min=0, help="The sampler's seed."),
    batch: int = typer.Option(4, "--batch", min=1, help="Trials evaluated together on the executor."),
    prune: bool = typer.Option(True, "--prune/--no-prune",
                               help="Stop a trial after a quarter or half of the train scenarios when it is worse "
                                    "than the median there (docs/suite.md); --no-prune runs every trial on all."),
    executor: ExecutorName = ExecutorOpt,
    scheduler: str = SchedulerOpt,
    workers: int = WorkersOpt,
    sets: list[str] = SetOpt,
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar or table."),
) -> None:
    """Tune a strategy's declared settings on the suite's train split; write tuned.yaml and the history."""
    import yaml

    from flexctl.config.schema import config_mapping
    from flexctl.experiments.executor import ExecutorSpec, check_executor
    from flexctl.experiments.tune import tune as run_tune
    from flexctl.io.results import Manifest, atomic_write_text, staged_run_dir, write_csv, write_json

    spec = ExecutorSpec(executor.value, workers, scheduler)
    check_executor(spec)
    compile_notice()
    data = config_mapping(config)
    folder = resolve_out(out, "tune")
    man = Manifest("tune", None, str(config), seed=seed,
                   extra={"strategy": strategy, "budget": budget, "prune": prune, **spec.describe(),
                          "set": list(sets or ())})
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        with progress_bar(f"tune {strategy}", budget, enabled=not quiet) as upd:
            res = run_tune(data, strategy, sets or (), budget=budget, scenarios=scenarios, seed=seed, batch=batch,
                           executor=spec, source_file=str(config), progress=upd, prune=prune)
        atomic_write_text(stage / TUNED_YAML, "# flexctl tune: best values on the train split "
                                              f"({res.scenarios} scenarios, {budget} trials, seed {seed}"
                                              f"{', pruned' if prune else ''})\n"
                          + yaml.safe_dump({"strategy": strategy, "overrides": res.overlay()}, sort_keys=False))
        write_json(stage / "tune.json", res.to_dict())
        write_csv(stage / "history.csv", *res.history())
        man.config = config_mapping(config)
        man.finish().write(stage)
    if not quiet:
        d, b = res.default, res.best
        rows = [[k, fmt(d["values"].get(k)), fmt(v)] for k, v in b["values"].items()]
        rows.append(["objective (geomean SSE, mm^2)", fmt(d["objective"]), fmt(b["objective"])])
        rows.append(["failed train runs", str(d["not_ok"]), str(b["not_ok"])])
        if res.settle_mm is not None:
            rows.append([f"exact train runs ending >= {res.settle_mm:g} mm off", str(d["unsettled"]),
                         str(b["unsettled"])])
        rows.append([f"PD update ratio Kd h / J (not run at {res.pd_update_limit:.3f})", fmt(d["pd_update_ratio"]), fmt(b["pd_update_ratio"])])
        pruned = len(res.trials) - len(res.finished)
        console.print(table(f"tune {strategy}: defaults vs best of {budget} trials ({pruned} pruned) on "
                            f"{res.scenarios} train scenarios",
                            ["setting", "default", "tuned"], rows))
    console.print(f"results in {folder}; use with: flexctl suite CONFIG --tuned {folder}")
