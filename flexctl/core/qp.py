"""The single wrapper around the Clarabel QP solver (the only module importing clarabel).

Problem form (dense data in, sparse CSC upper-triangular ``P`` to Clarabel)::

    minimise    1/2 x' P x + q' x
    subject to  lo <= G x <= hi          (rows with an infinite side are dropped)
                lb <= x <= ub            (optional simple bounds)

Clarabel facts this module guards against:

* ``P`` must be CSC and upper-triangular; a CSR or full matrix is silently misread.
* ``x`` comes back as a Python list.
* Its Rust panics derive from ``BaseException``, not ``Exception``.
* Solver statuses other than ``Solved`` are reported in :class:`QPResult`, never
  hidden; the caller decides between an error and a documented fallback.

Shortcut (``unconstrained_first=True``): when ``P`` is positive definite and the
unconstrained minimiser ``x = -P^-1 q`` satisfies every bound, it *is* the
solution of the constrained problem (convexity: no bound is active), so it is
returned without calling Clarabel (``method == "unconstrained"``). A Cholesky
factorisation decides definiteness; any doubt (not definite, a bound violated,
a non-finite value) goes to Clarabel. Exact, not an approximation: it agrees
with Clarabel to Clarabel's own tolerance.

Clarabel and ``scipy.sparse`` are imported on the first call that needs Clarabel
(``scipy.sparse`` alone costs 0.1-0.3 s of process start-up; a run whose bounds
never bind does not need it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from flexctl.core.kernels import unconstrained_qp

if TYPE_CHECKING:  # pragma: no cover - typing only
    import clarabel
    from scipy import sparse

__all__ = ["QPResult", "solve_qp"]

_OK_STATUSES = {"Solved"}
_ACCEPTABLE_STATUSES = {"Solved", "AlmostSolved"}


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes
    ----------
    x : ndarray, shape (n,) or None
        The minimiser, ``None`` when the solver produced nothing usable.
    status : str
        Clarabel's status name (``"Solved"``, ``"PrimalInfeasible"``, ...), or
        ``"Exception"`` when the solver raised.
    ok : bool
        True for ``Solved`` (and ``AlmostSolved`` when the caller accepts it).
    objective : float
        ``1/2 x'Px + q'x`` at ``x`` (nan when ``x`` is None).
    iterations : int
        Interior-point iterations.
    solve_time_s : float
        Clarabel's own reported solve time.
    wall_time_s : float
        Wall time of setup plus solve in this wrapper.
    reason : str
        Human-readable explanation when ``ok`` is False.
    method : str
        ``"clarabel"`` (interior point) or ``"unconstrained"`` (the shortcut of the
        module doc: no bound active; ``iterations`` is 0 and ``solve_time_s`` the time
        of the Cholesky solve).
    """

    x: np.ndarray | None
    status: str
    ok: bool
    objective: float
    iterations: int
    solve_time_s: float
    wall_time_s: float
    reason: str = ""
    extra: dict = field(default_factory=dict)
    method: str = "clarabel"

    def to_dict(self) -> dict:
        return {
            "x": None if self.x is None else self.x.tolist(),
            "status": self.status,
            "ok": self.ok,
            "objective": self.objective,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time_s,
            "wall_time_s": self.wall_time_s,
            "reason": self.reason,
            "method": self.method,
        }


@lru_cache(maxsize=8)
def _settings(tol: float, max_iter: int) -> "clarabel.DefaultSettings":
    import clarabel  # see the module doc

    s = clarabel.DefaultSettings()
    s.verbose = False
    s.max_iter = max_iter
    s.tol_gap_abs = tol
    s.tol_gap_rel = tol
    s.tol_feas = tol
    return s


@lru_cache(maxsize=16)
def _triu_pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column indices of a dense upper triangle in CSC order, and its ``indptr``."""
    cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
    rows = np.concatenate([np.arange(j + 1) for j in range(n)])
    indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
    return rows, cols, indptr


def _upper_csc(P: np.ndarray) -> "sparse.csc_matrix":
    """The upper triangle of the symmetric dense ``P`` as CSC (what Clarabel expects)."""
    from scipy import sparse  # see the module doc

    n = P.shape[0]
    rows, cols, indptr = _triu_pattern(n)
    return sparse.csc_matrix(((0.5 * (P + P.T))[rows, cols], rows, indptr), shape=(n, n))


@lru_cache(maxsize=16)
def _box_matrix(n: int) -> "sparse.csc_matrix":
    """``[I; -I]`` (2n, n) in CSC: the constraint matrix of finite two-sided simple bounds."""
    from scipy import sparse  # see the module doc

    data = np.tile([1.0, -1.0], n)
    indices = np.ravel(np.column_stack([np.arange(n), n + np.arange(n)]))
    return sparse.csc_matrix((data, indices, np.arange(0, 2 * n + 1, 2)), shape=(2 * n, n))


def _within(x: np.ndarray, low: np.ndarray | None, high: np.ndarray | None) -> bool:
    """``low <= x <= high`` everywhere (None = unbounded; NaN bounds fail)."""
    if low is not None and not np.all(np.asarray(low, dtype=float).ravel() <= x):
        return False
    return high is None or bool(np.all(x <= np.asarray(high, dtype=float).ravel()))


_NO_BOUND = np.empty(0)
_INVALID = "non-finite P or q"


def _unconstrained(P: np.ndarray, q: np.ndarray, G, lo, hi, lb, ub, t0: float) -> QPResult | None:
    """The minimiser ``-P^-1 q`` as the solution if ``P`` is definite and no bound is violated, else None.

    One compiled pass (:func:`flexctl.core.kernels.unconstrained_qp`) checks the data, solves and
    checks the simple bounds; a non-finite ``P`` or ``q`` gives the ``InvalidData`` result.
    """
    n = q.size
    lbv, ubv = (_NO_BOUND if b is None else np.ascontiguousarray(b, dtype=float).ravel() for b in (lb, ub))
    t1 = time.perf_counter()
    x, code, objective = unconstrained_qp(np.ascontiguousarray(P), np.ascontiguousarray(q), lbv, ubv)
    t2 = time.perf_counter()
    if code == 0:
        return QPResult(None, "InvalidData", False, float("nan"), 0, 0.0, t2 - t0, _INVALID)
    if code != 3 or not (G is None or _within(np.asarray(G, dtype=float).reshape(-1, n) @ x, lo, hi)):
        return None
    return QPResult(x, "Solved", True, float(objective), 0, t2 - t1, time.perf_counter() - t0,
                    method="unconstrained")


def solve_qp(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None = None,
    lo: np.ndarray | None = None,
    hi: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    *,
    tol: float = 1e-9,
    max_iter: int = 100,
    accept_almost: bool = True,
    unconstrained_first: bool = False,
) -> QPResult:
    """Solve a convex QP with two-sided linear and simple bounds using Clarabel.

    Parameters
    ----------
    P : ndarray, shape (n, n)
        Symmetric positive semidefinite Hessian (dense; symmetrised here).
    q : ndarray, shape (n,)
        Linear cost.
    G : ndarray, shape (m, n), optional
        Constraint matrix for ``lo <= G x <= hi``.
    lo, hi : ndarray, shape (m,), optional
        Lower/upper sides; ``-inf``/``inf`` entries are dropped.
    lb, ub : ndarray, shape (n,), optional
        Simple bounds on ``x``; infinite entries are dropped.
    tol : float
        Gap and feasibility tolerance handed to Clarabel.
    max_iter : int
        Iteration cap.
    accept_almost : bool
        Treat ``AlmostSolved`` (reduced accuracy) as usable.
    unconstrained_first : bool
        Try the exact shortcut of the module doc before Clarabel.

    Returns
    -------
    QPResult
        Never raises for a solver failure; inspect ``ok``/``status``/``reason``.
    """
    t0 = time.perf_counter()
    P = np.asarray(P, dtype=float)
    q = np.asarray(q, dtype=float).ravel()
    n = q.size
    if P.shape != (n, n):
        raise ValueError(f"P has shape {P.shape}, expected ({n}, {n})")
    if unconstrained_first:  # checks the data as below
        res = _unconstrained(P, q, G, lo, hi, lb, ub, t0)
        if res is not None:
            return res
    elif not (np.all(np.isfinite(P)) and np.all(np.isfinite(q))):
        return QPResult(None, "InvalidData", False, float("nan"), 0, 0.0, time.perf_counter() - t0, _INVALID)
    import clarabel  # see the module doc
    from scipy import sparse

    Ps = _upper_csc(P)
    box_only = (G is None and lb is not None and ub is not None
                and np.all(np.isfinite(lb)) and np.all(np.isfinite(ub)))
    if box_only:  # the MPC's common case: a cached [I; -I]
        A = _box_matrix(n)
        b = np.concatenate([np.asarray(ub, dtype=float).ravel(), -np.asarray(lb, dtype=float).ravel()])
    else:
        rows: list[np.ndarray] = []
        rhs: list[np.ndarray] = []

        def add(mat: np.ndarray, low: np.ndarray | None, high: np.ndarray | None) -> None:
            m = mat.shape[0]
            low = np.full(m, -np.inf) if low is None else np.asarray(low, dtype=float).ravel()
            high = np.full(m, np.inf) if high is None else np.asarray(high, dtype=float).ravel()
            up = np.isfinite(high)
            dn = np.isfinite(low)
            if np.any(up):
                rows.append(mat[up])
                rhs.append(high[up])
            if np.any(dn):
                rows.append(-mat[dn])
                rhs.append(-low[dn])

        if G is not None:
            add(np.asarray(G, dtype=float).reshape(-1, n), lo, hi)
        if lb is not None or ub is not None:
            add(np.eye(n), lb, ub)
        A = sparse.csc_matrix(np.vstack(rows)) if rows else sparse.csc_matrix((0, n))
        b = np.concatenate(rhs) if rows else np.zeros(0)
    cones = [clarabel.NonnegativeConeT(b.size)] if b.size else []
    try:
        solver = clarabel.DefaultSolver(Ps, q, A, b, cones, _settings(tol, max_iter))
        sol = solver.solve()
    except BaseException as exc:  # Clarabel's Rust panics derive from BaseException
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return QPResult(None, "Exception", False, float("nan"), 0, 0.0,
                        time.perf_counter() - t0, f"Clarabel raised {type(exc).__name__}: {exc}")
    status = str(sol.status)
    usable = _ACCEPTABLE_STATUSES if accept_almost else _OK_STATUSES
    x = np.asarray(sol.x, dtype=float)
    ok = status in usable and x.size == n and bool(np.all(np.isfinite(x)))
    reason = "" if ok else f"Clarabel status {status} after {sol.iterations} iterations"
    objective = float(0.5 * x @ P @ x + q @ x) if x.size == n else float("nan")
    return QPResult(
        x if ok else None,
        status,
        ok,
        objective,
        int(sol.iterations),
        float(sol.solve_time),
        time.perf_counter() - t0,
        reason,
    )
