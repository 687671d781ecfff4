"""Helpers for the bench end-to-end tests: the CLI in a subprocess, an in-thread emulator."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path


from flexctl.config.schema import load_config
from flexctl.hw.emulator import BenchEmulator, Faults

ROOT = Path(__file__).resolve().parents[2]

#: Two targets 1 s apart after a 1.0 s lead-in: 3 s of bench time per run.
SHORT_TARGETS = [{"pose_deg": [0, 30, -30, 25, 0, 0], "hold_s": 1.0},
                 {"pose_deg": [0, 5, 0, -5, 0, 0], "hold_s": 1.0}]


def start_emulator(config: Path, faults: Faults | None = None) -> BenchEmulator:
    return BenchEmulator(load_config(config).hw, faults).start()


def cli(args: list[str], timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``python -m flexctl ARGS`` the way a user would (real process, real pyserial)."""
    env = {**os.environ, "COLUMNS": "200"}
    env.pop("FLEXCTL_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "flexctl", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env=env, stdin=subprocess.DEVNULL)


def port_args(em: BenchEmulator, arm: bool = True) -> list[str]:
    out = ["--port", em.ports["arm"]] if arm else []
    for name, path in em.ports["sensors"].items():
        out += ["--sensor-port", f"{name}={path}"]
    return out


def read_log(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(path, newline="") as fh:
        header = next(csv.reader(fh))
    return header, rows


def read_summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())
