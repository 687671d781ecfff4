"""The time-optimal 3-5-3 planning problem (paper eq. 10-12) and its fitness.

A :class:`PlanningProblem` holds the waypoints and per-joint limits; it evaluates
candidate time triples in batches with the exact peaks of :mod:`flexctl.core.poly353`.
:class:`ProblemBatch` stacks several independent problems with the same number of
joints (paper mode runs one per joint side by side), so an optimiser evaluates every
problem's population in one vectorised call.

Constraint measure
------------------
For times ``t`` the *required scale* is

    s(t) = max over joints j and segments k of
           max(V_jk / Vmax_j, sqrt(A_jk / Amax_j), cbrt(J_jk / Jmax_j))

(peaks V, A, J exact). By the scaling law, ``s(t) * t`` is exactly on the limit
boundary, and ``t`` is feasible iff ``s(t) <= 1``. With only speed limits (the paper),
``s`` is the peak speed over ``V_max``: the paper's infeasible fitness ``|v(i, j)|``
(section 3.3) up to the constant ``V_max``.

Fitness switching (paper 3.3)
-----------------------------
A feasible individual is ranked by its total time ``t1 + t2 + t3`` (eq. 11); an
infeasible one by its violation ``s(t)``; every feasible individual ranks above every
infeasible one (:func:`rank_order`, :func:`better`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexctl.core import poly353

__all__ = [
    "PlanningProblem",
    "ProblemBatch",
    "Evaluation",
    "rank_order",
    "better",
    "FEASIBILITY_MARGIN",
]

# Times put on the limit boundary by scaling are scaled by (1 + FEASIBILITY_MARGIN)
# more, so that a plan reported feasible stays feasible when its peaks are recomputed
# from scratch (rounding); the cost is a relative 1e-12 in total time.
FEASIBILITY_MARGIN = 1e-12


def _limit_vector(value: float | np.ndarray | None, n: int, name: str, *, allow_none: bool
                  ) -> np.ndarray:
    if value is None:
        if not allow_none:
            raise ValueError(f"{name} is required")
        return np.full(n, np.inf)
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have {n} entries, got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be positive, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class PlanningProblem:
    """Waypoints, limits and time bounds of one 3-5-3 planning problem.

    Parameters
    ----------
    waypoints_rad : array_like, shape (4, n_joints)
        Start, two via points, end per joint (rad).
    v_max_rad_s : float or array_like, shape (n_joints,)
        Speed limits (rad/s), > 0 (paper eq. 10c-e, 12).
    a_max_rad_s2, j_max_rad_s3 : float or array_like, optional
        Acceleration / jerk limits (beyond the paper); None or inf = no limit.
    time_bounds_s : (float, float)
        Lower and upper bound of each segment time (s), ``0 < low < high``.
    """

    waypoints_rad: np.ndarray
    v_max_rad_s: np.ndarray
    a_max_rad_s2: np.ndarray
    j_max_rad_s3: np.ndarray
    time_bounds_s: tuple[float, float]

    def __init__(self, waypoints_rad: np.ndarray, v_max_rad_s: float | np.ndarray,
                 a_max_rad_s2: float | np.ndarray | None = None,
                 j_max_rad_s3: float | np.ndarray | None = None,
                 time_bounds_s: tuple[float, float] = (0.05, 60.0)) -> None:
        w = np.array(waypoints_rad, dtype=float)
        if w.ndim != 2 or w.shape[0] != 4 or w.shape[1] < 1:
            raise ValueError(f"waypoints_rad must have shape (4, n_joints), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("waypoints_rad must be finite")
        n = w.shape[1]
        v = _limit_vector(v_max_rad_s, n, "v_max_rad_s", allow_none=False)
        if not np.all(np.isfinite(v)):
            raise ValueError("v_max_rad_s must be finite")
        a = _limit_vector(a_max_rad_s2, n, "a_max_rad_s2", allow_none=True)
        j = _limit_vector(j_max_rad_s3, n, "j_max_rad_s3", allow_none=True)
        lo, hi = (float(x) for x in time_bounds_s)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo < hi):
            raise ValueError(f"time_bounds_s must be 0 < low < high, got {time_bounds_s}")
        for arr in (w, v, a, j):
            arr.setflags(write=False)
        object.__setattr__(self, "waypoints_rad", w)
        object.__setattr__(self, "v_max_rad_s", v)
        object.__setattr__(self, "a_max_rad_s2", a)
        object.__setattr__(self, "j_max_rad_s3", j)
        object.__setattr__(self, "time_bounds_s", (lo, hi))

    @property
    def n_joints(self) -> int:
        return int(self.waypoints_rad.shape[1])

    @property
    def has_acceleration_limit(self) -> bool:
        return bool(np.any(np.isfinite(self.a_max_rad_s2)))

    @property
    def has_jerk_limit(self) -> bool:
        return bool(np.any(np.isfinite(self.j_max_rad_s3)))

    def joint(self, i: int) -> "PlanningProblem":
        """The single-joint problem of joint ``i`` (0-based), for paper mode (eq. 11-12)."""
        return PlanningProblem(self.waypoints_rad[:, i:i + 1], self.v_max_rad_s[i:i + 1],
                               self.a_max_rad_s2[i:i + 1], self.j_max_rad_s3[i:i + 1],
                               self.time_bounds_s)

    def required_scale(self, times: np.ndarray) -> np.ndarray:
        """The required scale ``s(t)`` (module docstring), times (..., 3) -> (...)."""
        return poly353.required_scale(
            self.waypoints_rad, times, self.v_max_rad_s,
            self.a_max_rad_s2 if self.has_acceleration_limit else None,
            self.j_max_rad_s3 if self.has_jerk_limit else None)

    def evaluate(self, times: np.ndarray) -> "Evaluation":
        """Exact peaks, required scale and feasibility of one time triple (3,)."""
        t = np.asarray(times, dtype=float)
        if t.shape != (3,):
            raise ValueError(f"times must have shape (3,), got {t.shape}")
        c = poly353.coefficients(self.waypoints_rad, t)
        pk = poly353.peaks(c, t)
        s_v = np.max(pk.velocity_rad_s / self.v_max_rad_s[:, None])
        s_a = np.max(np.sqrt(pk.acceleration_rad_s2 / self.a_max_rad_s2[:, None]))
        s_j = np.max(np.cbrt(pk.jerk_rad_s3 / self.j_max_rad_s3[:, None]))
        s = float(max(s_v, s_a, s_j))
        lo, hi = self.time_bounds_s
        in_bounds = bool(np.all(t >= lo) and np.all(t <= hi))
        reasons = []
        viol_v = pk.velocity_rad_s > self.v_max_rad_s[:, None]
        viol_a = pk.acceleration_rad_s2 > self.a_max_rad_s2[:, None]
        viol_j = pk.jerk_rad_s3 > self.j_max_rad_s3[:, None]
        for name, viol, peak, lim, unit in (
                ("speed", viol_v, pk.velocity_rad_s, self.v_max_rad_s, "rad/s"),
                ("acceleration", viol_a, pk.acceleration_rad_s2, self.a_max_rad_s2, "rad/s^2"),
                ("jerk", viol_j, pk.jerk_rad_s3, self.j_max_rad_s3, "rad/s^3")):
            for jj, kk in zip(*np.nonzero(viol)):
                reasons.append(f"joint {jj + 1} segment {kk + 1} peak {name} "
                               f"{peak[jj, kk]:.6g} {unit} > limit {lim[jj]:.6g}")
        if not in_bounds:
            reasons.append(f"times {np.round(t, 6).tolist()} outside time_bounds_s [{lo}, {hi}]")
        feasible = (not reasons)
        return Evaluation(times_s=t.copy(), total_time_s=float(np.sum(t)), required_scale=s,
                          feasible=feasible, within_bounds=in_bounds,
                          peak_velocity_rad_s=pk.velocity_rad_s,
                          peak_acceleration_rad_s2=pk.acceleration_rad_s2,
                          peak_jerk_rad_s3=pk.jerk_rad_s3,
                          reason="; ".join(reasons) if reasons else "all limits met")

    def to_dict(self) -> dict:
        def lim(a: np.ndarray) -> list | None:
            return a.tolist() if np.any(np.isfinite(a)) else None
        return {
            "waypoints_rad": self.waypoints_rad.tolist(),
            "v_max_rad_s": self.v_max_rad_s.tolist(),
            "a_max_rad_s2": lim(self.a_max_rad_s2),
            "j_max_rad_s3": lim(self.j_max_rad_s3),
            "time_bounds_s": list(self.time_bounds_s),
        }


@dataclass(frozen=True)
class Evaluation:
    """Exact evaluation of one time triple against a problem.

    Attributes
    ----------
    times_s : ndarray, shape (3,)
    total_time_s : float
    required_scale : float
        ``s(t)``; feasible w.r.t. the limits iff ``<= 1``.
    feasible : bool
        Every limit met and every time within ``time_bounds_s``.
    within_bounds : bool
    peak_velocity_rad_s, peak_acceleration_rad_s2, peak_jerk_rad_s3 : ndarray, (n_joints, 3)
        Exact peaks per joint and segment.
    reason : str
        The violated limits (joint, segment, peak, limit), or "all limits met".
    """

    times_s: np.ndarray
    total_time_s: float
    required_scale: float
    feasible: bool
    within_bounds: bool
    peak_velocity_rad_s: np.ndarray
    peak_acceleration_rad_s2: np.ndarray
    peak_jerk_rad_s3: np.ndarray
    reason: str

    def to_dict(self) -> dict:
        return {
            "times_s": self.times_s.tolist(),
            "total_time_s": self.total_time_s,
            "required_scale": self.required_scale,
            "feasible": self.feasible,
            "within_bounds": self.within_bounds,
            "peak_velocity_rad_s": self.peak_velocity_rad_s.max(axis=1).tolist(),
            "peak_acceleration_rad_s2": self.peak_acceleration_rad_s2.max(axis=1).tolist(),
            "peak_jerk_rad_s3": self.peak_jerk_rad_s3.max(axis=1).tolist(),
            "peak_velocity_per_segment_rad_s": self.peak_velocity_rad_s.tolist(),
            "reason": self.reason,
        }


class ProblemBatch:
    """Several independent problems with the same joint count, evaluated together.

    Parameters
    ----------
    problems : sequence of PlanningProblem
        ``P`` problems (all with the same ``n_joints`` and ``time_bounds_s``).
    """

    def __init__(self, problems: list[PlanningProblem]) -> None:
        if not problems:
            raise ValueError("ProblemBatch needs at least one problem")
        nj = {p.n_joints for p in problems}
        tb = {p.time_bounds_s for p in problems}
        if len(nj) != 1 or len(tb) != 1:
            raise ValueError("problems in a batch need the same n_joints and time_bounds_s")
        self.problems = list(problems)
        self.time_bounds_s = problems[0].time_bounds_s
        # (P, 1, 4, J) and (P, 1, J): broadcast against times (P, M, 3)
        self._w = np.stack([p.waypoints_rad for p in problems])[:, None]
        self._v = np.stack([p.v_max_rad_s for p in problems])[:, None]
        self._a = np.stack([p.a_max_rad_s2 for p in problems])[:, None]
        self._j = np.stack([p.j_max_rad_s3 for p in problems])[:, None]
        self._use_a = any(p.has_acceleration_limit for p in problems)
        self._use_j = any(p.has_jerk_limit for p in problems)
        self.n_evaluations = 0

    @property
    def size(self) -> int:
        return len(self.problems)

    def required_scale(self, times: np.ndarray) -> np.ndarray:
        """``s(t)`` for times of shape (P, M, 3) -> (P, M)."""
        t = np.asarray(times, dtype=float)
        self.n_evaluations += int(np.prod(t.shape[:-1]))
        return poly353.required_scale(self._w, t, self._v,
                                      self._a if self._use_a else None,
                                      self._j if self._use_j else None)

    def repair_by_scaling(self, times: np.ndarray, scale: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Scale each individual onto the limit boundary (a Lamarckian repair).

        Every triple ``t`` with required scale ``s`` becomes ``k t`` with
        ``k = max(s (1 + margin), low / min(t))``, the smallest feasible multiple that
        respects the lower time bound. If ``k t`` exceeds the upper bound it is clipped
        and re-evaluated (it may stay infeasible).

        Returns
        -------
        times, scale : ndarray, (P, M, 3) and (P, M)
            Repaired times and their required scale (``s / k`` by the scaling law).
        """
        lo, hi = self.time_bounds_s
        t = np.asarray(times, dtype=float)
        k = np.maximum(scale * (1.0 + FEASIBILITY_MARGIN), lo / np.min(t, axis=-1))
        new_t = t * k[..., None]
        new_s = scale / k
        over = np.max(new_t, axis=-1) > hi
        if np.any(over):
            new_t = np.clip(new_t, lo, hi)
            idx = np.nonzero(over)
            # re-evaluate only the clipped individuals, problem by problem
            for p in np.unique(idx[0]):
                sel = idx[1][idx[0] == p]
                sub = np.zeros((self.size, sel.size, 3)) + new_t[p, sel][None]
                new_s[p, sel] = self.required_scale(sub)[p]
        return new_t, new_s


def rank_order(feasible: np.ndarray, total: np.ndarray, violation: np.ndarray) -> np.ndarray:
    """Indices that sort individuals best first (fitness switching, last axis).

    Feasible individuals come first, by total time; infeasible ones after, by violation.
    """
    key = np.where(feasible, total, violation)
    # lexsort: last key is primary
    if key.ndim == 1:
        return np.lexsort((key, ~feasible))
    return np.stack([np.lexsort((key[i], ~feasible[i])) for i in range(key.shape[0])])


def better(feas_a: np.ndarray, val_a: np.ndarray, feas_b: np.ndarray, val_b: np.ndarray
           ) -> np.ndarray:
    """Elementwise "a beats b" under fitness switching.

    ``val`` is the total time for feasible and the violation for infeasible individuals.
    Ties go to ``b`` (so an incumbent is kept).
    """
    return (feas_a & ~feas_b) | ((feas_a == feas_b) & (val_a < val_b))
