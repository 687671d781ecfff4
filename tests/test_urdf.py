"""Robots from URDF: the shipped arms against pinocchio, and every refused input named (exit 2).

pinocchio (``pin`` on PyPI, test-only) builds its own model from the same URDF file; joints
off flexctl's chain (the Panda's fingers) are locked at their neutral position with
``buildReducedModel``, which is what flexctl's importer does with them.
"""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from flexctl.config.schema import load_robot
from flexctl.core.dynamics import Dynamics
from flexctl.core.kinematics import fk
from flexctl.errors import ConfigError
from flexctl.resources import robots_dir

import pinocchio as pin  # the independent reference (test extra): a missing one fails, never skips

ARMS = {"panda": "panda_link8", "ur5": "tool0"}


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    # the parsed-chain cache of these tests lives in their tmp folder (also for the CLI subprocesses)
    monkeypatch.setenv("FLEXCTL_CACHE_DIR", str(tmp_path / "cache"))


def _pin_model(name: str, chain: list[str]):
    full = pin.buildModelFromUrdf(str(robots_dir() / f"{name}.urdf"))
    lock = [full.getJointId(j) for j in full.names[1:] if j not in chain]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    assert [model.names[i] for i in range(1, model.njoints)] == chain
    return model


@pytest.mark.parametrize("name", sorted(ARMS))
def test_rigid_body_terms_and_fk_equal_pinocchio(name):
    robot = load_robot(name)
    model = robot.to_model()
    chain = [j.name for j in robot.joints]
    pm = _pin_model(name, chain)
    data = pm.createData()
    tip = pm.getFrameId(ARMS[name])
    dyn = Dynamics(model)
    rng = np.random.default_rng(24)
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    for _ in range(100):
        q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
        qd = rng.normal(0.0, 1.5, model.n)
        H_ref = pin.crba(pm, data, q)
        H_ref = np.triu(H_ref) + np.triu(H_ref, 1).T  # crba fills the upper triangle
        H = dyn.mass_matrix(q)
        np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-9 * np.abs(H_ref).max())
        G_ref = pin.computeGeneralizedGravity(pm, data, q)
        np.testing.assert_allclose(dyn.gravity(q), G_ref, rtol=0, atol=1e-9 * np.abs(G_ref).max())
        nle0 = pin.nonLinearEffects(pm, data, q, np.zeros(model.n))
        np.testing.assert_allclose(dyn.bias(q, np.zeros(model.n)), nle0, rtol=0, atol=1e-9 * np.abs(nle0).max())
        nle = pin.nonLinearEffects(pm, data, q, qd)
        Hm, b = dyn.mass_and_bias(q, qd)
        np.testing.assert_allclose(b, nle, rtol=0, atol=1e-9 * np.abs(nle).max())
        np.testing.assert_allclose(Hm, H_ref, rtol=0, atol=1e-9 * np.abs(H_ref).max())
        pin.framesForwardKinematics(pm, data, q)
        np.testing.assert_allclose(fk(model, q)[0], data.oMf[tip].translation, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fk(model, q)[1], data.oMf[tip].rotation, rtol=0, atol=1e-9)


def test_panda_reading_notes_and_sources():
    robot = load_robot("panda")
    assert robot.to_model().n == 7
    notes = " | ".join(robot.from_urdf.notes)
    assert "panda_finger_joint1 (prismatic, off the chain) locked at 0" in notes
    assert "panda_hand" in notes
    for key in ("stiffness", "motor", "damping", "kinematics", "inertia"):
        assert robot.sources[key]
    # URDF <dynamics damping="0.003"> is the viscous link friction; the limits are <limit> in deg
    assert robot.joints[0].viscous_friction_nms_rad == 0.003
    np.testing.assert_allclose(robot.joints[3].limits_deg, np.degrees([-3.0718, -0.0698]))


# --- small URDFs for the refusals ------------------------------------------------------

INERTIAL = '<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'


def _urdf(joints: str, links=("base", "l1", "l2"), inertial: dict | None = None) -> str:
    inertial = inertial or {}
    body = "".join(f'<link name="{n}">{inertial.get(n, INERTIAL)}</link>' for n in links)
    return f'<?xml version="1.0"?><robot name="t">{body}{joints}</robot>'


def _rev(name, parent, child, kind="revolute", extra=""):
    limit = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if kind in ("revolute", "prismatic") else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>{limit}{extra}</joint>')


GOOD = _rev("j1", "base", "l1") + _rev("j2", "l1", "l2", kind="continuous")

ELASTIC = """
elastic:
  stiffness_nm_rad: 1.0e4
  motor_inertia_kg_m2: 1.0e-4
  gear_ratio: 50
  spring_damping_nms_rad: 0.0
sources: {stiffness: test value, motor: test value, damping: none}
"""


def _config(tmp_path, urdf: str, elastic: str = ELASTIC, tip: str = "l2"):
    (tmp_path / "arm.urdf").write_text(urdf)
    robot = f"name: t\nurdf: arm.urdf\nbase_link: base\ntip_link: {tip}\n" + elastic
    cfg = tmp_path / "cfg.yaml"
    # the cases' default joint lists are 1..6: a 2-joint arm names its own
    cfg.write_text("robot:\n" + textwrap.indent(robot, "  ") + "cases: {disturbance: {joints: [1, 2]}}\n")
    return cfg


def test_a_small_chain_loads_with_continuous_limits(tmp_path):
    from flexctl.config.schema import load_config

    cfg = load_config(_config(tmp_path, _urdf(GOOD)))
    j1, j2 = cfg.robot.joints
    assert j1.limits_deg == pytest.approx(np.degrees([-1, 1]).tolist())
    assert j2.limits_deg == [-360.0, 360.0]
    assert (j1.stiffness_nm_rad, j1.motor_inertia_kg_m2, j1.gear_ratio) == (1.0e4, 1.0e-4, 50)
    assert cfg.robot.to_model().has_dynamics


REFUSALS = [
    ("loop", _urdf(GOOD + _rev("j3", "base", "l2")), ELASTIC, "link 'l2' has two parents"),
    ("prismatic", _urdf(_rev("j1", "base", "l1") + _rev("slide", "l1", "l2", kind="prismatic")), ELASTIC,
     "joint 'slide' is prismatic"),
    ("floating", _urdf(_rev("j1", "base", "l1") + _rev("free", "l1", "l2", kind="floating")), ELASTIC,
     "joint 'free' is floating"),
    ("mimic", _urdf(_rev("j1", "base", "l1") + _rev("m", "l1", "l2", extra='<mimic joint="j1"/>')), ELASTIC,
     "joint 'm' mimics 'j1'"),
    ("no inertial", _urdf(GOOD, inertial={"l2": ""}), ELASTIC, "link 'l2' has no <inertial>"),
    ("no limit", _urdf(_rev("j1", "base", "l1").replace('<limit lower="-1" upper="1" effort="1" velocity="1"/>', "")
                       + _rev("j2", "l1", "l2")), ELASTIC, "revolute joint 'j1' has no <limit"),
    ("missing stiffness", _urdf(GOOD), ELASTIC.replace("  stiffness_nm_rad: 1.0e4\n", ""),
     "elastic.stiffness_nm_rad: missing"),
    ("missing joint value", _urdf(GOOD), ELASTIC.replace("gear_ratio: 50", "gear_ratio: {j1: 50}"),
     "elastic.gear_ratio: no value for joint(s) j2"),
    ("no elastic block", _urdf(GOOD), "sources: {stiffness: a, motor: b, damping: c}\n", "elastic: missing"),
    ("no source", _urdf(GOOD), ELASTIC.replace("motor: test value, ", ""), "sources.motor: missing"),
    ("friction", _urdf(_rev("j1", "base", "l1", extra='<dynamics damping="0.1" friction="0.5"/>')
                       + _rev("j2", "l1", "l2")), ELASTIC, "joint 'j1' has <dynamics friction=0.5>"),
]


@pytest.mark.parametrize("case, urdf, elastic, expected", REFUSALS)
def test_refused_urdf_raises_a_config_error_naming_the_element(tmp_path, case, urdf, elastic, expected):
    from flexctl.config.schema import load_config

    with pytest.raises(ConfigError) as err:
        load_config(_config(tmp_path, urdf, elastic))
    assert expected in str(err.value)


@pytest.mark.slow
@pytest.mark.parametrize("case, urdf, elastic, expected", REFUSALS)
def test_refused_urdf_exits_2_naming_the_element(tmp_path, cli, case, urdf, elastic, expected):
    cfg = _config(tmp_path, urdf, elastic)
    r = cli("check", str(cfg))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert expected in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_tip_not_below_base_and_unknown_link(tmp_path):
    from flexctl.config.schema import load_config

    with pytest.raises(ConfigError, match="tip_link: got 'nowhere'"):
        load_config(_config(tmp_path, _urdf(GOOD), tip="nowhere"))
    cfg = tmp_path / "cfg2.yaml"
    cfg.write_text("robot:\n" + textwrap.indent("name: t\nurdf: arm.urdf\nbase_link: l2\ntip_link: l1\n" + ELASTIC, "  ")
                   + "cases: {disturbance: {joints: [1, 2]}}\n")
    with pytest.raises(ConfigError, match="'l1' is not below base_link 'l2'"):
        load_config(cfg)


def test_the_chain_cache_is_keyed_by_the_file_content(tmp_path, monkeypatch):
    from flexctl.config import urdf as urdf_mod
    from flexctl.config.schema import load_config

    cfg = _config(tmp_path, _urdf(GOOD))
    first = load_config(cfg).robot
    calls = []
    real = urdf_mod.read_chain

    def counting(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(urdf_mod, "read_chain", counting)
    assert load_config(cfg).robot == first and calls == []  # served from the cache
    (tmp_path / "arm.urdf").write_text(_urdf(GOOD.replace('xyz="0 0 0.1"', 'xyz="0 0 0.2"', 1)))
    changed = load_config(cfg).robot
    assert len(calls) == 1 and changed.joints[0].origin_xyz_m == [0.0, 0.0, 0.2]


@pytest.mark.parametrize("config, n", [("panda.yaml", 7), ("ur5.yaml", 6)])
def test_example_configs_run_pd_and_the_hierarchy(config, n):
    import flexctl
    from tests.conftest import CONFIGS

    cfg = flexctl.load_config(CONFIGS / config, overrides=["sim.k_max=40"])
    for strategy in ("pd", "hierarchical"):
        run = flexctl.simulate(cfg, strategy=strategy)
        assert run.q.shape == (41, n) and np.all(np.isfinite(run.q))
        # starts at rest at the first waypoint and follows the plan within a few hundredths of a rad
        np.testing.assert_allclose(run.q[0], np.radians(cfg.plan.waypoints_deg[0]), atol=1e-12)
        assert np.abs(run.q - run.target).max() < 0.05, (strategy, np.abs(run.q - run.target).max(axis=0))
