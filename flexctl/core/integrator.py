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
   nodes, the trapezoidal update is *linear* in the state and torque: one
   symmetric positive definite 12x12 solve per sub-step (written out at
   :func:`flexctl.core.kernels.trapezoid_sweep`),
   with the torque law (the PD, eq. 14, optionally saturated) evaluated at each
   node. The 30 sub-steps of a sample run as one compiled sweep.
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
checked in the tests and by ``flexctl bench``. Without Coulomb friction the passes run in one
compiled call (:func:`flexctl.core.kernels.picard_window`, equal bit for bit to the loop of
:meth:`TrapezoidWindowIntegrator.step`; :data:`WINDOW_KERNEL` switches it off for a check).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexctl.core.kernels import picard_window, trapezoid_sweep
from flexctl.core.plant import FlexibleJointPlant

WINDOW_KERNEL = True
"""Run a window's Picard passes compiled where the plant allows it (no Coulomb friction)."""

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
        self._S = np.ascontiguousarray(plant.lin.S, dtype=float)
        self._Dm = np.ascontiguousarray(plant.lin.Dm, dtype=float)
        self._J = np.ascontiguousarray(plant.J, dtype=float)
        self._no_limit = np.full(n, np.inf)
        self._last = None  # previous window's nodes, for prediction

    def _rigid_body(self, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H and C q' + G at every node (node 0 is s0 itself), one batched evaluation."""
        n = self.n
        return self.plant.mass_and_bias(nodes[:, :n], nodes[:, 2 * n:3 * n])

    def _predict(self, s0: np.ndarray) -> np.ndarray:
        """Predicted node states: the previous window's increments continued from s0."""
        if self._last is None or not np.max(np.abs(self._last[-1] - s0)) <= 1e-6:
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
        s0 = np.ascontiguousarray(s0, dtype=float)
        Kx = np.ascontiguousarray(Kx, dtype=float)
        u = np.ascontiguousarray(u, dtype=float)
        limit = self._no_limit if tau_max is None else np.ascontiguousarray(
            np.broadcast_to(np.asarray(tau_max, dtype=float), (n,)))
        nodes = self._predict(s0)
        torques = np.empty((m, n))
        plant = self.plant
        if WINDOW_KERNEL and not plant.coulomb.any():  # the loop below, compiled
            nodes = np.ascontiguousarray(nodes, dtype=float)  # _predict made it: a fresh array, written in place
            passes, converged = picard_window(
                s0, nodes, Kx, u, limit, self.h, *plant.dyn.kernel_args, np.ascontiguousarray(plant.tau_ext, dtype=float),
                self._S, self._Dm, self._J, self.tol, self.max_passes, torques)
            self._last = nodes
            return WindowResult(nodes, torques, int(passes), bool(converged))
        passes = 0
        converged = False
        while passes < self.max_passes:
            passes += 1
            H, b = self._rigid_body(nodes)
            new = np.empty_like(nodes)
            ok = trapezoid_sweep(s0, np.ascontiguousarray(H, dtype=float), np.ascontiguousarray(b, dtype=float),
                                 Kx, u, limit, self._S, self._Dm, self._J, self.h, new, torques)
            if not ok:  # a non-finite or indefinite intermediate: report the window as failed
                new[1:] = np.nan
            d = np.abs(new[1:] - nodes[1:])
            change = d[:, :n].max() + self.h * d[:, 2 * n:3 * n].max()
            nodes = new
            if not ok or not np.isfinite(change):
                break
            if change < self.tol:
                converged = True
                break
        self._last = nodes
        return WindowResult(nodes, torques, passes, converged)

    def reset(self) -> None:
        """Forget the previous window (used for prediction only)."""
        self._last = None
