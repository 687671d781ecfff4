"""``flexctl plan``: time-optimal 3-5-3 segment times (GA, PSO, exact) and the Table 5 study."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import (ConfigArg, OutOpt, OverwriteOpt, SetOpt, fmt, load, progress_bar, resolve_out,
                                table)
from flexctl.errors import InputError


class Method(str, Enum):
    ga = "ga"
    pso = "pso"
    exact = "exact"


class Mode(str, Enum):
    paper = "paper"
    sync = "sync"


class Study(str, Enum):
    table5 = "table5"


def render_study(study) -> None:
    from flexctl import paper

    opt = study.optimum.total_time_s
    rows = []
    runs = max(r.run for r in study.runs)
    for i in range(1, runs + 1):
        row = [str(i)]
        for label in ("ga_paper", "pso_paper", "ga_default"):
            r = next(x for x in study.runs if x.label == label and x.run == i)
            row.append(f"{r.total_time_s:.4f}{'' if r.feasible else ' (infeasible)'}")
        row += [f"{paper.TABLE5_GA_S[i - 1]:.2f}" if i <= 10 else "-", f"{paper.TABLE5_PSO_S[i - 1]:.2f}" if i <= 10 else "-"]
        rows.append(row)
    console.print(table(f"Table 5: total time (s); exact optimum {opt:.6f} s",
                        ["run", "GA (paper preset)", "PSO (paper)", "GA (default)", "paper GA", "paper PSO"], rows))
    s = study.summary()
    console.print(table("gap to the exact optimum (%) and runtime",
                        ["configuration", "feasible", "min gap", "mean gap", "max gap", "mean runtime (s)"],
                        [[k, f"{v['feasible']}/{v['runs']}", v["gap_to_optimum_pct"]["min"],
                          v["gap_to_optimum_pct"]["mean"], v["gap_to_optimum_pct"]["max"], v["runtime_mean_s"]]
                         for k, v in s.items() if "feasible" in v]
                        + [[k, "-", v["gap_to_optimum_pct"]["min"], v["gap_to_optimum_pct"]["mean"],
                            v["gap_to_optimum_pct"]["max"], "-"] for k, v in s.items() if "feasible" not in v]))
    pt = study.paper_times
    console.print(table("the paper's own times (section 5.1) evaluated exactly",
                        ["", "times (s)", "total (s)", "peak |v| per joint (rad/s)", "respects V_max"],
                        [[k.upper(), ", ".join(f"{t:.4f}" for t in v["times_s"]), v["total_time_s"],
                          ", ".join(f"{x:.3f}" for x in v["peak_velocity_rad_s"]), v["respects_v_max"]]
                         for k, v in pt.items()]))


@app.command(name="plan")
def plan_cmd(
    config: Path = ConfigArg,
    method: Method = typer.Option(None, "--method", "-m", help="ga, pso or exact (default plan.method)."),
    mode: Mode = typer.Option(None, "--mode", help="paper: per joint then Step 8; sync: shared times "
                                                  "(default plan.mode)."),
    seed: int = typer.Option(None, "--seed", min=0, help="Random seed (default plan.seed)."),
    study: Study = typer.Option(None, "--study", help="table5: GA and PSO over seeds next to the paper's Table 5."),
    runs: int = typer.Option(10, "--runs", min=1, help="Runs per configuration of the study."),
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    sets: list[str] = SetOpt,
) -> None:
    """Plan the time-optimal 3-5-3: writes plan.json and trajectory.csv (or the Table 5 study)."""
    from flexctl.config.schema import require
    from flexctl.experiments.planning import plan_settings, problem_from_config
    from flexctl.io.planio import write_plan
    from flexctl.io.results import Manifest, staged_run_dir, write_csv, write_json
    from flexctl.planning.exact import exact_optimum
    from flexctl.planning.planner import plan as run_plan
    from flexctl.planning.planner import table5_study

    cfg = load(config, sets)
    require(cfg, "plan", "plan")
    problem = problem_from_config(cfg)
    try:
        exact_optimum(problem)  # fail early, naming the config, when no plan can be feasible
    except InputError as exc:
        raise InputError(f"{config}: plan: {exc}") from None
    settings = plan_settings(cfg, method.value if method else None, mode.value if mode else None, seed)
    dt = cfg.sim.dt_s if cfg.sim is not None else 0.02
    folder = resolve_out(out, "plan")
    man = Manifest.for_config("plan", cfg, seed=settings.seed)
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        if study is not None:
            with progress_bar("Table 5 study", 3 * runs) as upd:
                st = table5_study(problem, runs, settings.seed, progress=upd)
            write_json(stage / "study.json", st)
            header, rows = st.rows()
            write_csv(stage / "study.csv", header, rows)
            man.finish().write(stage)
        else:
            steps = settings.ga.generations if settings.method == "ga" else settings.pso.iterations
            with progress_bar(f"{settings.method} ({settings.mode})", steps) as upd:
                res = run_plan(problem, settings, progress=upd)
            write_plan(stage, res, dt)
            man.finish().write(stage)
    if study is not None:
        render_study(st)
    else:
        d = res.to_dict()
        console.print(table(
            f"plan: {settings.method} ({settings.mode}), seed {settings.seed}",
            ["", "t1 (s)", "t2 (s)", "t3 (s)", "total (s)"],
            [["times", *res.times_s.tolist(), res.total_time_s],
             ["exact optimum", *res.optimum.times_s.tolist(), res.optimum.total_time_s]],
            caption=f"feasible: {fmt(res.feasible)} ({res.evaluation.reason}); gap to optimum "
                    f"{res.gap_to_optimum_pct:.4f} %; peak |v| per joint "
                    + ", ".join(f"{v:.3f}" for v in d["peak_velocity_rad_s"]) + f" rad/s; {res.runtime_s:.3f} s"))
    say(f"results in {folder}")
