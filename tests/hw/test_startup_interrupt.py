"""Ctrl-C while the bench waits at start-up (sensors silent) stops at once, not after the timeout."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from hw_bench_helpers import ROOT, port_args, read_summary, start_emulator



@pytest.mark.realtime
def test_ctrl_c_during_start_up_aborts_at_once(bench_config, tmp_path):
    out = tmp_path / "run"
    em = start_emulator(bench_config)
    master, slave = os.openpty()  # a serial port on which no sensor ever speaks
    args = port_args(em)
    args[args.index(next(a for a in args if a.startswith("forearm=")))] = f"forearm={os.ttyname(slave)}"
    try:
        env = {**os.environ, "COLUMNS": "200"}
        env.pop("FLEXCTL_DEBUG", None)
        proc = subprocess.Popen([sys.executable, "-m", "flexctl", "hw", str(bench_config), *args,
                                 "--out", str(out), "--set", "hw.startup_timeout_s=120"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        deadline = time.monotonic() + 60
        while not (out / "log.csv").exists():  # the run folder exists: ports open, start-up under way
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)  # far below the 120 s start-up timeout
    finally:
        em.stop()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 7, (proc.returncode, stderr)
    assert "Ctrl-C" in stderr and "Traceback" not in stderr
    assert read_summary(out)["status"] == "interrupted"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["overrides"] == ["hw.startup_timeout_s=120"] and manifest["command"] == "hw"
