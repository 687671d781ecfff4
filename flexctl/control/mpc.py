"""The MPC layer's prediction model and controller (paper eq. 5 and 13, docs/control.md).

Prediction model
----------------
The paper's eq. 5 (a Taylor-discretised model whose printed ``B`` and ``G_p`` are
garbled) is replaced by a physically consistent version (see docs/control.md): the
*closed loop* of the flexible-joint plant under the PD bottom layer, with the set
point as input, linearised about the current (estimated) state by holding
``H(q)`` and the bias ``b = C(q, q') q' + G(q)`` constant over the horizon::

    H0 q''  = K (theta - q) + D (theta' - q') - F q' - b0
    J theta'' = tau - K (theta - q) - D (theta' - q'),   tau = Kp (theta_set - theta) - Kd theta'

It is discretised exactly: the plant over one PD sub-step ``h`` by the matrix
exponential with zero-order-hold torque, the PD applied at every sub-step as in
the simulation (so the model contains the discrete PD, not a continuous
idealisation), and the ``m`` sub-steps of one sample ``T`` composed into::

    s(k+1) = A s(k) + B theta_set(k) + c,     y(k) = q(k) = C s(k)

with ``s = [q, theta, q', theta']``. That affine model is condensed over ``Np``
samples with ``Nc`` free moves (:mod:`flexctl.control.linear_mpc`).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from flexctl.control.linear_mpc import (AffineModel, MixedLimit, MixedPrediction, MPCProblem, MPCSolution,
                                       Prediction, condense, condense_mixed, solve_condensed)
from flexctl.control.pd import PDGains, pd_feedback_matrix
from flexctl.core.kernels import closed_loop_sample, modal_prep, modal_substep
from flexctl.core.plant import FlexibleJointPlant, split_state
from flexctl.errors import SolverError

__all__ = ["ClosedLoopModel", "PredictionModel", "MPCSettings", "SetpointMPC", "MPCStep"]


class ClosedLoopModel:
    """Exact discrete model of plant + PD over one sample, linearised at a state.

    Parameters
    ----------
    plant : FlexibleJointPlant
    gains : PDGains
    dt_s : float
        Sample T (s).
    pd_substeps : int
        PD updates per sample (the PD holds its torque between them).
    """

    def __init__(self, plant: FlexibleJointPlant, gains: PDGains, dt_s: float, pd_substeps: int) -> None:
        self.plant = plant
        self.gains = gains
        self.n = n = plant.n
        self.dt_s = dt_s
        self.h = dt_s / pd_substeps
        self.m = pd_substeps
        self._Kx = pd_feedback_matrix(gains)
        self._C = np.hstack([np.eye(n), np.zeros((n, 3 * n))])
        self._steps = [int(b) for b in bin(pd_substeps)[2:]]  # binary powering of the sub-step map
        self._damped = bool(np.any(plant.Dsp) or np.any(plant.Fr))
        self._sqrt_J = np.ascontiguousarray(np.sqrt(plant.J), dtype=float)
        self._S = np.ascontiguousarray(plant.lin.S, dtype=float)
        self._kp = np.ascontiguousarray(gains.kp, dtype=float)
        self._Kx = np.ascontiguousarray(self._Kx, dtype=float)

    def continuous(self, H0: np.ndarray, b0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``ds/dt = Ac s + Bc tau + cc`` with H and bias frozen: shapes (4n,4n), (4n,n), (4n,)."""
        n, p = self.n, self.plant
        Hi = np.linalg.inv(H0)
        K, D, F = np.diag(p.K), np.diag(p.Dsp), np.diag(p.Fr)
        Ji = np.diag(1.0 / p.J)
        Ac = np.zeros((4 * n, 4 * n))
        Ac[:2 * n, 2 * n:] = np.eye(2 * n)
        Ac[2 * n:3 * n, :n] = -Hi @ K
        Ac[2 * n:3 * n, n:2 * n] = Hi @ K
        Ac[2 * n:3 * n, 2 * n:3 * n] = -Hi @ (D + F)
        Ac[2 * n:3 * n, 3 * n:] = Hi @ D
        Ac[3 * n:, :n] = Ji @ K
        Ac[3 * n:, n:2 * n] = -Ji @ K
        Ac[3 * n:, 2 * n:3 * n] = Ji @ D
        Ac[3 * n:, 3 * n:] = -Ji @ D
        Bc = np.zeros((4 * n, n))
        Bc[3 * n:] = Ji
        cc = np.zeros(4 * n)
        cc[2 * n:3 * n] = -Hi @ b0
        return Ac, Bc, cc

    def at(self, state: np.ndarray) -> AffineModel:
        """The affine sample model linearised at ``state`` (4n,): ``s+ = A s + B theta_set + c``."""
        n = self.n
        q, _, qd, _ = split_state(state, n)
        H0, b0 = self.plant.dyn.mass_and_bias(q, qd)
        return self.from_terms(H0, b0)

    def substep(self, H0: np.ndarray, b0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact ZOH discretisation over one PD sub-step: ``s+ = Ad s + Bd tau + cd``.

        Without spring damping and friction (the paper's model) this is done in the
        modal coordinates of ``M x'' + S x = f`` (``M = blkdiag(H0, J)``, ``x = [q, theta]``),
        where each mode is an exact oscillator (or a double integrator for the rigid
        modes); with damping it falls back to the matrix exponential, which is exact
        as well but slower (the stiff wrist mode needs many squarings).
        """
        n, N, h = self.n, 4 * self.n, self.h
        if self._damped:
            Ac, Bc, cc = self.continuous(H0, b0)
            aug = np.zeros((N + n + 1, N + n + 1))
            aug[:N, :N] = Ac
            aug[:N, N:N + n] = Bc
            aug[:N, -1] = cc
            from scipy.linalg import expm  # only the damped model; ~0.3 s of start-up otherwise

            E = expm(aug * h)
            return E[:N, :N], E[:N, N:N + n], E[:N, -1]
        w2, U, L, Li = self._modes(H0)
        return modal_substep(w2, U, L, Li, np.ascontiguousarray(b0, dtype=float), h)

    def _modes(self, H0: np.ndarray) -> tuple[np.ndarray, ...]:
        """Modes of ``M x'' + S x = f`` at ``H0``: ``w2`` (2n,), ``U``, ``L``, ``Li`` (2n, 2n) as in the kernels."""
        L, Li, Ks, ok = modal_prep(np.ascontiguousarray(H0, dtype=float), self._S, self._sqrt_J)
        if not ok:
            raise np.linalg.LinAlgError("the link inertia H(q) is not positive definite")
        w2, U = np.linalg.eigh(Ks)
        return w2, np.ascontiguousarray(U), L, Li

    def from_terms(self, H0: np.ndarray, b0: np.ndarray) -> AffineModel:
        """Same as :meth:`at` from given ``H0`` (n, n) and ``b0`` (n,)."""
        n, N = self.n, 4 * self.n
        if not self._damped:  # one compiled pass: modal sub-step, PD, m sub-steps by binary powering
            w2, U, L, Li = self._modes(H0)
            A, B, c = closed_loop_sample(w2, U, L, Li, np.ascontiguousarray(b0, dtype=float), self.h, self._Kx,
                                         self._kp, self.m)
            return AffineModel(A, B, c, self._C)
        Ad, Bd, cd = self.substep(H0, b0)
        # PD at the sub-step: tau = Kp theta_set - Kx s  ->  s+ = F s + G theta_set + g
        step = np.zeros((N + n + 1, N + n + 1))
        step[:N, :N] = Ad - Bd @ self._Kx
        step[:N, N:N + n] = Bd * self.gains.kp
        step[:N, -1] = cd
        step[N:, N:] = np.eye(n + 1)
        total = None
        power = step
        bits = self._steps[::-1]
        for i, bit in enumerate(bits):  # step ** m by binary powering
            if bit:
                total = power if total is None else power @ total
            if i + 1 < len(bits):
                power = power @ power
        return AffineModel(total[:N, :N], total[:N, N:N + n], total[:N, -1], self._C)


@dataclass(frozen=True)
class MPCSettings:
    """Horizons, weights and bounds of the set-point MPC (paper eq. 13).

    ``q_weight`` (n,) weighs link-angle errors (1/rad^2), ``r_weight`` (n,) set-point
    moves; ``u_lo``/``u_hi`` (n,) are the set-point bounds (paper 13c, +-pi);
    ``du_max`` (n,) optional move limits per sample (rad). ``on_failure``: ``"hold"``
    applies the previous solution's next move (or the target) and counts the
    failure; ``"error"`` raises. ``blocking``: what move blocking holds from ``nc``
    on: ``"setpoint"`` the set point itself (paper eq. 13d, literally), or
    ``"offset"`` the set point's offset from the target (the set point keeps
    following the target's preview beyond ``nc``). ``qp_shortcut``: take the
    unconstrained optimum without calling Clarabel when it violates no bound (exact,
    :mod:`flexctl.core.qp`); False always runs Clarabel. ``dy_weight`` (n,) and
    ``dy_max`` (n,, rad per sample) weigh and limit the predicted output moves
    (:mod:`flexctl.control.linear_mpc`); both off by default (the paper's MPC).
    ``mixed`` (a :class:`flexctl.control.linear_mpc.MixedLimit`) bounds a linear map of
    the predicted state and set point at every step; a solve it makes infeasible is
    repeated without it (counted as ``mixed_relaxed``). The horizons, weights and bounds
    have no defaults here: the config sections that set them (``control.mpc``,
    ``hw.mpc``) hold them.
    """

    np_: int
    nc: int
    q_weight: np.ndarray
    r_weight: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    du_max: np.ndarray | None = None
    on_failure: str = "hold"
    blocking: str = "offset"
    qp_shortcut: bool = True
    dy_weight: np.ndarray | None = None
    dy_max: np.ndarray | None = None
    mixed: MixedLimit | None = None


@dataclass(frozen=True)
class MPCStep:
    """One MPC solve: the move to apply and how it was obtained."""

    u0: np.ndarray
    solution: MPCSolution
    model_time_s: float
    total_time_s: float
    fallback: bool


class PredictionModel(Protocol):
    """What :class:`SetpointMPC` predicts with: linearise at a state, give an affine sample model."""

    def at(self, state: np.ndarray) -> AffineModel:
        ...


def _opt(x) -> np.ndarray | None:
    return None if x is None else np.asarray(x, float)


class SetpointMPC:
    """Receding-horizon set-point MPC (only the first move is applied).

    ``model`` is any :class:`PredictionModel`: the plant + PD closed loop
    (:class:`ClosedLoopModel`) in the simulation, the servo model
    (:class:`flexctl.control.servo_model.ServoModel`) on the LeArm bench. An affine model
    passed to :meth:`step` that is the very object of the previous step (a model that does
    not change with the state) is not condensed again.
    """

    def __init__(self, model: PredictionModel, settings: MPCSettings) -> None:
        self.model = model
        self.s = settings
        self.problem = MPCProblem(np.asarray(settings.q_weight, float), np.asarray(settings.r_weight, float),
                                  np.asarray(settings.u_lo, float), np.asarray(settings.u_hi, float),
                                  _opt(settings.du_max), _opt(settings.dy_weight), _opt(settings.dy_max),
                                  settings.mixed)
        self._condensed: tuple[AffineModel, Prediction, MixedPrediction | None] | None = None
        self.mixed_relaxed = 0
        self.status = Counter()
        self.methods = Counter()
        self.times: list[float] = []
        self.model_times: list[float] = []
        self.solver_times: list[float] = []
        self.fallbacks = 0
        self._last_plan: np.ndarray | None = None

    def step(self, state: np.ndarray, ref: np.ndarray, u_prev: np.ndarray,
             affine: AffineModel | None = None, u_ff: np.ndarray | None = None) -> MPCStep:
        """Solve at ``state`` (4n,) for references ``ref`` (np_, n) = q_d(k+1 .. k+np_).

        ``u_ff`` (np_, n) is the feed-forward set-point sequence (the target at
        k .. k+np_-1), used when ``blocking == "offset"``.
        """
        t0 = time.perf_counter()
        aff = affine if affine is not None else self.model.at(state)
        mixed = self.problem.mixed
        if self._condensed is not None and self._condensed[0] is aff:
            pred, pred_mixed = self._condensed[1:]
        else:
            pred = condense(aff, self.s.np_, self.s.nc)
            pred_mixed = None if mixed is None else condense_mixed(aff, mixed, self.s.np_, self.s.nc)
            self._condensed = (aff, pred, pred_mixed)
        t1 = time.perf_counter()
        ff = u_ff if self.s.blocking == "offset" else None
        sol = solve_condensed(pred, state, ref, u_prev, self.problem, u_ff=ff,
                              unconstrained_first=self.s.qp_shortcut, mixed_pred=pred_mixed)
        if not sol.ok and mixed is not None:  # the mixed limits are the first to give way
            self.mixed_relaxed += 1
            sol = solve_condensed(pred, state, ref, u_prev, replace(self.problem, mixed=None), u_ff=ff,
                                  unconstrained_first=self.s.qp_shortcut)
        self.status[sol.qp.status] += 1
        self.methods[sol.qp.method] += 1
        fallback = not sol.ok
        if fallback:
            self.fallbacks += 1
            if self.s.on_failure == "error":
                raise SolverError(f"MPC QP failed: {sol.qp.reason}")
            if self._last_plan is not None and self._last_plan.shape[0] > 1:
                u0 = self._last_plan[1]
                self._last_plan = self._last_plan[1:]
            else:
                u0 = np.clip(ref[0], self.problem.u_lo, self.problem.u_hi)
        else:
            u0 = sol.u0
            self._last_plan = sol.u
        t2 = time.perf_counter()
        self.times.append(t2 - t0)
        self.model_times.append(t1 - t0)
        self.solver_times.append(sol.qp.solve_time_s)
        return MPCStep(u0, sol, t1 - t0, t2 - t0, fallback)

    def stats(self) -> dict:
        """Timing (median, p99 per step, Clarabel's share) and solver status counts."""
        if not self.times:
            return {"steps": 0}
        t = np.asarray(self.times)
        out = {
            "steps": int(t.size),
            "step_time_median_ms": float(np.median(t) * 1e3),
            "step_time_p99_ms": float(np.percentile(t, 99) * 1e3),
            "step_time_max_ms": float(t.max() * 1e3),
            "condense_time_median_ms": float(np.median(self.model_times) * 1e3),
            "clarabel_solve_time_median_ms": float(np.median(self.solver_times) * 1e3),
            "clarabel_share_of_step": float(np.sum(self.solver_times) / np.sum(t)),
            "status_counts": dict(self.status),
            "qp_method_counts": dict(self.methods),
            "fallbacks": self.fallbacks,
        }
        if self.s.mixed is not None:
            out["mixed_relaxed"] = self.mixed_relaxed
        return out
