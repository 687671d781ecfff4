"""The model-based baselines (``pd-gravity``, ``feedforward``) and the strategy registry.

References: the static equilibrium of the flexible-joint model (closed form), a tight
``solve_ivp`` integration of the plant under the continuously applied flatness torque,
and the paper scenario run through the real command line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tests.conftest import PAPER_CFG, invoke_cli
from flexctl.cli.app import main
from flexctl.config.schema import load_config
from flexctl.core.plant import FlexibleJointPlant, join_state
from flexctl.core.poly353 import Trajectory353
from flexctl.core.robot import RobotModel
from flexctl.errors import InputError
from flexctl.experiments import strategies as registry
from flexctl.experiments.compare import compare
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import build_scenario
from flexctl.sim.runner import Command, PDStrategy
from flexctl.sim.strategies.inverse_dynamics import flat_reference, hold_times


def _static_scenario(q_deg):
    cfg = load_config(PAPER_CFG, ["sim.k_max=100"])
    w = np.radians(np.tile(np.asarray(q_deg, dtype=float), (4, 1)))
    return build_scenario(cfg, Trajectory353(w, np.array([1.0, 1.0, 1.0])), target_source={"kind": "static"})


def test_pd_gravity_holds_a_static_pose_with_zero_link_error():
    """At rest at q_d under gravity the spring carries G and the motor sits at its set point."""
    sc = _static_scenario([10.0, -40.0, 30.0, 0.0, 20.0, 0.0])  # joints 2-3 carry gravity here
    g = sc.plant.dyn.gravity(sc.target.waypoints_rad[0])
    assert np.max(np.abs(g[1:3])) > 10.0  # N m: a real load, so plain PD must sag
    pdg = run_strategy(sc, make_strategy("pd-gravity", sc))
    assert np.max(np.abs(pdg.q - pdg.target)) < 1e-10
    assert np.allclose(pdg.set_points[-1], pdg.target[-1] + g / sc.plant.K, atol=1e-12)
    plain = run_strategy(sc, make_strategy("pd", sc))
    sag = np.abs(plain.q[-1] - plain.target[-1])
    assert np.max(sag) > 1e-3  # rad: the plain PD's steady-state gravity sag K_p^-1 G + K^-1 G


def _flexible_two_link():
    model = RobotModel.from_params(
        "flex2", "standard", np.array([[0.0, 0.5, 0.0], [0.0, 0.4, 0.0]]),
        mass=np.array([1.3, 0.8]), com=np.array([[-0.3, 0, 0], [-0.25, 0, 0]]),
        inertia=np.array([np.diag([0, 0, 0.03]), np.diag([0, 0, 0.02])]),
        motor_inertia=np.array([0.05, 0.03]), stiffness=np.array([60.0, 40.0]),
        friction=np.array([0.1, 0.05]), gravity=np.array([0.0, -9.81, 0.0]))
    return FlexibleJointPlant(model)


@pytest.mark.slow
def test_flatness_torque_applied_continuously_tracks_the_target():
    """The plant under tau_d(t), integrated by DOP853 at rtol 1e-11, stays on q_d within 1e-6 rad."""
    plant = _flexible_two_link()
    traj = Trajectory353(np.array([[0.2, -0.3], [0.5, 0.1], [0.9, 0.4], [1.1, 0.2]]), np.array([0.5, 0.4, 0.5]))
    delta = 2e-4
    t0 = -4 * delta  # at rest before the start: the flat state there is the static equilibrium
    ref0 = flat_reference(plant, traj.derivatives, np.array([t0]), delta)
    s = join_state(ref0.q[0], ref0.theta[0], ref0.qd[0], ref0.thetad[0])
    assert np.allclose(s, plant.equilibrium(traj.waypoints_rad[0]), atol=1e-12)

    def rhs(t, x):
        return plant.rhs(x, flat_reference(plant, traj.derivatives, np.array([t]), delta).tau[0])

    # the flat torque carries a smoothed impulse of width 2 delta wherever q''' jumps: at the start,
    # the two junctions and the end
    jumps = np.concatenate([[0.0], np.cumsum(traj.times_s)])
    knots = np.concatenate([[t0], *[[tj - 2 * delta, tj + 2 * delta] for tj in jumps], [traj.duration_s + 0.2]])
    errs = []
    for a, b in zip(knots[:-1], knots[1:]):
        fine = (b - a) < 5 * delta
        sol = solve_ivp(rhs, (a, b), s, method="DOP853", rtol=1e-11, atol=1e-12,
                        max_step=delta / 8 if fine else np.inf, dense_output=True)
        assert sol.success
        t = np.linspace(a, b, 50)
        errs.append(np.max(np.abs(sol.sol(t)[:2].T - traj.evaluate(t)[0])))
        s = sol.y[:, -1]
    assert max(errs) < 1e-6, errs
    # the same torque without the motor-side terms (rigid-body feed-forward) is far off: the check can fail
    rigid = flat_reference(plant, traj.derivatives, np.array([0.7]), delta)
    assert not np.allclose(rigid.theta, rigid.q, atol=1e-3)


def test_hold_times_centre_the_reference_on_the_pd_updates():
    t_set, t_tau = hold_times(np.array([0, 3]), 0.02, 30, "mid_sample")
    h = 0.02 / 30
    assert np.allclose(t_set, [np.mean(np.arange(30) * h), 0.06 + np.mean(np.arange(30) * h)])
    assert np.allclose(t_tau, [0.01, 0.07])
    assert np.array_equal(hold_times(np.array([2]), 0.02, 30, "sample_instant")[0], [0.04])


@pytest.fixture(scope="module")
def paper_runs():
    sc = build_scenario(load_config(PAPER_CFG))
    table, _ = compare(sc, ["pd", "pd-gravity", "feedforward", "hierarchical"], "pd")
    return table


@pytest.mark.slow
def test_feedforward_on_the_paper_scenario(paper_runs):
    """Nominal terminal SSE of the flatness feed-forward PD at most 0.05 mm^2 (plain PD: ~3.3e4)."""
    ff = paper_runs.scores["feedforward"]
    assert ff.terminal_sse_mm2 <= 0.05
    assert paper_runs.scores["pd-gravity"].terminal_sse_mm2 < 0.05 * paper_runs.scores["pd"].terminal_sse_mm2
    d = paper_runs.to_dict()
    assert d["baseline"] == "pd" and set(d["strategies"]) == {"pd", "pd-gravity", "feedforward", "hierarchical"}
    for name, e in d["strategies"].items():
        assert set(e) >= {"terminal_sse_mm2", "joint_sse_deg2", "improvement_pct"}
        assert len(e["joint_sse_deg2"]) == 6 and set(e["improvement_pct"]) >= {"terminal", "joints"}
    assert d["strategies"]["pd"]["improvement_pct"]["terminal"] == 0.0


class _HoldStart:
    """A test strategy: hold the first target point (registered below, nowhere else)."""

    name = "test-hold-start"

    def reset(self, ctx):
        self.q0 = ctx.target_q[0]

    def command(self, obs):
        return Command(self.q0)

    def stats(self):
        return {}


def test_a_registered_strategy_is_accepted_by_simulate_and_compare(tmp_path):
    registry.register("test-hold-start", lambda sc: _HoldStart(), "hold the start (test)")
    try:
        for args in (["simulate", str(PAPER_CFG), "--strategy", "test-hold-start"],
                     ["compare", str(PAPER_CFG), "--strategies", "pd,test-hold-start", "--no-sweep"]):
            out = tmp_path / args[0]
            with pytest.raises(SystemExit) as exc:
                main([*args, "--set", "sim.k_max=20", "-q", "--out", str(out)])
            assert exc.value.code in (0, None)
        assert json.loads((tmp_path / "simulate" / "summary.json").read_text())["strategy"] == "test-hold-start"
        d = json.loads((tmp_path / "compare" / "compare.json").read_text())
        assert list(d["strategies"]) == ["pd", "test-hold-start"]
    finally:
        registry._REGISTRY.pop("test-hold-start", None)


def test_unknown_strategy_names_exit_2_naming_them():
    r = invoke_cli("compare", str(PAPER_CFG), "--strategies", "pd,mpc-magic", "--no-sweep")
    assert r.returncode == 2 and "mpc-magic" in r.stderr and "feedforward" in r.stderr
    assert "Traceback" not in r.stderr
    r = invoke_cli("simulate", str(PAPER_CFG), "--strategy", "nope")
    assert r.returncode == 2 and "nope" in r.stderr
    with pytest.raises(InputError, match="more than once"):
        registry.check_strategy_names(["pd", "pd"], "--strategies")
    assert isinstance(make_strategy("pd", build_scenario(load_config(PAPER_CFG, ["sim.k_max=5"]))), PDStrategy)
