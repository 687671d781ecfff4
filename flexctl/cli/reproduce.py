"""``flexctl reproduce``: every paper result from the configs, REPORT.md, figures; ``--check`` against the committed one."""

from __future__ import annotations

import tempfile
from pathlib import Path

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import OverwriteOpt, ResumeOpt, SetOpt, compile_notice, load, multi_run, progress_bar, table
from flexctl.errors import CheckError, InputError

SECTIONS = ("planning", "table6", "noise", "disturbance", "sweep", "study", "robustness", "bench")  # = experiments.reproduce.SECTIONS
DEFAULT_OUT = Path("results/paper")


def _reference() -> dict | None:
    """The stored solve_ivp reference of a source checkout (absent from an installed wheel)."""
    import flexctl  # noqa: PLC0415
    from flexctl.io.reference import load_reference  # noqa: PLC0415

    return load_reference(Path(flexctl.__file__).resolve().parents[1] / "tests" / "data" / "paper_pd_reference.npz")


def run_reproduction(out: Path, sections: tuple[str, ...], workers: int | None, *, overwrite: bool,
                     sets: list[str] | None = None, quiet: bool = False, resume: bool = False) -> None:
    """Reproduce ``sections`` into ``out`` (staged; ``overwrite`` replaces only an earlier flexctl run).

    Under the interrupt policy of multi-run commands (:func:`flexctl.cli.common.multi_run`):
    each finished section is kept; ``resume`` runs only the sections still missing.
    """
    import shutil  # noqa: PLC0415

    from flexctl import __version__  # noqa: PLC0415
    from flexctl.experiments.reproduce import reproduce as reproduce_sections  # noqa: PLC0415
    from flexctl.io.reproduction import write_reproduction  # noqa: PLC0415 - matplotlib
    from flexctl.io.results import Manifest, commit_text  # noqa: PLC0415
    from flexctl.resources import example_config  # noqa: PLC0415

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
            from flexctl.hw.session import emulated_runs  # noqa: PLC0415 - pty machinery only when asked

            return emulated_runs(load(example_config("learm.yaml")), stage / "_bench_runs", on_event=None)

        def on_step(done: int, total: int, text: str) -> None:
            say(f"reproduce: {text}", "dim", err=True)
            upd(done, total + 1)

        rep = reproduce_sections(cfg, sections, workers=workers, reference=reference, bench=bench,
                                 on_step=on_step, log=run.journal)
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
    from flexctl.io.check import compare_trees  # noqa: PLC0415

    if not out.is_dir():
        raise InputError(f"--check: no committed reproduction at {out} (a source checkout has results/paper; "
                         "give its path with --out, or run `flexctl reproduce` without --check to write one)")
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
