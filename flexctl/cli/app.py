"""The ``flexctl`` typer application and its error boundary.

Commands live in sibling modules (``cli/<topic>.py``) that register themselves on
:data:`app`. :func:`main` is the console entry point: it maps every
:class:`flexctl.errors.FlexctlError` to its exit code with a one-paragraph
message on stderr and never shows a traceback (set ``FLEXCTL_DEBUG=1`` to see one).
"""

from __future__ import annotations

import os
import sys

import typer
from rich.console import Console
from rich.markup import escape

from flexctl import __version__
from flexctl.errors import FlexctlError

app = typer.Typer(
    name="flexctl",
    help=(
        "Plan and control a 6-DOF flexible-joint arm: time-optimal 3-5-3 planning (GA, PSO, "
        "exact optimum), MPC set points over joint PD, robustness cases, and a LeArm bench "
        "over serial. Every command reads a validated YAML config and writes CSV/JSON "
        "results with a manifest."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

err_console = Console(stderr=True, highlight=False)
console = Console(highlight=False)


def _version_callback(value: bool) -> None:
    if value:
        console.print(f"flexctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version_callback, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """flexctl command line."""


def _register_commands() -> None:
    # Imported for their side effect of adding commands to ``app``.
    from flexctl.cli import commands  # noqa: F401


def main(argv: list[str] | None = None) -> None:
    """Console entry point with the domain-error boundary."""
    _register_commands()
    debug = os.environ.get("FLEXCTL_DEBUG", "") not in ("", "0")
    try:
        # standalone mode: typer/click handle usage errors (exit 2) and --help themselves
        app(args=argv, prog_name="flexctl")
    except FlexctlError as exc:
        if debug:
            raise
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}", markup=True, soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)
    except Exception as exc:  # the last line of defence: a bug, not a user error
        if debug:
            raise
        err_console.print(
            f"[bold red]internal error:[/] {type(exc).__name__}: {exc}\n"
            "This is a bug in flexctl; rerun with FLEXCTL_DEBUG=1 for the traceback and report it.",
            soft_wrap=True)
        sys.exit(1)
