"""The bottom-layer joint PD (paper eq. 14): ``tau = -Kp (theta_meas - theta_set) - Kd theta'_meas``.

No gravity compensation (as in the paper). The default gain rule (docs/control.md) places
each joint's motor-side loop at bandwidth ``w`` and damping ``zeta`` for the
effective inertia ``Jeff_i = J_i + H_ii(q0)``::

    Kp_i = Jeff_i w^2,      Kd_i = 2 zeta Jeff_i w
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PDGains", "bandwidth_gains", "pd_feedback_matrix", "pd_torque"]


@dataclass(frozen=True)
class PDGains:
    """Diagonal PD gains.

    Attributes
    ----------
    kp : ndarray, shape (n,)
        Proportional gains (N m/rad).
    kd : ndarray, shape (n,)
        Derivative gains (N m s/rad).
    rule : str
        How they were obtained (``"bandwidth w=30 zeta=1"`` or ``"explicit"``).
    torque_limit : ndarray, shape (n,) or None
        Saturation (N m), None for none.
    """

    kp: np.ndarray
    kd: np.ndarray
    rule: str = "explicit"
    torque_limit: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {
            "kp_nm_rad": self.kp.tolist(),
            "kd_nms_rad": self.kd.tolist(),
            "rule": self.rule,
            "torque_limit_nm": None if self.torque_limit is None else self.torque_limit.tolist(),
        }


def bandwidth_gains(J: np.ndarray, H_diag: np.ndarray, w_rad_s: float, zeta: float,
                    torque_limit: np.ndarray | None = None) -> PDGains:
    """Gains of the bandwidth rule (docs/control.md) from rotor inertia ``J`` and ``diag H(q0)`` (both (n,), kg m^2)."""
    jeff = np.asarray(J, dtype=float) + np.asarray(H_diag, dtype=float)
    return PDGains(jeff * w_rad_s ** 2, 2.0 * zeta * jeff * w_rad_s,
                   f"bandwidth w={w_rad_s:g} rad/s zeta={zeta:g}", torque_limit)


PD_UPDATE_LIMIT = 2.0
"""The update ratio ``Kd h / J`` at which the PD's own update loop turns unstable (:func:`update_ratio`)."""


def update_ratio(gains: PDGains, J: np.ndarray, h_s: float) -> np.ndarray:
    """``a = Kd h / J`` per joint, shape (n,), for a PD update ``h_s`` (s) on rotors of inertia ``J`` (kg m^2).

    Over one update the spring and the link barely move, so a rotor under the held derivative
    torque follows ``v+ = (1 - a) v``: the loop rings from update to update above 1 and diverges
    above :data:`PD_UPDATE_LIMIT` (docs/control.md, "The PD update's own stability limit").
    """
    return np.asarray(gains.kd, dtype=float) * h_s / np.asarray(J, dtype=float)


def update_limit(substeps: int, differenced: bool) -> float:
    """The largest update ratio ``a = Kd h / J`` whose update mode still decays by a factor e
    within one sample of ``substeps`` PD updates (docs/control.md, "The PD update's own stability limit").

    * Exact speeds: ``v+ = (1 - a) v``, so ``|1 - a|^m <= 1/e``: ``a <= 1 + exp(-1/m)``.
    * Speeds differenced over one update: with the torque held over an update, the speed from the
      angles of updates j-1 and j is the mean ``(v_{j-1} + v_j) / 2``, so
      ``v_{j+1} = v_j - (a/2) (v_j + v_{j-1})``, with poles ``z^2 - (1 - a/2) z + a/2 = 0``: complex
      above ``a = 6 - 4 sqrt(2)`` with modulus ``sqrt(a/2)``, hence ``a <= 2 exp(-2/m)``. The loop
      is still stable up to :data:`PD_UPDATE_LIMIT`, but far less damped near it: at ``a = 1.96`` a
      disturbance keeps 0.99 of itself per update against 0.96 with exact speeds.

    Both tend to :data:`PD_UPDATE_LIMIT` as ``substeps`` grows; for 30 updates they are 1.967 and 1.871.
    """
    m = int(substeps)
    if m < 1:
        raise ValueError(f"substeps must be at least 1, got {substeps!r}")
    return 2.0 * float(np.exp(-2.0 / m)) if differenced else 1.0 + float(np.exp(-1.0 / m))


def pd_feedback_matrix(gains: PDGains) -> np.ndarray:
    """State-feedback form ``tau = u - Kx s`` on ``s = [q, theta, q', theta']``.

    Returns ``Kx`` of shape (n, 4n): ``Kp`` on theta, ``Kd`` on theta'. The
    feed-forward is ``u = Kp (theta_set - e_theta)`` with ``e_theta`` the
    measurement offset (noise, disturbance) on the motor angle.
    """
    n = gains.kp.size
    Kx = np.zeros((n, 4 * n))
    Kx[:, n:2 * n] = np.diag(gains.kp)
    Kx[:, 3 * n:] = np.diag(gains.kd)
    return Kx


def pd_torque(gains: PDGains, theta_meas: np.ndarray, thetad_meas: np.ndarray,
              theta_set: np.ndarray, tau_ff: np.ndarray | float = 0.0) -> np.ndarray:
    """Eq. 14 plus a feed-forward torque, evaluated directly (saturated when configured), shape (..., n)."""
    tau = -gains.kp * (theta_meas - theta_set) - gains.kd * thetad_meas + tau_ff
    if gains.torque_limit is not None:
        tau = np.clip(tau, -gains.torque_limit, gains.torque_limit)
    return tau
