"""Flexible-joint plant and the trapezoid-window integrator: invariants, limits and a solve_ivp reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexctl.config.schema import load_config
from flexctl.core.integrator import TrapezoidWindowIntegrator
from flexctl.core.kinematics import fk
from flexctl.core.plant import FlexibleJointPlant, split_state
from flexctl.core.robot import RobotModel
from flexctl.experiments.scenario import build_scenario
from flexctl.sim.ivp_reference import fingerprint, reference_pd_run
from flexctl.sim.runner import PDStrategy, SimSettings, simulate
from tests.conftest import PAPER_CFG, ROOT

N = 6
REF_FILE = ROOT / "flexctl" / "resources" / "reference" / "paper_pd_reference.npz"


def _free_run(plant, s0, windows, h=0.02 / 30, m=30, tau=None):
    """Integrate with a constant torque (no feedback); returns all node states."""
    integ = TrapezoidWindowIntegrator(plant, h, m)
    tau = np.zeros(plant.n) if tau is None else tau
    Kx = np.zeros((plant.n, 4 * plant.n))
    u = np.tile(tau, (m, 1))
    out = [s0[None]]
    s = s0
    for _ in range(windows):
        r = integ.step(s, Kx, u)
        assert r.converged
        out.append(r.states[1:])
        s = r.states[-1]
    return np.concatenate(out)


def test_energy_conserved_without_torque_and_damping(paper_plant):
    """tau = 0, no damping: kinetic + gravity + spring energy is conserved.

    Stated bound: over 2 s (100 samples, 3000 trapezoid sub-steps, wrist mode at 2.5 kHz
    not resolved by the step) the energy stays within 1e-4 of the energy in motion
    (max of kinetic + spring energy); measured 1.3e-5.
    """
    s0 = paper_plant.equilibrium(np.radians([10, -20, 30, -40, 50, -60]))
    s0[N:2 * N] += 0.002  # deflect the springs
    s0[3 * N:] += 0.3  # spin the rotors
    S = _free_run(paper_plant, s0, 100)
    E = paper_plant.energy(S)
    q, th, qd, thd = split_state(S, N)
    moving = paper_plant.dyn.kinetic_energy(q, qd) + 0.5 * np.sum(paper_plant.J * thd ** 2, axis=1) \
        + 0.5 * np.sum(paper_plant.K * (th - q) ** 2, axis=1)
    drift = np.max(np.abs(E - E[0]))
    assert drift / moving.max() < 1e-4, drift / moving.max()
    assert np.ptp(moving) > 0.1 * moving.max()  # energy really moves between forms


def _rigid_solution(model, tau, q0, t_end):
    from flexctl.core.dynamics import Dynamics

    dyn = Dynamics(model)

    def rhs(_t, x):
        q, qd = x[:N], x[N:]
        H, b = dyn.mass_and_bias(q, qd)
        return np.r_[qd, np.linalg.solve(H + np.diag(model.motor_inertia), tau - b)]

    sol = solve_ivp(rhs, (0, t_end), np.r_[q0, np.zeros(N)], method="DOP853", rtol=1e-11, atol=1e-12)
    return sol.y[:N, -1]


def test_stiff_limit_approaches_rigid_arm(paper_model):
    """As K grows, the link motion approaches the rigid arm with inertia H + J (error ~ 1/K)."""
    q0 = np.radians([5, -10, 15, -20, 25, -30])
    tau = np.array([8.0, -60.0, -20.0, 0.6, 0.4, 0.2])
    t_end = 0.2
    q_rigid = _rigid_solution(paper_model, tau, q0, t_end)
    errs = []
    for K in (1e4, 1e5, 1e6):
        model = RobotModel(**{**paper_model.__dict__, "stiffness": np.full(N, K)})
        plant = FlexibleJointPlant(model)
        # consistent start: springs pre-loaded so that link and rotor accelerate together
        H, b = plant.dyn.mass_and_bias(q0, np.zeros(N))
        qdd = np.linalg.solve(H + np.diag(plant.J), tau - b)
        s0 = np.r_[q0, q0 + (H @ qdd + b) / K, np.zeros(2 * N)]
        S = _free_run(plant, s0, int(round(t_end / 0.02)), tau=tau)
        errs.append(np.max(np.abs(S[-1, :N] - q_rigid)))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.02 * errs[0]  # two decades of K: error down by more than 50x
    assert errs[2] < 1e-4


@pytest.mark.slow
def test_integrator_matches_solve_ivp_on_a_segment(paper_plant):
    """Live check: the first 0.5 s of the paper PD run against DOP853 at rtol 1e-10."""
    sc = build_scenario(load_config(PAPER_CFG))
    settings = SimSettings(k_max=25)
    fast = simulate(sc.plant, sc.gains, sc.target.evaluate, PDStrategy(), settings)
    ref = reference_pd_run(sc.plant, sc.gains, sc.target.evaluate, settings)
    S = ref["states"]
    err_q = np.max(np.abs(fast.q - S[:, :N]), axis=0)
    assert np.all(err_q[:3] < 1e-5) and np.all(err_q[3:] < 1e-4), err_q
    dp = np.linalg.norm(fk(sc.model, fast.q)[0] - fk(sc.model, S[:, :N])[0], axis=1) * 1e3
    assert dp.max() < 0.01
    # the stored full-run reference starts like this live one: angles to 1e-9 rad; velocities to 1e-6 rad/s,
    # since DOP853 at rtol 1e-10 fixes the stiff wrist mode's velocity (1.6e4 rad/s mode) only to about
    # 1e-7 rad/s (6e-8 seen between numpy/scipy builds)
    stored = np.load(REF_FILE)["states"][:26]
    assert np.allclose(stored[:, :2 * N], S[:, :2 * N], rtol=0, atol=1e-9)
    assert np.allclose(stored[:, 2 * N:], S[:, 2 * N:], rtol=0, atol=1e-6)


@pytest.mark.slow
def test_integrator_matches_stored_full_reference():
    """The full paper PD run (705 samples) against the stored DOP853 reference (rtol 1e-10).

    Targets (issue 3): < 1e-5 rad on joints 1-3, < 1e-4 rad on joints 4-6, < 0.01 mm terminal.
    """
    assert REF_FILE.exists(), "flexctl/resources/reference/paper_pd_reference.npz is missing: run benchmarks/make_reference.py"
    stored = np.load(REF_FILE)
    sc = build_scenario(load_config(PAPER_CFG))
    assert str(stored["fingerprint"]) == fingerprint(sc.plant, sc.gains, stored["set_points"], sc.settings), \
        "the stored reference is stale: rerun benchmarks/make_reference.py"
    fast = simulate(sc.plant, sc.gains, sc.target.evaluate, PDStrategy(), sc.settings)
    S = stored["states"]
    err_q = np.max(np.abs(fast.q - S[:, :N]), axis=0)
    dp = np.linalg.norm(fk(sc.model, fast.q)[0] - fk(sc.model, S[:, :N])[0], axis=1) * 1e3
    assert np.all(err_q[:3] < 1e-5) and np.all(err_q[3:] < 1e-4), err_q
    assert dp.max() < 0.01, dp.max()


def test_initial_state_is_static_equilibrium(paper_plant):
    q0 = np.radians([3, 20, -30, 10, 40, 0])
    s = paper_plant.equilibrium(q0)
    qdd, thdd = paper_plant.accelerations(s, paper_plant.K * (s[N:2 * N] - s[:N]))
    assert np.allclose(qdd, 0, atol=1e-8) and np.allclose(thdd, 0, atol=1e-8)  # rounding / H66 = 4e-5


def test_wrist_mode_frequency(paper_plant):
    """docs/model.md: the light wrist link gives a mode near sqrt(K / 4e-5) = 1.6e4 rad/s."""
    w = paper_plant.natural_frequencies(np.zeros(N))
    assert 1.5e4 < w.max() < 1.7e4
