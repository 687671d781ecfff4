"""`plant:` changes the simulated arm only, and equals a robot file edited by hand to the same values."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from flexctl.config.schema import load_config
from flexctl.core.kinematics import jacobian
from flexctl.core.plant import FlexibleJointPlant
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import scenario_from_config
from flexctl.sim.runner import Command
from tests.conftest import CONFIGS, PAPER_CFG

ROBOT = CONFIGS / "robots" / "paper-arm.yaml"
GAINS = {"kp": [2400.0, 4000.0, 850.0, 170.0, 150.0, 170.0], "kd": [160.0, 270.0, 56.0, 11.5, 10.3, 11.6]}


class Recorder:
    """A PD strategy that keeps what the runner hands it."""

    name = "recorder"

    def reset(self, ctx):
        self.ctx = ctx

    def command(self, obs):
        return Command(self.ctx.target_q[obs.k])

    def stats(self):
        return {}


def _cfg(tmp_path, robot=ROBOT, k_max=40, **sections) -> object:
    d = yaml.safe_load(PAPER_CFG.read_text())
    d["robot"] = str(robot)
    d["sim"]["k_max"] = k_max
    d.update(sections)
    p = tmp_path / f"cfg{len(list(tmp_path.glob('cfg*.yaml')))}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return load_config(p)


def test_plant_section_changes_only_the_simulated_arm(tmp_path):
    nom = scenario_from_config(_cfg(tmp_path))
    sc = scenario_from_config(_cfg(tmp_path, plant={"stiffness_scale": 2.0, "link_mass_scale": 1.2,
                                                   "motor_inertia_scale": 1.5}))
    K0, J0 = nom.plant.K, nom.plant.J
    # the controller's side: model, gains and the MPC/estimator model are the nominal robot
    assert np.array_equal(sc.plant.K, K0) and np.array_equal(sc.plant.J, J0)
    assert np.array_equal(sc.gains.kp, nom.gains.kp) and np.array_equal(sc.gains.kd, nom.gains.kd)
    assert np.array_equal(sc.plant.model.mass, nom.plant.model.mass)
    # the simulated side
    assert np.allclose(sc.true_plant.K, 2 * K0) and np.allclose(sc.true_plant.J, 1.5 * J0)
    assert np.allclose(sc.true_plant.model.mass, 1.2 * nom.model.mass)
    rec = Recorder()
    res = run_strategy(sc, rec)
    assert rec.ctx.model is sc.plant and rec.ctx.gains is sc.gains
    hier = make_strategy("hierarchical", sc)
    run_strategy(sc, hier)
    assert hier.ctx.model is sc.plant and np.array_equal(hier.ctx.model.K, K0)  # MPC and estimator model
    # the run starts at rest in the *simulated* arm's static equilibrium: theta - q = G_true(q0) / K_true
    q0 = res.q[0]
    G_true = sc.true_plant.dyn.gravity(q0)
    assert np.allclose(res.theta[0] - q0, G_true / (2 * K0), rtol=0, atol=1e-15)
    assert not np.allclose(G_true, nom.plant.dyn.gravity(q0))
    nominal = run_strategy(nom, Recorder())
    assert np.max(np.abs(res.q - nominal.q)) > 1e-5  # the arm moved differently


def _edited_robot(tmp_path, k_scale, m_scale, j_scale, fr, sd):
    d = yaml.safe_load(ROBOT.read_text())
    for j in d["joints"]:  # (PyYAML reads "1.0e4" as a string: convert)
        j["stiffness_nm_rad"] = float(j["stiffness_nm_rad"]) * k_scale
        j["mass_kg"] = float(j["mass_kg"]) * m_scale
        j["inertia_kg_m2"] = [float(v) * m_scale for v in j["inertia_kg_m2"]]
        j["motor_inertia_kg_m2"] = float(j["motor_inertia_kg_m2"]) * j_scale
        j["viscous_friction_nms_rad"] = fr
        j["spring_damping_nms_rad"] = sd
    p = tmp_path / "edited-arm.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def test_perturbed_plant_equals_hand_edited_robot(tmp_path):
    k, m, j, fr, sd = 0.5, 1.2, 1.5, 1.0, 0.3
    control = {"pd": GAINS}  # same explicit gains on both sides: the bandwidth rule would use each nominal
    by_hand = scenario_from_config(_cfg(tmp_path, robot=_edited_robot(tmp_path, k, m, j, fr, sd), control=control))
    by_cfg = scenario_from_config(_cfg(tmp_path, control=control, plant={
        "stiffness_scale": k, "link_mass_scale": m, "motor_inertia_scale": j,
        "viscous_friction_nm_s_rad": fr, "spring_damping_nm_s_rad": sd}))
    a, b = by_hand.true_plant, by_cfg.true_plant
    for name in ("K", "J", "Fr", "Dsp"):
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=1e-14, atol=0), name
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-2, 2, (5, 6)), rng.uniform(-1, 1, (5, 6))
    (Ha, ba), (Hb, bb) = a.mass_and_bias(q, qd), b.mass_and_bias(q, qd)
    assert np.allclose(Ha, Hb, rtol=1e-12, atol=1e-14) and np.allclose(ba, bb, rtol=1e-12, atol=1e-12)
    ra = run_strategy(by_hand, make_strategy("pd", by_hand))
    rb = run_strategy(by_cfg, make_strategy("pd", by_cfg))
    assert np.allclose(ra.q, rb.q, rtol=0, atol=1e-11) and np.allclose(ra.theta, rb.theta, rtol=0, atol=1e-11)


def test_payload_is_a_point_mass_at_the_terminal_point(tmp_path):
    """H gains mp Jv' Jv and G gains -mp Jv' g (Jv: the terminal point's Jacobian), the closed form."""
    mp = 2.5
    nom = scenario_from_config(_cfg(tmp_path)).plant
    pay = scenario_from_config(_cfg(tmp_path, plant={"payload_kg": mp})).true_plant
    g = nom.model.gravity
    for q in np.random.default_rng(1).uniform(-2, 2, (4, 6)):
        Jv = jacobian(nom.model, q)[:3]
        assert np.allclose(pay.dyn.mass_matrix(q), nom.dyn.mass_matrix(q) + mp * Jv.T @ Jv, atol=1e-12)
        assert np.allclose(pay.dyn.gravity(q), nom.dyn.gravity(q) - mp * Jv.T @ g, atol=1e-10)


def test_coulomb_friction_is_smoothed_sign(paper_model):
    fc = np.array([1.0, 2.0, 0.5, 0.0, 0.1, 0.2])
    p = FlexibleJointPlant(paper_model, coulomb_nm=fc, coulomb_velocity_rad_s=1e-3)
    nom = FlexibleJointPlant(paper_model)
    q = np.full(6, 0.3)
    qd = np.array([0.5, -0.2, 0.1, 1.0, -1.0, 0.05])  # all >> 1e-3 rad/s: tanh = sign
    assert np.allclose(p.mass_and_bias(q, qd)[1] - nom.mass_and_bias(q, qd)[1], fc * np.sign(qd), atol=1e-12)
    assert np.allclose(p.mass_and_bias(q, np.zeros(6))[1], nom.mass_and_bias(q, np.zeros(6))[1], atol=0)
    assert np.array_equal(p.equilibrium(q), nom.equilibrium(q))


def test_per_joint_length_must_match_the_robot(tmp_path):
    """6-value plant entries on a robot of another joint count are a config error naming the field."""
    from flexctl.config.plant import PlantConfig
    from flexctl.core.robot import RobotModel
    from flexctl.errors import ConfigError
    from flexctl.experiments.scenario import simulated_plant

    model = RobotModel.from_params("two", "standard", np.array([[0, 0.3, 0], [0, 0.2, 0]]), mass=[1, 1],
                                   motor_inertia=[0.1, 0.1], stiffness=[100, 100])
    with pytest.raises(ConfigError, match="plant: stiffness_scale"):
        simulated_plant(PlantConfig(stiffness_scale=[1.0] * 6), model, file="x.yaml")
