"""Figure conventions: the case window is found in any case description, noise folders get a spread plot."""

from __future__ import annotations

import pytest

from flexctl.io.figures import case_window
from tests.conftest import PAPER_CFG, invoke_cli


def test_case_window_from_paper_case2_and_from_combined_cases():
    assert case_window({"kind": "step_disturbance", "start_s": 5.0, "duration_s": 1.0, "joints": [1]}) == (5.0, 6.0)
    nested = {"cases": ["noise", "disturbance"],
              "measurement": {"kind": "combined", "parts": [{"kind": "uniform_noise"},
                                                            {"kind": "step_disturbance", "start_s": 2.0,
                                                             "duration_s": 0.5}]}}
    assert case_window(nested) == (2.0, 2.5)
    assert case_window({"kind": "nominal"}) is None and case_window(None) is None


@pytest.mark.slow
def test_plot_of_a_noise_folder_draws_the_seed_spread(tmp_path):
    out = tmp_path / "noise"
    r = invoke_cli("noise", str(PAPER_CFG), "--seeds", "2", "--strategies", "pd,feedforward", "--set", "sim.k_max=20",
                "-q", "--out", str(out))
    assert r.returncode == 0, r.stderr
    r = invoke_cli("plot", str(out))
    assert r.returncode == 0, r.stderr
    png = out / "figures" / "noise_seed_spread.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "figures" / "seed0" / "fig10_terminal_xy.png").exists()
