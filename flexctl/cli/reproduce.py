"""``flexctl reproduce``: every paper result from the configs, REPORT.md, figures; ``--check`` against the committed one."""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import OverwriteOpt, SetOpt, load, progress_bar, table
from flexctl.errors import CheckError, InputError

SECTIONS = ("planning", "table6", "noise", "disturbance", "sweep", "study", "bench")  # = experiments.reproduce.SECTIONS
DEFAULT_OUT = Path("results/paper")


def _reference_path() -> Path:
    """The stored solve_ivp reference of a source checkout (absent from an installed wheel)."""
    import flexctl  # noqa: PLC0415

    return Path(flexctl.__file__).resolve().parents[1] / "tests" / "data" / "paper_pd_reference.npz"


def _integrator_accuracy(rep, sc) -> dict | None:
    from flexctl.io.reference import load_reference  # noqa: PLC0415
    from flexctl.sim.reference import accuracy, fingerprint  # noqa: PLC0415

    ref = load_reference(_reference_path())
    if ref is None or rep.table6_runs.get("pd") is None:
        return None
    if ref["fingerprint"] != fingerprint(sc.plant, sc.gains, ref["set_points"], sc.settings):
        return None
    acc = accuracy(sc.model, rep.table6_runs["pd"].q, ref["states"][:, :sc.model.n])
    return {**acc, "method": ref["method"], "rtol": ref["rtol"], "atol": ref["atol"], "nfev": ref["nfev"],
            "reference_wall_time_s_not_compared": ref["wall_time_s"]}


def _bench(out: Path) -> dict:
    from flexctl.hw.session import emulated_runs  # noqa: PLC0415 - pty machinery only when asked
    from flexctl.io import figures, report  # noqa: PLC0415 - matplotlib loads slowly; only here
    from flexctl.io.check import bench_headline  # noqa: PLC0415
    from flexctl.io.results import write_json  # noqa: PLC0415
    from flexctl.resources import example_config  # noqa: PLC0415

    cfg = load(example_config("learm.yaml"))
    runs = emulated_runs(cfg, out / "_bench_runs", on_event=None)
    summaries = {k: res.to_dict() for k, (res, _) in runs.items()}
    for k, s in summaries.items():  # full summaries: kept, not compared (ports, packet counts, timing)
        write_json(out / "bench" / "full" / f"{k}_summary.json", s)
    write_json(out / "bench" / "headline.json", bench_headline(summaries))
    figures.plot_bench_joints({k: f / "log.csv" for k, (_, f) in runs.items()}, (2, 3, 4), out / "figures")
    return {"report": report.bench_section(summaries), "summaries": summaries}


def _merge(parts: list) -> object:
    """One Reproduction from per-section ones (each field from the part that set it)."""
    first = parts[0]
    merged = {}
    for f in dataclasses.fields(first):
        values = [getattr(p, f.name) for p in parts]
        set_ = [v for v in values if v not in (None, {}, [])]
        merged[f.name] = set_[0] if set_ else values[0]
    return dataclasses.replace(first, **merged)


def run_reproduction(out: Path, sections: tuple[str, ...], workers: int | None, *, overwrite: bool,
                     sets: list[str] | None = None, quiet: bool = False) -> None:
    """Reproduce ``sections`` into ``out`` (staged; ``overwrite`` replaces only an earlier flexctl run)."""
    import shutil  # noqa: PLC0415

    import numpy as np  # noqa: PLC0415

    from flexctl import __version__, paper  # noqa: PLC0415
    from flexctl.core.kinematics import fk  # noqa: PLC0415
    from flexctl.experiments.reproduce import reproduce_planning, reproduce_simulation  # noqa: PLC0415
    from flexctl.experiments.scenario import build_scenario  # noqa: PLC0415
    from flexctl.io.reproduction import write_planning, write_reproduction  # noqa: PLC0415 - matplotlib
    from flexctl.io.results import Manifest, git_commit, staged_run_dir  # noqa: PLC0415
    from flexctl.resources import example_config  # noqa: PLC0415

    cfg = load(example_config("paper.yaml"), sets)
    sim_sections = [s for s in sections if s not in ("planning", "bench")]
    steps = ([("planning", "planning: section 5.1 and Table 5")] if "planning" in sections else []) \
        + [(s, f"simulation: {s}") for s in sim_sections] \
        + ([("bench", "bench on the emulator (real time, about 12 s)")] if "bench" in sections else []) \
        + [("report", "REPORT.md and figures")]
    man = Manifest.for_config("reproduce", cfg, extra={"sections": list(sections)})
    with staged_run_dir(out, overwrite=overwrite) as stage, \
            progress_bar("reproduce", len(steps), enabled=not quiet) as upd:
        planning = bench = None
        parts = []
        for i, (name, what) in enumerate(steps):
            say(f"reproduce: {what}", "dim", err=True)
            if name == "planning":
                planning = write_planning(stage, reproduce_planning(cfg), cfg.sim.dt_s)
            elif name == "bench":
                bench = _bench(stage)
            elif name == "report":
                rep = _merge(parts) if parts else reproduce_simulation(cfg, (), workers=workers)
                sc = build_scenario(cfg)
                fk_mm = fk(sc.model, np.radians(np.array(paper.TABLE4_DEG)))[0] * 1e3
                write_reproduction(stage, rep, meta={"flexctl_version": __version__, "git_commit": git_commit()},
                                   fk_table4_mm=fk_mm, integrator=_integrator_accuracy(rep, sc),
                                   planning=planning, bench=bench)
            else:
                parts.append(reproduce_simulation(cfg, (name,), workers=workers))
            upd(i + 1, len(steps))
        shutil.rmtree(stage / "_bench_runs", ignore_errors=True)
        man.finish().write(stage)


@app.command()
def reproduce(
    out: Path = typer.Option(DEFAULT_OUT, "--out", "-o", help="Where to write the reproduction."),
    overwrite: bool = OverwriteOpt,
    check: bool = typer.Option(False, "--check", help="Regenerate into a temporary folder and compare with "
                                                      "--out (the committed results/paper) instead of writing it."),
    section: list[str] = typer.Option(None, "--section", help=f"Only these sections ({', '.join(SECTIONS)})."),
    workers: int = typer.Option(None, "--workers", min=1, help="Parallel processes (default: CPU count)."),
    sets: list[str] = SetOpt,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Reproduce the paper's tables and figures from the packaged configs and write REPORT.md beside them.

    The configs are the ones `flexctl init` copies (paper.yaml, learm.yaml). `--set`
    changes them for a quick try (the overrides are recorded in manifest.json; the result
    is then not the paper's and cannot be `--check`ed).
    """
    sections = tuple(section) if section else SECTIONS
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise InputError(f"--section: unknown {bad}; expected some of {list(SECTIONS)}")
    if check and sets:
        raise InputError("--check compares the paper's configs with the committed results; it takes no --set")
    if not check:
        run_reproduction(out, sections, workers, overwrite=overwrite, sets=sets, quiet=quiet)
        say(f"reproduction written to {out} (see {out / 'REPORT.md'})")
        return
    from flexctl.io.check import compare_trees  # noqa: PLC0415

    if not out.is_dir():
        raise CheckError(f"--check: no committed reproduction at {out}")
    with tempfile.TemporaryDirectory(prefix="flexctl-reproduce-") as tmp:
        fresh = Path(tmp) / "paper"
        run_reproduction(fresh, sections, workers, overwrite=False, quiet=quiet)
        problems, n = compare_trees(out, fresh, only=set(sections) if section else None)
    if problems:
        console.print(table("reproduce --check: mismatches", ["file", "where", "committed", "fresh", "why"],
                            [[p.file, p.path, str(p.committed)[:40], str(p.fresh)[:40], p.why] for p in problems[:40]]))
        raise CheckError(f"{len(problems)} mismatch(es) between {out} and a fresh reproduction "
                         f"({n} JSON files compared)")
    say(f"reproduce --check passed: {n} JSON files agree with {out} within the tolerances "
        "of flexctl/io/check.py", "green")
