"""`flexctl robot export` and `robot show`: the URDF round trip and the MJCF run in MuJoCo.

The URDF round trip: the paper arm (standard DH, a joint offset) written as URDF plus its
elastic robot file, read back through the URDF importer, simulates the paper's PD run like the
DH file (1e-9 rad). The MJCF check: MuJoCo (test-only, an independent simulator with its own
integrator) runs the exported arm (rotor hinge with armature J, link hinge with stiffness K)
under the same PD law and set points as flexctl.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import flexctl
from flexctl.config.schema import config_from_mapping, config_mapping, load_robot
from tests.conftest import PAPER_CFG


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXCTL_CACHE_DIR", str(tmp_path / "cache"))


def test_paper_arm_urdf_round_trip_simulates_the_same(tmp_path):
    from flexctl.io.robot_export import urdf_robot_yaml, urdf_text

    rc = load_robot("paper-arm")
    (tmp_path / "pa.urdf").write_text(urdf_text(rc.to_model()))
    (tmp_path / "pa.yaml").write_text(urdf_robot_yaml(rc.to_model(), "pa.urdf", [j.motor_inertia_kg_m2 for j in rc.joints],
                                                      [j.gear_ratio for j in rc.joints], dict(rc.sources)))
    robot = load_robot(str(tmp_path / "pa.yaml"))
    assert robot.from_urdf is not None and robot.dh_convention is None  # really read from the URDF
    a, b = load_robot("paper-arm").to_model(), robot.to_model()
    np.testing.assert_array_equal(b.offset, 0.0)  # the +90 deg offset of joint 2 went into the joint origin
    np.testing.assert_allclose(b.motor_inertia, a.motor_inertia, rtol=1e-15)
    data = config_mapping(PAPER_CFG)
    dh_run = flexctl.simulate(config_from_mapping(data, source_file=str(PAPER_CFG)), strategy="pd")
    urdf_run = flexctl.simulate(config_from_mapping({**data, "robot": str(tmp_path / "pa.yaml")},
                                                    source_file=str(PAPER_CFG)), strategy="pd")
    assert dh_run.q.shape == urdf_run.q.shape == (706, 6)
    for field in ("q", "theta", "qd", "thetad"):
        np.testing.assert_allclose(getattr(urdf_run, field), getattr(dh_run, field), rtol=0, atol=1e-9)
    np.testing.assert_allclose(urdf_run.terminal_mm, dh_run.terminal_mm, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_export_cli_writes_both_files_and_never_replaces_one(tmp_path, cli):
    r = cli("robot", "export", "paper-arm", "--urdf", str(tmp_path / "pa.urdf"), "--mjcf", str(tmp_path / "pa.xml"))
    assert r.returncode == 0, r.stderr
    assert load_robot(str(tmp_path / "pa.yaml")).to_model().n == 6
    assert "balanceinertia" in r.stdout  # the PUMA link-3 inertia is reported

    keep = tmp_path / "arm.yaml"
    keep.write_text("mine")
    r = cli("robot", "export", "paper-arm", "--urdf", str(tmp_path / "arm.urdf"))
    assert r.returncode == 2 and "exists" in r.stderr
    assert keep.read_text() == "mine" and not (tmp_path / "arm.urdf").exists()
    r = cli("robot", "export", "paper-arm")
    assert r.returncode == 2 and "--urdf" in r.stderr


@pytest.mark.slow
def test_robot_show_names_sources_and_urdf(cli):
    r = cli("robot", "show", "ur5", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["joints"] == 6 and info["form"] == "URDF chain" and info["simulable"]
    assert info["from_urdf"]["tip_link"] == "tool0" and len(info["from_urdf"]["sha256"]) == 64
    assert info["chain"][0]["name"] == "shoulder_pan_joint"
    assert info["chain"][0]["reflected_inertia_kg_m2"] == pytest.approx(6e-5 * 101 ** 2, rel=1e-12)
    assert "harmonic" in info["sources"]["stiffness"].lower()
    r = cli("robot", "show", "paper-arm")
    assert r.returncode == 0 and "standard DH" in r.stdout and "paper section 5.2" in r.stdout
    r = cli("robot", "show", "no-such-arm")
    assert r.returncode == 2 and "ROBOT" in r.stderr


def _mujoco_pd(text: str, run, gains, settings, k_end: int, substeps_per_pd: int = 40) -> np.ndarray:
    """The PD law of flexctl (eq. 14, set point held over T, torque held over a PD sub-step) in MuJoCo."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    h = settings.dt_s / settings.pd_substeps
    m.opt.timestep = h / substeps_per_pd
    d.qpos[0::2] = run.theta[0]             # motor joints
    d.qpos[1::2] = run.q[0] - run.theta[0]  # spring joints: q = theta + delta
    q = [run.q[0].copy()]
    for k in range(k_end):
        for _ in range(settings.pd_substeps):
            d.ctrl[:] = -gains.kp * (d.qpos[0::2] - run.set_points[k]) - gains.kd * d.qvel[0::2]
            for _ in range(substeps_per_pd):
                mujoco.mj_step(m, d)
        q.append(d.qpos[0::2] + d.qpos[1::2])
    return np.array(q)


@pytest.mark.slow
def test_mjcf_export_reproduces_the_pd_run_in_mujoco():
    import mujoco  # noqa: F401 - the independent reference (test extra); a missing one fails
    from flexctl.experiments.scenario import scenario_from_config
    from flexctl.io.robot_export import mjcf_text

    k_end = 100  # 2 s of the paper's PD run: the start of the motion, the fast transients
    data = config_mapping(PAPER_CFG)
    # the classic PUMA link-3 inertia (0.066, 0.086, 0.0125) breaks the triangle inequality that MuJoCo
    # enforces (it would change it: balanceinertia); a physical one (Izz 0.021) keeps the comparison exact
    data["robot"]["joints"][2]["inertia_kg_m2"] = [0.066, 0.086, 0.021]
    cfg = config_from_mapping(data, [f"sim.k_max={k_end}"], source_file=str(PAPER_CFG))
    run = flexctl.simulate(cfg, strategy="pd")
    sc = scenario_from_config(cfg)
    text, notes = mjcf_text(sc.plant.model)
    assert notes == ["link 1 (joint1): first link: moments about axes normal to joint 1 raised (no effect on "
                     "the dynamics)"]
    q_mj = _mujoco_pd(text, run, sc.gains, sc.settings, k_end)
    err = np.abs(q_mj - run.q).max(axis=0)
    moved = np.abs(run.q - run.q[0]).max(axis=0)
    # flexctl's trapezoidal integrator is within 1e-5 rad (joints 1-3) / 1e-4 rad (4-6) of an exact
    # solution (docs/model.md); MuJoCo's RK4 at h/40 is far closer, so this bounds the MJCF semantics
    assert np.all(err[:3] < 1e-5) and np.all(err[3:] < 1e-4), err
    assert np.all(err < 0.01 * np.maximum(moved, 1e-3)), (err, moved)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_mjcf_mass_matrix_is_the_flexible_joint_model(name):
    """In MuJoCo's coordinates (theta, delta), q = theta + delta: M = [[H + J, H], [H, H]] (dof order).

    (The paper arm is left out: its PUMA link-3 inertia is changed by MuJoCo's balanceinertia; the PD-run
    test covers it with a physical one.)
    """
    import mujoco
    from flexctl.core.dynamics import Dynamics
    from flexctl.io.robot_export import TINY_INERTIA_KG_M2, mjcf_text

    model = load_robot(name).to_model()
    text, _ = mjcf_text(model)
    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    n = model.n
    rng = np.random.default_rng(7)
    dyn = Dynamics(model)
    for _ in range(5):
        theta, delta = rng.uniform(-1, 1, n), rng.uniform(-0.05, 0.05, n)
        d.qpos[0::2], d.qpos[1::2] = theta, delta
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        M = np.zeros((2 * n, 2 * n))
        mujoco.mj_fullM(m, d, M)  # MuJoCo 4 signature
        H = dyn.mass_matrix(theta + delta)
        scale = np.abs(H).max()
        # the rotors' 1e-12 kg m^2 placeholder inertia and 1e-9 kg masses are far below this tolerance
        np.testing.assert_allclose(M[1::2, 1::2], H, rtol=0, atol=1e-9 * scale + 10 * TINY_INERTIA_KG_M2)
        np.testing.assert_allclose(M[0::2, 1::2], H, rtol=0, atol=1e-9 * scale + 10 * TINY_INERTIA_KG_M2)
        np.testing.assert_allclose(M[0::2, 0::2], H + np.diag(model.motor_inertia), rtol=0, atol=1e-8 * scale)
        # gravity: MuJoCo's bias at rest is G(q) on both dofs of each joint, plus K delta on the spring dofs
        G = dyn.gravity(theta + delta)
        np.testing.assert_allclose(d.qfrc_bias[1::2], G, rtol=0, atol=1e-7 * max(1.0, np.abs(G).max()))
        np.testing.assert_allclose(d.qfrc_passive[1::2], -model.stiffness * delta, rtol=1e-12, atol=1e-9)
