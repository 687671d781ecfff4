"""The 3-5-3 joint trajectory (paper section 3.1, eq. 6-9), batched, with exact peaks.

Per joint ``i`` the trajectory through the waypoints ``phi_0 -> phi_1 -> phi_2 -> phi_3``
has three segments, each in its own *local* time ``tau``:

* segment 1, cubic ``h_1(tau)`` on ``[0, t1]`` (eq. 6a),
* segment 2, quintic ``h_2(tau)`` on ``[0, t2]`` (eq. 6b),
* segment 3, cubic ``h_3(tau)`` on ``[0, t3]`` (eq. 6c).

The 14 coefficients per joint follow from 14 linear conditions (the paper's printed
matrix D of eq. 7 is garbled, so the system is derived here from the conditions):

====  =====================================  ====================================
 #    condition                              consequence
====  =====================================  ====================================
 1-3  h1(0) = phi0, h1'(0) = 0, h1''(0) = 0   a10 = phi0, a11 = a12 = 0
 4    h1(t1) = phi1                           a13 = (phi1 - phi0) / t1^3
 5-7  h3(t3) = phi3, h3'(t3) = h3''(t3) = 0   h3 = phi3 + a33 (tau - t3)^3
 8    h3(0) = phi2                            a33 = (phi3 - phi2) / t3^3
 9-10 h2(0) = phi1, h2(t2) = phi2             quintic end positions
11-12 h2'(0) = h1'(t1), h2''(0) = h1''(t1)    quintic start velocity/acceleration
13-14 h2'(t2) = h3'(0), h2''(t2) = h3''(0)    quintic end velocity/acceleration
====  =====================================  ====================================

So the system decouples: both cubics are fixed by their own four conditions and the
quintic is the Hermite quintic between the junction states. The closed form below is
therefore exact and costs a few array operations for any number of time triples; it
is non-singular for every positive ``t1, t2, t3`` (the paper's "non-full-rank" cases
are zero times).

Coefficient layout
------------------
``coeffs[..., j, k, p]`` multiplies ``tau**p`` (ascending powers, ``p = 0..5``) of
segment ``k`` (0, 1, 2) of joint ``j``, in local time ``tau`` (s); the cubics have
``p = 4, 5`` equal to zero. Units: rad / s**p.

Exact peaks
-----------
The peak of ``|f|`` over a segment of a polynomial ``f`` is attained at a segment end
or at a real root of ``f'`` inside the segment. Roots of derivatives of degree <= 2
are taken in closed form; the only degree-3 case (the acceleration of the quintic,
whose roots locate the velocity extrema of segment 2) is bracketed between the
closed-form roots of its own derivative and solved by safeguarded Newton on each
monotone piece, so no root is ever missed and no sampling grid is used.

Time scaling
------------
Scaling all three times by ``s`` maps ``h(tau)`` to ``h(tau / s)``: every velocity
is divided by ``s``, acceleration by ``s**2`` and jerk by ``s**3``
(:func:`required_scale` uses this).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "N_SEGMENTS",
    "evaluate_derivatives",
    "coefficients",
    "evaluate",
    "segment_derivatives",
    "Peaks",
    "peaks",
    "peak_velocity",
    "required_scale",
    "fast_peaks",
    "PeakCandidates",
    "peak_candidates",
    "scale_pieces",
    "polynomial_abs_max",
    "Trajectory353",
]

N_SEGMENTS = 3
_NCOEF = 6

# Safeguarded Newton for the cubic roots: iterations stop when every step is below
# this fraction of the segment length (the peak value is then exact to rounding, since
# the velocity is stationary at the root) or after _NEWTON_MAX iterations.
_NEWTON_RTOL = 1e-10
_NEWTON_MAX = 100


def _as_times(times: np.ndarray) -> np.ndarray:
    t = np.asarray(times, dtype=float)
    if t.shape[-1:] != (3,):
        raise ValueError(f"times must have shape (..., 3), got {t.shape}")
    return t


def _as_waypoints(waypoints: np.ndarray) -> np.ndarray:
    w = np.asarray(waypoints, dtype=float)
    if w.ndim < 2 or w.shape[-2] != 4:
        raise ValueError(f"waypoints must have shape (..., 4, n_joints), got {w.shape}")
    return w


def _junctions_and_quintic(w: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Segment displacements, junction states and the quintic's top coefficients.

    Returns ``(d1, d3, v0, a0, v1, a1, c3, c4, c5)``: ``d1 = phi1 - phi0``, ``d3 = phi3 - phi2``;
    velocity/acceleration at the end of the first cubic (``v0``, ``a0``) and at the start of
    the last (``v1``, ``a1``), which the quintic must match (conditions 11-14); and its
    coefficients of ``tau^3 .. tau^5`` (Hermite quintic over ``t2``). Shapes (..., n_joints).
    """
    p0, p1, p2, p3 = (w[..., i, :] for i in range(4))
    t1, t2, t3 = (t[..., i, None] for i in range(3))
    d1 = p1 - p0
    d3 = p3 - p2
    with np.errstate(divide="ignore", invalid="ignore"):
        v0 = 3.0 * d1 / t1
        a0 = 6.0 * d1 / t1**2
        v1 = 3.0 * d3 / t3
        a1 = -6.0 * d3 / t3**2
        dp = p2 - p1
        T = t2
        c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T**2) / (2.0 * T**3)
        c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T**2) / (2.0 * T**4)
        c5 = (12.0 * dp - 6.0 * (v1 + v0) * T - (a0 - a1) * T**2) / (2.0 * T**5)
    return d1, d3, v0, a0, v1, a1, c3, c4, c5


def coefficients(waypoints: np.ndarray, times: np.ndarray) -> np.ndarray:
    """3-5-3 coefficients from the 14 boundary and continuity conditions (eq. 6-9).

    Parameters
    ----------
    waypoints : array_like, shape (..., 4, n_joints)
        ``phi_0 .. phi_3`` per joint (rad). Leading dimensions broadcast with those of
        ``times``.
    times : array_like, shape (..., 3)
        Segment durations ``(t1, t2, t3)`` (s), all positive.

    Returns
    -------
    ndarray, shape (broadcast(...), n_joints, 3, 6)
        Ascending-power coefficients per joint and segment in local time (see the
        module docstring). Non-positive times give non-finite coefficients; callers
        validate times first.
    """
    w = _as_waypoints(waypoints)
    t = _as_times(times)
    p0, p1, p2, _ = (w[..., i, :] for i in range(4))            # (..., J)
    t1, _, t3 = (t[..., i, None] for i in range(3))               # (..., 1)
    d1, d3, v0, a0, _, _, c3, c4, c5 = _junctions_and_quintic(w, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        a13 = d1 / t1**3
        a33 = d3 / t3**3
        b1 = 3.0 * d3 / t3
        b2 = -3.0 * d3 / t3**2
    shape = np.broadcast_shapes(d1.shape, c3.shape)
    out = np.zeros(shape + (N_SEGMENTS, _NCOEF))
    zero = np.zeros(shape)
    out[..., 0, 0] = p0
    out[..., 0, 3] = a13
    out[..., 1, 0] = p1 + zero
    out[..., 1, 1] = v0
    out[..., 1, 2] = 0.5 * a0
    out[..., 1, 3] = c3
    out[..., 1, 4] = c4
    out[..., 1, 5] = c5
    out[..., 2, 0] = p2 + zero
    out[..., 2, 1] = b1
    out[..., 2, 2] = b2
    out[..., 2, 3] = a33
    return out


def _polyder(c: np.ndarray) -> np.ndarray:
    """Derivative of ascending-power coefficients along the last axis (same length)."""
    n = c.shape[-1]
    d = np.zeros_like(c)
    d[..., : n - 1] = c[..., 1:] * np.arange(1, n)
    return d


def _polyval(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Horner evaluation of ascending-power coefficients ``c[..., p]`` at ``x[...]``."""
    y = np.zeros(np.broadcast_shapes(c.shape[:-1], np.shape(x)))
    for p in range(c.shape[-1] - 1, -1, -1):
        y = y * x + c[..., p]
    return y


def segment_derivatives(coeffs: np.ndarray, order: int) -> np.ndarray:
    """Coefficients of the ``order``-th time derivative (same layout as ``coeffs``)."""
    c = np.asarray(coeffs, dtype=float)
    for _ in range(order):
        c = _polyder(c)
    return c


def evaluate(coeffs: np.ndarray, times: np.ndarray, t: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration of one 3-5-3 trajectory at global times.

    Parameters
    ----------
    coeffs : ndarray, shape (n_joints, 3, 6)
        From :func:`coefficients` for one time triple.
    times : array_like, shape (3,)
        Segment durations (s).
    t : array_like, shape (n_steps,) or scalar
        Global time from the start (s). Before 0 the start point is held and after
        ``t1 + t2 + t3`` the end point (both at rest, consistent with the boundary
        conditions).

    Returns
    -------
    q, qd, qdd : ndarray, shape (n_steps, n_joints)
        rad, rad/s, rad/s^2 (time-major).
    """
    q, qd, qdd = evaluate_derivatives(coeffs, times, t, 2)
    return q, qd, qdd


def evaluate_derivatives(coeffs: np.ndarray, times: np.ndarray, t: np.ndarray, order: int) -> np.ndarray:
    """The trajectory and its time derivatives up to ``order`` at global times.

    Same conventions as :func:`evaluate`; inside a segment the derivatives are those
    of its polynomial (at a junction, the later segment's: from the third derivative
    on they jump there), before the start and after the end all derivatives are 0.

    Returns
    -------
    ndarray, shape (order + 1, n_steps, n_joints)
        ``[q, q', q'', ...]`` in rad, rad/s, rad/s^2, ...
    """
    c = np.asarray(coeffs, dtype=float)
    if c.ndim != 3 or c.shape[1:] != (N_SEGMENTS, _NCOEF):
        raise ValueError(f"coeffs must have shape (n_joints, 3, 6), got {c.shape}")
    tt = _as_times(times)
    if tt.shape != (3,):
        raise ValueError(f"times must have shape (3,), got {tt.shape}")
    if not 0 <= int(order) < _NCOEF:
        raise ValueError(f"order must be 0..{_NCOEF - 1}, got {order}")
    tg = np.atleast_1d(np.asarray(t, dtype=float))
    if tg.ndim != 1:
        raise ValueError(f"t must be a scalar or 1-D, got shape {tg.shape}")
    ends = np.cumsum(tt)
    starts = ends - tt
    seg = np.searchsorted(ends, tg, side="right")                   # 0, 1, 2 or 3 (past end)
    seg_c = np.minimum(seg, N_SEGMENTS - 1)
    tau = np.where(seg >= N_SEGMENTS, tt[-1], tg - starts[seg_c])
    tau = np.clip(tau, 0.0, tt[seg_c])
    before = tg < 0.0
    tau = np.where(before, 0.0, tau)
    seg_c = np.where(before, 0, seg_c)
    cs = c[:, seg_c, :].transpose(1, 0, 2)                        # (n, J, 6)
    x = tau[:, None]
    out = np.empty((int(order) + 1, tg.size, c.shape[0]))
    for d in range(int(order) + 1):
        out[d] = _polyval(cs, x)
        cs = _polyder(cs)
    # exact holds: the end conditions are zero velocity and acceleration
    done = (seg >= N_SEGMENTS) | before
    out[1:, done] = 0.0
    return out


# ---------------------------------------------------------------------------------
# exact extrema of |f| on [0, T]


def _quadratic_roots(c0: np.ndarray, c1: np.ndarray, c2: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Real roots of ``c0 + c1 x + c2 x^2`` (NaN where absent), stable formula.

    Degenerate leading coefficients fall back to the linear root; a constant has none.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = c1 * c1 - 4.0 * c2 * c0
        sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        q = -0.5 * (c1 + np.where(c1 >= 0.0, sq, -sq))
        r1 = np.where(c2 != 0.0, q / c2, np.nan)
        r2 = np.where(q != 0.0, c0 / q, np.where(c2 != 0.0, 0.0, np.nan))
        lin = np.where(c1 != 0.0, -c0 / c1, np.nan)
        quad = c2 != 0.0
        r1 = np.where(quad, r1, lin)
        r2 = np.where(quad, r2, np.nan)
    return r1, r2


def _roots_deg2_in(c: np.ndarray, T: np.ndarray) -> list[np.ndarray]:
    """Roots in [0, T] of polynomials of degree <= 2 (``c[..., :3]``); NaN where absent."""
    r1, r2 = _quadratic_roots(c[..., 0], c[..., 1], c[..., 2])
    out = []
    for r in (r1, r2):
        out.append(np.where((r >= 0.0) & (r <= T), r, np.nan))
    return out


def _bracketed_newton(c: np.ndarray, a: np.ndarray, b: np.ndarray, fa: np.ndarray,
                      fb: np.ndarray, has: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Root of the cubic ``c`` in each bracket ``[a, b]`` with ``f(a) f(b) <= 0``.

    Newton's method from the secant point, falling back to bisection whenever a step
    leaves the current bracket; converged entries are dropped from the working set so
    the rare slow ones (roots near a double root) cost little. Entries where ``has`` is
    False are returned unchanged (midpoint) and must be masked by the caller.
    """
    shape = a.shape
    c = c.reshape(-1, c.shape[-1])
    a, b, fa, fb = (v.reshape(-1) for v in (a, b, fa, fb))
    tol = np.broadcast_to(tol, shape).reshape(-1)
    x = 0.5 * (a + b)
    work = np.nonzero(has.reshape(-1))[0]
    if work.size == 0:
        return x.reshape(shape)
    c, a, b, fa, fb, tol = c[work], a[work], b[work], fa[work], fb[work], tol[work]
    # orient the bracket so that f(lo) <= 0 <= f(hi)
    flip = fa > fb
    lo = np.where(flip, b, a)
    hi = np.where(flip, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = a - fa * (b - a) / (fb - fa)
    xw = np.where(np.isfinite(xs) & (xs >= np.minimum(a, b)) & (xs <= np.maximum(a, b)),
                  xs, 0.5 * (a + b))
    dc = c[:, 1:] * np.arange(1, c.shape[-1])
    idx = np.arange(work.size)
    for _ in range(_NEWTON_MAX):
        cw = c[idx]
        fx = ((cw[:, 3] * xw + cw[:, 2]) * xw + cw[:, 1]) * xw + cw[:, 0]
        dw = dc[idx]
        dfx = (dw[:, 2] * xw + dw[:, 1]) * xw + dw[:, 0]
        neg = fx < 0.0
        lw = np.where(neg, xw, lo[idx])
        hw = np.where(neg, hi[idx], xw)
        lo[idx] = lw
        hi[idx] = hw
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = xw - fx / dfx
        left = np.minimum(lw, hw)
        right = np.maximum(lw, hw)
        bad = ~np.isfinite(xn) | (xn < left) | (xn > right)
        xn = np.where(bad, 0.5 * (lw + hw), xn)
        going = np.abs(xn - xw) > tol[idx]
        x[work[idx]] = xn
        if not np.any(going):
            break
        idx = idx[going]
        xw = xn[going]
    return x.reshape(shape)


def _roots_deg3_in(c: np.ndarray, T: np.ndarray) -> list[np.ndarray]:
    """Real roots in [0, T] of polynomials of degree <= 3 (``c[..., :4]``).

    The interval is split at the (closed-form) roots of the derivative, so ``f`` is
    monotone on each of the (up to) three pieces; a piece whose ends differ in sign
    holds exactly one root, found by Newton's method safeguarded by bisection.

    Returns
    -------
    list of ndarray
        The three per-piece roots and the two split points (NaN where absent); every
        finite entry lies in [0, T]. The split points are returned as extra
        candidates so that a near-double root is never lost to rounding.
    """
    c = c[..., :4]
    dc = _polyder(c)
    s1, s2 = _roots_deg2_in(dc, T)
    s1f = np.where(np.isnan(s1), T, s1)
    s2f = np.where(np.isnan(s2), T, s2)
    lo_s = np.minimum(s1f, s2f)
    hi_s = np.maximum(s1f, s2f)
    zero = np.zeros_like(T)
    # the three monotone pieces stacked on a leading axis: (3, ...)
    a = np.stack([zero, lo_s, hi_s])
    b = np.stack([lo_s, hi_s, T + zero])
    fa = _polyval(c, a)
    fb = _polyval(c, b)
    has = (fa * fb <= 0.0) & (b >= a)
    x = _bracketed_newton(np.broadcast_to(c, a.shape + (4,)), a, b, fa, fb, has,
                          _NEWTON_RTOL * np.maximum(np.abs(T + zero), np.finfo(float).tiny))
    roots = list(np.where(has, np.clip(x, a, b), np.nan))
    extra = [np.where(np.isnan(s1), np.nan, s1), np.where(np.isnan(s2), np.nan, s2)]
    return roots + extra


def polynomial_abs_max(c: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Exact ``max |f(x)|`` over ``x`` in ``[0, T]`` for ascending coefficients ``c``.

    Parameters
    ----------
    c : ndarray, shape (..., n)
        Ascending-power coefficients; the polynomial degree must be <= 4 (the
        velocity of a quintic). Trailing zero coefficients are allowed.
    T : ndarray, shape (...)
        Interval lengths (> 0).

    Returns
    -------
    ndarray, shape (...)
        The maximum, from the interval ends and the real roots of ``f'`` in between.
    """
    c = np.asarray(c, dtype=float)
    T = np.asarray(T, dtype=float)
    if c.shape[-1] > 5 and np.any(c[..., 5:] != 0.0):
        raise ValueError("polynomial_abs_max supports degree <= 4")
    dc = _polyder(c)
    if c.shape[-1] <= 3 or not np.any(dc[..., 3:] != 0.0):
        cand = _roots_deg2_in(dc, T)
    else:
        cand = _roots_deg3_in(dc, T)
    best = np.maximum(np.abs(_polyval(c, np.zeros_like(T))), np.abs(_polyval(c, T)))
    for x in cand:
        v = np.abs(_polyval(c, np.where(np.isnan(x), 0.0, x)))
        best = np.maximum(best, np.where(np.isnan(x), 0.0, v))
    return best


@dataclass(frozen=True)
class Peaks:
    """Exact peak magnitudes per joint and segment.

    Attributes
    ----------
    velocity_rad_s, acceleration_rad_s2, jerk_rad_s3 : ndarray, shape (..., n_joints, 3)
        ``max |h'|``, ``max |h''|``, ``max |h'''|`` over each segment (None when not
        requested).
    """

    velocity_rad_s: np.ndarray | None
    acceleration_rad_s2: np.ndarray | None
    jerk_rad_s3: np.ndarray | None


def _segment_lengths(coeffs: np.ndarray, times: np.ndarray) -> np.ndarray:
    t = _as_times(times)
    # (..., 3) -> (..., 1, 3) to broadcast over joints
    return np.broadcast_to(t[..., None, :], coeffs.shape[:-1])


def _peak_of_derivative(coeffs: np.ndarray, T: np.ndarray, order: int) -> np.ndarray:
    d = segment_derivatives(coeffs, order)
    out = np.empty(coeffs.shape[:-1])
    # cubic segments (0 and 2): derivative degree <= 2, closed form
    for k in (0, 2):
        out[..., k] = polynomial_abs_max(d[..., k, :4], T[..., k])
    out[..., 1] = polynomial_abs_max(d[..., 1, :5], T[..., 1])
    return out


def peaks(coeffs: np.ndarray, times: np.ndarray, *, velocity: bool = True,
          acceleration: bool = True, jerk: bool = True) -> Peaks:
    """Exact peak |velocity|, |acceleration|, |jerk| per joint and segment.

    Parameters
    ----------
    coeffs : ndarray, shape (..., n_joints, 3, 6)
        From :func:`coefficients`.
    times : array_like, shape (..., 3)
        The segment durations the coefficients were built for (s).
    velocity, acceleration, jerk : bool
        Which peaks to compute (the others are None).

    Returns
    -------
    Peaks
        Arrays of shape (..., n_joints, 3).
    """
    c = np.asarray(coeffs, dtype=float)
    T = _segment_lengths(c, times)
    return Peaks(
        velocity_rad_s=_peak_of_derivative(c, T, 1) if velocity else None,
        acceleration_rad_s2=_peak_of_derivative(c, T, 2) if acceleration else None,
        jerk_rad_s3=_peak_of_derivative(c, T, 3) if jerk else None,
    )


def peak_velocity(waypoints: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Exact peak |velocity| per joint and segment, shape (..., n_joints, 3) (rad/s)."""
    c = coefficients(waypoints, times)
    return peaks(c, times, acceleration=False, jerk=False).velocity_rad_s


@dataclass(frozen=True)
class PeakCandidates:
    """Every candidate extremum value of the 3-5-3, as smooth "pieces" (all >= 0).

    The exact peak of each segment is the maximum over its candidates; each candidate
    is a smooth function of the times except where a root appears or disappears.
    Arrays have shape (..., n_joints, n_candidates):

    velocity_rad_s (5)
        ``[seg 1 end = seg 2 start, seg 2 end = seg 3 start, seg 2 at the acceleration
        root in each of its three monotone pieces]`` (0 where a piece has no root); the
        junction values belong to both adjacent segments (continuity).
    acceleration_rad_s2 (4), optional
        ``[seg 1 end = seg 2 start, seg 2 end = seg 3 start, seg 2 at each root of its
        jerk (quadratic)]``.
    jerk_rad_s3 (5), optional
        ``[seg 1 (constant), seg 3 (constant), seg 2 at tau = 0, at tau = t2, at the
        root of its snap (linear)]``.
    """

    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray | None
    jerk_rad_s3: np.ndarray | None

    # which segments each candidate column belongs to: velocity and acceleration are
    # continuous, so the junction values are candidates of both adjacent segments
    VELOCITY_SEGMENTS = ((0, 1), (1, 2), (1,), (1,), (1,))
    ACCELERATION_SEGMENTS = ((0, 1), (1, 2), (1,), (1,))
    JERK_SEGMENTS = ((0,), (2,), (1,), (1,), (1,))


def peak_candidates(waypoints: np.ndarray, times: np.ndarray, *, acceleration: bool = False,
                    jerk: bool = False) -> PeakCandidates:
    """Candidate extremum values of |velocity|, |acceleration|, |jerk| (hot path).

    The structure of the 3-5-3 is used explicitly:

    * segment 1, ``h1 = phi0 + d1 (tau/t1)^3``: the velocity ``3 d1 tau^2 / t1^3`` has its
      only critical point at ``tau = 0`` (where it is 0), so its peak is the end value
      ``3 |d1| / t1``; acceleration peak ``6 |d1| / t1^2`` (end), jerk ``6 |d1| / t1^3``
      (constant);
    * segment 3 mirrored: ``3 |d3| / t3``, ``6 |d3| / t3^2``, ``6 |d3| / t3^3`` at ``tau = 0``;
    * segment 2 (quintic): its end values (equal to the neighbours' by continuity for
      velocity and acceleration) and its values at the real roots of the next
      derivative inside the segment; the cubic's roots are bracketed between the
      closed-form roots of its own derivative.

    Parameters
    ----------
    waypoints : array_like, shape (..., 4, n_joints)
    times : array_like, shape (..., 3)
    acceleration, jerk : bool
        Also compute these candidates (velocity always).

    Returns
    -------
    PeakCandidates
    """
    w = _as_waypoints(waypoints)
    t = _as_times(times)
    t1, t2, t3 = (t[..., i, None] for i in range(3))
    d1, d3, v0, a0, v1, a1, c3, c4, c5 = _junctions_and_quintic(w, t)
    ad1 = np.abs(d1)
    ad3 = np.abs(d3)
    with np.errstate(divide="ignore", invalid="ignore"):
        T = t2 + np.zeros_like(c3 + v0 + v1)
        z = np.zeros_like(T)
        c2 = 0.5 * a0 + z
        c1 = v0 + z
        # velocity (quartic) / acceleration (cubic) / jerk (quadratic) of segment 2
        vq = np.stack([c1, 2.0 * c2, 3.0 * c3, 4.0 * c4, 5.0 * c5], axis=-1)
        acc = np.stack([2.0 * c2, 6.0 * c3, 12.0 * c4, 20.0 * c5], axis=-1)
        vel = [3.0 * ad1 / t1 + z, 3.0 * ad3 / t3 + z]
        for x in _roots_deg3_in(acc, T)[:3]:
            vel.append(np.where(np.isnan(x), 0.0, np.abs(_polyval(vq, np.nan_to_num(x)))))
        accel = jrk = None
        jq = np.stack([6.0 * c3, 24.0 * c4, 60.0 * c5], axis=-1)
        if acceleration:
            accel = [6.0 * ad1 / t1**2 + z, 6.0 * ad3 / t3**2 + z]
            for x in _roots_deg2_in(jq, T):
                accel.append(np.where(np.isnan(x), 0.0, np.abs(_polyval(acc, np.nan_to_num(x)))))
            accel = np.stack(accel, axis=-1)
        if jerk:
            xs = -c4 / (5.0 * c5)
            inside = (c5 != 0.0) & (xs > 0.0) & (xs < T)
            jrk = np.stack([6.0 * ad1 / t1**3 + z, 6.0 * ad3 / t3**3 + z, np.abs(jq[..., 0]),
                            np.abs(_polyval(jq, T)),
                            np.where(inside, np.abs(_polyval(jq, np.where(inside, xs, 0.0))), 0.0)],
                           axis=-1)
    return PeakCandidates(velocity_rad_s=np.stack(vel, axis=-1), acceleration_rad_s2=accel,
                          jerk_rad_s3=jrk)


def _segment_max(cand: np.ndarray, segments: tuple[tuple[int, ...], ...]) -> np.ndarray:
    cols = [[i for i, segs in enumerate(segments) if k in segs] for k in range(N_SEGMENTS)]
    return np.stack([np.max(cand[..., c], axis=-1) for c in cols], axis=-1)


def fast_peaks(waypoints: np.ndarray, times: np.ndarray, *, acceleration: bool = False,
               jerk: bool = False) -> Peaks:
    """Exact peaks from waypoints and times via :func:`peak_candidates` (hot path).

    Same values as ``peaks(coefficients(waypoints, times), times)`` (tests cross-check
    them). Arrays (..., n_joints, 3); acceleration/jerk None unless requested.
    """
    pc = peak_candidates(waypoints, times, acceleration=acceleration, jerk=jerk)
    return Peaks(
        velocity_rad_s=_segment_max(pc.velocity_rad_s, PeakCandidates.VELOCITY_SEGMENTS),
        acceleration_rad_s2=(None if pc.acceleration_rad_s2 is None else
                             _segment_max(pc.acceleration_rad_s2,
                                          PeakCandidates.ACCELERATION_SEGMENTS)),
        jerk_rad_s3=(None if pc.jerk_rad_s3 is None else
                     _segment_max(pc.jerk_rad_s3, PeakCandidates.JERK_SEGMENTS)))


def scale_pieces(waypoints: np.ndarray, times: np.ndarray, v_max: np.ndarray,
                 a_max: np.ndarray | None = None, j_max: np.ndarray | None = None
                 ) -> np.ndarray:
    """Every candidate of :func:`peak_candidates` as a required-scale term.

    ``V / V_max``, ``sqrt(A / A_max)``, ``cbrt(J / J_max)`` per candidate, flattened:
    shape (..., n_pieces). Their maximum is :func:`required_scale`; each piece is smooth
    in the times away from root events (used by the exact optimum's Newton polish).
    """
    use_a = a_max is not None and bool(np.any(np.isfinite(a_max)))
    use_j = j_max is not None and bool(np.any(np.isfinite(j_max)))
    pc = peak_candidates(waypoints, times, acceleration=use_a, jerk=use_j)
    v = np.asarray(v_max, dtype=float)[..., :, None]
    parts = [pc.velocity_rad_s / v]
    if use_a:
        parts.append(np.sqrt(pc.acceleration_rad_s2 / np.asarray(a_max, dtype=float)[..., :, None]))
    if use_j:
        parts.append(np.cbrt(pc.jerk_rad_s3 / np.asarray(j_max, dtype=float)[..., :, None]))
    return np.concatenate([p.reshape(p.shape[:-2] + (-1,)) for p in parts], axis=-1)


def required_scale(waypoints: np.ndarray, times: np.ndarray, v_max: np.ndarray,
                   a_max: np.ndarray | None = None, j_max: np.ndarray | None = None
                   ) -> np.ndarray:
    """Smallest factor ``s`` such that ``s * times`` meets every limit (the scaling law).

    Since velocity scales as ``1/s``, acceleration as ``1/s^2`` and jerk as ``1/s^3``,

        s = max over joints and segments of
            max(V_peak / V_max, sqrt(A_peak / A_max), cbrt(J_peak / J_max)).

    ``times`` is feasible iff ``s <= 1``; ``s * times`` lies on the limit boundary.

    Parameters
    ----------
    waypoints : array_like, shape (..., 4, n_joints)
        rad.
    times : array_like, shape (..., 3)
        s.
    v_max : array_like, shape (..., n_joints)
        rad/s, > 0 (broadcast against the joint axis).
    a_max, j_max : array_like, shape (..., n_joints), optional
        rad/s^2, rad/s^3; None (or inf) means no limit.

    Returns
    -------
    ndarray, shape (...)
    """
    use_a = a_max is not None and bool(np.any(np.isfinite(a_max)))
    use_j = j_max is not None and bool(np.any(np.isfinite(j_max)))
    pk = fast_peaks(waypoints, times, acceleration=use_a, jerk=use_j)
    v = np.asarray(v_max, dtype=float)[..., :, None]
    s = np.max(pk.velocity_rad_s / v, axis=(-2, -1))
    if use_a:
        a = np.asarray(a_max, dtype=float)[..., :, None]
        s = np.maximum(s, np.max(np.sqrt(pk.acceleration_rad_s2 / a), axis=(-2, -1)))
    if use_j:
        j = np.asarray(j_max, dtype=float)[..., :, None]
        s = np.maximum(s, np.max(np.cbrt(pk.jerk_rad_s3 / j), axis=(-2, -1)))
    return s


@dataclass(frozen=True)
class Trajectory353:
    """One synchronised 3-5-3 joint trajectory (the planning layer's output).

    Parameters
    ----------
    waypoints_rad : ndarray, shape (4, n_joints)
        ``phi_0 .. phi_3`` (rad).
    times_s : ndarray, shape (3,)
        Segment durations (s), all positive and finite.

    Attributes
    ----------
    coeffs : ndarray, shape (n_joints, 3, 6)
        Ascending-power coefficients in local time (see module docstring).
    """

    waypoints_rad: np.ndarray
    times_s: np.ndarray
    coeffs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w = np.array(self.waypoints_rad, dtype=float)
        t = np.array(self.times_s, dtype=float)
        if w.ndim != 2 or w.shape[0] != 4:
            raise ValueError(f"waypoints_rad must have shape (4, n_joints), got {w.shape}")
        if t.shape != (3,):
            raise ValueError(f"times_s must have shape (3,), got {t.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(t)) and np.all(t > 0)):
            raise ValueError("waypoints must be finite and times finite and positive")
        w.setflags(write=False)
        t.setflags(write=False)
        c = coefficients(w, t)
        c.setflags(write=False)
        object.__setattr__(self, "waypoints_rad", w)
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "coeffs", c)

    @property
    def n_joints(self) -> int:
        return int(self.waypoints_rad.shape[1])

    @property
    def duration_s(self) -> float:
        """Total time ``t1 + t2 + t3`` (s)."""
        return float(np.sum(self.times_s))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd at global times ``t`` (s), each (n_steps, n_joints); holds outside."""
        return evaluate(self.coeffs, self.times_s, t)

    def derivatives(self, t: np.ndarray, order: int) -> np.ndarray:
        """``[q, q', ..., q^(order)]`` at global times ``t``, shape (order + 1, n_steps, n_joints)."""
        return evaluate_derivatives(self.coeffs, self.times_s, t, order)

    def sample(self, dt_s: float, n_steps: int | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sample at ``k * dt_s``, ``k = 0 .. n_steps - 1``.

        Parameters
        ----------
        dt_s : float
            Sampling period T (s), > 0.
        n_steps : int, optional
            Number of samples; default ``ceil(duration / dt_s) + 1`` so the last sample
            is at or past the end (holding the final point).

        Returns
        -------
        t, q, qd, qdd : ndarray
            ``t`` shape (n_steps,) in s; the others (n_steps, n_joints).
        """
        if not (np.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        if n_steps is None:
            n_steps = int(np.ceil(self.duration_s / dt_s - 1e-9)) + 1
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        t = np.arange(n_steps) * float(dt_s)
        q, qd, qdd = self.evaluate(t)
        return t, q, qd, qdd

    def peaks(self) -> Peaks:
        """Exact peaks per joint and segment, arrays (n_joints, 3)."""
        return peaks(self.coeffs, self.times_s)
