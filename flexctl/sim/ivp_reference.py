"""A tight-tolerance ``scipy.integrate.solve_ivp`` reference for the PD run (integrator check).

The PD torque is held over each sub-step (zero-order hold), so the reference
restarts the ODE solver at every PD update and integrates the full nonlinear
plant (:meth:`FlexibleJointPlant.rhs`) in between with DOP853 at ``rtol = 1e-10``.
It is slow (about 50 right-hand sides per sub-step, limited by the 2.5 kHz
wrist mode) and exists only to measure the fast integrator's error.
"""

from __future__ import annotations

import hashlib
import json
import time
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from flexctl.control.pd import PDGains, pd_torque
from flexctl.core.kinematics import fk
from flexctl.core.plant import FlexibleJointPlant
from flexctl.core.robot import RobotModel
from flexctl.sim.runner import SimSettings, TargetFn

__all__ = ["reference_pd_run", "fingerprint", "accuracy"]


def fingerprint(plant: FlexibleJointPlant, gains: PDGains, set_points: np.ndarray, settings: SimSettings) -> str:
    """A hash of everything the reference depends on (to detect a stale stored reference)."""
    m = plant.model
    parts = [m.alpha, m.a, m.d, m.offset, m.mass, m.com, m.inertia, m.motor_inertia, m.stiffness,
             m.spring_damping, m.friction, m.gravity, gains.kp, gains.kd, set_points,
             np.array([settings.dt_s, settings.pd_substeps])]
    h = hashlib.sha256()
    for p in parts:
        h.update(np.ascontiguousarray(np.asarray(p, dtype=float)).tobytes())
    return h.hexdigest()[:16]


def reference_pd_run(
    plant: FlexibleJointPlant,
    gains: PDGains,
    target: TargetFn,
    settings: SimSettings,
    *,
    k_end: int | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    method: str = "DOP853",
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Simulate the PD strategy with ``solve_ivp`` between PD updates.

    Returns a dict with ``states`` (k_end + 1, 4n) at the samples, ``nfev``, ``wall_time_s``,
    ``set_points`` (k_end + 1, n) and the settings used.
    """
    n = plant.n
    T, m = settings.dt_s, settings.pd_substeps
    K = settings.k_max if k_end is None else k_end
    h = T / m
    t = np.arange(K + 1) * T
    sets = np.asarray(target(t)[0], dtype=float)
    s = plant.equilibrium(sets[0])
    out = np.empty((K + 1, 4 * n))
    out[0] = s
    nfev = 0
    first = h / 4
    t0 = time.perf_counter()
    for k in range(K):
        for _ in range(m):
            tau = pd_torque(gains, s[n:2 * n], s[3 * n:], sets[k])
            sol = solve_ivp(lambda _t, x, tau=tau: plant.rhs(x, tau), (0.0, h), s, method=method,
                            rtol=rtol, atol=atol, first_step=first)
            if not sol.success:
                raise RuntimeError(f"reference solver failed at sample {k}: {sol.message}")
            nfev += sol.nfev
            s = sol.y[:, -1]
            if sol.t.size > 1:
                first = min(h, float(np.diff(sol.t)[-1]))
        out[k + 1] = s
        if progress is not None:
            progress(k + 1, K)
    return {"states": out, "set_points": sets, "nfev": nfev, "wall_time_s": time.perf_counter() - t0,
            "rtol": rtol, "atol": atol, "method": method, "k_end": K,
            "settings": json.dumps({"dt_s": T, "pd_substeps": m})}


def accuracy(model: RobotModel, q_fast: np.ndarray, q_ref: np.ndarray) -> dict:
    """Max |q| error per joint (rad) and max terminal error (mm) of a run against a reference."""
    err = np.max(np.abs(np.asarray(q_fast) - np.asarray(q_ref)), axis=0)
    dp = np.linalg.norm(fk(model, q_fast)[0] - fk(model, q_ref)[0], axis=1) * 1e3
    return {"max_abs_q_err_rad": err.tolist(), "max_terminal_err_mm": float(dp.max()), "samples": int(len(q_ref))}
