"""Every input is read bounded by the bytes read, not by the size a file claims (issue 26).

A stream, a FIFO or a device is cut at the limit and refused with exit code 2, in bounded
memory: the reproductions are `flexctl check /dev/zero` (grew to 19 GB), a FIFO, a pipe on
stdin and `bench --compare /dev/zero`.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from flexctl.config import limits
from flexctl.config.loader import read_bounded, read_yaml
from flexctl.config.planfile import read_plan_file
from flexctl.errors import ConfigError, InputError
from tests.conftest import PAPER_CFG, ROOT

MEMORY_CAP = 1_500_000_000  # bytes of address space for the child: far below what an unbounded read takes


def _capped() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def _flexctl(*args: str, stdin=None) -> subprocess.Popen:
    env = {**os.environ, "FLEXCTL_DEBUG": "", "COLUMNS": "120"}
    return subprocess.Popen([sys.executable, "-m", "flexctl", *args], cwd=ROOT, env=env, stdin=stdin,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_capped)


def _finish(proc: subprocess.Popen) -> tuple[int, str]:
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def test_check_dev_zero_exits_2_in_bounded_memory():
    rc, err = _finish(_flexctl("check", "/dev/zero"))
    assert rc == 2, err
    assert "/dev/zero" in err and f"more than {limits.MAX_FILE_BYTES} bytes" in err
    assert "Traceback" not in err and "MemoryError" not in err


def _endless_writer(fh) -> threading.Thread:
    def write() -> None:
        try:
            while True:
                fh.write(b"a: 1\n" * 10_000)
        except (BrokenPipeError, OSError, ValueError):
            pass

    t = threading.Thread(target=write, daemon=True)
    t.start()
    return t


def test_check_of_an_endless_fifo_exits_2(tmp_path):
    fifo = tmp_path / "cfg.yaml"
    os.mkfifo(fifo)
    proc = _flexctl("check", str(fifo))
    with open(fifo, "wb") as fh:  # blocks until flexctl opens it for reading
        t = _endless_writer(fh)
        rc, err = _finish(proc)
    t.join(5)
    assert rc == 2, err
    assert "a stream or device" in err and "Traceback" not in err


def test_check_of_an_endless_pipe_on_stdin_exits_2():
    proc = _flexctl("check", "/dev/stdin", stdin=subprocess.PIPE)
    t = _endless_writer(proc.stdin.buffer)
    err = proc.stderr.read()
    proc.wait(timeout=120)
    t.join(5)
    assert proc.returncode == 2, err
    assert f"more than {limits.MAX_FILE_BYTES} bytes" in err


def test_bench_compare_dev_zero_exits_2_before_benchmarking():
    rc, err = _finish(_flexctl("bench", "--compare", "/dev/zero", "--no-processes"))
    assert rc == 2, err
    assert "--compare /dev/zero" in err and "more than" in err


def test_read_bounded_stops_at_limit_plus_one_byte(tmp_path):
    ok = tmp_path / "ok.bin"
    ok.write_bytes(b"x" * 1000)
    assert read_bounded(ok, 1000, InputError) == b"x" * 1000
    big = tmp_path / "big.bin"
    big.write_bytes(b"x" * 1001)
    with pytest.raises(InputError, match="more than 1000 bytes"):
        read_bounded(big, 1000, InputError)

    class Counting:  # a file object that counts what is read from it
        def __init__(self) -> None:
            self.n = 0

    # /dev/zero: the reader asks for at most limit + 1 bytes in total
    seen = Counting()
    real_open = Path.open

    def counting_open(self, *a, **k):
        fh = real_open(self, *a, **k)
        real_read = fh.read

        def read(size=-1):
            assert size != -1, "an unbounded read"
            data = real_read(size)
            seen.n += len(data)
            return data

        return type("F", (), {"read": staticmethod(read), "__enter__": lambda s: s,
                              "__exit__": lambda s, *e: fh.close()})()

    Path.open = counting_open
    try:
        with pytest.raises(InputError):
            read_bounded("/dev/zero", 5000, InputError)
    finally:
        Path.open = real_open
    assert seen.n == 5001


def test_yaml_calibration_and_robot_reads_go_through_the_bound(tmp_path):
    """Calibration and servo-model files are read by read_yaml (config/hw.py), like configs and robots."""
    big = tmp_path / "calibration.yaml"
    big.write_bytes(b"# " + b"x" * limits.MAX_FILE_BYTES + b"\n")
    with pytest.raises(ConfigError, match="more than"):
        read_yaml(big)
    assert read_yaml(PAPER_CFG)["robot"]


def test_plan_file_from_a_device_is_refused():
    with pytest.raises(InputError, match=r"plan file /dev/zero: more than \d+ bytes"):
        read_plan_file("/dev/zero")
    with pytest.raises(InputError, match="not found"):
        read_plan_file("/nonexistent/plan.json")
