"""Shared fixtures: the repository paths, the paper robot, two CLI runners (a subprocess, in process)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
PAPER_CFG = CONFIGS / "paper.yaml"


@pytest.fixture(scope="session")
def paper_model():
    from flexctl.config.schema import load_robot

    return load_robot("paper-arm", base=CONFIGS).to_model()


@pytest.fixture(scope="session")
def paper_plant(paper_model):
    from flexctl.core.plant import FlexibleJointPlant

    return FlexibleJointPlant(paper_model)


@pytest.fixture(scope="session")
def table4_rad() -> np.ndarray:
    from flexctl import paper

    return np.radians(np.array(paper.TABLE4_DEG))


def sigint_as_at_a_terminal() -> None:
    """``preexec_fn`` of a child the test will Ctrl-C: SIGINT at its default action.

    A command started in the background by a non-interactive shell (``cmd &``, ``nohup``)
    inherits SIGINT ignored, by POSIX convention, and flexctl respects that (only SIGTERM
    reaches it there); a test of Ctrl-C must give its child the terminal's default instead.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the real ``flexctl`` entry point in a subprocess (exit codes, stderr, no traceback)."""
    env = {**os.environ, "COLUMNS": "120", "FLEXCTL_DEBUG": ""}
    return subprocess.run([sys.executable, "-m", "flexctl", *args], cwd=cwd or ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


class _EntryPoint:
    """``flexctl.cli.app.main`` as click's ``CliRunner`` calls a command (``.name``, ``.main(args=...)``)."""

    name = "flexctl"

    def main(self, args=(), **_: object) -> None:
        from flexctl.cli import app as cli_app

        # a fresh process makes its rich consoles on first use, after COLUMNS is set: so does each call here
        cli_app.console._real = cli_app.err_console._real = None
        cli_app.main(list(args))


def invoke_cli(*args: str, cwd: Path | None = None, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """Run a ``flexctl`` command in this process, through the app's error boundary.

    Click's ``CliRunner`` (typer's base) captures stdout and stderr and calls :func:`flexctl.cli.app.main` with
    ``argv``: the same commands, exit codes and messages as the console script, but no new
    interpreter (0.5-1.5 s of start-up per call here) and never the ``os._exit`` fast exit, which
    only a process's own command line takes. For the contract of a command (exit code, message,
    files written); tests about the process itself (signals, exit path, start-up) use :func:`run_cli`.
    ``env`` adds to (or, with None values, removes from) the environment for the call.
    Returns a ``CompletedProcess`` like :func:`run_cli`.
    """
    from click.testing import CliRunner

    with contextlib.chdir(cwd or ROOT):
        res = CliRunner().invoke(_EntryPoint(), list(args), env={"COLUMNS": "120", "FLEXCTL_DEBUG": "", **(env or {})})
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception  # main() turns every error into SystemExit: anything else is a test bug
    return subprocess.CompletedProcess(["flexctl", *args], res.exit_code, res.stdout, res.stderr)


@pytest.fixture
def cli():
    return invoke_cli
