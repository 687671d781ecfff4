"""Reference signals of the model-based baselines: gravity and flatness-based inverse dynamics.

The flexible-joint model (docs/model.md; paper eq. 1-2, spring torque ``s = K (theta - q)``)::

    H(q) q'' + C(q, q') q' + G(q) + F q' = K (theta - q)          link
    J theta'' + K (theta - q) = tau                                motor

is differentially flat in ``q``: along a desired ``q_d(t)`` the motor angle and
torque that produce it are algebraic in ``q_d`` and its derivatives::

    tau_l   = H(q_d) q_d'' + C(q_d, q_d') q_d' + G(q_d) + F q_d'   link torque the spring must supply
    theta_d = q_d + K^-1 tau_l
    tau_d   = J theta_d'' + tau_l

``theta_d'`` and ``theta_d''`` need ``tau_l'`` and ``tau_l''``, i.e. ``q_d'''`` and
``q_d''''``; they are taken by central differences in time of ``tau_l`` evaluated
at the exact polynomial ``q_d`` (the 3-5-3 trajectory gives every derivative in
closed form; inside a segment the difference error is of order ``delta^2``, at a
junction, where ``q_d'''`` jumps, it smears the jump over ``2 delta``).
Spring damping ``D (theta' - q')`` would turn the algebraic ``theta_d`` into an ODE;
it is zero in the paper's model and is neglected here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from flexctl.core.plant import FlexibleJointPlant

__all__ = ["ReferenceFn", "FlatReference", "flat_reference", "gravity_reference", "hold_times"]

ReferenceFn = Callable[[np.ndarray, int], np.ndarray]
"""``f(t, order)`` -> ``[q_d, q_d', ..., q_d^(order)]`` of shape (order + 1, m, n) at times ``t`` (m,) s."""


@dataclass(frozen=True)
class FlatReference:
    """Motor-side reference of a link trajectory at times ``t`` (each array (m, n), SI).

    Attributes
    ----------
    q, qd : link angle and rate of the desired trajectory (rad, rad/s).
    theta, thetad : motor angle and rate that realise it (rad, rad/s).
    tau : motor torque that realises it (N m).
    """

    q: np.ndarray
    qd: np.ndarray
    theta: np.ndarray
    thetad: np.ndarray
    tau: np.ndarray


def _link_torque(model: FlexibleJointPlant, d: np.ndarray) -> np.ndarray:
    """``H q'' + C q' + G + F q'`` for derivative stacks ``d`` (>= 3, m, n)."""
    H, b = model.dyn.mass_and_bias(d[0], d[1])
    return np.einsum("mij,mj->mi", H, d[2]) + b + model.Fr * d[1]


def flat_reference(model: FlexibleJointPlant, reference: ReferenceFn, t: np.ndarray,
                   delta_s: float = 2e-4) -> FlatReference:
    """Flatness-based inverse dynamics of the flexible-joint ``model`` along ``reference``.

    Parameters
    ----------
    model : FlexibleJointPlant
        The controller's model (nominal robot).
    reference : ReferenceFn
        The desired link trajectory and its derivatives.
    t : ndarray, shape (m,)
        Times (s).
    delta_s : float
        Step of the central differences of the link torque in time (s).
    """
    t = np.asarray(t, dtype=float)
    m = t.size
    d = reference(np.concatenate([t - delta_s, t, t + delta_s]), 2)       # (3, 3m, n)
    tl = _link_torque(model, d)
    lo, mid, hi = tl[:m], tl[m:2 * m], tl[2 * m:]
    dmid = d[:, m:2 * m]
    tl_d = (hi - lo) / (2 * delta_s)
    tl_dd = (hi - 2 * mid + lo) / delta_s ** 2
    theta = dmid[0] + mid / model.K
    thetad = dmid[1] + tl_d / model.K
    thetadd = dmid[2] + tl_dd / model.K
    return FlatReference(dmid[0], dmid[1], theta, thetad, model.J * thetadd + mid)


def gravity_reference(model: FlexibleJointPlant, reference: ReferenceFn, t: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Deflection-corrected motor set point ``q_d + K^-1 G(q_d)`` and ``G(q_d)`` at ``t``, each (m, n)."""
    q = reference(np.asarray(t, dtype=float), 0)[0]
    g = model.dyn.gravity(q)
    return q + g / model.K, g


def hold_times(k: np.ndarray, dt_s: float, pd_substeps: int, timing: str) -> tuple[np.ndarray, np.ndarray]:
    """Where in sample ``k`` a held reference is evaluated: ``(t_setpoint, t_torque)`` (s).

    ``sample_instant``: both at ``k T``. ``mid_sample``: the set point at the mean of
    the sample's PD update instants, ``k T + (m - 1) h / 2``, and the torque at the
    middle of the hold, ``k T + T / 2`` (``h = T / m``). With the PD acting on a
    reference held over the sample, this makes the mean torque over the sample equal
    the mean of the desired torque to second order (the held reference lags the
    moving one by half a hold otherwise).
    """
    t0 = np.asarray(k, dtype=float) * dt_s
    if timing == "sample_instant":
        return t0, t0
    if timing == "mid_sample":
        h = dt_s / pd_substeps
        return t0 + (pd_substeps - 1) * h / 2, t0 + dt_s / 2
    raise ValueError(f"timing must be 'mid_sample' or 'sample_instant', got {timing!r}")
