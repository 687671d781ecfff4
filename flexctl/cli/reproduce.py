"""``flexctl reproduce``: every paper result from the configs, REPORT.md, figures; ``--check`` against the committed one."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import typer

from flexctl import __version__, paper
from flexctl.cli.app import app, console, err_console
from flexctl.cli.common import load, table
from flexctl.core.kinematics import fk
from flexctl.errors import CheckError, InputError
from flexctl.experiments.reproduce import SECTIONS, reproduce_planning, reproduce_simulation
from flexctl.experiments.scenario import build_scenario
from flexctl.io.check import bench_headline, compare_trees
from flexctl.io.reference import load_reference
from flexctl.io.results import Manifest, git_commit, staged_run_dir, write_json
from flexctl.sim.reference import accuracy, fingerprint

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = Path("results/paper")


def _integrator_accuracy(rep, sc) -> dict | None:
    ref = load_reference(ROOT / "tests" / "data" / "paper_pd_reference.npz")
    if ref is None or rep.table6_runs.get("pd") is None:
        return None
    if ref["fingerprint"] != fingerprint(sc.plant, sc.gains, ref["set_points"], sc.settings):
        return None
    acc = accuracy(sc.model, rep.table6_runs["pd"].q, ref["states"][:, :sc.model.n])
    return {**acc, "method": ref["method"], "rtol": ref["rtol"], "atol": ref["atol"], "nfev": ref["nfev"],
            "reference_wall_time_s_not_compared": ref["wall_time_s"]}


def _bench(out: Path, say) -> dict:
    from flexctl.hw.session import emulated_runs  # noqa: PLC0415 - pty machinery only when asked
    from flexctl.io import figures, report  # noqa: PLC0415 - matplotlib loads slowly; only here

    cfg = load(ROOT / "configs" / "learm.yaml")
    runs = emulated_runs(cfg, out / "_bench_runs", on_event=None)
    summaries = {k: res.to_dict() for k, (res, _) in runs.items()}
    for k, s in summaries.items():  # full summaries: kept, not compared (ports, packet counts, timing)
        write_json(out / "bench" / "full" / f"{k}_summary.json", s)
    write_json(out / "bench" / "headline.json", bench_headline(summaries))
    figures.plot_bench_joints({k: f / "log.csv" for k, (_, f) in runs.items()}, (2, 3, 4), out / "figures")
    return {"report": report.bench_section(summaries), "summaries": summaries}


def run_reproduction(out: Path, sections: tuple[str, ...], workers: int | None, say) -> None:
    from flexctl.io.reproduction import write_planning, write_reproduction  # noqa: PLC0415 - matplotlib

    cfg = load(ROOT / "configs" / "paper.yaml")
    with staged_run_dir(out, overwrite=True) as stage:
        man = Manifest("reproduce", cfg.resolved(), "configs/paper.yaml", extra={"sections": list(sections)})
        planning = None
        if "planning" in sections:
            say("planning: section 5.1 and Table 5")
            planning = write_planning(stage, reproduce_planning(cfg), cfg.sim.dt_s)
        rep = reproduce_simulation(cfg, sections, workers=workers, say=say)
        sc = build_scenario(cfg)
        integ = _integrator_accuracy(rep, sc)
        bench = None
        if "bench" in sections:
            say("bench on the emulator (real time, about 12 s)")
            bench = _bench(stage, say)
        fk_mm = fk(sc.model, np.radians(np.array(paper.TABLE4_DEG)))[0] * 1e3
        write_reproduction(stage, rep, meta={"flexctl_version": __version__, "git_commit": git_commit()},
                           fk_table4_mm=fk_mm, integrator=integ, planning=planning, bench=bench)
        shutil.rmtree(stage / "_bench_runs", ignore_errors=True)
        man.finish().write(stage)


@app.command()
def reproduce(
    out: Path = typer.Option(DEFAULT_OUT, "--out", "-o", help="Where to write the reproduction."),
    check: bool = typer.Option(False, "--check", help="Regenerate into a temporary folder and compare with "
                                                      "--out (the committed results/paper) instead of writing it."),
    section: list[str] = typer.Option(None, "--section", help=f"Only these sections ({', '.join(SECTIONS)})."),
    workers: int = typer.Option(None, "--workers", min=1, help="Parallel processes (default: CPU count)."),
) -> None:
    """Reproduce the paper's tables and figures from configs/ and write REPORT.md beside them."""
    sections = tuple(section) if section else SECTIONS
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise InputError(f"--section: unknown {bad}; expected some of {list(SECTIONS)}")

    def say(msg: str) -> None:
        err_console.print(f"[dim]reproduce: {msg}[/]", markup=True)

    if not check:
        run_reproduction(out, sections, workers, say)
        console.print(f"reproduction written to {out} (see {out / 'REPORT.md'})")
        return
    if not out.is_dir():
        raise CheckError(f"--check: no committed reproduction at {out}")
    with tempfile.TemporaryDirectory(prefix="flexctl-reproduce-") as tmp:
        fresh = Path(tmp) / "paper"
        run_reproduction(fresh, sections, workers, say)
        problems, n = compare_trees(out, fresh, only=set(sections) if section else None)
    if problems:
        console.print(table("reproduce --check: mismatches", ["file", "where", "committed", "fresh", "why"],
                            [[p.file, p.path, str(p.committed)[:40], str(p.fresh)[:40], p.why] for p in problems[:40]]))
        raise CheckError(f"{len(problems)} mismatch(es) between {out} and a fresh reproduction "
                                   f"({n} JSON files compared)")
    console.print(f"[green]reproduce --check passed[/]: {n} JSON files agree with {out} within the tolerances "
                  "of flexctl/io/check.py", markup=True)
