"""``hierarchical-ff`` does no harm off the paper's trajectory (the issue "A hierarchy that generalises").

Closed-loop runs on two held-out motions of the paper arm (other waypoints, the exact time optimum,
a 2 s hold after the motion in which the target holds its last point), each against the
``feedforward`` baseline on the same plant and sensing, and against ``hierarchical-ff-v1`` (the
hierarchy as first built) where that shows the case is one a hierarchy can fail. References: the
feed-forward's own SSE, the plant's and the model's rest equilibria (``equilibrium``), and a Monte
Carlo of rounding errors for the sensor model.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from flexctl.config.plant import PlantConfig
from flexctl.config.schema import load_config
from flexctl.control.tracking import SensorModel
from flexctl.experiments.cases import case_setup, run_case
from flexctl.experiments.planning import plan_from_config, target_from_plan
from flexctl.experiments.scenario import build_scenario, simulated_plant
from tests.conftest import PAPER_CFG

HOLD_S = 2.0
MOTIONS = {  # deg: start, two via points, end (inside the PUMA-560 ranges)
    "reach": [[0, 0, 0, 0, 0, 0], [20, -15, 10, 30, 20, -30], [45, -30, 25, 60, 35, -60],
              [60, -40, 30, 90, 45, -90]],
    "short": [[0, -10, 10, 20, 0, 0], [15, 10, -10, 0, 15, 20], [5, 25, -25, -20, 30, 45],
              [-10, 30, -35, -30, 20, 60]],
}
_PLANS: dict = {}


def _scenario(motion: str, overrides=(), plant: dict | None = None):
    base = [f"plan.waypoints_deg={json.dumps(MOTIONS[motion])}", "plan.method=exact", "plan.mode=sync"]
    if motion not in _PLANS:
        _PLANS[motion] = target_from_plan(plan_from_config(load_config(PAPER_CFG, base)))
    traj, source = _PLANS[motion]
    k_max = math.ceil((traj.duration_s + HOLD_S) / 0.02)
    cfg = load_config(PAPER_CFG, [*base, f"sim.k_max={k_max}", *overrides])
    sc = build_scenario(cfg, traj, target_source=source)
    if plant:
        pc = PlantConfig.model_validate({**cfg.plant.model_dump(), **plant})
        sc = dataclasses.replace(sc, cfg=cfg.model_copy(update={"plant": pc}),
                                 true_plant=simulated_plant(pc, sc.model, sc.plant))
    return sc


def _run(sc, cases, names, seed=None):
    setup = case_setup(sc.cfg, list(cases) or ["external_torque"], sc.model.n, noise_seed=seed)
    if not cases:  # no case: the plant alone differs
        setup = dataclasses.replace(setup, names=(), conditions=dataclasses.replace(setup.conditions, events=()))
    return run_case(sc, setup, names)


def _err_mm(r) -> np.ndarray:
    return np.linalg.norm(r.terminal_mm - r.target_terminal_mm, axis=1)


def _sse(r) -> float:
    return float(r.metrics["terminal_sse_mm2"])


def test_the_declared_encoder_errors_match_a_monte_carlo_of_rounding():
    """Angle error std c/sqrt(12), differenced speed error sqrt(2) c/(sqrt(12) h), correlation 1/sqrt(2)."""
    h, counts = 0.02 / 30, 4096
    c = 2 * np.pi / counts
    rng = np.random.default_rng(0)
    a0 = rng.uniform(-1, 1, 200_000)
    a1 = a0 + rng.uniform(-1, 1, a0.size) * 50 * c  # the next update, many counts away: independent roundings
    e0, e1 = np.round(a0 / c) * c - a0, np.round(a1 / c) * c - a1
    ev = (e1 - e0) / h
    s_a, s_v, corr = SensorModel.from_sensing(h, None, counts).errors(1.0)
    assert s_a == pytest.approx(e1.std(), rel=0.01)
    assert s_v == pytest.approx(ev.std(), rel=0.01)
    assert corr == pytest.approx(np.corrcoef(e1, ev)[0, 1], abs=0.01)
    noisy = SensorModel.from_sensing(h, 1e-3, None).errors(1.0)  # uniform +-1e-3: std 1e-3/sqrt(3), exact speeds
    assert noisy == pytest.approx((np.std(rng.uniform(-1e-3, 1e-3, 200_000)), 0.0, 0.0), rel=0.01)


@pytest.mark.slow
def test_a_20_ms_compute_delay_gives_bounded_error_and_no_ringing_after_the_motion():
    """Link masses 1.2x the model's and a 20 ms delay: within the feed-forward's error, settled in the hold.

    The same case rings after the motion with the hierarchy as first built (no delay model),
    which shows the case is one the check can fail.
    """
    sc = _scenario("short", ["cases.compute_delay.delay_s=0.02"], {"link_mass_scale": 1.2})
    runs = _run(sc, ["compute_delay"], ["hierarchical-ff", "hierarchical-ff-v1", "feedforward"])
    hold_end = runs["feedforward"].t >= runs["feedforward"].t[-1] - 1.0
    new, v1 = _err_mm(runs["hierarchical-ff"]), _err_mm(runs["hierarchical-ff-v1"])
    assert _sse(runs["hierarchical-ff"]) < _sse(runs["feedforward"])
    assert new[hold_end].max() < 0.01  # settled: the last second of the hold
    assert v1[hold_end].max() > 0.1  # the undelayed model rings there
    sp = runs["hierarchical-ff"].set_points[hold_end]
    assert np.ptp(sp, axis=0).max() < 1e-5  # and the set points are still (rad)


@pytest.mark.slow
@pytest.mark.parametrize("counts", [1024, 4096, 65536])
def test_encoder_cases_within_1_2x_of_the_feedforward(counts):
    """Quantised angles with differenced speeds, the default settings (the sensor declared by the case)."""
    sc = _scenario("reach", [f"cases.encoder.counts_per_rev={counts}"])
    runs = _run(sc, ["encoder"], ["hierarchical-ff", "feedforward"])
    assert _sse(runs["hierarchical-ff"]) <= 1.2 * _sse(runs["feedforward"])


@pytest.mark.slow
@pytest.mark.parametrize("stiffness", [2.5, 3.0])
def test_the_start_from_a_different_equilibrium_corrects_no_more_than_the_difference(stiffness):
    """The plant starts at rest at its own equilibrium; its motor angles differ from the model's.

    While the planned motion is still smaller than that difference, no set-point correction is
    larger than it (the hierarchy as first built corrected up to 15-40x more).
    """
    sc = _scenario("reach", plant={"stiffness_scale": stiffness})
    runs = _run(sc, [], ["hierarchical-ff", "hierarchical-ff-v1", "feedforward"])
    n = sc.model.n
    q0 = sc.target.evaluate(np.zeros(1))[0][0]
    diff = np.abs(sc.true_plant.equilibrium(q0)[n:2 * n] - sc.plant.equilibrium(q0)[n:2 * n]).max()
    t = runs["feedforward"].t
    moved = np.abs(sc.target.evaluate(t)[0] - q0).max(axis=1)
    early = moved < diff
    assert early.sum() >= 5  # the start-up window is several samples long
    corr = {s: np.abs(runs[s].set_points - runs["feedforward"].set_points)[early].max()
            for s in ("hierarchical-ff", "hierarchical-ff-v1")}
    assert corr["hierarchical-ff"] <= 1.05 * diff
    assert corr["hierarchical-ff-v1"] > 2 * diff


@pytest.mark.slow
def test_no_noise_driven_start_up_transient():
    """Measurement noise (uniform +-1 mrad): the start-up peak is the feed-forward's, over four seeds."""
    sc = _scenario("short")
    peaks = {s: [] for s in ("hierarchical-ff", "hierarchical-ff-v1", "feedforward")}
    for seed in range(4):
        runs = _run(sc, ["noise"], list(peaks), seed)
        for s, r in runs.items():
            peaks[s].append(_err_mm(r)[r.t <= 0.3].max())
    ff = np.mean(peaks["feedforward"])
    assert np.mean(peaks["hierarchical-ff"]) <= 1.2 * ff
    assert np.mean(peaks["hierarchical-ff-v1"]) > 2 * ff


@pytest.mark.parametrize("motion", ["reach", "short"])
def test_do_no_harm_under_an_unmodelled_spring_damping(motion):
    """Spring damping 50 N m s/rad (not in the model): at most 1.2x the feed-forward's terminal SSE."""
    sc = _scenario(motion, plant={"spring_damping_nm_s_rad": 50.0})
    runs = _run(sc, [], ["hierarchical-ff", "feedforward"])
    assert _sse(runs["hierarchical-ff"]) <= 1.2 * _sse(runs["feedforward"])


@pytest.mark.slow
def test_speed_offsets_settle_exact_sensing_offset_free_under_a_stiffness_error():
    """Stiffness 1.9x, link masses 0.8x, rotor inertia 1.45x, exact sensing: the option settles the hold.

    With two torque states per joint against four measured outputs (two angles, two speeds) the
    filter keeps innovations it cannot explain; at the default settings the hold then rings at
    up to 0.3 mm (tuned: a stationary offset of 0.01-0.04 mm, docs/control.md, point 11). An
    offset on each measured speed (``speed_offsets``, off by default) gives as many disturbance
    states as measured outputs, the condition for offset-free estimation.
    """
    plant = {"stiffness_scale": 1.9, "link_mass_scale": 0.8, "motor_inertia_scale": 1.45}
    runs = {so: _run(_scenario("reach", [f"control.mpc_ff.speed_offsets={so}"], plant), [],
                     ["hierarchical-ff", "feedforward"]) for so in ("true", "false")}
    hold_end = runs["true"]["feedforward"].t >= runs["true"]["feedforward"].t[-1] - 1.0
    new, old = _err_mm(runs["true"]["hierarchical-ff"]), _err_mm(runs["false"]["hierarchical-ff"])
    assert old[hold_end].max() > 0.1  # without the speed offsets the hold rings
    assert new[hold_end].max() < 0.005 and new[-1] < new[hold_end][0]  # with them it settles
    assert _sse(runs["true"]["hierarchical-ff"]) < 0.5 * _sse(runs["false"]["hierarchical-ff"]) \
        < 0.1 * _sse(runs["true"]["feedforward"])
