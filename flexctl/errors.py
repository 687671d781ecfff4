"""The one domain error hierarchy of flexctl.

Every error a user can cause or meet is a :class:`FlexctlError`; the CLI maps
``exit_code`` to the process exit status and prints ``str(error)`` without a
traceback. Library callers catch the subclass they care about.

Exit codes
----------
1  unexpected internal failure (a bug: please report it)
2  bad input: configuration, command-line values, output folder
3  planning failed (no feasible plan within the configured bounds)
4  simulation diverged or was stopped
5  optimisation solver failure that could not be handled
6  hardware: serial port missing, busy, forbidden, or protocol failure
7  hardware safety stop (sensor timeout, limit fault, interrupted run)
8  ``reproduce --check`` found results that differ from the committed ones
9  hardware set-point guard: a bench set point chattered (reversed) or left its path
   beyond ``hw.guard``; the arm was stopped with a hold (a safety stop of its own)
"""

from __future__ import annotations


class FlexctlError(Exception):
    """Base class of every error flexctl raises on purpose."""

    exit_code: int = 1


class InputError(FlexctlError):
    """Bad user input that is not a config file (CLI value, unreachable point, ...)."""

    exit_code = 2


class ConfigError(InputError):
    """A configuration file is unreadable, malformed or invalid.

    Parameters
    ----------
    file : str
        Path of the offending file (as given by the user).
    problems : list of str
        One line per problem: ``field.path: got VALUE; expected ...``.
    """

    def __init__(self, file: str, problems: list[str]) -> None:
        self.file = file
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"invalid config {file}:\n{lines}")


class OutputError(InputError):
    """The output folder cannot be used (exists and is not empty, not writable)."""


class PlanningError(FlexctlError):
    """No plan could be found (infeasible bounds, singular system)."""

    exit_code = 3


class SimulationError(FlexctlError):
    """The simulation diverged or left its configured bounds."""

    exit_code = 4


class SolverError(FlexctlError):
    """An optimisation solver failed and no documented fallback applies."""

    exit_code = 5


class HardwareError(FlexctlError):
    """Serial port or device problem (missing, busy, forbidden, bad reply)."""

    exit_code = 6


class SafetyStop(HardwareError):
    """The bench loop stopped the arm for safety (sensor timeout, Ctrl-C, fault)."""

    exit_code = 7


class SetpointGuardStop(SafetyStop):
    """The bench's set-point guard stopped the arm (set-point chatter or an excursion beyond the path)."""

    exit_code = 9


class CheckError(FlexctlError):
    """A reproduction check found differences with the committed results."""

    exit_code = 8


class Terminated(KeyboardInterrupt):
    """SIGTERM (``kill``, ``timeout``, a batch scheduler) received: handled like Ctrl-C.

    A subclass of :class:`KeyboardInterrupt`, so every clean-up that Ctrl-C runs (a pool's
    workers stopped, a bench run's arm stopped, a study's finished runs kept) runs for it
    too; the command line exits with ``exit_code`` 143 (128 + SIGTERM) instead of 130.
    Not a :class:`FlexctlError`: nothing went wrong, the run was asked to stop.
    """

    exit_code = 143


def as_interrupt(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM behind ``exc``, or None.

    A signal that arrives while compiled code (a numba kernel) runs raises its
    ``KeyboardInterrupt`` inside that call, and the call then fails with a ``SystemError``
    ("returned a result with an exception set") caused by it: that is an interrupt too.
    """
    seen = 0
    while exc is not None and seen < 10:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        if not isinstance(exc, SystemError):
            return None
        exc = exc.__cause__ or exc.__context__
        seen += 1
    return None
