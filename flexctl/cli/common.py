"""Helpers shared by the command modules: config loading, output folders, rich rendering.

Light at import (no numpy, pydantic, rich or flexctl.experiments): the modules that
need them are imported inside the helpers, so a command module stays cheap to import.
"""

from __future__ import annotations

import json
from enum import Enum
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

import typer

from flexctl.cli.app import console, shown_text
from flexctl.errors import InputError

if TYPE_CHECKING:  # pragma: no cover - typing only
    from rich.table import Table

    from flexctl.config.schema import FlexctlConfig

__all__ = ["ConfigArg", "OutOpt", "SetOpt", "OverwriteOpt", "ExecutorName", "ExecutorOpt", "SchedulerOpt",
           "WorkersOpt", "ResumeOpt", "load", "compile_notice", "resolve_out", "multi_run", "shown_text", "table", "print_json", "progress_bar", "fmt"]

ConfigArg = typer.Argument(..., help="YAML config file (see `flexctl schema`).", show_default=False)
OutOpt = typer.Option(None, "--out", "-o",
                      help="Output folder (default: a new folder under results/runs/<command>/).")
OverwriteOpt = typer.Option(False, "--overwrite",
                            help="Replace an earlier flexctl run in --out (a folder holding a flexctl "
                                 "manifest.json and only the files it lists); nothing else is ever deleted.")


SetOpt = typer.Option(None, "--set",
                      help="Override a config value: KEY=VALUE with a dotted KEY and a YAML VALUE "
                           "(repeatable), e.g. --set sim.dt_s=0.01 --set control.mpc.np=20.",
                      show_default=False)


class ExecutorName(str, Enum):
    """Where independent runs go (see :mod:`flexctl.experiments.executor`)."""

    local = "local"
    dask = "dask"


ExecutorOpt = typer.Option(ExecutorName.local, "--executor", "-e",
                           help="local: processes on this machine; dask: a Dask cluster "
                                "(pip install 'flexctl\\[dask]').")
SchedulerOpt = typer.Option(None, "--scheduler",
                            help="Dask scheduler address (tcp://host:8786); without it --executor dask "
                                 "starts a LocalCluster for the run.")
WorkersOpt = typer.Option(None, "--workers", "-j", min=1,
                          help="Processes (local) or LocalCluster workers (default: the CPU count; with "
                               "--scheduler the cluster's own workers run the tasks).")


def load(path: Path, sets: list[str] | None = None) -> "FlexctlConfig":
    """Load and validate a config with ``--set`` overrides (errors become exit code 2)."""
    from flexctl.config.schema import load_config  # pydantic only when a command runs

    return load_config(path, sets or ())


def compile_notice() -> None:
    """Say on stderr when this run first has to compile the numerical kernels (once per install)."""
    from flexctl.cli.app import say
    from flexctl.core.kernels import notify_compiles  # numba; every caller runs kernels

    notify_compiles(lambda name: say("compiling flexctl's numerical kernels for this machine (once after an "
                                     "install or upgrade, about 15-60 s; later runs load them from the cache)",
                                     err=True))


def resolve_out(out: Path | None, command: str) -> Path:
    """``--out`` or a fresh ``results/runs/<command>/<timestamp>/``; names the staging folders
    that killed runs left beside it (and how to remove them)."""
    from flexctl.io.results import default_out_dir, partials_near

    folder = out if out is not None else default_out_dir(command)
    left = partials_near(folder)
    if left:
        from flexctl.cli.app import say

        shown = ", ".join(shown_text(str(p)) for p in left[:3]) + (f" and {len(left) - 3} more" if len(left) > 3 else "")
        say(f"note: {len(left)} unfinished staging folder(s) of killed flexctl runs: {shown}; "
            f"`flexctl <command> ... --resume --out DIR` takes over the finished runs of a multi-run command, "
            f"`flexctl clean {shown_text(str(folder.parent))}` removes them", err=True)
    return folder


ResumeOpt = typer.Option(False, "--resume",
                         help="Continue an interrupted run in --out (Ctrl-C, SIGTERM, or a killed run's staging "
                              "folder): keep its finished runs and run only the missing ones.")


@contextmanager
def multi_run(out: Path | None, manifest: Any, *, overwrite: bool, resume: bool,
              identity: Any = None) -> Iterator[Any]:
    """Open the output folder of a multi-run command under the interrupt policy.

    Yields a :class:`flexctl.io.multirun.MultiRun` (``.stage`` to write into, ``.journal``
    to pass to the study as its task log). Ctrl-C or SIGTERM keeps the finished runs in the
    folder (manifest ``status: interrupted``, what is ``missing``), prints where and how to
    resume, and exits 130 / 143; ``resume`` continues such a run. One call adopts the whole
    policy (see :mod:`flexctl.io.multirun`).
    """
    from flexctl.cli.app import interrupt_reported, say
    from flexctl.errors import Terminated, as_interrupt
    from flexctl.io.multirun import multi_run_dir

    if resume and out is None:
        raise InputError("--resume needs --out: the folder of the interrupted run")
    command = manifest.command
    folder = resolve_out(out, command)
    try:
        with multi_run_dir(folder, manifest, overwrite=overwrite, resume=resume, identity=identity) as run:
            if run.resumed_from is not None:
                say(f"resuming {shown_text(str(run.resumed_from))}: {run.resumed} finished runs kept, "
                    "running the rest", err=True)
            yield run
    except BaseException as raised:
        exc = as_interrupt(raised)
        if exc is None:
            raise
        kept = getattr(exc, "flexctl_kept", None)
        how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        if kept:
            say(f"{command} {how}: {kept['finished']} finished runs are kept in {shown_text(str(folder))} "
                f"({kept['missing']} missing, listed in its manifest.json); to complete it, run the same command "
                f"with --resume --out {shown_text(str(folder))}", err=True)
        else:
            say(f"{command} {how} before any run finished; nothing was kept", err=True)
        interrupt_reported()
        raise exc from None


def check_port_path(port: str, label: str) -> None:
    """Refuse a port that names a regular file or a folder (a serial port is a device, a pty or a
    URL such as ``socket://``): a clear :class:`HardwareError` instead of the serial library's
    "Inappropriate ioctl for device". A path that does not exist is left to the serial layer."""
    import os
    import stat

    from flexctl.errors import HardwareError

    if "://" in port:
        return
    try:
        mode = os.stat(port).st_mode
    except OSError:
        return
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        kind = "a regular file" if stat.S_ISREG(mode) else "a folder"
        raise HardwareError(f"{label}: {shown_text(port)} is {kind}, not a serial port (expected a device such "
                            "as /dev/ttyUSB0 or /dev/rfcomm0, or a pty of `flexctl hw emulate`)")


def announce_bench(session: Any, n_targets: int) -> None:
    """Check the bench session's port paths, then say what runs (the log is named when it is written)."""
    from flexctl.cli.app import say

    if not session.dry_run and session.arm_port:
        check_port_path(session.arm_port, "--port")
    for name, port in session.sensor_ports.items():
        check_port_path(port, f"--sensor-port {shown_text(name)}")
    say(f"bench: {shown_text(session.strategy)}, {n_targets} targets"
        + (" (dry run: the arm port is not used)" if session.dry_run else ""), "dim", err=True)


def fmt(x: Any, digits: int = 4) -> str:
    """Compact number formatting for tables."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if x == 0:
            return "0"
        ax = abs(x)
        if ax >= 1e5 or ax < 1e-3:
            return f"{x:.{digits - 1}e}"
        return f"{x:.{digits}g}" if ax < 1 else f"{x:,.{max(digits - len(str(int(ax))), 1)}f}"
    return str(x)


def table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]], caption: str | None = None) -> "Table":
    """A rich table of ``rows`` (numbers through :func:`fmt`), first column left-aligned."""
    from rich.table import Table

    t = Table(title=shown_text(title), caption=None if caption is None else shown_text(caption),
              show_lines=False, header_style="bold")
    for i, c in enumerate(columns):
        # fold: a long cell (a strategy name, a swept key=value) continues on the next line at a
        # narrow terminal instead of being cut with an ellipsis, so no value is ever lost
        t.add_column(c, justify="left" if i == 0 else "right", overflow="fold")
    for r in rows:
        t.add_row(*["\n".join(shown_text(x) for x in v.split("\n")) if isinstance(v, str) else fmt(v)
                    for v in r])
    return t


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout (machine-readable output)."""
    from flexctl.io.results import to_jsonable

    typer.echo(json.dumps(to_jsonable(obj)))


@contextmanager
def progress_bar(description: str, total: int, enabled: bool = True) -> Iterator[Callable[[int, int], None]]:
    """A rich progress bar with elapsed time and ETA; yields ``update(done, total)``.

    Used by every multi-run command. Drawn on the terminal only (transient, nothing in
    a pipe or log); ``enabled=False`` (``--quiet``) draws nothing.
    """
    if not enabled:
        yield lambda done, tot: None
        return
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    with Progress(TextColumn("{task.description}", style="bold", markup=False), BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("eta"),
                  TimeRemainingColumn(), console=console.real, transient=True) as prog:
        task = prog.add_task(description, total=total)

        def update(done: int, tot: int) -> None:
            prog.update(task, completed=done, total=tot)

        yield update
