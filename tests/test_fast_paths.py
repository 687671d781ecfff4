"""The fast paths of issue 14 against independent references.

* The QP shortcut (unconstrained optimum when no bound is active) gives the same MPC
  set points as Clarabel, step by step, on the paper run and on runs with active bounds.
* The compiled kernels against numpy's dense algebra, a direct definition, or a
  differently organised solve of the same trapezoidal equations.
* ``flexctl bench`` targets and ``--compare`` ratios.
* Start-up: what a ``simulate -q`` process imports (and what it need not), cached kernels
  loading from the on-disk cache with the same numbers (and compiling still working), the fast CSV path.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import flexctl.control.mpc as mpc_module
from flexctl.config.schema import load_config
from flexctl.control.linear_mpc import solve_condensed
from flexctl.core import kernels
from flexctl.core.dynamics import Dynamics
from flexctl.core.kinematics import link_transforms
from flexctl.core.qp import solve_qp
from flexctl.core.robot import RobotModel
from flexctl.experiments.bench import TARGETS, bench_row, compare_rows
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import build_scenario
from tests.conftest import PAPER_CFG, invoke_cli
from tests.test_architecture import MODULES, _imports

RNG = np.random.default_rng(14)


def _spd(d: int) -> np.ndarray:
    M = RNG.standard_normal((d, d))
    return M @ M.T + d * np.eye(d)


# -- QP shortcut vs Clarabel on whole runs ---------------------------------------------------

def _run_recording(monkeypatch, overrides: list[str]) -> list[dict]:
    """Run the hierarchical strategy; at every MPC step also solve the same QP with Clarabel.

    The Clarabel reference uses tol 1e-12: at the run's tol 1e-9 Clarabel's own set points
    are only accurate to about 2e-9 rad (measured on the paper run against tol 1e-12, where
    the shortcut and Clarabel agree to 3e-13), so it could not check 1e-9 agreement.
    """
    steps: list[dict] = []

    def both(pred, x0, ref, u_prev, prob, **kw):
        fast = solve_condensed(pred, x0, ref, u_prev, prob, **kw)
        clar = solve_condensed(pred, x0, ref, u_prev, prob, **{**kw, "unconstrained_first": False, "tol": 1e-12})
        steps.append({"method": fast.qp.method, "fast": fast.u, "clarabel": clar.u, "ok": clar.ok,
                      "obj_fast": fast.qp.objective, "obj_clarabel": clar.qp.objective,
                      "lo": prob.u_lo, "hi": prob.u_hi, "u_prev": np.array(u_prev), "du_max": prob.du_max})
        return fast

    monkeypatch.setattr(mpc_module, "solve_condensed", both)
    sc = build_scenario(load_config(PAPER_CFG, overrides))
    res = run_strategy(sc, make_strategy("hierarchical", sc))
    assert res.strategy_stats["mpc"]["fallbacks"] == 0
    return steps


@pytest.mark.slow
def test_shortcut_equals_clarabel_on_the_paper_run(monkeypatch):
    steps = _run_recording(monkeypatch, [])
    assert len(steps) == 706
    assert all(s["method"] == "unconstrained" for s in steps)  # +-180 deg never binds on the paper run
    err = max(np.max(np.abs(s["fast"] - s["clarabel"])) for s in steps)
    assert err < 1e-9, err


@pytest.mark.slow
def test_shortcut_equals_clarabel_with_active_setpoint_bounds(monkeypatch):
    """Set-point bounds of +-140 deg bind on joints 4 and 6 near the end (targets -140.7 and 145.7 deg)."""
    steps = _run_recording(monkeypatch, ["control.mpc.setpoint_bounds_deg=[-140, 140]"])
    fast = [s for s in steps if s["method"] == "unconstrained"]
    clar = [s for s in steps if s["method"] == "clarabel"]
    assert len(clar) > 50 and len(fast) > 50
    # the bounds really bind where Clarabel was needed
    assert any(np.any(np.isclose(np.abs(s["clarabel"][0]), np.radians(140), atol=1e-6)) for s in clar)
    err = max(np.max(np.abs(s["fast"] - s["clarabel"])) for s in fast)
    assert err < 1e-9, err
    # where a bound is active the shortcut declines and the answer is Clarabel's (within its tolerance)
    assert all(np.all(s["fast"] >= s["lo"] - 1e-9) and np.all(s["fast"] <= s["hi"] + 1e-9) for s in clar)


@pytest.mark.slow
def test_shortcut_is_optimal_and_feasible_under_a_rate_limit(monkeypatch):
    """With a rate limit the QP is flat along some moves, so Clarabel's set points are only
    determined to its objective tolerance (1e-4 rad differences between tol 1e-9 and 1e-12);
    the shortcut's answer is then checked as what it is: feasible, and never worse than Clarabel's."""
    steps = _run_recording(monkeypatch, ["control.mpc.rate_limit_rad_s=0.3", "sim.k_max=300"])
    fast = [s for s in steps if s["method"] == "unconstrained"]
    assert len(fast) > 20 and len(fast) < len(steps)  # both paths taken
    for s in fast:
        assert s["obj_fast"] <= s["obj_clarabel"] + 1e-12 * max(1.0, abs(s["obj_clarabel"]))
        moves = np.diff(np.vstack([s["u_prev"], s["fast"]]), axis=0)
        assert np.all(np.abs(moves) <= s["du_max"])


def test_qp_shortcut_declines_when_a_bound_binds_or_p_is_singular():
    P = _spd(4)
    q = RNG.standard_normal(4)
    x_free = np.linalg.solve(P, -q)
    inside = solve_qp(P, q, lb=x_free - 1, ub=x_free + 1, unconstrained_first=True)
    assert inside.method == "unconstrained" and inside.iterations == 0
    assert np.allclose(inside.x, x_free, rtol=0, atol=1e-12)
    binding = solve_qp(P, q, lb=x_free - 1, ub=x_free - 0.5, unconstrained_first=True)
    assert binding.method == "clarabel" and binding.ok
    assert np.all(binding.x <= x_free - 0.5 + 1e-8) and np.any(np.isclose(binding.x, x_free - 0.5, atol=1e-7))
    G = np.ones((1, 4))
    rows = solve_qp(P, q, G, lo=np.array([-np.inf]), hi=np.array([G[0] @ x_free - 0.1]), unconstrained_first=True)
    assert rows.method == "clarabel" and rows.ok and G[0] @ rows.x <= G[0] @ x_free - 0.1 + 1e-8
    singular = np.diag([1.0, 1.0, 0.0, 1.0])
    res = solve_qp(singular, np.array([1.0, 0, 0, 0]), lb=-np.ones(4), ub=np.ones(4), unconstrained_first=True)
    assert res.method == "clarabel" and res.ok


# -- compiled kernels ---------------------------------------------------------------------------

def test_numba_is_confined_to_the_kernels_module():
    users = [m for m, path in MODULES if any(i.split(".")[0] == "numba" for i in _imports(path, m))]
    assert users == ["flexctl.core.kernels"], users


_IMPORTS_OF_A_RUN = """
import sys, contextlib, io
from flexctl.cli.app import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(["simulate", {cfg!r}, "-q", "-s", {strategy!r}, "--set", "sim.k_max=20", "-o", {out!r}])
    except SystemExit as exc:
        assert not exc.code, exc.code
print(sorted(m for m in ("scipy.linalg", "scipy.sparse", "clarabel", "matplotlib", "rich") if m in sys.modules))
"""


@pytest.mark.parametrize("strategy,loaded", [("pd", []), pytest.param("hierarchical", [], marks=pytest.mark.slow)])
def test_a_simulate_process_imports_only_what_it_uses(tmp_path, strategy, loaded):
    """``simulate -q``: no plotting, no rich, no scipy.linalg (the undamped model needs no ``expm``), and
    no Clarabel/scipy.sparse while no bound binds."""
    code = _IMPORTS_OF_A_RUN.format(cfg=str(PAPER_CFG), strategy=strategy, out=str(tmp_path / "run"))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == str(loaded), r.stdout + r.stderr


def test_csv_array_path_writes_the_same_bytes_as_the_row_path(tmp_path):
    from flexctl.io.results import write_csv

    a = RNG.standard_normal((40, 7)) * np.logspace(-300, 300, 7)
    a[0, :5] = [np.nan, np.inf, -np.inf, -0.0, 5e-324]
    header = [f"c{i}" for i in range(7)]
    write_csv(tmp_path / "array.csv", header, a)
    write_csv(tmp_path / "rows.csv", header, [[float(v) for v in row] for row in a])
    assert (tmp_path / "array.csv").read_bytes() == (tmp_path / "rows.csv").read_bytes()
    assert (tmp_path / "array.csv").read_text().splitlines()[1].split(",")[:5] == ["nan", "inf", "-inf", "-0.0",
                                                                                    "5e-324"]


def test_cholesky_kernels_match_numpy():
    M = _spd(12)
    L, Li, ok = kernels.cholesky_factor(M)
    assert ok
    assert np.allclose(L, np.linalg.cholesky(M), rtol=0, atol=1e-12)
    assert np.allclose(Li, np.linalg.inv(np.linalg.cholesky(M)), rtol=0, atol=1e-12)
    B = RNG.standard_normal((12, 5))
    X, ok = kernels.spd_solve(M, B)
    assert ok and np.allclose(X, np.linalg.solve(M, B), rtol=0, atol=1e-12)
    x = B[:, 0].copy()
    assert kernels.cholesky_solve(M, x, np.empty((12, 12))) and np.allclose(x, np.linalg.solve(M, B[:, 0]))
    indefinite = np.diag([1.0, -1.0, 2.0])
    assert not kernels.cholesky_factor(indefinite)[2]
    assert not kernels.spd_solve(indefinite, np.ones((3, 1)))[1]
    assert not kernels.cholesky_solve(np.diag([1.0, np.nan]), np.ones(2), np.empty((2, 2)))


@pytest.mark.parametrize("nc", [1, 3, 8])
def test_block_toeplitz_and_its_product_from_the_definition(nc):
    np_, ny, nu = 8, 2, 3
    G = RNG.standard_normal((np_, ny, nu))
    u = RNG.standard_normal((np_, nu))
    # definition: y(m) = sum_{j <= m} G[m - j] u(j); blocked inputs u(j) = U[min(j, nc - 1)]
    y = np.array([sum(G[m - j] @ u[j] for j in range(m + 1)) for m in range(np_)]).reshape(-1)
    assert np.allclose(kernels.toeplitz_apply(G, u), y, rtol=0, atol=1e-12)
    U = RNG.standard_normal((nc, nu))
    ub = U[np.minimum(np.arange(np_), nc - 1)]
    yb = np.array([sum(G[m - j] @ ub[j] for j in range(m + 1)) for m in range(np_)]).reshape(-1)
    assert np.allclose(kernels.block_toeplitz(G, nc) @ U.reshape(-1), yb, rtol=0, atol=1e-12)


def test_trapezoid_sweep_solves_the_trapezoidal_equations(paper_plant):
    """Each sub-step against a dense 24x24 solve of the two trapezoidal equations, with saturation."""
    p = paper_plant
    n, m, h = 6, 5, 0.02 / 30
    S, Dm = p.lin.S, p.lin.Dm + 0.01 * np.eye(2 * n)  # also exercise a damping term
    q_nodes = np.radians([10, -20, 30, -40, 50, -60]) + 0.01 * RNG.standard_normal((m + 1, n))
    H, b = p.dyn.mass_and_bias(q_nodes, 0.1 * RNG.standard_normal((m + 1, n)))
    Kx = np.hstack([np.zeros((n, n)), np.diag(p.K * 0.01), np.zeros((n, n)), np.diag(p.J * 30)])
    u = RNG.standard_normal((m, n)) * 50
    tau_max = np.full(n, 40.0)
    s0 = np.concatenate([q_nodes[0], q_nodes[0] + 1e-3, 0.1 * RNG.standard_normal(2 * n)])
    states, torques = np.empty((m + 1, 4 * n)), np.empty((m, n))
    assert kernels.trapezoid_sweep(s0, H, b, Kx, u, tau_max, S, Dm, p.J, h, states, torques)
    s = s0
    I2 = np.eye(2 * n)
    for k in range(m):
        tau = np.clip(u[k] - Kx @ s, -tau_max, tau_max)
        M0 = np.block([[H[k], np.zeros((n, n))], [np.zeros((n, n)), np.diag(p.J)]])
        M1 = np.block([[H[k + 1], np.zeros((n, n))], [np.zeros((n, n)), np.diag(p.J)]])
        x0, v0 = s[:2 * n], s[2 * n:]
        a0 = np.linalg.solve(M0, np.r_[-b[k], tau] - S @ x0 - Dm @ v0)
        # unknowns z = [x1, v1]:  x1 - h/2 v1 = x0 + h/2 v0;  M1 v1 + h/2 (S x1 + Dm v1) = M1 v0 + h/2 (M1 a0 + F1)
        A = np.block([[I2, -h / 2 * I2], [h / 2 * S, M1 + h / 2 * Dm]])
        rhs = np.r_[x0 + h / 2 * v0, M1 @ v0 + h / 2 * (M1 @ a0 + np.r_[-b[k + 1], tau])]
        s = np.linalg.solve(A, rhs)
        assert np.allclose(torques[k], tau, rtol=0, atol=1e-9)
        assert np.allclose(states[k + 1], s, rtol=1e-10, atol=1e-12), k
    assert np.any(np.abs(torques) == 40.0)  # saturation was exercised


def test_rigid_body_kernel_modified_dh_against_energy():
    """Modified (Craig) DH: G = dV/dq and 1/2 qd' H qd = kinetic energy of finite-differenced link motion."""
    n = 4
    model = RobotModel.from_params(
        "craig4", "modified", np.array([[0.0, 0.0, 0.1], [np.pi / 2, 0.05, 0.0], [0.0, 0.3, 0.02], [-np.pi / 2, 0.02, 0.25]]),
        offset=np.array([0.1, -0.2, 0.0, 0.3]), mass=np.array([2.0, 1.5, 1.0, 0.5]),
        com=RNG.uniform(-0.1, 0.1, (n, 3)), inertia=np.array([np.diag(RNG.uniform(0.01, 0.05, 3)) for _ in range(n)]),
        gravity=np.array([0.0, 0.0, -9.81]))
    dyn = Dynamics(model)
    q = np.array([0.3, -0.7, 1.1, 0.4])
    qd = np.array([0.5, -0.3, 0.8, -1.2])
    eps = 1e-6
    grad = np.array([(dyn.potential_energy(q + eps * e) - dyn.potential_energy(q - eps * e)) / (2 * eps) for e in np.eye(n)])
    assert np.allclose(dyn.gravity(q), grad, atol=1e-7)
    Tp, Tm, T = link_transforms(model, q + eps * qd), link_transforms(model, q - eps * qd), link_transforms(model, q)
    ke = 0.0
    for i in range(n):
        v = ((Tp[i + 1, :3, 3] + Tp[i + 1, :3, :3] @ model.com[i]) - (Tm[i + 1, :3, 3] + Tm[i + 1, :3, :3] @ model.com[i])) / (2 * eps)
        W = (Tp[i + 1, :3, :3] - Tm[i + 1, :3, :3]) / (2 * eps) @ T[i + 1, :3, :3].T
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        Ib = T[i + 1, :3, :3] @ model.inertia[i] @ T[i + 1, :3, :3].T
        ke += 0.5 * model.mass[i] * v @ v + 0.5 * w @ Ib @ w
    assert np.isclose(dyn.kinetic_energy(q, qd), ke, rtol=1e-7)
    qdd = RNG.standard_normal(n)
    H, bias = dyn.mass_and_bias(q, qd)
    assert np.allclose(H @ qdd + bias, dyn.rnea(q, qd, qdd), atol=1e-12)


# -- bench targets and --compare --------------------------------------------------------------

def test_bench_rows_carry_targets_and_compare_gives_ratios():
    assert TARGETS["pd_run"] == (">=", 30.0) and TARGETS["mpc_median"] == ("<=", 0.6)
    fast = bench_row("pd paper run", 31.0, "x real time", "", "pd_run")
    slow = bench_row("MPC step median", 0.7, "ms", "", "mpc_median")
    assert fast["met"] is True and fast["target"] == ">= 30x"
    assert slow["met"] is False and slow["target"] == "<= 0.6 ms"
    before = [{"name": "pd paper run", "value": 10.0, "unit": "x real time"},
              {"name": "MPC step median", "value": 1.4, "unit": "ms"}]
    rows = {r["name"]: r for r in compare_rows(before, [fast, slow, bench_row("new figure", 1.0, "s", "")])}
    assert rows["pd paper run"]["ratio"] == pytest.approx(3.1) and rows["pd paper run"]["better"] is True
    assert rows["MPC step median"]["ratio"] == pytest.approx(0.5) and rows["MPC step median"]["better"] is True
    assert rows["new figure"]["ratio"] is None and rows["new figure"]["before"] is None


def test_bench_compare_with_a_bad_file_is_an_input_error(tmp_path):
    bad = tmp_path / "bench.json"
    bad.write_text(json.dumps({"rows": [{"value": 1.0}]}))
    for target in (bad, tmp_path / "missing.json"):
        res = invoke_cli("bench", "--compare", str(target), "--no-processes", "-o", str(tmp_path / "out"))
        assert res.returncode == 2, res.stderr
        assert "--compare" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


_COMPILE_PROBE = """
import numpy as np
from numba import njit
from flexctl.core import kernels
seen = []
kernels.notify_compiles(seen.append)
G = np.ones((3, 2, 2)); u = np.ones((3, 2))
y = kernels.toeplitz_apply(G, u)
kernels.toeplitz_apply(G, u)
M = np.array([[4.0, 2.0], [2.0, 3.0]])
L, Li, ok = kernels.cholesky_factor(M)
assert ok and np.allclose(L, np.linalg.cholesky(M), rtol=0, atol=1e-15)
assert np.allclose(Li @ L, np.eye(2), rtol=0, atol=1e-15)
dot = njit(lambda a, b: np.dot(a, b))  # compiled after the kernels are loaded, and using BLAS
a = np.arange(12.0).reshape(3, 4); b = np.arange(8.0).reshape(4, 2)
assert np.array_equal(dot(a, b), a @ b)
print(seen, y[-2:].tolist())
"""


@pytest.mark.slow
def test_compile_notice_fires_on_a_real_compile_only_and_cached_kernels_give_the_same_numbers(tmp_path):
    """With an empty numba cache the first call compiles (the callback hears it once); a second
    process with the same cache loads the kernels and hears nothing. Both get the closed-form
    Toeplitz product and numpy's Cholesky factor, and a kernel compiled after the cached load
    (one that calls BLAS) still works."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    first = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], capture_output=True, text=True, env=env, timeout=600)
    again = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], capture_output=True, text=True, env=env, timeout=600)
    assert first.returncode == 0 and again.returncode == 0, first.stderr + again.stderr
    # y[m] = sum_{j <= m} G u = 2 (m + 1) per output: the last step m = 2 gives 6
    assert first.stdout.strip() == "['toeplitz_apply'] [6.0, 6.0]"
    assert again.stdout.strip() == "[] [6.0, 6.0]"
