"""Write a reproduction folder (tables, figures, REPORT.md) from :class:`Reproduction` data.

Large time series are written to a scratch sub-folder only to draw the figures and are
removed afterwards, so the committed ``results/paper/`` stays small.
"""

from __future__ import annotations

import shutil
from pathlib import Path
import numpy as np

from flexctl import paper
from flexctl.experiments.compare import ScoreTable
from flexctl.experiments.reproduce import Reproduction
from flexctl.io import figures, report
from flexctl.io.results import atomic_write_text, write_csv, write_json
from flexctl.core.poly353 import Trajectory353
from flexctl.io.check import bench_headline
from flexctl.io.robust import write_robustness_study
from flexctl.io.runs import write_comparison, write_sim_run

__all__ = ["write_reproduction", "write_planning", "write_bench", "section_folders"]

_EXTRA_FOLDERS = {"table6": ("integrator",)}
"""Folders a section writes besides its own: the integrator's accuracy is measured on Table 6's PD run."""


def section_folders(sections: tuple[str, ...] | list[str]) -> set[str]:
    """The top-level folders of a reproduction that ``sections`` write (what a partial ``--check`` compares)."""
    return {f for s in sections for f in (s, *_EXTRA_FOLDERS.get(s, ()))}


def _write_comparison(folder: Path, table: ScoreTable, runs: dict, scratch: Path, scenario: dict) -> dict[str, Path]:
    write_comparison(folder, table, scenario)
    out = {}
    for name, res in runs.items():
        write_json(folder / name / "summary.json", {**res.to_dict(), "scenario": scenario})
        write_sim_run(scratch / folder.name / name, res)
        out[name] = scratch / folder.name / name
    return out


def write_planning(stage: Path, prep, dt_s: float) -> str:
    """Section 5.1 outputs: study, plans, Figures 3-8, convergence; returns the report section."""
    study = prep.study
    folder = stage / "planning"
    write_json(folder / "study.json", study)
    header, rows = study.rows()
    write_csv(folder / "study.csv", header, rows)
    write_json(folder / "plan_default_ga.json", {**prep.ga_plan.to_dict(), "dt_s": dt_s})  # no time series:
    write_json(folder / "plan_exact.json", {**prep.exact_plan.to_dict(), "dt_s": dt_s})  # load_plan rebuilds it
    figs = stage / "figures"
    problem = prep.ga_plan.problem
    v_max = problem.v_max_rad_s
    for label, times, numbers, suffix in (("PSO (paper's times)", paper.PSO_TIMES_S, (3, 4, 5), ""),
                                          ("GA (paper's times)", paper.GA_TIMES_S, (6, 7, 8), ""),
                                          ("exact optimum", prep.exact_plan.times_s, (6, 7, 8), "_optimum")):
        traj = Trajectory353(problem.waypoints_rad, np.asarray(times))
        t, q, qd, qdd = traj.sample(dt_s / 4)
        paths = figures.plot_plan_curves(t, q, qd, qdd, label, v_max, figs, numbers,
                                         junctions=np.cumsum(traj.times_s)[:2])
        if suffix:
            for p in paths:
                p.rename(p.with_name(p.stem + suffix + p.suffix))
    names = {"ga_paper": "GA, paper preset", "pso_paper": "PSO, paper settings", "ga_default": "GA, default"}
    hist = {names[k]: [r.history_best_total_s for r in study.runs if r.label == k] for k in names}
    figures.plot_convergence(hist, study.optimum.total_time_s, figs / "convergence.png")
    return report.planning_section(study.to_dict(), prep.ga_plan.to_dict())


def write_bench(stage: Path, runs: dict) -> str:
    """The bench section: full summaries (kept, not compared), the checked headline, the joint figure.

    ``runs`` maps a strategy to ``(result, run folder)`` as the emulated bench returns them;
    returns the report section.
    """
    summaries = {k: res.to_dict() for k, (res, _) in runs.items()}
    for k, s in summaries.items():  # ports, packet counts and timing: kept, not compared
        write_json(stage / "bench" / "full" / f"{k}_summary.json", s)
    write_json(stage / "bench" / "headline.json", bench_headline(summaries))
    figures.plot_bench_joints({k: f / "log.csv" for k, (_, f) in runs.items()}, (2, 3, 4), stage / "figures")
    return report.bench_section(summaries)


def write_generalisation(stage: Path, study: dict) -> str:
    """Per suite: ``suite.json`` (compared by ``--check``), ``scenarios.csv`` (the runs) and figures."""
    from flexctl.experiments.suite import METRICS
    from flexctl.io.suite import plot_suite

    for label, res in study.items():
        folder = stage / "generalisation" / label
        write_json(folder / "suite.json", {k: res[k] for k in ("config", "plan", "summary", "by_family")})
        cols = ["scenario", "strategy", "status", *(m for m in METRICS if m != "wall_s"), "tags"]
        write_csv(folder / "scenarios.csv", cols,
                  [[r.get(c) if c != "tags" else " ".join(r["tags"]) for c in cols] for r in res["rows"]])
        for p in plot_suite(folder, res["summary"], res["by_family"], f"{label}, test split"):
            p.replace(stage / "figures" / f"generalisation_{label}_{p.name}")
        (folder / "figures").rmdir()
    return report.generalisation_section(study)


def write_reproduction(stage: Path, rep: Reproduction, *, meta: dict) -> list[str]:
    """Write everything into ``stage``; return the report's sections (markdown)."""
    figs = stage / "figures"
    scratch = stage / "_timeseries"
    fk_table4_mm = rep.fk_table4_mm
    parts = [report.header_section(meta), report.model_notes_section(), report.kinematics_section(fk_table4_mm)]
    write_json(stage / "kinematics" / "table3.json",
               {"fk_of_table4_mm": fk_table4_mm.tolist(), "paper_table3_mm": [list(p) for p in paper.TABLE3_MM],
                "distance_mm": np.linalg.norm(fk_table4_mm - np.array(paper.TABLE3_MM), axis=1).tolist()})
    if rep.planning is not None:
        parts.append(write_planning(stage, rep.planning, rep.scenario["dt_s"]))
    if rep.table6 is not None:
        runs = _write_comparison(stage / "table6", rep.table6, rep.table6_runs, scratch, rep.scenario)
        literal = rep.table6_literal.to_dict() if rep.table6_literal is not None else None
        if literal is not None:
            write_json(stage / "table6" / "literal_eq13d" / "compare.json", literal)
        parts.append(report.table6_section(rep.table6.to_dict(), literal))
        figures.plot_terminal(runs, figs, 9, 10, "terminal trajectories (nominal), paper.yaml")
        figures.plot_joint_angles(runs, figs)
    if rep.noise is not None:
        nd = rep.noise.to_dict()
        write_json(stage / "noise" / "compare.json", {**nd, "scenario": rep.scenario})
        write_csv(stage / "noise" / "compare.csv", *rep.noise.mean_table().rows())
        write_csv(stage / "noise" / "seeds.csv", *rep.noise.rows())
        runs = {}
        for name, res in rep.noise_runs.items():
            write_sim_run(scratch / "noise" / name, res)
            runs[name] = scratch / "noise" / name
        if runs:
            figures.plot_terminal(runs, figs / "case1_noise", 17, 17, "Case 1, noise (first seed), paper.yaml")
        figures.plot_seed_spread(nd, figs / "case1_noise" / "seed_spread.png", "Case 1, noise, paper.yaml")
    if rep.disturbance is not None:
        runs = _write_comparison(stage / "disturbance", rep.disturbance, rep.disturbance_runs, scratch,
                                 rep.scenario)
        figures.plot_terminal(runs, figs / "case2_disturbance", 18, 18, "Case 2, measurement offset, paper.yaml",
                              figures.case_window(rep.disturbance.case))
    if rep.noise is not None and rep.disturbance is not None:  # the report sets the two cases side by side
        nd = rep.noise.to_dict()
        parts.append(report.baselines_section(rep.table6.to_dict(), nd, rep.disturbance.to_dict())
                     if rep.table6 is not None else "")
        parts.append(report.cases_section(nd, rep.disturbance.to_dict()))
    if rep.sweep is not None:
        write_json(stage / "sweep" / "sweep.json", rep.sweep.to_dict())
        h, r = rep.sweep.rows()
        write_csv(stage / "sweep" / "sweep.csv", h, r)
        figures.plot_sweep(rep.sweep.to_dict(), figs / "pd_gain_sweep.png")
        parts.append(report.sweep_section(rep.sweep.to_dict()))
    if rep.study is not None:
        write_json(stage / "study" / "study.json", rep.study)
        parts.append(report.study_section(rep.study))
    if rep.robustness is not None:
        write_robustness_study(stage / "robustness", rep.robustness)
        parts.append(report.robustness_section(rep.robustness.to_dict(), *rep.robustness.rows(),
                                               *rep.robustness.prior_rows()))
    if rep.generalisation is not None:
        parts.append(write_generalisation(stage, rep.generalisation))
    if rep.integrator is not None:
        write_json(stage / "integrator" / "accuracy.json", rep.integrator)
    parts.append(report.integrator_section(rep.integrator))
    if rep.bench is not None:
        parts.append(write_bench(stage, rep.bench))
    shutil.rmtree(scratch, ignore_errors=True)
    atomic_write_text(stage / "REPORT.md", "\n".join(parts))
    return parts
