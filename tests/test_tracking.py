"""The hierarchy around the feed-forward (``hierarchical-ff``): exact nominally, stable and offset-free under model error.

References: the ``feedforward`` baseline on the same scenario (the nominal case must be
identical), the closed-form static equilibrium (a gravity error is a constant link
torque at rest), and boundedness on the corner plants of the stiffness box.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexctl.config.schema import load_config
from flexctl.core.plant import FlexibleJointPlant
from flexctl.core.poly353 import Trajectory353
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import build_scenario
from flexctl.sim.runner import simulate
from tests.conftest import PAPER_CFG


def _run(sc, name, plant=None):
    return simulate(plant or sc.plant, sc.gains, sc.target.evaluate, make_strategy(name, sc), sc.settings,
                    model=sc.plant)


def test_nominal_run_is_the_feedforward_itself():
    """With the plant equal to the model the deviation is zero and so is every correction."""
    sc = build_scenario(load_config(PAPER_CFG, ["sim.k_max=150"]))
    ff = run_strategy(sc, make_strategy("feedforward", sc))
    hf = run_strategy(sc, make_strategy("hierarchical-ff", sc))
    assert np.max(np.abs(hf.set_points - ff.set_points)) < 1e-9  # rad: the QP's tolerance, nothing more
    assert np.isclose(hf.metrics["terminal_sse_mm2"], ff.metrics["terminal_sse_mm2"], rtol=1e-4)


def test_torque_states_remove_a_static_gravity_error():
    """Link masses 1.2x at a loaded static pose: a constant link torque the model does not know.

    ``pd-gravity`` settles off target by its closed-form deflection; the hierarchy's torque
    states absorb the error and bring the link back towards the target. With the default
    (noise-tolerant) filter tuning this integral action is slow, a time constant of several
    seconds, so the check is the trend over 20 s, not a settled zero.
    """
    cfg = load_config(PAPER_CFG, ["sim.k_max=1000"])
    w = np.radians(np.tile([10.0, -40.0, 30.0, 0.0, 20.0, 0.0], (4, 1)))
    sc = build_scenario(cfg, Trajectory353(w, np.array([1.0, 1.0, 1.0])), target_source={"kind": "static"})
    m = sc.model
    heavy = FlexibleJointPlant(dataclasses.replace(m, mass=m.mass * 1.2, inertia=m.inertia * 1.2))
    s0 = heavy.equilibrium(w[0])
    hf = simulate(heavy, sc.gains, sc.target.evaluate, make_strategy("hierarchical-ff", sc), sc.settings, s0=s0,
                  model=sc.plant)
    pg = simulate(heavy, sc.gains, sc.target.evaluate, make_strategy("pd-gravity", sc), sc.settings, s0=s0,
                  model=sc.plant)
    dG = heavy.dyn.gravity(pg.q[-1]) - sc.plant.dyn.gravity(w[0])
    # pd-gravity at rest: K (theta - q) = G_true(q) and Kp (theta_set - theta) + G_model(q_d) = K (theta - q),
    # so the motor settles dG / Kp short of its set point
    assert np.allclose(pg.set_points[-1] - pg.theta[-1], dG / sc.gains.kp, atol=1e-7)
    assert np.max(np.abs(pg.q[-1] - w[0])) > 1e-3
    err = np.max(np.abs(hf.q - w[0]), axis=1)
    assert err[-1] < 0.4 * np.max(np.abs(pg.q[-1] - w[0]))
    assert err[1000] < 0.6 * err[500] < 0.6 * 0.6 * err[100]  # still shrinking: integral action, not a fixed offset


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_bounded_under_stiffness_error(scale):
    """The corner plants of the stiffness box: the paper's hierarchy diverges here, this one must not."""
    sc = build_scenario(load_config(PAPER_CFG))
    m = sc.model
    plant = FlexibleJointPlant(dataclasses.replace(m, stiffness=m.stiffness * scale))
    hf = _run(sc, "hierarchical-ff", plant)
    assert np.max(np.abs(hf.q - hf.target)) < np.radians(1.0)
    ff = _run(sc, "feedforward", plant)
    assert hf.metrics["terminal_sse_mm2"] < ff.metrics["terminal_sse_mm2"]
