"""Shared fixtures: the repository paths, the paper robot, a CLI runner."""

from __future__ import annotations

import os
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


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the real ``flexctl`` entry point in a subprocess (exit codes, stderr, no traceback)."""
    env = {**os.environ, "COLUMNS": "120", "FLEXCTL_DEBUG": ""}
    return subprocess.run([sys.executable, "-m", "flexctl", *args], cwd=cwd or ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture
def cli():
    return run_cli
