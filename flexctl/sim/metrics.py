"""Tracking metrics: the sum of squared errors of paper eq. 15, with units stated.

SSE is summed over samples k = 1..k_max (sample 0 is the initial state, where
both strategies start identically). Joint SSE compares link angles ``q`` with the
target ``q_d`` in deg^2; the terminal SSE compares ``FK(q)`` with ``FK(q_d)`` in
mm^2 (for the paper arm FK gives the wrist centre, so wrist joints 4-6 never
show in it). The paper feeds the motor angles ``theta`` to FK and states no
units; the ``*_motor_*`` variants reproduce that choice.
"""

from __future__ import annotations

import numpy as np

from flexctl.core.kinematics import fk
from flexctl.core.robot import RobotModel

__all__ = ["sse_metrics", "improvement_pct"]


def sse_metrics(model: RobotModel, q: np.ndarray, theta: np.ndarray, q_d: np.ndarray) -> dict:
    """SSE of a run.

    Parameters
    ----------
    model : RobotModel
    q, theta, q_d : ndarray, shape (k_max + 1, n)
        Link angles, motor angles and target at samples 0..k_max (rad).

    Returns
    -------
    dict
        ``joint_sse_deg2`` (n,), ``terminal_sse_mm2``, ``joint_sse_motor_deg2`` (n,),
        ``terminal_sse_motor_mm2``, ``joint_rms_deg`` (n,), ``terminal_rms_mm``,
        ``terminal_max_mm``, ``samples``.
    """
    sl = slice(1, None)
    eq = np.degrees(q[sl] - q_d[sl])
    et = np.degrees(theta[sl] - q_d[sl])
    p_d = fk(model, q_d[sl])[0] * 1e3
    dp = fk(model, q[sl])[0] * 1e3 - p_d
    dpt = fk(model, theta[sl])[0] * 1e3 - p_d
    d2 = np.sum(dp ** 2, axis=1)
    k = eq.shape[0]
    return {
        "samples": int(k),
        "joint_sse_deg2": np.sum(eq ** 2, axis=0).tolist(),
        "terminal_sse_mm2": float(np.sum(d2)),
        "joint_sse_motor_deg2": np.sum(et ** 2, axis=0).tolist(),
        "terminal_sse_motor_mm2": float(np.sum(dpt ** 2)),
        "joint_rms_deg": np.sqrt(np.mean(eq ** 2, axis=0)).tolist(),
        "terminal_rms_mm": float(np.sqrt(np.mean(d2))),
        "terminal_max_mm": float(np.sqrt(np.max(d2))),
    }


def improvement_pct(sse_pd: float | np.ndarray, sse_hier: float | np.ndarray) -> float | np.ndarray:
    """``100 (SSE_PD - SSE_hier) / SSE_PD`` (docs/control.md)."""
    pd = np.asarray(sse_pd, dtype=float)
    hi = np.asarray(sse_hier, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(pd > 0, 100.0 * (pd - hi) / pd, 0.0)
    return float(out) if out.ndim == 0 else out
