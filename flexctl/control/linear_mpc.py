"""Condensed linear MPC with move blocking (paper eq. 13), solved by the core QP wrapper.

Model (discrete, affine)::

    x(m+1) = A x(m) + B u(m) + c,      y(m) = C x(m)

Decision variables are the first ``nc`` inputs ``u(0) .. u(nc-1)``; from ``nc`` to
``np_ - 1`` the input is held at ``u(nc-1)`` (paper 13d). The cost is

    sum_{m=1..np_} || y(m) - r(m) ||^2_Q  +  sum_{m=0..nc-1} || u(m) - u(m-1) ||^2_R

with ``u(-1)`` the input applied last, subject to ``u_lo <= u(m) <= u_hi`` (paper 13c)
and optionally ``|u(m) - u(m-1)| <= du_max``.

Two options act on the predicted *output moves* ``y(m) - y(m-1)`` (``y(0) = C x0``), both
off unless given (the paper's problem is unchanged then, to the last bit):
``dy_weight`` adds ``sum_{m=1..np_} || y(m) - y(m-1) ||^2_S`` (a penalty on predicted
speed: the plan decelerates before the target), ``dy_max`` the linear constraints
``|y(m) - y(m-1)| <= dy_max`` (a rate limit on the predicted motion, which keeps a
linear model inside the range where it holds). The LeArm bench uses both.

``mixed`` (a :class:`MixedLimit`) bounds a linear map of the predicted state and the input
at each step, ``|E x(m) + F u(m)| <= limit`` for ``m = 0 .. np_ - 1`` (rows that no decision
reaches are left out): the bench keeps each servo's drive inside its rate limit with it.
It needs its rows condensed (:func:`condense_mixed`, passed to :func:`solve_condensed` as
``mixed_pred``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flexctl.core.kernels import condense_affine, condensed_qp, toeplitz_apply
from flexctl.core.qp import QPResult, solve_qp

__all__ = ["AffineModel", "Prediction", "condense", "MixedLimit", "MPCProblem", "MPCSolution", "qp_data",
           "output_moves", "MixedPrediction", "condense_mixed", "mixed_rows", "solve_condensed"]


@dataclass(frozen=True)
class AffineModel:
    """Discrete affine model ``x+ = A x + B u + c``, ``y = C x``.

    Shapes: ``A`` (nx, nx), ``B`` (nx, nu), ``c`` (nx,), ``C`` (ny, nx).
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    C: np.ndarray


@dataclass(frozen=True)
class Prediction:
    """Stacked outputs ``Y = Fx x0 + Fu U + f`` over the horizon.

    ``Y`` has shape (np_ * ny,) ordered step-major (y(1), y(2), ...), ``U`` has
    shape (nc * nu,) ordered step-major (u(0), u(1), ...).
    """

    Fx: np.ndarray  # (np_*ny, nx)
    Fu: np.ndarray  # (np_*ny, nc*nu): response to the nc free moves (last one held)
    f: np.ndarray  # (np_*ny,)
    np_: int
    nc: int
    ny: int
    nu: int
    impulse: np.ndarray | None = None  # (np_, ny, nu): C A^i B, the response i + 1 steps after an input
    C: np.ndarray | None = None  # (ny, nx): the output map, for y(0) = C x0


def condense(model: AffineModel, np_: int, nc: int) -> Prediction:
    """Condense the affine model over ``np_`` steps with ``nc`` free moves.

    Parameters
    ----------
    model : AffineModel
    np_ : int
        Prediction horizon (number of predicted outputs), >= 1.
    nc : int
        Control horizon, ``1 <= nc <= np_``.
    """
    if not (1 <= nc <= np_):
        raise ValueError(f"need 1 <= nc <= np_, got nc={nc}, np_={np_}")
    A, B, c, C = (np.ascontiguousarray(x, dtype=float) for x in (model.A, model.B, model.c, model.C))
    # C A^m, the impulse responses C A^i B, the affine response sum_{i<m} C A^i c, and
    # y(m) = ... + sum_{j=0}^{m-1} C A^{m-1-j} B u(j): block lower-triangular Toeplitz, and with
    # move blocking (paper 13d) u(j) = u(nc - 1) for j >= nc - 1; one compiled pass
    Fx, Fu, f, CAB = condense_affine(A, B, c, C, np_, nc)
    return Prediction(Fx, Fu, f, np_, nc, C.shape[0], B.shape[1], CAB, C)


@dataclass(frozen=True)
class MixedLimit:
    """``|E x(m) + F u(m)| <= limit`` at every predicted step ``m = 0 .. np_ - 1`` (module docstring).

    Shapes: ``E`` (k, nx), ``F`` (k, nu), ``limit`` (k,).
    """

    E: np.ndarray
    F: np.ndarray
    limit: np.ndarray


@dataclass(frozen=True)
class MPCProblem:
    """Weights and bounds of the condensed MPC.

    ``q_weight`` (ny,) and ``r_weight`` (nu,) are diagonal weights; ``u_lo``/``u_hi``
    (nu,) the input box; ``du_max`` (nu,) optional move limits (``None`` = none);
    ``dy_weight`` (ny,) an optional weight on the predicted output moves and ``dy_max``
    (ny,) optional limits on them; ``mixed`` optional state-input limits (module docstring).
    """

    q_weight: np.ndarray
    r_weight: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray
    du_max: np.ndarray | None = None
    dy_weight: np.ndarray | None = None
    dy_max: np.ndarray | None = None
    mixed: MixedLimit | None = None


@dataclass(frozen=True)
class MPCSolution:
    """First move and full plan of one MPC solve.

    ``u`` (nc, nu) the optimal moves, ``u0`` (nu,) the one to apply; ``qp`` the
    raw solver result (status, timing).
    """

    u: np.ndarray | None
    qp: QPResult

    @property
    def ok(self) -> bool:
        return self.qp.ok

    @property
    def u0(self) -> np.ndarray | None:
        return None if self.u is None else self.u[0]


@lru_cache(maxsize=16)
def _moves(nc: int, nu: int) -> np.ndarray:
    """Difference operator ``D``: (D U)[m] = u(m) - u(m-1) with u(-1) taken from outside (read-only)."""
    D = np.eye(nc * nu) - np.eye(nc * nu, k=-nu)
    D.setflags(write=False)
    return D


@lru_cache(maxsize=16)
def _weights(np_: int, nc: int, nu: int, q_weight: bytes, r_weight: bytes) -> tuple[np.ndarray, ...]:
    """Stacked output weights ``Qd`` (np_ ny,), ``D' R`` and ``D' R D`` (nc nu, nc nu); read-only."""
    Qd = np.tile(np.frombuffer(q_weight), np_)
    DR = _moves(nc, nu).T * np.tile(np.frombuffer(r_weight), nc)
    DRD = DR @ _moves(nc, nu)
    for a in (Qd, DR, DRD):
        a.setflags(write=False)
    return Qd, DR, DRD


def output_moves(pred: Prediction, x0: np.ndarray, *, u_ff: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Predicted output moves as ``Gy U + free``: ``Gy`` (np_ ny, nc nu), ``free`` (np_ ny,).

    Row block ``m`` is ``y(m+1) - y(m)`` with ``y(0) = C x0``; ``u_ff`` as in :func:`qp_data`.
    """
    if pred.C is None:
        raise ValueError("output moves need the output map C of condense() in the Prediction")
    ny = pred.ny
    y_free = _free_response(pred, x0, u_ff)
    free = y_free.copy()
    free[ny:] -= y_free[:-ny]
    free[:ny] -= pred.C @ x0
    Gy = pred.Fu.copy()
    Gy[ny:] -= pred.Fu[:-ny]
    return Gy, free


def _free_response(pred: Prediction, x0: np.ndarray, u_ff: np.ndarray | None) -> np.ndarray:
    """The stacked outputs (np_ ny,) from ``x0`` with every decision zero (``u_ff`` applied, if given)."""
    y = pred.Fx @ x0 + pred.f
    if u_ff is not None:
        y = y + toeplitz_apply(pred.impulse, np.ascontiguousarray(u_ff, dtype=float).reshape(pred.np_, pred.nu))
    return y


@dataclass(frozen=True)
class MixedPrediction:
    """A :class:`MixedLimit`'s rows condensed: ``E x(m) + F u(m)`` (m = 0 .. np_ - 1) is
    ``G U + free``, ``G`` (np_ k, nc nu) the same at every state (:func:`condense_mixed`)."""

    pred: Prediction  # the model condensed with E as its output
    G: np.ndarray


def condense_mixed(model: AffineModel, mixed: MixedLimit, np_: int, nc: int) -> MixedPrediction:
    """Condense ``mixed``'s rows over the horizon of :func:`condense` (``U`` as in :func:`qp_data`:
    ``u(m) = u_ff(m) + U(min(m, nc - 1))``)."""
    E, F = np.asarray(mixed.E, dtype=float), np.asarray(mixed.F, dtype=float)
    pred = condense(AffineModel(model.A, model.B, model.c, E), np_, nc)
    k, nu = E.shape[0], pred.nu
    G = np.zeros((np_ * k, nc * nu))
    G[k:] = pred.Fu[:(np_ - 1) * k]  # E x(m) for m >= 1; E x(0) no decision reaches
    for m in range(np_):
        j = min(m, nc - 1)
        G[m * k:(m + 1) * k, j * nu:(j + 1) * nu] += F
    G.setflags(write=False)
    return MixedPrediction(pred, G)


def mixed_rows(mixed_pred: MixedPrediction, x0: np.ndarray, mixed: MixedLimit, *, u_ff: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """``E x(m) + F u(m)``, m = 0 .. np_ - 1, as ``G U + free``: ``G`` (np_ k, nc nu), ``free`` (np_ k,).

    ``mixed_pred`` from :func:`condense_mixed`; ``U`` and ``u_ff`` as in :func:`qp_data`.
    """
    E, F, pred = np.asarray(mixed.E, dtype=float), np.asarray(mixed.F, dtype=float), mixed_pred.pred
    k = E.shape[0]
    e_free = _free_response(pred, x0, u_ff)
    free = np.concatenate([E @ x0, e_free[:(pred.np_ - 1) * k]])
    if u_ff is not None:
        free += (np.asarray(u_ff, dtype=float).reshape(pred.np_, pred.nu) @ F.T).reshape(-1)
    return mixed_pred.G, free


def _qp_terms(pred: Prediction, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray, prob: MPCProblem,
              u_ff: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray] | None,
                                             np.ndarray, np.ndarray]:
    """``P``, ``q``, ``output_moves`` when an output-move option is on (else None), and the offsets'
    simple bounds ``lb``, ``ub`` (:func:`solve_condensed`): ``Fu' Qd Fu`` by BLAS, the rest of ``P``, ``q``
    and the bounds in one compiled pass (:func:`flexctl.core.kernels.condensed_qp`)."""
    nc, nu, np_ = pred.nc, pred.nu, pred.np_
    qw, rw = np.asarray(prob.q_weight, dtype=float), np.asarray(prob.r_weight, dtype=float)
    Qd, DR, DRD = _weights(np_, nc, nu, qw.tobytes(), rw.tobytes())
    if u_ff is None:
        uff = np.zeros((np_, nu))  # exact: adds zeros
    elif pred.impulse is None:
        raise ValueError("a feed-forward input needs the impulse responses of condense() in the Prediction")
    else:
        uff = np.ascontiguousarray(u_ff, dtype=float).reshape(np_, nu)
    impulse = pred.impulse if pred.impulse is not None else np.zeros((np_, pred.ny, nu))
    FuQ = np.multiply(pred.Fu.T, Qd, order="C")
    P, q, lb, ub = condensed_qp(
        np.ascontiguousarray(pred.Fx, dtype=float), FuQ, FuQ @ pred.Fu,
        np.ascontiguousarray(pred.f, dtype=float), np.ascontiguousarray(impulse, dtype=float),
        np.ascontiguousarray(x0, dtype=float), np.ascontiguousarray(ref, dtype=float).reshape(-1),
        np.ascontiguousarray(u_prev, dtype=float).reshape(nu), uff, DR, DRD,
        np.ascontiguousarray(prob.u_lo, dtype=float), np.ascontiguousarray(prob.u_hi, dtype=float))
    moves = None
    if prob.dy_weight is not None or prob.dy_max is not None:
        moves = output_moves(pred, x0, u_ff=u_ff)
    if prob.dy_weight is not None:
        Gy, free = moves
        GyS = Gy.T * np.tile(np.asarray(prob.dy_weight, dtype=float), pred.np_)
        P = P + 2.0 * (GyS @ Gy)
        q = q + 2.0 * (GyS @ free)
    return P, q, moves, lb, ub


def qp_data(pred: Prediction, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray,
            prob: MPCProblem, *, u_ff: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Hessian ``P`` and gradient ``q`` of the condensed cost (with the 1/2 convention).

    ``ref`` has shape (np_, ny): the references r(1) .. r(np_). With ``u_ff``
    (np_, nu) the decision variables are offsets ``delta`` from that feed-forward
    input sequence, ``u(m) = u_ff(m) + delta(min(m, nc - 1))``: move blocking then
    holds the *offset*, not the input (see :func:`solve_condensed`).
    """
    P, q, _, _, _ = _qp_terms(pred, x0, ref, u_prev, prob, u_ff)
    return P, q


def solve_condensed(pred: Prediction, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray,
                    prob: MPCProblem, *, u_ff: np.ndarray | None = None, tol: float = 1e-9,
                    unconstrained_first: bool = False, mixed_pred: MixedPrediction | None = None) -> MPCSolution:
    """Solve one condensed MPC problem with Clarabel.

    Parameters
    ----------
    pred : Prediction
    x0 : ndarray, shape (nx,)
    ref : ndarray, shape (np_, ny)
    u_prev : ndarray, shape (nu,)
        The input applied last (for the move penalty and rate limits).
    prob : MPCProblem
    u_ff : ndarray, shape (np_, nu), optional
        Feed-forward inputs; the QP then optimises offsets from them and the
        blocking holds the offset (``u_ff = None``: the input itself is held, the
        literal paper eq. 13d). Input bounds hold for every ``m < np_`` either way.
    unconstrained_first : bool
        Return the unconstrained optimum without Clarabel when it violates no bound
        (exact: see :mod:`flexctl.core.qp`).
    mixed_pred : MixedPrediction, optional
        ``prob.mixed``'s rows condensed (:func:`condense_mixed`); required with ``prob.mixed``.

    Returns an :class:`MPCSolution` whose ``u`` (nc, nu) are the actual inputs
    u(0) .. u(nc-1), or None when the solve failed; ``qp.reason`` says why. Never
    returns a silently wrong move.
    """
    nc, nu, np_ = pred.nc, pred.nu, pred.np_
    P, q, moves, lb, ub = _qp_terms(pred, x0, ref, u_prev, prob, u_ff)  # lb, ub on the offsets at every step
    uff = np.zeros((np_, nu)) if u_ff is None else np.asarray(u_ff, dtype=float).reshape(np_, nu)
    G = lo = hi = None
    if prob.du_max is not None:
        G = _moves(nc, nu)
        off = -G @ uff[:nc].reshape(-1)
        off[:nu] += u_prev
        dmax = np.tile(prob.du_max, nc)
        lo, hi = off - dmax, off + dmax
    rows = []
    if prob.dy_max is not None:
        rows.append((*moves, np.tile(np.asarray(prob.dy_max, dtype=float), np_)))
    if prob.mixed is not None:
        if mixed_pred is None:
            raise ValueError("mixed limits need their rows condensed (mixed_pred, condense_mixed)")
        rows.append((*mixed_rows(mixed_pred, x0, prob.mixed, u_ff=u_ff), np.tile(np.asarray(prob.mixed.limit, float), np_)))
    for Gr, free, lim in rows:
        reached = np.any(Gr, axis=1)  # rows no decision reaches (a dead time): what the past committed
        Gr, free, lim = Gr[reached], free[reached], lim[reached]
        if G is None:
            G, lo, hi = Gr, -lim - free, lim - free
        else:
            G, lo, hi = np.vstack([G, Gr]), np.concatenate([lo, -lim - free]), np.concatenate([hi, lim - free])
    res = solve_qp(P, q, G, lo, hi, lb, ub, tol=tol, unconstrained_first=unconstrained_first)
    u = None if res.x is None else res.x.reshape(nc, nu) + uff[:nc]
    return MPCSolution(u, res)
