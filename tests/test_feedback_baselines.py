"""The integral and torque-feedback baselines against their static closed forms.

A constant link torque ``tau_e`` on joint 1 of the paper arm (its axis is vertical, so
gravity never depends on it) while the arm holds a pose: at rest the link equation
gives ``K (theta - q) = -tau_e`` and the motor equation ``K (theta - q) = Kp (theta_set -
theta) + tau_ff``. So ``feedforward`` leaves the link error ``tau_e (1/K + 1/Kp)``;
``feedforward-i`` removes it, its integral state settling at ``-tau_e (1/K + 1/Kp)``;
``torque-feedback`` (``u = u_n + K_T (u_n - tau_J)``) settles where ``tau_J = u_n``, so it
leaves the feed-forward's error whatever ``K_T``, while it changes the transient.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import PAPER_CFG

TAU_E = 5.0  # N m on joint 1
HOLD = ["plan.waypoints_deg=[[10, 5, -5, 20, 10, 0], [10, 5, -5, 20, 10, 0], [10, 5, -5, 20, 10, 0], "
        "[10, 5, -5, 20, 10, 0]]", "sim.target.times_s=[1.0, 1.0, 1.0]", "sim.k_max=600",
        f"cases.external_torque.torque_nm=[{TAU_E}, 0, 0, 0, 0, 0]", "cases.external_torque.start_s=0.5",
        "cases.external_torque.duration_s=100"]


def _run(strategy: str, *sets: str):
    from flexctl.config.schema import load_config
    from flexctl.experiments.cases import case_setup
    from flexctl.experiments.runs import make_strategy, run_strategy
    from flexctl.experiments.scenario import scenario_from_config

    cfg = load_config(PAPER_CFG, [*HOLD, *sets])
    sc = scenario_from_config(cfg)
    setup = case_setup(cfg, ["external_torque"], sc.model.n)
    strat = make_strategy(strategy, sc)
    res = run_strategy(sc, strat, None, None, setup.conditions)
    return sc, strat, res


def test_feedforward_static_error_is_the_closed_form() -> None:
    sc, _, res = _run("feedforward")
    K, kp = sc.plant.K[0], sc.gains.kp[0]
    err = res.q[-1, 0] - res.target[-1, 0]
    assert err == pytest.approx(TAU_E * (1 / K + 1 / kp), rel=1e-3)


def test_integral_action_removes_a_constant_link_torque_exactly() -> None:
    sc, strat, res = _run("feedforward-i", "control.baselines.integral_gain_per_s=5")
    K, kp = sc.plant.K[0], sc.gains.kp[0]
    assert abs(res.q[-1, 0] - res.target[-1, 0]) < 1e-5 * TAU_E * (1 / K + 1 / kp)
    assert strat.x[0] == pytest.approx(-TAU_E * (1 / K + 1 / kp), rel=1e-4)
    # the other joints, untouched by the torque, stay where they are
    assert np.max(np.abs(res.q[-1, 1:] - res.target[-1, 1:])) < 1e-6


def test_integral_clamp_bounds_the_state() -> None:
    bound = 1e-4  # smaller than the 5.05e-4 rad the torque needs
    sc, strat, res = _run("feedforward-i", f"control.baselines.integral_bound_rad={bound}")
    assert abs(strat.x[0]) == pytest.approx(bound)
    K, kp = sc.plant.K[0], sc.gains.kp[0]
    assert res.q[-1, 0] - res.target[-1, 0] == pytest.approx(TAU_E * (1 / K + 1 / kp) - bound, rel=1e-3)


def test_torque_feedback_keeps_the_static_stiffness_and_changes_the_transient() -> None:
    runs = {g: _run("torque-feedback", f"control.baselines.torque_feedback_gain={g}") for g in (0.0, 0.5)}
    sc = runs[0.0][0]
    K, kp = sc.plant.K[0], sc.gains.kp[0]
    for g, (_, _, res) in runs.items():
        assert res.q[-1, 0] - res.target[-1, 0] == pytest.approx(TAU_E * (1 / K + 1 / kp), rel=1e-3), g
    a, b = (runs[g][2].q[:, 0] for g in (0.0, 0.5))
    assert np.max(np.abs(a - b)) > 1e-3 * TAU_E * (1 / K + 1 / kp)  # the torque loop acts in the transient
    assert np.array_equal(a, _run("feedforward")[2].q[:, 0])  # K_T = 0 is the feed-forward
