"""The CLI process: it ends without the interpreter's teardown and loses nothing by it; no pydantic plugin scan.

``flexctl`` as a process (``python -m flexctl``) calls ``os._exit`` once the command has
returned, stdout/stderr are flushed and the ``atexit`` handlers have run. Checked here
against the normal exit (``FLEXCTL_DEBUG=1``): the same files byte for byte, the same exit
codes and messages; threads still running keep the normal exit.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from flexctl import __version__
from tests.conftest import PAPER_CFG, ROOT

_SHORT = ("--set", "sim.k_max=20")


def _flexctl(*args: str, debug: bool = False) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "120", "FLEXCTL_DEBUG": "1" if debug else ""}
    return subprocess.run([sys.executable, "-m", "flexctl", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env=env)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.slow
def test_a_simulate_process_writes_the_same_results_as_a_normal_exit(tmp_path):
    fast = _flexctl("simulate", str(PAPER_CFG), "--strategy", "hierarchical", *_SHORT, "-o", str(tmp_path / "fast"))
    slow = _flexctl("simulate", str(PAPER_CFG), "--strategy", "hierarchical", *_SHORT, "-o", str(tmp_path / "slow"),
                    debug=True)
    assert fast.returncode == 0 and slow.returncode == 0, fast.stderr + slow.stderr
    # everything printed arrives through the pipe: the last line names the results folder
    assert fast.stdout.strip().splitlines()[-1] == f"results in {tmp_path / 'fast'}"
    a, b = _files(tmp_path / "fast"), _files(tmp_path / "slow")
    assert sorted(a) == sorted(b) == ["manifest.json", "summary.json", "timeseries.csv"]
    assert a["timeseries.csv"] == b["timeseries.csv"]
    assert len(a["timeseries.csv"].decode().splitlines()) == 1 + 21  # header + samples 0..20


@pytest.mark.slow
def test_exit_codes_and_messages_are_kept(tmp_path):
    assert _flexctl("--version").stdout == f"flexctl {__version__}\n"
    for debug in (False, True):
        r = _flexctl("simulate", str(tmp_path / "absent.yaml"), "-q", debug=debug)
        if not debug:  # FLEXCTL_DEBUG shows the traceback instead of the message
            assert r.returncode == 2 and "error:" in r.stderr and "file not found" in r.stderr, r.stderr
            assert "Traceback" not in r.stderr
        else:
            assert r.returncode == 1 and "Traceback" in r.stderr
    usage = _flexctl("simulate")  # click's usage error
    assert usage.returncode == 2 and "Missing argument" in usage.stderr


_PROBE = """
import atexit, sys, threading, time
from pathlib import Path
out = Path(sys.argv[1])
atexit.register(lambda: (out / "atexit").write_text("ran"))

class Teardown:  # deleted by the interpreter's teardown only
    def __del__(self):
        (out / "teardown").write_text("ran")

keep = Teardown()
if sys.argv[2] == "thread":  # a thread still working when the command returns
    def late():
        time.sleep(0.5)
        (out / "thread").write_text("ran")
    threading.Thread(target=late).start()
from flexctl.cli.app import main
sys.argv = ["flexctl", "--version"]
main()
"""


def _probe(folder: Path, mode: str, debug: bool = False) -> set[str]:
    folder.mkdir()
    env = {**os.environ, "FLEXCTL_DEBUG": "1" if debug else ""}
    r = subprocess.run([sys.executable, "-c", _PROBE, str(folder), mode], capture_output=True, text=True,
                       timeout=120, env=env, cwd=ROOT)
    assert r.returncode == 0 and r.stdout == f"flexctl {__version__}\n", r.stderr
    return {p.name for p in folder.iterdir()}


def test_teardown_is_skipped_but_atexit_handlers_run(tmp_path):
    assert _probe(tmp_path / "fast", "plain") == {"atexit"}
    assert _probe(tmp_path / "debug", "plain", debug=True) == {"atexit", "teardown"}


def test_a_running_thread_keeps_the_normal_exit(tmp_path):
    assert _probe(tmp_path / "thread", "thread") == {"atexit", "teardown", "thread"}


_PLUGINS = """
import atexit, sys
from pathlib import Path
out = Path(sys.argv[1])

def report():  # did pydantic look for plugins in the installed packages' entry points?
    from pydantic.plugin import _loader
    out.write_text(str(_loader._plugins is not None))

atexit.register(report)
from flexctl.cli.app import main
sys.argv = ["flexctl", "check", sys.argv[2]]
main()
"""


@pytest.mark.slow
def test_the_cli_skips_pydantic_plugin_discovery_unless_the_user_sets_it(tmp_path):
    for value, scanned in ((None, "False"), ("0", "True")):
        env = {k: v for k, v in os.environ.items() if k != "PYDANTIC_DISABLE_PLUGINS"}
        if value is not None:
            env["PYDANTIC_DISABLE_PLUGINS"] = value
        out = tmp_path / f"scanned-{value}"
        r = subprocess.run([sys.executable, "-c", _PLUGINS, str(out), str(PAPER_CFG)], capture_output=True,
                           text=True, timeout=300, env=env, cwd=ROOT)
        assert r.returncode == 0, r.stderr
        assert out.read_text() == scanned
