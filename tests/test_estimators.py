"""One estimator interface (:class:`flexctl.control.estimator.Estimator`) for every MPC layer.

The contract each estimator is held to: fed measurements that its own model predicts
exactly from the inputs it is told were applied, it keeps its estimate on the data and
learns no disturbance. The data are made here by stepping that model directly, so an
estimator that ignored ``predict``'s input, mis-ordered the cycle or drifted would fail.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import numpy as np
import pytest

from flexctl.control.estimator import BiasKalman, Estimator, PassThrough, make_estimator
from flexctl.control.mpc import ClosedLoopModel
from flexctl.control.pd import bandwidth_gains
from flexctl.control.servo_model import ServoModel
from flexctl.control.settings import EstimatorSettings, TrackingSettings
from flexctl.control.tracking import DeviationKalman
from flexctl.hw.settings import BenchMPCSettings
from flexctl.hw.strategies import BiasEstimator

PACKAGE = Path(__file__).resolve().parents[1] / "flexctl"
STEPS = 40


def _estimator_classes() -> list[tuple[str, str]]:
    """Every flexctl class whose name says it estimates a state: (module, class)."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        mod = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.name.endswith(("Estimator", "Kalman", "Observer", "Filter")):
                out.append((mod, node.name))
    return out


def test_every_state_estimator_implements_the_one_interface():
    found = _estimator_classes()
    assert {"BiasKalman", "DeviationKalman", "BiasEstimator"} <= {c for _, c in found}
    for mod, name in found:
        cls = getattr(importlib.import_module(mod), name)
        assert issubclass(cls, Estimator), f"{mod}.{name} does not implement flexctl.control.estimator.Estimator"
    assert issubclass(PassThrough, Estimator)


@pytest.fixture(scope="module")
def closed_loop(paper_plant):
    gains = bandwidth_gains(paper_plant.J, np.diag(paper_plant.dyn.mass_matrix(np.zeros(6))), 30.0, 1.0)
    return ClosedLoopModel(paper_plant, gains, 0.02, 30)


def _set_points(rng: np.random.Generator, n: int, start: np.ndarray) -> np.ndarray:
    """A smooth random walk of set points (STEPS, n), rad."""
    return start + np.cumsum(rng.normal(0.0, 0.01, (STEPS, n)), axis=0)


@pytest.mark.parametrize("kind", ["none", "bias_kalman"])
def test_the_arm_estimators_stay_on_data_their_model_predicts(closed_loop, kind):
    """``x+ = A(x) x + B(x) u + c(x)``, the model linearised at the true state each sample."""
    rng = np.random.default_rng(7)
    n = closed_loop.n
    est = make_estimator(EstimatorSettings(kind=kind), closed_loop)
    assert isinstance(est, BiasKalman if kind == "bias_kalman" else PassThrough)
    x = np.r_[rng.uniform(-0.3, 0.3, n), np.zeros(3 * n)]
    x[n:2 * n] = x[:n]
    for u in _set_points(rng, n, x[:n]):
        x_hat = est.correct(x)
        assert np.allclose(x_hat, x, atol=1e-9)
        aff = est.mpc_model
        exact = closed_loop.at(x)
        assert np.allclose(aff.A, exact.A) and np.allclose(aff.B, exact.B)
        assert np.allclose(aff.c, exact.c, atol=1e-9)  # no input offset learned
        est.predict(u)
        x = exact.A @ x + exact.B @ u + exact.c
    if kind == "bias_kalman":
        assert est.innovations == STEPS - 1
        assert np.abs(est.bias).max() < 1e-9


def test_the_deviation_filter_stays_on_data_its_model_predicts():
    """``e+ = A e + effect`` with no torque disturbance: ``z = [e, 0]`` throughout."""
    rng = np.random.default_rng(11)
    n, T = 2, 0.02
    A = np.eye(4 * n) + T * np.diag(np.ones(2 * n), 2 * n)  # positions integrate the speeds
    B = rng.normal(0.0, 0.1, (4 * n, n))
    E = rng.normal(0.0, 0.01, (4 * n, 2 * n))
    kf = DeviationKalman(TrackingSettings(adaptive=False, adapt_noise=False), n, T, E, np.ones(n), np.zeros(n))
    e = rng.normal(0.0, 1e-3, 4 * n)
    for delta in rng.normal(0.0, 1e-3, (STEPS, n)):
        z = kf.correct(e)
        assert np.allclose(z[:4 * n], e, atol=1e-12) and np.allclose(z[4 * n:], 0.0, atol=1e-12)
        effect = B @ delta
        kf.predict(effect, (A, B))
        e = A @ e + effect
    assert kf.updates == STEPS - 1 and kf.gated == 0


def test_the_bench_estimator_stays_on_data_its_servo_model_predicts():
    rng = np.random.default_rng(5)
    model = ServoModel.from_params(0.1, 170.0, 0.02, motor_lag_s=0.035, dead_time_s=0.03)
    q0 = np.radians([0, 20, -10, 5, 0, 0])
    measured = np.array([False, True, True, True, False, False])
    for rest_step in (True, False):
        est = BiasEstimator(model, BenchMPCSettings(rest_step=rest_step), q0, measured)
        z = model.initial(q0)
        target = q0 + np.radians([0, 10, -5, 5, 0, 0])
        for k, u in enumerate(_set_points(rng, 6, q0)):
            est.retarget(target if k >= STEPS // 2 else q0)
            state = est.correct(model.position(z))
            assert np.allclose(state, model.state(z, np.zeros(6)), atol=1e-12)
            est.predict(u)
            z = model.advance(z, u, np.zeros(6))
        assert np.all(est.bias == 0.0)


def test_the_cycle_is_correct_then_predict():
    rng = np.random.default_rng(2)
    n = 1
    kf = DeviationKalman(TrackingSettings(), n, 0.02, np.zeros((4, 2)), np.ones(n), np.zeros(n))
    with pytest.raises(RuntimeError, match="before the first correct"):
        kf.predict(np.zeros(4), (np.eye(4), np.zeros((4, 1))))
    kf.correct(rng.normal(size=4))
    with pytest.raises(RuntimeError, match="twice without predict"):
        kf.correct(rng.normal(size=4))
