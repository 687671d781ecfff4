"""The exact time-optimal 3-5-3 by the time-scaling argument (docs/planning.md).

Scaling all three segment times by ``s`` divides every velocity by ``s`` (acceleration
by ``s^2``, jerk by ``s^3``). Write the times as ``t = T r`` with ratios ``r`` on the
simplex ``r1 + r2 + r3 = 1``. For a fixed ratio the smallest feasible total time is the
required scale of ``r`` (see :mod:`flexctl.planning.problem`), raised to the lower time
bound if needed:

    G(r) = max( s(r), low / min(r) ),       total time = G(r),   t = G(r) r.

So the problem (paper eq. 10-12, synchronised over joints) is the 2-D minimisation of
the non-smooth function G over the open simplex. G is the maximum of smooth *pieces*
(every candidate extremum of every joint and segment, scaled to its limit, see
:func:`flexctl.core.poly353.scale_pieces`, and ``low / r_k``). It is solved
deterministically in three stages:

1. a triangular grid over the simplex (``grid`` points per side);
2. from the best few well-separated grid points, a shrinking-lattice pattern search
   (all starts batched): a ``(2m+1) x (2m+1)`` lattice around each incumbent; move to
   the best lattice point, else shrink the spacing; stop at ``pattern_xtol``.
   Pattern search alone stalls on the curved ridges where two pieces are equal, so
3. a Newton polish on the optimality conditions of each plausible active set among
   the pieces that are nearly maximal there: one active piece ``a``: ``grad f_a = 0``;
   two: ``f_a = f_b`` and ``grad f_a x grad f_b = 0`` (anti-parallel gradients, i.e.
   stationary along the ridge); three: ``f_a = f_b = f_c`` (a vertex). Derivatives are
   central differences on a 3 x 3 stencil, all hypotheses batched. Each candidate point
   is scored by the exact G, and the best point found so far is kept, so the polish can
   only improve on stage 2. When a ridge's stationary point lies beyond the vertex where
   a third piece takes over, a *ridge walk* (chord points projected back onto
   ``f_a = f_b``) brings that piece into the next round's active sets. A round ends
   early once a first-order certificate holds (0 in the convex hull of the active
   gradients).

The result is always a feasible point (G is evaluated exactly), i.e. an upper bound
on the true optimum that is, in tests, within rounding of it.

The upper time bound is handled exactly: if the unconstrained optimum has a segment
longer than ``high``, the problem is re-solved with the exact penalty
``G(r) + rho * max(0, G(r) max(r) - high)``; if even the smallest achievable longest
segment ``min_r G(r) max(r)`` exceeds ``high``, no feasible plan exists
(:class:`flexctl.errors.InputError`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from flexctl.core import poly353
from flexctl.errors import InputError
from flexctl.planning.problem import FEASIBILITY_MARGIN, Evaluation, PlanningProblem

__all__ = ["ExactSettings", "ExactResult", "exact_optimum", "minimum_scale_total"]


@dataclass(frozen=True)
class ExactSettings:
    """Settings of the deterministic simplex search (see module docstring)."""

    grid: int = 32
    starts: int = 3
    window: int = 2
    shrink: float = 0.3
    pattern_xtol: float = 1e-4
    xtol: float = 1e-11
    max_iterations: int = 400
    polish: bool = True
    polish_candidates: int = 5
    polish_iterations: int = 8
    polish_rounds: int = 3
    fd_step: float = 1e-5

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class ExactResult:
    """The exact optimum of one problem.

    Attributes
    ----------
    times_s : ndarray, shape (3,)
        Optimal segment times (s), on the limit boundary up to a relative 1e-12 margin.
    total_time_s : float
    ratios : ndarray, shape (3,)
        ``times_s / total_time_s``.
    evaluation : Evaluation
        Exact peaks and feasibility at ``times_s``.
    active : list of str
        Which constraints are (nearly) active at the optimum.
    upper_bound_active : bool
    n_evaluations : int
        Number of time triples evaluated.
    runtime_s : float
    """

    times_s: np.ndarray
    total_time_s: float
    ratios: np.ndarray
    evaluation: Evaluation
    active: list[str]
    upper_bound_active: bool
    n_evaluations: int
    runtime_s: float
    settings: ExactSettings = field(default_factory=ExactSettings)

    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    def to_dict(self) -> dict:
        return {
            "times_s": self.times_s.tolist(),
            "total_time_s": self.total_time_s,
            "ratios": self.ratios.tolist(),
            "feasible": self.feasible,
            "active": self.active,
            "upper_bound_active": self.upper_bound_active,
            "n_evaluations": self.n_evaluations,
            "runtime_s": self.runtime_s,
            "settings": self.settings.to_dict(),
        }


class _Objective:
    """G(r) and its pieces on barycentric points ``(u, v)`` -> ``r = (u, v, 1 - u - v)``."""

    def __init__(self, problem: PlanningProblem) -> None:
        self.problem = problem
        self.n = 0
        p = problem
        self._a = p.a_max_rad_s2 if p.has_acceleration_limit else None
        self._j = p.j_max_rad_s3 if p.has_jerk_limit else None

    @staticmethod
    def ratios(uv: np.ndarray) -> np.ndarray:
        return np.stack([uv[..., 0], uv[..., 1], 1.0 - uv[..., 0] - uv[..., 1]], axis=-1)

    def pieces(self, uv: np.ndarray) -> np.ndarray:
        """All pieces at points (..., 2) -> (..., n_pieces); inf outside the simplex."""
        r = self.ratios(uv)
        inside = np.all(r > 0.0, axis=-1)
        safe = np.where(inside[..., None], r, 1.0 / 3.0)
        self.n += int(np.sum(inside))
        p = self.problem
        scale = poly353.scale_pieces(p.waypoints_rad, safe, p.v_max_rad_s, self._a, self._j)
        lower = p.time_bounds_s[0] / safe
        out = np.concatenate([scale, lower], axis=-1)
        return np.where(inside[..., None], out, np.inf)

    def total(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(G(r), max(r)) for points (N, 2); outside the open simplex G = inf."""
        g = np.max(self.pieces(uv), axis=-1)
        return g, np.max(self.ratios(uv), axis=-1)


def _grid(n: int) -> np.ndarray:
    i, j = np.meshgrid(np.arange(1, n), np.arange(1, n), indexing="ij")
    keep = (i + j) <= n - 1
    return np.stack([i[keep], j[keep]], axis=-1) / n


def _search(fun, settings: ExactSettings, xtol: float | None = None
            ) -> tuple[np.ndarray, float, int]:
    """Grid + shrinking-lattice pattern search of ``fun(uv (N,2)) -> (N,)``.

    All starts are advanced together (one batched evaluation per iteration).
    Returns the best point, its value and the number of iterations.
    """
    pts = _grid(settings.grid)
    vals = fun(pts)
    order = np.argsort(vals, kind="stable")
    h0 = 1.0 / settings.grid
    starts: list[int] = []
    for idx in order:
        if not np.isfinite(vals[idx]):
            break
        if all(np.max(np.abs(pts[idx] - pts[s])) > 2.5 * h0 for s in starts):
            starts.append(int(idx))
        if len(starts) >= settings.starts:
            break
    if not starts:
        return pts[order[0]], float(vals[order[0]]), 0
    m = settings.window
    offs = np.arange(-m, m + 1, dtype=float)
    lattice = np.stack(np.meshgrid(offs, offs, indexing="ij"), axis=-1).reshape(-1, 2)
    lattice = lattice[np.any(lattice != 0.0, axis=1)]          # the centre is the incumbent
    x = pts[starts].copy()                                       # (S, 2)
    fx = vals[starts].copy()                                     # (S,)
    h = np.full(len(starts), h0)
    active = np.ones(len(starts), dtype=bool)
    iters = 0
    for _ in range(settings.max_iterations):
        iters += 1
        ia = np.nonzero(active)[0]
        cand = x[ia, None, :] + h[ia, None, None] * lattice[None]          # (A, L, 2)
        fc = fun(cand.reshape(-1, 2)).reshape(ia.size, -1)
        k = np.argmin(fc, axis=1)
        fk = fc[np.arange(ia.size), k]
        move = fk < fx[ia]
        x[ia[move]] = cand[np.arange(ia.size)[move], k[move]]
        fx[ia[move]] = fk[move]
        h[ia[~move]] *= settings.shrink
        active = h >= (settings.xtol if xtol is None else xtol)
        if not np.any(active):
            break
    b = int(np.argmin(fx))
    return x[b], float(fx[b]), iters


_STENCIL = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1],
                     [1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=float)


@np.errstate(invalid="ignore", over="ignore")
def _newton_conditions(P: np.ndarray, idx: np.ndarray, m: np.ndarray, h: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Residual F and Jacobian J of the optimality conditions of each hypothesis.

    ``P`` (H, 9, n) are the pieces on each hypothesis' stencil, ``idx`` (H, 3) its
    (padded) pieces and ``m`` (H,) its size; derivatives by central differences.
    """
    sel = np.take_along_axis(P, idx[:, None, :], axis=2)                  # (H, 9, 3)
    f = sel[:, 0]
    g = np.stack([(sel[:, 1] - sel[:, 2]) / (2 * h), (sel[:, 3] - sel[:, 4]) / (2 * h)], axis=-1)
    hxx = (sel[:, 1] - 2 * sel[:, 0] + sel[:, 2]) / h**2
    hyy = (sel[:, 3] - 2 * sel[:, 0] + sel[:, 4]) / h**2
    hxy = (sel[:, 5] - sel[:, 6] - sel[:, 7] + sel[:, 8]) / (4 * h**2)
    Hs = np.stack([np.stack([hxx, hxy], -1), np.stack([hxy, hyy], -1)], -2)   # (H, 3, 2, 2)
    F = np.zeros((idx.shape[0], 2))
    J = np.zeros((idx.shape[0], 2, 2))
    k = m == 1                       # smooth minimum of one piece: grad f_a = 0
    F[k] = g[k, 0]
    J[k] = Hs[k, 0]
    k = m == 2                       # ridge: f_a = f_b, gradients anti-parallel
    ga, gb, Ha, Hb = g[k, 0], g[k, 1], Hs[k, 0], Hs[k, 1]
    F[k, 0] = f[k, 0] - f[k, 1]
    F[k, 1] = ga[:, 0] * gb[:, 1] - ga[:, 1] * gb[:, 0]
    J[k, 0] = ga - gb
    J[k, 1] = (Ha[:, 0, :] * gb[:, 1, None] + ga[:, 0, None] * Hb[:, 1, :]
               - Ha[:, 1, :] * gb[:, 0, None] - ga[:, 1, None] * Hb[:, 0, :])
    k = m == 3                       # vertex: f_a = f_b = f_c
    F[k, 0] = f[k, 0] - f[k, 1]
    F[k, 1] = f[k, 0] - f[k, 2]
    J[k, 0] = g[k, 0] - g[k, 1]
    J[k, 1] = g[k, 0] - g[k, 2]
    return F, J


def _polish(obj: _Objective, x0: np.ndarray, f0: float, settings: ExactSettings
            ) -> tuple[np.ndarray, float]:
    """Active-set Newton polish (stage 3).

    The ``polish_candidates`` largest pieces at the incumbent (those within 20 % of G)
    give every candidate active set of size 1-3; Newton's method is run on each set's
    optimality conditions (batched) and the converged points are scored by the exact
    G. The best one becomes the incumbent and the round repeats with its active set,
    until nothing improves.
    """
    h = settings.fd_step
    x, fx = np.array(x0, dtype=float), float(f0)
    max_step = 0.05
    for _ in range(settings.polish_rounds):
        p0 = obj.pieces(x[None])[0]
        order = np.argsort(-p0, kind="stable")
        top = [int(i) for i in order[: settings.polish_candidates]
               if np.isfinite(p0[i]) and p0[i] >= 0.8 * fx]
        hyps = [list(c) for mm in (1, 2, 3) for c in _combinations(top, mm)]
        if not hyps:
            break
        m = np.array([len(c) for c in hyps])
        idx = np.array([c + [c[0]] * (3 - len(c)) for c in hyps])
        X = np.repeat(x[None], len(hyps), axis=0)
        going = np.ones(len(hyps), dtype=bool)
        for it in range(settings.polish_iterations):
            ia = np.nonzero(going)[0]
            if ia.size == 0:
                break
            P = obj.pieces(X[ia, None, :] + h * _STENCIL[None])              # (A, 9, n)
            if it >= 2:
                # drop hypotheses that wander far uphill (they cannot win)
                far = np.max(P[:, 0, :], axis=-1) > 1.05 * fx
                going[ia[far]] = False
                keep = ~far
                ia, P = ia[keep], P[keep]
                if ia.size == 0:
                    break
            F, J = _newton_conditions(P, idx[ia], m[ia], h)
            ok = np.all(np.isfinite(F), axis=1) & np.all(np.isfinite(J), axis=(1, 2))
            F = np.where(ok[:, None], F, 0.0)
            J = np.where(ok[:, None, None], J, np.eye(2))
            dx = -np.einsum("aij,aj->ai", np.linalg.pinv(J), F)
            norm = np.linalg.norm(dx, axis=1)
            dx *= np.minimum(1.0, max_step / np.maximum(norm, 1e-300))[:, None]
            X[ia] = X[ia] + np.where(ok[:, None], dx, 0.0)
            going[ia[~ok | (norm < settings.xtol)]] = False
        vals = np.max(obj.pieces(X), axis=-1)
        b = int(np.argmin(vals))
        x_start, improved = x, False
        if vals[b] < fx:
            x, fx, improved = X[b], float(vals[b]), True
            if _certified(obj, x, fx, h):
                break
        # ridge walk: the stationary point of a two-piece ridge may lie beyond the
        # vertex where a third piece takes over; search along the ridge between the
        # round's start and each two-piece Newton point (chord points projected back
        # onto f_a = f_b), so that the third piece enters the next round's active set
        ridge = np.nonzero(m == 2)[0]
        if ridge.size:
            xr, fr = _ridge_walk(obj, x_start, X[ridge], idx[ridge, :2], h)
            if fr < fx:
                x, fx, improved = xr, fr, True
        if not improved:
            break
    return x, fx


@np.errstate(invalid="ignore", over="ignore")
def _ridge_walk(obj: _Objective, x0: np.ndarray, ends: np.ndarray, pairs: np.ndarray,
                h: float, n_points: int = 16, n_project: int = 3) -> tuple[np.ndarray, float]:
    """Best exact G on the ridges ``f_a = f_b`` between ``x0`` and each end point."""
    alphas = np.arange(1, n_points + 1) / n_points
    C = x0[None, None, :] + alphas[None, :, None] * (ends - x0[None])[:, None, :]  # (R, A, 2)
    a = np.repeat(pairs[:, 0], n_points)
    b = np.repeat(pairs[:, 1], n_points)
    C = C.reshape(-1, 2)
    rows = np.arange(C.shape[0])
    for _ in range(n_project):
        P = obj.pieces(C[:, None, :] + h * _STENCIL[None, :5])                   # (N, 5, n)
        d = P[:, :, a][rows, :, rows] - P[:, :, b][rows, :, rows]                # (N, 5)
        w = np.stack([(d[:, 1] - d[:, 2]) / (2 * h), (d[:, 3] - d[:, 4]) / (2 * h)], axis=-1)
        ww = np.sum(w * w, axis=1)
        step = np.where((ww > 0) & np.isfinite(d[:, 0]), d[:, 0] / np.maximum(ww, 1e-300), 0.0)
        C = C - step[:, None] * w
    vals = np.max(obj.pieces(C), axis=-1)
    k = int(np.argmin(vals))
    return C[k], float(vals[k])


def _certified(obj: _Objective, x: np.ndarray, fx: float, h: float, rtol: float = 1e-9
               ) -> bool:
    """First-order optimality check of a minimax point (local minimum certificate).

    With the active pieces A (within ``rtol`` of G): 0 must lie in the convex hull of
    their gradients (|A| = 3: barycentric multipliers >= 0; |A| = 2: anti-parallel
    gradients; |A| = 1: vanishing gradient and positive-definite Hessian).
    """
    P = obj.pieces(x[None] + h * _STENCIL)
    if not np.all(np.isfinite(P)):
        return False
    act = np.nonzero(P[0] >= fx * (1.0 - rtol))[0]
    g = np.stack([(P[1] - P[2]) / (2 * h), (P[3] - P[4]) / (2 * h)], axis=-1)[act]
    gnorm = np.linalg.norm(g, axis=1)
    if act.size == 1:
        i = act[0]
        hxx = (P[1, i] - 2 * P[0, i] + P[2, i]) / h**2
        hyy = (P[3, i] - 2 * P[0, i] + P[4, i]) / h**2
        hxy = (P[5, i] - P[6, i] - P[7, i] + P[8, i]) / (4 * h**2)
        return bool(gnorm[0] <= 1e-6 * max(fx, 1.0) and hxx > 0 and hxx * hyy - hxy**2 > 0)
    if act.size == 2:
        cross = g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
        return bool(np.dot(g[0], g[1]) < 0 and abs(cross) <= 1e-6 * gnorm[0] * gnorm[1])
    if act.size == 3:
        A = np.vstack([g.T, np.ones(3)])
        try:
            lam = np.linalg.solve(A, np.array([0.0, 0.0, 1.0]))
        except np.linalg.LinAlgError:
            return False
        return bool(np.all(lam >= -1e-9))
    return False


def _combinations(items: list[int], m: int) -> list[tuple[int, ...]]:
    return list(combinations(items, m))


def _minimise(obj: _Objective, fun, settings: ExactSettings, polish: bool
              ) -> tuple[np.ndarray, float]:
    if not polish:
        x, f, _ = _search(fun, settings)
        return x, f
    x, f, _ = _search(fun, settings, xtol=settings.pattern_xtol)
    return _polish(obj, x, f, settings)


def minimum_scale_total(problem: PlanningProblem, ratios: np.ndarray) -> np.ndarray:
    """Smallest feasible total time along given ratios (..., 3) (closed form).

    ``max(s(r), low / min r)`` with ``r`` normalised to sum 1; the upper bound is not
    applied.
    """
    r = np.asarray(ratios, dtype=float)
    r = r / np.sum(r, axis=-1, keepdims=True)
    s = problem.required_scale(r)
    return np.maximum(s, problem.time_bounds_s[0] / np.min(r, axis=-1))


def _active(ev: Evaluation, problem: PlanningProblem, rtol: float = 1e-6) -> list[str]:
    out = []
    for name, peak, lim, pw in (("speed", ev.peak_velocity_rad_s, problem.v_max_rad_s, 1.0),
                                ("acceleration", ev.peak_acceleration_rad_s2,
                                 problem.a_max_rad_s2, 0.5),
                                ("jerk", ev.peak_jerk_rad_s3, problem.j_max_rad_s3, 1.0 / 3.0)):
        ratio = (peak / lim[:, None]) ** pw
        for j, k in zip(*np.nonzero(ratio >= 1.0 - rtol)):
            out.append(f"joint {j + 1} segment {k + 1} {name}")
    lo, hi = problem.time_bounds_s
    for k, t in enumerate(ev.times_s):
        if t <= lo * (1 + rtol):
            out.append(f"segment {k + 1} lower time bound")
        if t >= hi * (1 - rtol):
            out.append(f"segment {k + 1} upper time bound")
    return out


def exact_optimum(problem: PlanningProblem, settings: ExactSettings | None = None
                  ) -> ExactResult:
    """Minimise ``t1 + t2 + t3`` subject to every joint's limits (synchronised times).

    Parameters
    ----------
    problem : PlanningProblem
    settings : ExactSettings, optional

    Returns
    -------
    ExactResult

    Raises
    ------
    InputError
        The time bounds cannot contain a feasible plan (the upper bound is shorter
        than the shortest achievable longest segment).
    """
    settings = settings or ExactSettings()
    t0 = time.perf_counter()
    obj = _Objective(problem)
    lo, hi = problem.time_bounds_s

    def g(uv: np.ndarray) -> np.ndarray:
        return obj.total(uv)[0]

    uv, total = _minimise(obj, g, settings, settings.polish)
    r = obj.ratios(uv)
    upper_active = False
    if np.max(r) * total > hi:
        def longest(p: np.ndarray) -> np.ndarray:
            gv, rmax = obj.total(p)
            return gv * rmax

        uv_l, best_longest, _ = _search(longest, settings)
        if best_longest > hi * (1.0 + 1e-12):
            raise InputError(
                f"time_bounds_s [{lo:g}, {hi:g}] s cannot contain a feasible plan: with these "
                f"limits the longest segment must be at least {best_longest:.6g} s, which is above "
                f"the upper bound {hi:g} s; raise the upper bound or the limits")
        rho = 1e3 * (1.0 + total)

        def penalised(p: np.ndarray) -> np.ndarray:
            gv, rmax = obj.total(p)
            return gv + rho * np.maximum(0.0, gv * rmax - hi)

        uv, total, _ = _search(penalised, settings)
        r = obj.ratios(uv)
        if np.max(r) * total > hi:
            # the penalty optimum sits on the bound up to rounding: start from the
            # min-longest point, which is feasible, if the penalty search did worse
            r_l = obj.ratios(uv_l)
            total_l = float(g(uv_l[None])[0])
            uv, r, total = uv_l, r_l, total_l
        upper_active = True
    times = total * r * (1.0 + FEASIBILITY_MARGIN)
    times = np.minimum(times, hi)
    ev = problem.evaluate(times)
    return ExactResult(times_s=times, total_time_s=float(np.sum(times)), ratios=r,
                       evaluation=ev, active=_active(ev, problem), upper_bound_active=upper_active,
                       n_evaluations=obj.n, runtime_s=time.perf_counter() - t0,
                       settings=settings)
