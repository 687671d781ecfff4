"""Fixtures of the bench tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hw_bench_helpers import ROOT, SHORT_TARGETS


@pytest.fixture(scope="session")
def bench_config(tmp_path_factory) -> Path:
    """configs/learm.yaml with the short target list (robot resolved by name)."""
    data = yaml.safe_load((ROOT / "configs" / "learm.yaml").read_text())
    data["hw"]["targets"] = SHORT_TARGETS
    data["hw"]["lead_in_s"] = 1.0
    path = tmp_path_factory.mktemp("cfg") / "bench.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
