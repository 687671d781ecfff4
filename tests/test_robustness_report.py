"""The reproduction's "Robustness beyond the paper": the study's cases, both filter priors, the report section."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from flexctl.config.schema import load_config
from flexctl.experiments.robust import PRIOR_CASES, PRIORS, REPORT_CASES, robustness_study
from flexctl.experiments.scenario import scenario_from_config
from flexctl.io.report import robustness_section
from tests.conftest import PAPER_CFG

pytestmark = pytest.mark.slow  # the study below: about 300 short runs (25-60 s here)


@pytest.fixture(scope="module")
def study():
    # 8 s of the paper run: the disturbances of cases: start at t = 5 s and last 1 s
    cfg = load_config(PAPER_CFG, ["sim.k_max=400"])
    return robustness_study(cfg, strategies=["pd", "hierarchical-ff"], samples=2, workers=1)


def _sse(row: dict) -> float:
    assert row["status"] == "ok", row
    return row["terminal_sse_mm2"]


def test_every_case_and_strategy_is_run(study):
    assert [c["case"] for c in study.cases] == [label for label, _, _ in REPORT_CASES]
    for c in study.cases:
        assert set(c["results"]) == {"pd", "hierarchical-ff"}
    assert set(study.priors["cases"]) == {label for label, _ in PRIOR_CASES}
    assert study.priors["default"] in PRIORS
    assert study.monte_carlo.samples == 2 and len(study.monte_carlo.rows) == 4


def test_the_cases_do_what_they_say(study):
    by = {c["case"]: c["results"] for c in study.cases}
    nominal = _sse(by["nominal"]["pd"])
    # a physical torque pulse and a real step of the arm both add error to the plain PD
    assert _sse(by["external torque pulse (cases.external_torque)"]["pd"]) > 1.05 * nominal
    assert _sse(by["true-state step (cases.state_step)"]["pd"]) > nominal
    # friction on the links changes the plain PD's lag; doubled stiffness changes its deflection
    assert _sse(by["stiffness 2x"]["pd"]) != pytest.approx(nominal, rel=1e-3)


def test_each_prior_wins_its_own_case(study):
    offset, step = (study.priors["cases"][label] for label, _ in PRIOR_CASES)
    # a sensor offset is best handled by a filter that expects one, a real displacement by one that expects torques
    assert _sse(offset["measurement_offset"]) < _sse(offset["torque"])
    assert _sse(step["torque"]) < _sse(step["measurement_offset"])


def test_report_section_states_the_numbers(study):
    d = study.to_dict()
    text = robustness_section(d, *study.rows(), *study.prior_rows())
    assert text.startswith("## 6c. Robustness beyond the paper")
    assert "Monte-Carlo: 2 draws" in text
    for label, _, _ in REPORT_CASES:
        assert label in text
    assert f"The default is `{study.priors['default']}`" in text
    # the table read back as a reader would: one row per case, one column per strategy, each terminal SSE
    # printed to 4 significant digits (so within 0.05 % of the study's number)
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("| case |"))
    table = [line for line in itertools.takewhile(lambda x: x.startswith("|"), lines[first:]) if line.startswith("| ")]
    columns = [h.strip() for h in table[0].strip("|").split("|")]
    assert columns == ["case", "pd_terminal_sse_mm2", "hierarchical-ff_terminal_sse_mm2"]
    cells = {row[0]: row[1:] for row in ([c.strip() for c in line.strip("|").split("|")] for line in table[1:])}
    for c in study.cases:
        for s, r in c["results"].items():
            cell = cells[c["case"]][columns.index(f"{s}_terminal_sse_mm2") - 1]
            if r["status"] == "ok":
                assert float(cell.replace(",", "")) == pytest.approx(r["terminal_sse_mm2"], rel=5e-4), (c["case"], s)
            else:
                assert cell.startswith(r["status"]), (c["case"], s, cell)


def test_the_pulse_case_reports_its_recovery_against_the_ringing_bound(study):
    """Per joint, the largest link error from 1 s after the pulse's end, and the closed-form 2 tau / K.

    With ``sim.k_max=400`` the run ends 2 s after the pulse: 1 s of recovery window.
    """
    cfg = load_config(PAPER_CFG)
    tau = np.asarray(cfg.cases.external_torque.torque_nm)
    K = scenario_from_config(cfg).model.stiffness
    pulse = next(c for c in study.cases if "external_torque" in c["cases"])
    for r in pulse["results"].values():
        assert np.allclose(r["pulse_ringing_bound_deg"], np.degrees(2 * tau / K), rtol=1e-12)
    pd, hf = (np.asarray(pulse["results"][s]["after_pulse_max_deg"]) for s in ("pd", "hierarchical-ff"))
    assert np.all(pd[:3] > 0.01)  # the plain PD has not recovered: it is still lagging and sagging
    assert np.all(hf[:3] < 0.01)  # the hierarchy's arm joints have
    assert all("after_pulse_max_deg" not in r for c in study.cases if "external_torque" not in c["cases"]
               for r in c["results"].values())
    text = robustness_section(study.to_dict(), *study.rows(), *study.prior_rows())
    assert "**After the torque pulse.**" in text and "2 tau / K" in text
