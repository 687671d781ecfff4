"""``flexctl reproduce``: every paper result from the configs, REPORT.md, figures; ``--check`` against the committed one."""

from __future__ import annotations

import tempfile
from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import OverwriteOpt, ResumeOpt, SetOpt, compile_notice, load, multi_run, progress_bar, table
from flexctl.errors import CheckError, InputError

SECTIONS = ("planning", "table6", "noise", "disturbance", "sweep", "study", "robustness", "generalisation",
            "bench")  # = experiments.reproduce.SECTIONS
DEFAULT_OUT = Path("results/paper")


def _reference() -> dict | None:
    """The stored solve_ivp reference shipped in the package (None only if it was removed)."""
    from flexctl.io.ivp_reference import load_reference, packaged_reference_path

    return load_reference(packaged_reference_path())


def _suites(sets: list[str] | None) -> list:
    """The packaged suites of the generalisation section with their packaged tuned overlays."""
    from flexctl.cli.suite import read_tuned
    from flexctl.config.overrides import apply_overrides, parse_overrides
    from flexctl.config.schema import config_mapping
    from flexctl.experiments.reproduce import SuiteInput
    from flexctl.resources import SUITE_CONFIGS, configs_dir, tuned_files

    out = []
    for name in SUITE_CONFIGS:
        path = configs_dir() / name
        data = config_mapping(path)
        if sets:  # the same --set as the paper config, where they fit (a quick try, not a reproduction)
            data = apply_overrides(data, parse_overrides(sets))
        robot = data["robot"]["name"] if isinstance(data.get("robot"), dict) else str(data.get("robot"))
        tuned = tuple((s, tuple(o)) for s, o in (read_tuned(f) for f in tuned_files(name)))
        out.append(SuiteInput(robot, data, str(path), tuned))
    return out


def run_reproduction(out: Path, sections: tuple[str, ...], workers: int | None, *, overwrite: bool,
                     sets: list[str] | None = None, quiet: bool = False, resume: bool = False) -> None:
    """Reproduce ``sections`` into ``out`` (staged; ``overwrite`` replaces only an earlier flexctl run).

    Under the interrupt policy of multi-run commands (:func:`flexctl.cli.common.multi_run`):
    each finished section is kept; ``resume`` runs only the sections still missing.
    """
    import shutil

    from flexctl import __version__
    from flexctl.experiments.reproduce import reproduce as reproduce_sections
    from flexctl.io.reproduction import write_reproduction  # matplotlib
    from flexctl.io.results import Manifest, commit_text
    from flexctl.resources import example_config

    cfg = load(example_config("paper.yaml"), sets)
    compile_notice()
    reference = _reference()
    if reference is None and "table6" in sections:
        say("note: the integrator-accuracy check needs the stored solve_ivp reference of a source checkout "
            "(tests/data/paper_pd_reference.npz); not part of an installed wheel, so REPORT.md leaves it out",
            err=True)
    man = Manifest.for_config("reproduce", cfg, extra={"sections": list(sections)})
    with multi_run(out, man, overwrite=overwrite, resume=resume, identity={"sections": list(sections)}) as run, \
            progress_bar("reproduce", len(sections) + 1, enabled=not quiet) as upd:
        stage = run.stage

        def bench():
            from flexctl.hw.session import emulated_runs  # pty machinery only when asked

            return emulated_runs(load(example_config("learm.yaml")), stage / "_bench_runs", on_event=None)

        def on_step(done: int, total: int, text: str) -> None:
            say(f"reproduce: {text}", "dim", err=True)
            upd(done, total + 1)

        rep = reproduce_sections(cfg, sections, workers=workers, reference=reference, bench=bench,
                                 suites=_suites(sets) if "generalisation" in sections else (), on_step=on_step,
                                 log=run.journal)
        say("reproduce: REPORT.md and figures", "dim", err=True)
        write_reproduction(stage, rep, meta={"flexctl_version": __version__, "git_commit": commit_text()})
        upd(len(sections) + 1, len(sections) + 1)
        shutil.rmtree(stage / "_bench_runs", ignore_errors=True)


@app.command()
def reproduce(
    out: Path = typer.Option(DEFAULT_OUT, "--out", "-o", help="Where to write the reproduction."),
    overwrite: bool = OverwriteOpt,
    check: bool = typer.Option(False, "--check", help="Regenerate into a temporary folder and compare with "
                                                      "--out (the committed results/paper) instead of writing it."),
    section: list[str] = typer.Option(None, "--section", help=f"Only these sections ({', '.join(SECTIONS)})."),
    workers: int = typer.Option(None, "--workers", min=1, help="Parallel processes (default: CPU count)."),
    sets: list[str] = SetOpt,
    resume: bool = ResumeOpt,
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
    if check and resume:
        raise InputError("--resume continues an interrupted reproduction; --check always runs a fresh one")
    if not check:
        run_reproduction(out, sections, workers, overwrite=overwrite, sets=sets, quiet=quiet, resume=resume)
        say(f"reproduction written to {out} (see {out / 'REPORT.md'})")
        return
    from flexctl.io.check import compare_trees
    from flexctl.io.reproduction import section_folders

    if not out.is_dir():
        raise InputError(f"--check: no committed reproduction at {out} (a source checkout has results/paper; "
                         "give its path with --out, or run `flexctl reproduce` without --check to write one)")
    with tempfile.TemporaryDirectory(prefix="flexctl-reproduce-") as tmp:
        fresh = Path(tmp) / "paper"
        run_reproduction(fresh, sections, workers, overwrite=False, quiet=quiet)
        problems, n = compare_trees(out, fresh, only=section_folders(sections) if section else None)
    if problems:
        console.print(table("reproduce --check: mismatches", ["file", "where", "committed", "fresh", "why"],
                            [[p.file, p.path, str(p.committed)[:40], str(p.fresh)[:40], p.why] for p in problems[:40]]))
        raise CheckError(f"{len(problems)} mismatch(es) between {out} and a fresh reproduction "
                         f"({n} JSON files compared)")
    say(f"reproduce --check passed: {n} JSON files agree with {out} within the tolerances "
        "of flexctl/io/check.py", "green")
