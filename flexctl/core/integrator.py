"""Fast, accurate integration of the flexible-joint plant over one sampling period.

The problem
-----------
The paper arm's wrist spring mode is near 1.6e4 rad/s (2.5 kHz), so an explicit
method at the PD step h = T/30 = 0.667 ms is unstable (h w = 10.7), and one small
enough to be stable costs ~1e6 rigid-body evaluations per run.

The scheme
----------
Each PD sub-step [t_n, t_n+1] is advanced with the **trapezoidal rule** (implicit,
A-stable, second order, no numerical damping of the undamped spring modes) on
the full nonlinear system, with the motor torque held (zero-order hold). Two
observations make it cheap:

1. With the rigid-body terms ``H(q)`` and ``b = C q' + G`` fixed at the sub-step
   nodes, the trapezoidal update is *linear* in the state and torque, so it is a
   matrix map ``s+ = Phi_n s + Gamma_n tau_n + gamma_n`` that can be built for all
   30 sub-steps of a sample at once (batched 6x6 / 12x12 algebra). A linear
   state-feedback torque law (the PD, eq. 14) folds into the map.
2. ``H`` and ``b`` vary slowly (on the time scale of the motion, not of the
   springs), so they can be evaluated for all nodes of the sample in one batched
   rigid-body call at *predicted* node states, then re-evaluated at the computed
   states until the node states stop changing (a Picard / waveform-relaxation
   iteration over the window). Each pass contracts the node error by a factor
   measured at about 5e-5 on the paper arm (it is of order ``h T |d(H^-1 b)/dq|``),
   so the first pass (prediction error ~1e-5 rad) is followed by one check pass
   (change ~1e-9 rad): the accepted nodes are then within ~1e-13 rad of the fixed
   point. ``tol`` bounds the change of the last pass.

The converged result is the trapezoidal solution of the full nonlinear system,
independent of the prediction; accuracy against a tight ``solve_ivp`` reference is
checked in the tests and by ``flexctl bench``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexctl.core.plant import FlexibleJointPlant

__all__ = ["WindowResult", "TrapezoidWindowIntegrator"]


@dataclass(frozen=True)
class WindowResult:
    """States and torques over one window of ``m`` sub-steps.

    Attributes
    ----------
    states : ndarray, shape (m + 1, 4n)
        Node states, ``states[0]`` the initial one.
    torques : ndarray, shape (m, n)
        Torque held over each sub-step (after saturation).
    passes : int
        Picard passes used.
    converged : bool
        Node change below tolerance within the pass limit.
    """

    states: np.ndarray
    torques: np.ndarray
    passes: int
    converged: bool


class TrapezoidWindowIntegrator:
    """Trapezoidal rule over ``m`` ZOH sub-steps of size ``h`` with Picard-iterated rigid-body terms.

    The torque law on sub-step n is ``tau_n = sat(u_n - Kx s_n)``: a linear
    state feedback ``Kx`` (n, 4n) plus a feed-forward ``u_n`` (m, n), saturated at
    ``tau_max`` (None = no saturation). For the PD of eq. 14 with measurement
    offsets ``e_n`` on theta: ``Kx = [0, Kp, 0, Kd]`` and ``u_n = Kp (theta_set - e_n)``.

    Parameters
    ----------
    plant : FlexibleJointPlant
    h : float
        Sub-step (s).
    m : int
        Sub-steps per window.
    tol : float
        Convergence threshold on the node change between passes (rad; velocities
        enter multiplied by ``h``). The remaining error is about the contraction
        factor times this change.
    max_passes : int
        Pass limit; a window that has not converged by then is reported so.
    """

    def __init__(self, plant: FlexibleJointPlant, h: float, m: int, *, tol: float = 1e-8,
                 max_passes: int = 8) -> None:
        self.plant = plant
        self.h = float(h)
        self.m = int(m)
        self.tol = tol
        self.max_passes = max_passes
        n = plant.n
        self.n = n
        S, Dm = plant.lin.S, plant.lin.Dm
        hh = self.h
        self._S = S
        self._Dm = Dm
        # Schur-complement pieces of W = M1 + h/2 Dm + h^2/4 S (see _maps)
        c2, c1 = hh * hh / 4, hh / 2
        beta = c1 * plant.Dsp + c2 * plant.K
        delta = plant.J + beta
        self._r = beta / delta
        self._schur_diag = np.diag(c1 * (plant.Dsp + plant.Fr) + c2 * plant.K - beta * beta / delta)
        self._inv_delta = np.diag(1.0 / delta)
        self._M1_template = np.zeros((m, 2 * n, 2 * n))
        self._M1_template[:, n:, n:] = np.diag(plant.J)
        self._last = None  # previous window's nodes, for prediction

    # -- per-window linear maps ------------------------------------------------------------
    def _maps(self, H: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Phi (m, 4n, 4n), Gamma (m, 4n, n), gamma (m, 4n) from node values H (m+1, n, n), b (m+1, n).

        Trapezoidal sub-step with ``x = [q, theta]``, ``v = [q', theta']``, ``M = blkdiag(H, J)``::

            x1 = x0 + h/2 (v0 + v1)
            M1 (v1 - v0) = h/2 M1 M0^-1 (F0 - S x0 - Dm v0) + h/2 (F1 - S x1 - Dm v1)

        with ``F = [-b, tau]``. Solving for ``v1`` needs ``W = M1 + h/2 Dm + h^2/4 S``,
        inverted through its Schur complement (its motor block is diagonal).
        """
        n, hh = self.n, self.h
        S, Dm = self._S, self._Dm
        n2 = 2 * n
        H0, H1 = H[:-1], H[1:]
        b0, b1 = b[:-1], b[1:]
        G = np.swapaxes(np.linalg.solve(np.swapaxes(H0, -1, -2), np.swapaxes(H1, -1, -2)), -1, -2)  # H1 H0^-1
        # W^-1 by blocks: W = [[H1 + diag(a), -diag(beta)], [-diag(beta), diag(delta)]]
        Si = np.linalg.inv(H1 + self._schur_diag)
        r = self._r
        P = np.empty((H1.shape[0], n2, n2))
        P[:, :n, :n] = Si
        P[:, :n, n:] = Si * r
        P[:, n:, :n] = r[:, None] * Si
        P[:, n:, n:] = self._inv_delta + r[:, None] * Si * r
        M1 = self._M1_template.copy()
        M1[:, :n, :n] = H1
        R1Dm = np.broadcast_to(Dm, M1.shape).copy()
        R1S = np.broadcast_to(S, M1.shape).copy()
        R1Dm[:, :n, :] = G @ Dm[:n, :]
        R1S[:, :n, :] = G @ S[:n, :]
        Pv = P @ (M1 - (hh * hh / 4) * S - (hh / 2) * R1Dm)
        Px = -(hh / 2) * (P @ (S + R1S))
        Ptau = hh * P[:, :, n:]
        rb = (G @ b0[..., None])[..., 0] + b1
        pb = -(hh / 2) * (P[:, :, :n] @ rb[..., None])[..., 0]
        N = 2 * n2
        Phi = np.empty((H1.shape[0], N, N))
        I2 = np.eye(n2)
        Phi[:, :n2, :n2] = I2 + (hh / 2) * Px
        Phi[:, :n2, n2:] = (hh / 2) * (I2 + Pv)
        Phi[:, n2:, :n2] = Px
        Phi[:, n2:, n2:] = Pv
        Gam = np.concatenate([(hh / 2) * Ptau, Ptau], axis=1)
        gam = np.concatenate([(hh / 2) * pb, pb], axis=1)
        return Phi, Gam, gam

    def _rigid_body(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H and C q' + G at every node (node 0 is s0 itself), one batched evaluation."""
        n = self.n
        return self.plant.mass_and_bias(nodes[:, :n], nodes[:, 2 * n:3 * n])

    def _predict(self, s0: np.ndarray) -> np.ndarray:
        """Predicted node states: the previous window's increments continued from s0."""
        if self._last is None or not np.allclose(self._last[-1], s0, rtol=0, atol=1e-6):
            return np.repeat(s0[None, :], self.m + 1, axis=0)
        prev = self._last
        return s0[None, :] + (prev - prev[0])  # same increments as last window

    def step(self, s0: np.ndarray, Kx: np.ndarray, u: np.ndarray,
             tau_max: np.ndarray | None = None) -> WindowResult:
        """Advance ``m`` sub-steps from ``s0`` (4n,) under ``tau_n = sat(u_n - Kx s_n)``.

        Parameters
        ----------
        s0 : ndarray, shape (4n,)
        Kx : ndarray, shape (n, 4n)
        u : ndarray, shape (m, n)
        tau_max : ndarray, shape (n,), optional
        """
        n, m = self.n, self.m
        nodes = self._predict(s0)
        passes = 0
        converged = False
        while passes < self.max_passes:
            passes += 1
            H, b = self._rigid_body(nodes)
            Phi, Gam, gam = self._maps(H, b)
            new = np.empty_like(nodes)
            new[0] = s0
            if tau_max is None:
                A = Phi - Gam @ Kx
                c = (Gam @ u[..., None])[..., 0] + gam
                s = s0
                for k in range(m):
                    s = A[k] @ s + c[k]
                    new[k + 1] = s
                torques = u - new[:-1] @ Kx.T
            else:
                torques = np.empty((m, n))
                s = s0
                for k in range(m):
                    tau = np.clip(u[k] - Kx @ s, -tau_max, tau_max)
                    torques[k] = tau
                    s = Phi[k] @ s + Gam[k] @ tau + gam[k]
                    new[k + 1] = s
            change = np.max(np.abs(new[1:, :n] - nodes[1:, :n])) + \
                self.h * np.max(np.abs(new[1:, 2 * n:3 * n] - nodes[1:, 2 * n:3 * n]))
            nodes = new
            if not np.all(np.isfinite(new)):
                break
            if change < self.tol:
                converged = True
                break
        self._last = nodes
        return WindowResult(nodes, torques, passes, converged)

    def reset(self) -> None:
        """Forget the previous window (used for prediction only)."""
        self._last = None
