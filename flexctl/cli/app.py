"""The ``flexctl`` typer application and its error boundary.

Commands live in sibling modules (``cli/<topic>.py``) that register themselves on
:data:`app`; :mod:`flexctl.cli.commands` lists them. A module is imported only when
one of its commands runs, so ``flexctl --help`` and ``--version`` start fast.
:func:`main` is the console entry point: it maps every
:class:`flexctl.errors.FlexctlError` to its exit code with a one-paragraph
message on stderr and never shows a traceback (set ``FLEXCTL_DEBUG=1`` to see one).
Messages are printed literally: text from the user (a value, a path, a port) is never
read as rich markup.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import importlib.util
import os
import signal
import sys
import threading
import warnings
from typing import Any, Iterator

from typing import TYPE_CHECKING

import typer
from typer.core import TyperCommand, TyperGroup

from flexctl import __version__
from flexctl.cli.commands import COMMANDS
from flexctl.errors import FlexctlError, Terminated, as_interrupt

if TYPE_CHECKING:  # pragma: no cover - typing only
    from rich.console import Console

__all__ = ["app", "console", "err_console", "main", "say", "say_error", "shown_text"]


def _modules(entry: tuple[str, str, str]) -> list[str]:
    """The installed modules of a command-table row (none when its first module is absent)."""
    names = entry[1].split(",")
    if importlib.util.find_spec(names[0]) is None:
        return []
    return [names[0]] + [m for m in names[1:] if importlib.util.find_spec(m) is not None]


def available_commands() -> list[tuple[str, str, str]]:
    """The rows of :data:`flexctl.cli.commands.COMMANDS` whose module is installed."""
    return [e for e in COMMANDS if _modules(e)]


class _LazyGroup(TyperGroup):
    """The root group: imports a command's module the first time the command is needed.

    While the root help is formatted, commands not yet imported are shown from the
    table in :mod:`flexctl.cli.commands` (no import at all).
    """

    _listing = False

    def list_commands(self, ctx: Any) -> list[str]:
        names = [name for name, _, _ in available_commands()]
        return names + [n for n in self.commands if n not in names]

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        entry = next((e for e in available_commands() if e[0] == cmd_name), None)
        if entry is None:
            return None
        if self._listing:
            return TyperCommand(name=cmd_name, help=entry[2])
        for module in _modules(entry):
            importlib.import_module(module)  # registers its commands on ``app``
        built = typer.main.get_command(app)
        for name, cmd in built.commands.items():
            self.commands.setdefault(name, cmd)
        return self.commands.get(cmd_name)

    def format_help(self, ctx: Any, formatter: Any) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


app = typer.Typer(
    cls=_LazyGroup,
    name="flexctl",
    help=(
        "Plan and control a 6-DOF flexible-joint arm: time-optimal 3-5-3 planning (GA, PSO, "
        "exact optimum), MPC set points over joint PD, robustness cases, and a LeArm bench "
        "over serial. Every command reads a validated YAML config and writes CSV/JSON "
        "results with a manifest. Start with `flexctl init` to get example configs."
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

class _LazyConsole:
    """A rich ``Console`` made on first use: importing rich costs 30-60 ms of start-up, and
    ``flexctl --version`` or ``simulate -q`` draw nothing with it. Attribute access is
    forwarded to the real console (:attr:`real`, for APIs that need the object itself)."""

    def __init__(self, **options: Any) -> None:
        self._options = options
        self._real: Console | None = None

    @property
    def real(self) -> "Console":
        if self._real is None:
            from rich.console import Console  # see the class doc

            self._real = Console(**self._options)
        return self._real

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


err_console = _LazyConsole(stderr=True, highlight=False, markup=False)
console = _LazyConsole(highlight=False, markup=False)


def _escaped(text: str) -> str:
    """``text`` line by line through :func:`shown_text` (control characters escaped)."""
    return "\n".join(shown_text(line) for line in str(text).split("\n"))


def shown_text(text: Any) -> str:
    """A user-given string (a name, a path, a port) as printed: control characters escaped.

    Tabs, newlines, ESC and every other C0/C1 control character or bidi override become
    ``\\xNN`` / ``\\uNNNN`` escapes, so a file name or a robot name can never move the cursor,
    change colours or hide text on the terminal. Everything else is left as it is (so the
    function is idempotent: escaping twice changes nothing). Used by ``say``, ``say_error``
    and :func:`table`, so every message and table cell goes through it.
    """
    import unicodedata

    out = []
    for ch in str(text):
        if not (ch.isprintable() or ch == " ") or unicodedata.category(ch) in ("Cc", "Cf"):
            out.append(ch.encode("unicode_escape").decode("ascii"))
        else:
            out.append(ch)
    return "".join(out)


def say(text: str, style: str | None = None, *, err: bool = False) -> None:
    """Print ``text`` literally (never as markup, control characters escaped), optionally in one rich ``style``."""
    from rich.text import Text  # rich only when something is printed

    (err_console if err else console).print(Text(_escaped(text), style=style or ""), soft_wrap=True)


def say_error(label: str, text: str) -> None:
    """``label: text`` on stderr, the label in bold red, the text literally (control characters escaped)."""
    from rich.text import Text

    err_console.print(Text.assemble((f"{label}:", "bold red"), " ", _escaped(text)), soft_wrap=True)


def _version_callback(value: bool) -> None:
    if value:
        say(f"flexctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version_callback, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """flexctl command line."""


def _register_commands() -> None:
    """Import every command module now (for tools that walk ``app``, e.g. typer's CliRunner tests)."""
    for entry in available_commands():
        for module in _modules(entry):
            importlib.import_module(module)


def _teardown_can_be_skipped() -> bool:
    """True when ending the process without the interpreter's teardown loses nothing.

    That needs the command to have left no other thread (a pool's workers, a Dask client's
    event loop, the bench emulator) and no child process behind: those are stopped and
    joined by the normal exit, which then runs.
    """
    if threading.active_count() > 1:
        return False
    mp = sys.modules.get("multiprocessing")  # never imported: no child process
    return mp is None or not mp.active_children()


class _EndBeforeTeardown:
    """Ends the process with ``code`` when the interpreter's last garbage collection finds it.

    An instance is made part of a reference cycle and dropped, with automatic collection
    put off (the threshold raised out of reach; collection stays enabled): nothing frees it until the interpreter, on its way out, has run every ``atexit``
    handler (``logging.shutdown``, finalizers of temporary folders and multiprocessing,
    the caller's own) and flushed stdout and stderr, and then collects garbage before it
    tears the modules down. Its ``__del__`` then calls ``os._exit``: what is skipped is the
    module-by-module teardown (numpy, numba, pydantic, ...), 0.15-0.5 s of a ``simulate``
    process. Only public APIs (``gc``, ``__del__``, ``os._exit``).
    """

    def __init__(self, code: int) -> None:
        self.code = code
        self.cycle = self

    def __del__(self) -> None:
        for stream in (sys.stdout, sys.stderr):
            try:
                if stream is not None:
                    stream.flush()
            except (OSError, ValueError):  # a closed pipe or stream: nothing more can be written to it
                pass
        os._exit(self.code)


def _exit_without_teardown(code: object) -> None:
    """Arrange for the process to end with exit status ``code`` (an int or None) after the
    ``atexit`` handlers, without the interpreter's teardown (see :class:`_EndBeforeTeardown`).

    Does nothing for a non-int code (a message): the normal exit prints it.
    """
    if code is not None and not isinstance(code, int):
        return
    gc.set_threshold(2**31 - 1)  # no automatic collection: only the interpreter's final one finds the cycle
    _EndBeforeTeardown(code or 0)


def main(argv: list[str] | None = None) -> None:
    """Console entry point with the domain-error boundary.

    ``argv`` None (the console script, ``python -m flexctl``) runs the process's own command
    line (without pydantic plugins unless ``PYDANTIC_DISABLE_PLUGINS`` says otherwise) and, once the
    command has returned and everything is written, ends the process without
    the interpreter's teardown (:func:`_exit_without_teardown`) when that is safe
    (:func:`_teardown_can_be_skipped`); the exit status is the same. With ``FLEXCTL_DEBUG`` set,
    or ``argv`` given (a caller in the same interpreter), it raises ``SystemExit`` as usual.
    """
    debug = os.environ.get("FLEXCTL_DEBUG", "") not in ("", "0")
    if argv is None:
        # pydantic looks for plugins in every installed package's entry points when the first model is
        # built (0.05-0.1 s of each command); the CLI's config models use none. A value the user set wins.
        os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "1")
    try:
        with _sigterm_as_interrupt():
            _run(argv, debug)
    except SystemExit as exc:
        if argv is None and not debug and _teardown_can_be_skipped():
            _exit_without_teardown(exc.code)
        raise


_INTERRUPT: dict[str, Any] = {}
"""What stopped the command (``signal``) and whether a message already said so (``reported``)."""


def interrupt_reported() -> None:
    """Say that the command has told the user about its interrupt (no generic message then)."""
    _INTERRUPT["reported"] = True


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While a command runs, SIGTERM raises :class:`flexctl.errors.Terminated` (a KeyboardInterrupt):
    ``kill``, ``timeout`` and batch schedulers stop a run as cleanly as Ctrl-C (exit 143)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum: int, frame: object) -> None:
        _INTERRUPT["signal"] = "SIGTERM"
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(argv: list[str] | None, debug: bool) -> None:
    """Run one command; every outcome ends in ``SystemExit`` with the exit code."""
    if not debug:
        # numpy floating-point warnings (overflow in a diverging run, ...) are not messages for
        # the user: the run's status and the exit code say what happened
        warnings.simplefilter("ignore", RuntimeWarning)
    _INTERRUPT.clear()
    try:
        # standalone mode: typer/click handle usage errors (exit 2) and --help themselves; typer turns
        # Ctrl-C (and so SIGTERM, see _sigterm_as_interrupt) into exit 130
        try:
            app(args=argv, prog_name="flexctl")
        except SystemExit as exc:
            if exc.code != 130:
                raise
            terminated = _INTERRUPT.get("signal") == "SIGTERM"
            if not _INTERRUPT.get("reported"):
                say("terminated (SIGTERM)" if terminated else "interrupted", err=True)
            sys.exit(Terminated.exit_code if terminated else 130)
    except FlexctlError as exc:
        if debug:
            raise
        say_error("error", str(exc))
        sys.exit(exc.exit_code)
    except KeyboardInterrupt as exc:
        say("terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted", err=True)
        sys.exit(Terminated.exit_code if isinstance(exc, Terminated) else 130)
    except Exception as exc:  # the last line of defence: a bug, not a user error
        interrupt = as_interrupt(exc)  # Ctrl-C or SIGTERM inside compiled code
        if interrupt is not None:
            terminated = isinstance(interrupt, Terminated)
            if not _INTERRUPT.get("reported"):
                say("terminated (SIGTERM)" if terminated else "interrupted", err=True)
            sys.exit(Terminated.exit_code if terminated else 130)
        if debug:
            raise
        say_error("internal error", f"{type(exc).__name__}: {str(exc)[:2000]}\n"
                  "This is a bug in flexctl; rerun with FLEXCTL_DEBUG=1 for the traceback and report it.")
        sys.exit(1)
    sys.exit(0)  # click's standalone mode exits itself; this only covers a normal return
