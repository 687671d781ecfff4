"""Compiled inner loops (numba): rigid-body terms of a serial arm and the trapezoidal sub-step sweep.

Why compiled
------------
A 6-joint arm's rigid-body terms are a few hundred flops and one trapezoidal
sub-step about a thousand; in numpy each of those operations costs a call of
about a microsecond on arrays of 3 to 24 numbers, so a run spent most of its
time in call overhead (55-83 us per PD sub-step before these kernels). These loops do the
same arithmetic once per number. They are compiled on first use and cached on
disk (``cache=True``: later processes load the machine code, they do not
recompile); no ``fastmath``, so every operation is IEEE double precision as in
numpy and results differ from the earlier numpy formulation by rounding only.

This is the only module that imports numba. The callers (:mod:`flexctl.core.dynamics`,
:mod:`flexctl.core.integrator`) keep the documented interfaces; the formulas are
explained there.

Start-up cost
-------------
A process loads each kernel's machine code from numba's cache on its first call.
numba's cache loader first "refreshes" its compiler (typing and lowering registries
for every numpy function it supports, 0.2-0.4 s, including an import of
``scipy.linalg`` for its BLAS check), which only compiling needs: rebuilding cached
code needs the runtime (NRT) and the code generator alone, and numba's compiler
refreshes itself whenever it does compile. :func:`_lean_cache_loading` makes these
kernels' caches load that way (without the refresh); a kernel that is not in the
cache, or any failure of the lean load, goes through numba's own path. It touches
only these dispatchers and leaves them untouched if numba's cache layout differs.

The first run after an install or upgrade compiles the kernels (10-60 s, then cached);
:func:`notify_compiles` lets a front end say so when it happens.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numba import njit


def notify_compiles(callback: Callable[[str], None]) -> None:
    """Call ``callback(kernel_name)`` once, when a kernel of this module is about to be compiled.

    Only a real compilation calls it (numba's ``numba:compile`` event: the machine code was
    not in the on-disk cache, i.e. the first run after an install or upgrade); loading a
    cached kernel calls nothing.
    """
    from numba.core import event

    class _Once(event.Listener):
        fired = False

        def on_start(self, ev: event.Event) -> None:
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            if not self.fired and getattr(func, "__module__", None) == __name__:
                self.fired = True
                callback(func.__name__)

        def on_end(self, ev: event.Event) -> None:
            pass

    event.register("numba:compile", _Once())

__all__ = ["rigid_body_terms", "trapezoid_sweep", "cholesky_solve", "cholesky_resolve", "cholesky_factor", "spd_solve", "block_toeplitz",
           "toeplitz_apply", "modal_prep", "modal_substep", "closed_loop_sample", "kalman_step",
           "condense_affine", "condensed_qp", "unconstrained_qp", "deadband_servo", "servo_response"]


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def rigid_body_terms(q, qd, qdd, g, want_h, C0, C1, C2, offset, ax, pt, mass, com, inertia):
    """Inverse dynamics ``H qdd + C qd + G`` and (if ``want_h``) ``H`` for a batch of states.

    Parameters
    ----------
    q, qd, qdd : ndarray, shape (B, n)
        Joint angles (rad), rates (rad/s), accelerations (rad/s^2).
    g : ndarray, shape (3,)
        Gravity in the base frame (m/s^2); zeros to leave gravity out.
    want_h : bool
        Also compute the inertia matrix (else ``H`` is left at zero).
    C0, C1, C2 : ndarray, shape (n, 4, 4)
        Joint basis: ``A_i = C0_i + cos(theta_i) C1_i + sin(theta_i) C2_i`` (see kinematics).
    offset : ndarray, shape (n,)
        Joint angle offsets (rad).
    ax, pt : ndarray, shape (n, 3)
        Joint i's axis and a point on it in frame i (before the joint), see
        :func:`flexctl.core.kinematics.joint_basis`.
    mass, com, inertia : ndarray, shapes (n,), (n, 3), (n, 3, 3)
        Link masses (kg), COM in the link frame (m), COM inertia in the link frame (kg m^2).

    Returns
    -------
    H : ndarray, shape (B, n, n)
    tau : ndarray, shape (B, n)
        ``H qdd + C qd + G`` (N m).
    """
    B, n = q.shape
    H = np.zeros((B, n, n))
    tau = np.empty((B, n))
    R = np.empty((n + 1, 3, 3))
    o = np.empty((n + 1, 3))
    z = np.empty((n, 3))
    p = np.empty((n, 3))
    c = np.empty((n, 3))
    Ib = np.empty((n, 3, 3))
    f = np.empty((n, 3))
    mom = np.empty((n, 3))
    Jv = np.empty((n, n, 3))
    cumI = np.empty((n, 3, 3))
    A = np.empty((3, 4))
    RI = np.empty((3, 3))
    for bi in range(B):
        # forward kinematics: T_{i+1} = T_i A_i (rotation R and origin o of frames 0..n)
        for r in range(3):
            o[0, r] = 0.0
            for k in range(3):
                R[0, r, k] = 1.0 if r == k else 0.0
        for i in range(n):
            th = q[bi, i] + offset[i]
            ct, st = np.cos(th), np.sin(th)
            for r in range(3):
                for k in range(4):
                    A[r, k] = C0[i, r, k] + ct * C1[i, r, k] + st * C2[i, r, k]
            for r in range(3):
                for k in range(3):
                    R[i + 1, r, k] = R[i, r, 0] * A[0, k] + R[i, r, 1] * A[1, k] + R[i, r, 2] * A[2, k]
                o[i + 1, r] = R[i, r, 0] * A[0, 3] + R[i, r, 1] * A[1, 3] + R[i, r, 2] * A[2, 3] + o[i, r]
        # joint axes and points on them, COM positions and COM inertia in the base frame
        for i in range(n):
            for r in range(3):
                z[i, r] = R[i, r, 0] * ax[i, 0] + R[i, r, 1] * ax[i, 1] + R[i, r, 2] * ax[i, 2]
                p[i, r] = R[i, r, 0] * pt[i, 0] + R[i, r, 1] * pt[i, 1] + R[i, r, 2] * pt[i, 2] + o[i, r]
                c[i, r] = o[i + 1, r] + R[i + 1, r, 0] * com[i, 0] + R[i + 1, r, 1] * com[i, 1] \
                    + R[i + 1, r, 2] * com[i, 2]
            for r in range(3):
                for k in range(3):
                    RI[r, k] = R[i + 1, r, 0] * inertia[i, 0, k] + R[i + 1, r, 1] * inertia[i, 1, k] \
                        + R[i + 1, r, 2] * inertia[i, 2, k]
            for r in range(3):
                for k in range(3):
                    Ib[i, r, k] = RI[r, 0] * R[i + 1, k, 0] + RI[r, 1] * R[i + 1, k, 1] + RI[r, 2] * R[i + 1, k, 2]
        # Newton-Euler, base frame: outward velocities/accelerations, link forces and moments
        w0 = w1 = w2 = 0.0
        wd0 = wd1 = wd2 = 0.0
        ap0, ap1, ap2 = -g[0], -g[1], -g[2]  # gravity as a base acceleration: a(p_1) = -g
        for i in range(n):
            zq0, zq1, zq2 = z[i, 0] * qd[bi, i], z[i, 1] * qd[bi, i], z[i, 2] * qd[bi, i]
            w0, w1, w2 = w0 + zq0, w1 + zq1, w2 + zq2
            x0, x1, x2 = _cross(w0, w1, w2, zq0, zq1, zq2)
            wd0 += z[i, 0] * qdd[bi, i] + x0
            wd1 += z[i, 1] * qdd[bi, i] + x1
            wd2 += z[i, 2] * qdd[bi, i] + x2
            # COM acceleration: a(p_i) + wd x rc + w x (w x rc), rc = c_i - p_i
            r0, r1, r2 = c[i, 0] - p[i, 0], c[i, 1] - p[i, 1], c[i, 2] - p[i, 2]
            t0, t1, t2 = _cross(wd0, wd1, wd2, r0, r1, r2)
            u0, u1, u2 = _cross(w0, w1, w2, r0, r1, r2)
            v0, v1, v2 = _cross(w0, w1, w2, u0, u1, u2)
            mi = mass[i]
            f[i, 0] = mi * (ap0 + (t0 + v0))
            f[i, 1] = mi * (ap1 + (t1 + v1))
            f[i, 2] = mi * (ap2 + (t2 + v2))
            # moment about the base origin: I wd + w x (I w) + c x f
            Iw0 = Ib[i, 0, 0] * w0 + Ib[i, 0, 1] * w1 + Ib[i, 0, 2] * w2
            Iw1 = Ib[i, 1, 0] * w0 + Ib[i, 1, 1] * w1 + Ib[i, 1, 2] * w2
            Iw2 = Ib[i, 2, 0] * w0 + Ib[i, 2, 1] * w1 + Ib[i, 2, 2] * w2
            y0, y1, y2 = _cross(w0, w1, w2, Iw0, Iw1, Iw2)
            e0, e1, e2 = _cross(c[i, 0], c[i, 1], c[i, 2], f[i, 0], f[i, 1], f[i, 2])
            mom[i, 0] = (Ib[i, 0, 0] * wd0 + Ib[i, 0, 1] * wd1 + Ib[i, 0, 2] * wd2) + y0 + e0
            mom[i, 1] = (Ib[i, 1, 0] * wd0 + Ib[i, 1, 1] * wd1 + Ib[i, 1, 2] * wd2) + y1 + e1
            mom[i, 2] = (Ib[i, 2, 0] * wd0 + Ib[i, 2, 1] * wd1 + Ib[i, 2, 2] * wd2) + y2 + e2
            if i + 1 < n:  # a(p_{i+1}) = a(p_i) + wd x r + w x (w x r), r = p_{i+1} - p_i on link i
                r0, r1, r2 = p[i + 1, 0] - p[i, 0], p[i + 1, 1] - p[i, 1], p[i + 1, 2] - p[i, 2]
                t0, t1, t2 = _cross(wd0, wd1, wd2, r0, r1, r2)
                u0, u1, u2 = _cross(w0, w1, w2, r0, r1, r2)
                v0, v1, v2 = _cross(w0, w1, w2, u0, u1, u2)
                ap0 += t0 + v0
                ap1 += t1 + v1
                ap2 += t2 + v2
        # inward: force F and moment N of links j..n; tau_j = z_j . (N - p_j x F)
        F0 = F1 = F2 = 0.0
        N0 = N1 = N2 = 0.0
        for j in range(n - 1, -1, -1):
            F0, F1, F2 = F0 + f[j, 0], F1 + f[j, 1], F2 + f[j, 2]
            N0, N1, N2 = N0 + mom[j, 0], N1 + mom[j, 1], N2 + mom[j, 2]
            x0, x1, x2 = _cross(p[j, 0], p[j, 1], p[j, 2], F0, F1, F2)
            tau[bi, j] = z[j, 0] * (N0 - x0) + z[j, 1] * (N1 - x1) + z[j, 2] * (N2 - x2)
        if not want_h:
            continue
        # H_jk = sum_{i >= max(j,k)} m_i Jv_ij . Jv_ik + z_j' (sum_{i >= max(j,k)} I_i) z_k,
        # Jv_ij = z_j x (c_i - p_j)
        for i in range(n):
            for j in range(i + 1):
                Jv[i, j, 0], Jv[i, j, 1], Jv[i, j, 2] = _cross(z[j, 0], z[j, 1], z[j, 2], c[i, 0] - p[j, 0],
                                                               c[i, 1] - p[j, 1], c[i, 2] - p[j, 2])
        for r in range(3):
            for k in range(3):
                cumI[n - 1, r, k] = Ib[n - 1, r, k]
        for i in range(n - 2, -1, -1):
            for r in range(3):
                for k in range(3):
                    cumI[i, r, k] = cumI[i + 1, r, k] + Ib[i, r, k]
        for j in range(n):
            for k in range(j + 1):
                acc = 0.0
                for i in range(j, n):
                    acc += mass[i] * (Jv[i, j, 0] * Jv[i, k, 0] + Jv[i, j, 1] * Jv[i, k, 1] + Jv[i, j, 2] * Jv[i, k, 2])
                for r in range(3):
                    acc += z[j, r] * (cumI[j, r, 0] * z[k, 0] + cumI[j, r, 1] * z[k, 1] + cumI[j, r, 2] * z[k, 2])
                H[bi, j, k] = acc
                H[bi, k, j] = acc
    return H, tau


@njit(cache=True)
def cholesky_resolve(L, x):
    """Solve ``L L' y = x`` in place (x becomes y) with a lower Cholesky factor ``L`` (d, d)."""
    d = L.shape[0]
    for i in range(d):
        t = x[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]
    for i in range(d - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, d):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]


@njit(cache=True)
def cholesky_solve(M, x, L):
    """Solve ``M y = x`` in place (x becomes y) for SPD ``M``, ``L`` a scratch (d, d) array.

    Returns False when ``M`` is not positive definite (x then undefined).
    """
    d = M.shape[0]
    for j in range(d):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        ljj = np.sqrt(s)
        L[j, j] = ljj
        for i in range(j + 1, d):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / ljj
    cholesky_resolve(L, x)
    return True


@njit(cache=True)
def cholesky_factor(M):
    """Lower Cholesky factor ``L`` of SPD ``M`` (d, d) and its inverse; ``ok`` False if not definite.

    Returns ``(L, L^-1, ok)``.
    """
    d = M.shape[0]
    L = np.zeros((d, d))
    Li = np.zeros((d, d))
    for j in range(d):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return L, Li, False
        L[j, j] = np.sqrt(s)
        for i in range(j + 1, d):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    for j in range(d):  # forward substitution on the columns of I
        Li[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, d):
            t = 0.0
            for k in range(j, i):
                t -= L[i, k] * Li[k, j]
            Li[i, j] = t / L[i, i]
    return L, Li, True


@njit(cache=True)
def spd_solve(M, B):
    """``X = M^-1 B`` for SPD ``M`` (d, d) and ``B`` (d, k) by Cholesky; ``ok`` False if not definite.

    Returns ``(X, ok)``.
    """
    d, k = B.shape
    X = B.copy()
    L = np.empty((d, d))
    x = np.empty(d)
    for c in range(k):
        for i in range(d):
            x[i] = X[i, c]
        if c == 0:
            if not cholesky_solve(M, x, L):
                return X, False
        else:
            cholesky_resolve(L, x)
        for i in range(d):
            X[i, c] = x[i]
    return X, True


@njit(cache=True)
def trapezoid_sweep(s0, H, b, Kx, u, tau_max, S, Dm, J, h, states, torques):
    """Trapezoidal sub-steps with rigid-body terms fixed at the nodes (see :mod:`flexctl.core.integrator`).

    Sub-step k, ``x = [q, theta]``, ``v = [q', theta']``, ``M_k = blkdiag(H_k, J)``,
    ``F = [-b, tau_k]`` with ``tau_k = clip(u_k - Kx s_k, -tau_max, tau_max)``::

        W v1 = M1 v0 + h/2 M1 M0^-1 (F0 - S x0 - Dm v0) + h/2 (F1 - S x0 - h/2 S v0),
        W = M1 + h/2 Dm + h^2/4 S,      x1 = x0 + h/2 (v0 + v1)

    Parameters
    ----------
    s0 : ndarray, shape (4n,)
    H, b : ndarray, shapes (m+1, n, n), (m+1, n)
        Rigid-body terms at the nodes (node 0 belongs to ``s0``).
    Kx, u : ndarray, shapes (n, 4n), (m, n)
    tau_max : ndarray, shape (n,)
        Torque bound (N m); ``inf`` for none.
    S, Dm : ndarray, shape (2n, 2n)
        Spring and damping coupling; ``J`` (n,) rotor inertia; ``h`` the sub-step (s).
    states, torques : ndarray, shapes (m+1, 4n), (m, n)
        Filled with the node states and the torque of each sub-step.

    Returns
    -------
    bool
        False if a matrix lost positive definiteness (states are then not valid).
    """
    m, n = u.shape
    n2 = 2 * n
    N = 4 * n
    c1 = 0.5 * h
    c2 = 0.25 * h * h
    W = np.empty((n2, n2))
    L = np.empty((n2, n2))
    L6 = np.empty((n, n))
    f0 = np.empty(n2)
    y = np.empty(n)
    rhs = np.empty(n2)
    s = np.empty(N)
    for i in range(N):
        s[i] = s0[i]
        states[0, i] = s0[i]
    for k in range(m):
        # held torque of the sub-step
        for j in range(n):
            t = u[k, j]
            for i in range(N):
                t -= Kx[j, i] * s[i]
            if t > tau_max[j]:
                t = tau_max[j]
            elif t < -tau_max[j]:
                t = -tau_max[j]
            torques[k, j] = t
        # f0 = F0 - S x0 - Dm v0
        for r in range(n2):
            t = 0.0
            for i in range(n2):
                t += S[r, i] * s[i] + Dm[r, i] * s[n2 + i]
            f0[r] = (-b[k, r] if r < n else torques[k, r - n]) - t
        # link part of M0^-1 f0 (motor part: M1 M0^-1 = I on the motor rows)
        for r in range(n):
            y[r] = f0[r]
        if not cholesky_solve(H[k], y, L6):
            return False
        # rhs = M1 (v0 + h/2 a0) + h/2 (F1 - S x0 - h/2 S v0)
        for r in range(n2):
            t = 0.0
            for i in range(n2):
                t += S[r, i] * (s[i] + c1 * s[n2 + i])
            F1 = -b[k + 1, r] if r < n else torques[k, r - n]
            if r < n:
                mv = 0.0
                for i in range(n):
                    mv += H[k + 1, r, i] * (s[n2 + i] + c1 * y[i])
            else:
                mv = J[r - n] * s[n2 + r] + c1 * f0[r]
            rhs[r] = mv + c1 * (F1 - t)
        for r in range(n2):
            for i in range(n2):
                W[r, i] = c1 * Dm[r, i] + c2 * S[r, i]
        for r in range(n):
            for i in range(n):
                W[r, i] += H[k + 1, r, i]
            W[n + r, n + r] += J[r]
        if not cholesky_solve(W, rhs, L):
            return False
        for i in range(n2):
            s[i] = s[i] + c1 * (s[n2 + i] + rhs[i])
            s[n2 + i] = rhs[i]
        for i in range(N):
            states[k + 1, i] = s[i]
    return True


@njit(cache=True)
def block_toeplitz(G, nc):
    """Response matrix of move-blocked inputs, from a sequence of impulse-response blocks.

    Parameters
    ----------
    G : ndarray, shape (np_, ny, nu)
        ``G[i]`` the response of the output ``i + 1`` steps after an input.
    nc : int
        Free moves: inputs from ``nc - 1`` on are one (the last free move), 1 <= nc <= np_.

    Returns
    -------
    ndarray, shape (np_ * ny, nc * nu)
        Block (m, j) = ``G[m - j]`` for ``j <= m < np_``, ``j < nc - 1`` (zero above the
        diagonal); the last block column sums the blocks of the held inputs,
        ``sum_{i <= m - nc + 1} G[i]``.
    """
    np_, ny, nu = G.shape
    out = np.zeros((np_ * ny, nc * nu))
    for m in range(np_):
        for j in range(min(m + 1, nc - 1)):
            for r in range(ny):
                for k in range(nu):
                    out[m * ny + r, j * nu + k] = G[m - j, r, k]
    j0 = (nc - 1) * nu
    for r in range(ny):
        for k in range(nu):
            acc = 0.0
            for m in range(nc - 1, np_):
                acc += G[m - nc + 1, r, k]
                out[m * ny + r, j0 + k] = acc
    return out


@njit(cache=True)
def condense_affine(A, B, c, C, np_, nc):
    """Stacked predictions of ``x+ = A x + B u + c``, ``y = C x`` over ``np_`` steps (``nc`` free moves).

    Parameters
    ----------
    A, B, c, C : ndarray, shapes (nx, nx), (nx, nu), (nx,), (ny, nx)
    np_, nc : int
        Horizons, ``1 <= nc <= np_``.

    Returns
    -------
    Fx : ndarray, shape (np_ ny, nx)
        ``C A^m``, m = 1 .. np_ (row block m - 1).
    Fu : ndarray, shape (np_ ny, nc nu)
        :func:`block_toeplitz` of the impulse responses.
    f : ndarray, shape (np_ ny,)
        ``sum_{i < m} C A^i c``.
    impulse : ndarray, shape (np_, ny, nu)
        ``C A^i B``, i = 0 .. np_ - 1.
    """
    nx, nu = B.shape
    ny = C.shape[0]
    CA = np.empty((np_ + 1, ny, nx))
    CA[0] = C
    for m in range(1, np_ + 1):
        _matmul(CA[m - 1], A, CA[m])
    impulse = np.empty((np_, ny, nu))
    f = np.empty(np_ * ny)
    acc = np.zeros(ny)
    for i in range(np_):
        _matmul(CA[i], B, impulse[i])
        for r in range(ny):
            t = 0.0
            for k in range(nx):
                t += CA[i, r, k] * c[k]
            acc[r] += t
            f[i * ny + r] = acc[r]
    Fx = CA[1:].copy().reshape(np_ * ny, nx)
    return Fx, block_toeplitz(impulse, nc), f, impulse


@njit(cache=True)
def condensed_qp(Fx, FuQ, FuQFu, f, impulse, x0, ref, u_prev, uff, DR, DRD, u_lo, u_hi):
    """Hessian, gradient and simple bounds of the condensed MPC in offsets from a feed-forward input.

    The cost ``||Fx x0 + f + T uff + Fu U - ref||^2_Qd + ||D U - e||^2_R`` of the offsets ``U``
    (``T uff`` the response to ``uff`` through ``impulse``, :func:`toeplitz_apply`;
    ``e = [u_prev, 0, ...] - D uff``, ``D`` the move difference) is ``1/2 U' P U + q' U``
    up to a constant, with ``DR = D' R``, ``DRD = D' R D`` (:mod:`flexctl.control.linear_mpc`).

    Parameters
    ----------
    Fx, f, impulse : ndarray
        The :class:`~flexctl.control.linear_mpc.Prediction` arrays, shapes (np_ ny, nx),
        (np_ ny,), (np_, ny, nu).
    FuQ, FuQFu : ndarray, shapes (nc nu, np_ ny), (nc nu, nc nu)
        ``Fu' Qd`` and ``Fu' Qd Fu`` (``Fu`` the prediction's move response, ``Qd`` the output
        weights; one BLAS product is faster than compiled loops at this size).
    x0 : ndarray, shape (nx,)
    ref : ndarray, shape (np_ ny,)
    u_prev : ndarray, shape (nu,)
    uff : ndarray, shape (np_, nu)
        Feed-forward inputs (zeros: the inputs themselves are the decisions).
    DR, DRD : ndarray, shape (nc nu, nc nu)
    u_lo, u_hi : ndarray, shape (nu,)
        Input bounds, to hold at every step ``m < np_``.

    Returns
    -------
    P : ndarray, shape (nc nu, nc nu)
    q : ndarray, shape (nc nu,)
    lb, ub : ndarray, shape (nc nu,)
        Bounds on the offsets; the held last move takes the tightest of steps ``nc - 1 ..``.
    """
    nv, R = FuQ.shape
    np_, nu = uff.shape
    nc = nv // nu
    resid = toeplitz_apply(impulse, uff)
    for r in range(R):
        t = f[r] - ref[r]
        for k in range(x0.shape[0]):
            t += Fx[r, k] * x0[k]
        resid[r] += t
    e = np.zeros(nv)
    for k in range(nu):
        e[k] = u_prev[k] - uff[0, k]
    for m in range(1, nc):
        for k in range(nu):
            e[m * nu + k] = -(uff[m, k] - uff[m - 1, k])
    P = np.empty((nv, nv))
    q = np.empty(nv)
    for a in range(nv):
        t = 0.0
        for r in range(R):
            t += FuQ[a, r] * resid[r]
        d = 0.0
        for b in range(nv):
            d += DR[a, b] * e[b]
            P[a, b] = 2.0 * (FuQFu[a, b] + DRD[a, b])
        q[a] = 2.0 * (t - d)
    lb = np.empty(nv)
    ub = np.empty(nv)
    for m in range(nc - 1):
        for k in range(nu):
            lb[m * nu + k] = u_lo[k] - uff[m, k]
            ub[m * nu + k] = u_hi[k] - uff[m, k]
    j = (nc - 1) * nu
    for k in range(nu):
        lo = -np.inf
        hi = np.inf
        for m in range(nc - 1, np_):
            lo = max(lo, u_lo[k] - uff[m, k])
            hi = min(hi, u_hi[k] - uff[m, k])
        lb[j + k] = lo
        ub[j + k] = hi
    return P, q, lb, ub


@njit(cache=True)
def unconstrained_qp(P, q, lb, ub):
    """The minimiser of ``1/2 x' P x + q' x`` if it is unique, finite and within ``lb <= x <= ub``.

    ``lb``/``ub`` (n,) or empty (no bound); a NaN bound is never met. Returns ``(x, code,
    objective)``: ``code`` 0 non-finite ``P`` or ``q``; 1 the symmetrised ``P`` not positive
    definite or ``x`` not finite; 2 a bound violated; 3 ``x`` is the solution (then also
    of the bounded problem, :mod:`flexctl.core.qp`).
    """
    n = q.shape[0]
    x = np.empty(n)
    for i in range(n):
        if not np.isfinite(q[i]):
            return x, 0, np.nan
        for j in range(n):
            if not np.isfinite(P[i, j]):
                return x, 0, np.nan
    S = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            S[i, j] = 0.5 * (P[i, j] + P[j, i])
        x[i] = -q[i]
    if not cholesky_solve(S, x, np.empty((n, n))):
        return x, 1, np.nan
    for i in range(n):
        if not np.isfinite(x[i]):
            return x, 1, np.nan
    for i in range(lb.shape[0]):
        if not lb[i] <= x[i]:
            return x, 2, np.nan
    for i in range(ub.shape[0]):
        if not x[i] <= ub[i]:
            return x, 2, np.nan
    obj = 0.0
    for i in range(n):
        t = 0.0
        for j in range(n):
            t += P[i, j] * x[j]
        obj += x[i] * (0.5 * t + q[i])
    return x, 3, obj


@njit(cache=True)
def toeplitz_apply(G, u):
    """Outputs of an input sequence through impulse-response blocks: ``y[m] = sum_{j <= m} G[m - j] u[j]``.

    ``G`` (np_, ny, nu), ``u`` (np_, nu); returns ``y`` flattened, shape (np_ * ny,).
    """
    np_, ny, nu = G.shape
    y = np.zeros(np_ * ny)
    for m in range(np_):
        for j in range(m + 1):
            for r in range(ny):
                t = 0.0
                for k in range(nu):
                    t += G[m - j, r, k] * u[j, k]
                y[m * ny + r] += t
    return y


@njit(cache=True)
def _matmul(A, B, out, skip_zeros=False):
    """``out = A @ B`` (row-major loops; the inner one runs along rows of ``B`` and ``out``).

    ``skip_zeros`` for a structured ``A`` (identity blocks, selections): its zero entries are
    skipped, which leaves every sum of finite numbers the same to the last bit.
    """
    r, k = A.shape
    c = B.shape[1]
    for i in range(r):
        for j in range(c):
            out[i, j] = 0.0
        for p in range(k):
            a = A[i, p]
            if skip_zeros and a == 0.0:
                continue
            for j in range(c):
                out[i, j] += a * B[p, j]


@njit(cache=True)
def _matmul_structured_b(A, B, out):
    """``out = A @ B`` for a structured ``B``: its zero entries are skipped (as in :func:`_matmul`)."""
    r, k = A.shape
    c = B.shape[1]
    out[:, :] = 0.0
    for p in range(k):
        for j in range(c):
            b = B[p, j]
            if b != 0.0:
                for i in range(r):
                    out[i, j] += A[i, p] * b


@njit(cache=True)
def modal_prep(H0, S, sqrt_J):
    """Mass-normalised stiffness of ``M x'' + S x = f``, ``M = blkdiag(H0, diag(J))``.

    Parameters
    ----------
    H0 : ndarray, shape (n, n)
        Link inertia (SPD).
    S : ndarray, shape (2n, 2n)
        Spring coupling of ``x = [q, theta]``.
    sqrt_J : ndarray, shape (n,)
        Square roots of the rotor inertias.

    Returns
    -------
    L, Li, Ks : ndarray, shape (2n, 2n) each
        ``M = L L'`` (``L = blkdiag(chol(H0), diag(sqrt_J))``), ``Li = L^-1`` and
        ``Ks = Li S Li'`` (symmetric; its eigenvectors give the modes).
    ok : bool
        False when ``H0`` is not positive definite.
    """
    n = H0.shape[0]
    n2 = 2 * n
    L = np.zeros((n2, n2))
    Li = np.zeros((n2, n2))
    Ks = np.zeros((n2, n2))
    Lh, Lhi, ok = cholesky_factor(H0)
    if not ok:
        return L, Li, Ks, False
    for i in range(n):
        for j in range(n):
            L[i, j] = Lh[i, j]
            Li[i, j] = Lhi[i, j]
        L[n + i, n + i] = sqrt_J[i]
        Li[n + i, n + i] = 1.0 / sqrt_J[i]
    T = np.empty((n2, n2))
    _matmul(Li, S, T)
    for i in range(n2):  # Ks = T Li'
        for j in range(n2):
            acc = 0.0
            for k in range(n2):
                acc += T[i, k] * Li[j, k]
            Ks[i, j] = acc
    return L, Li, Ks, True


@njit(cache=True)
def _compose(F2, G2, F1, G1, F, G):
    """The affine map ``(F2, G2)`` after ``(F1, G1)``: ``F = F2 F1``, ``G = F2 G1 + G2``."""
    _matmul(F2, F1, F)
    _matmul(F2, G1, G)
    for i in range(G.shape[0]):
        for j in range(G.shape[1]):
            G[i, j] += G2[i, j]


@njit(cache=True)
def closed_loop_sample(w2, U, L, Li, b0, h, Kx, kp, m):
    """Exact sample model of the undamped flexible-joint plant under a discrete PD, from its modes.

    Over one PD sub-step ``h`` the plant ``M x'' + S x = f`` with the force
    ``f = [-b0, tau]`` held is exact in the modal coordinates ``x = Phi eta``
    (``Phi = Li' U``, ``Phi' M Phi = I``, ``Phi' S Phi = diag(w2)``): each mode an
    oscillator of frequency ``w = sqrt(w2)`` (a double integrator at ``w = 0``). With the PD
    ``tau = kp theta_set - Kx s`` at every sub-step the sub-step map is affine,
    ``s+ = F s + G theta_set + g``, and ``m`` sub-steps compose by binary powering.

    Parameters
    ----------
    w2, U : ndarray, shapes (2n,), (2n, 2n)
        Eigenvalues and orthonormal eigenvectors of ``Ks`` (:func:`modal_prep`).
    L, Li : ndarray, shape (2n, 2n)
        As returned by :func:`modal_prep`.
    b0 : ndarray, shape (n,)
        Rigid-body bias ``C q' + G`` held over the sample (N m).
    h : float
        PD sub-step (s).
    Kx : ndarray, shape (n, 4n)
        PD state feedback on ``s = [q, theta, q', theta']``; ``kp`` (n,) its set-point gain.
    m : int
        Sub-steps per sample, >= 1.

    Returns
    -------
    A, B, c : ndarray, shapes (4n, 4n), (4n, n), (4n,)
        ``s(k+1) = A s(k) + B theta_set + c``. The first sub-step's ``Ad``, ``Bd``, ``cd``
        (without the PD) are :func:`modal_substep`.
    """
    Ad, Bd, cd = modal_substep(w2, U, L, Li, b0, h)
    N, n = Bd.shape
    # one PD sub-step as an affine map on [s, theta_set, 1]: columns 0..n-1 of G take theta_set, column n the constant
    F1 = np.empty((N, N))
    G1 = np.empty((N, n + 1))
    for i in range(N):
        for j in range(N):
            t = Ad[i, j]
            for k in range(n):
                t -= Bd[i, k] * Kx[k, j]
            F1[i, j] = t
        for k in range(n):
            G1[i, k] = Bd[i, k] * kp[k]
        G1[i, n] = cd[i]
    have = False
    FT = np.empty((N, N))
    GT = np.empty((N, n + 1))
    Ft = np.empty((N, N))
    Gt = np.empty((N, n + 1))
    while True:  # binary powering, lowest bit first: total = power o total
        if m & 1:
            if have:
                _compose(F1, G1, FT, GT, Ft, Gt)
                FT, Ft = Ft, FT
                GT, Gt = Gt, GT
            else:
                FT[:, :] = F1
                GT[:, :] = G1
                have = True
        m >>= 1
        if m == 0:
            break
        _compose(F1, G1, F1, G1, Ft, Gt)
        F1, Ft = Ft, F1
        G1, Gt = Gt, G1
    B = np.empty((N, n))
    c = np.empty(N)
    for i in range(N):
        for k in range(n):
            B[i, k] = GT[i, k]
        c[i] = GT[i, n]
    return FT, B, c


@njit(cache=True)
def modal_substep(w2, U, L, Li, b0, h):
    """Exact ZOH sub-step ``s+ = Ad s + Bd tau + cd`` of the undamped plant from its modes.

    Arguments as in :func:`closed_loop_sample`. Returns ``Ad`` (4n, 4n), ``Bd`` (4n, n),
    ``cd`` (4n,): per mode ``[[c, s/w], [-w s, c]]`` on the state and ``[(1-c)/w^2, s/w]``
    on the force (``c = cos(w h)``, ``s = sin(w h)``; exact limits at ``w = 0``).
    """
    n2 = w2.shape[0]
    n = n2 // 2
    N = 2 * n2
    Phi = np.empty((n2, n2))  # Li' U
    Pin = np.empty((n2, n2))  # U' L'
    for i in range(n2):
        for j in range(n2):
            a = 0.0
            b = 0.0
            for k in range(n2):
                a += Li[k, i] * U[k, j]
                b += U[k, i] * L[j, k]
            Phi[i, j] = a
            Pin[i, j] = b
    g = np.empty((4, n2))  # modal gains: c, s/w, -w s, (1 - c)/w^2
    for j in range(n2):
        w = np.sqrt(w2[j]) if w2[j] > 0.0 else 0.0
        x = w * h
        sx = np.sin(x) / x if x != 0.0 else 1.0
        y = 0.5 * x
        sy = np.sin(y) / y if y != 0.0 else 1.0
        g[0, j] = np.cos(x)
        g[1, j] = h * sx
        g[2, j] = -w * w * g[1, j]
        g[3, j] = 0.5 * h * h * sy * sy
    Ad = np.empty((N, N))
    Fx = np.empty((N, n2))  # response to the force f = [-b0, tau]
    for i in range(n2):
        for j in range(n2):
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            f3 = 0.0
            f1 = 0.0
            for k in range(n2):
                pk = Phi[i, k]
                a0 += pk * g[0, k] * Pin[k, j]
                a1 += pk * g[1, k] * Pin[k, j]
                a2 += pk * g[2, k] * Pin[k, j]
                f3 += pk * g[3, k] * Phi[j, k]
                f1 += pk * g[1, k] * Phi[j, k]
            Ad[i, j] = a0
            Ad[i, n2 + j] = a1
            Ad[n2 + i, j] = a2
            Ad[n2 + i, n2 + j] = a0
            Fx[i, j] = f3
            Fx[n2 + i, j] = f1
    Bd = np.empty((N, n))
    cd = np.empty(N)
    for i in range(N):
        t = 0.0
        for k in range(n):
            Bd[i, k] = Fx[i, n + k]
            t -= Fx[i, k] * b0[k]
        cd[i] = t
    return Ad, Bd, cd


@njit(cache=True)
def kalman_step(x, P, A, B, c, u, bias_col, Hm, R, Qd, y):
    """One step of a linear Kalman filter whose state ends with input offsets: predict, then update.

    State ``z = [s (ns), ..., d (nu)]``, the last ``nu`` entries from ``bias_col`` on an offset
    on the input; the model ``s+ = A s + B (u - d) + c``, every other entry a random walk.

    Parameters
    ----------
    x, P : ndarray, shapes (N,), (N, N)
        Estimate and covariance after the previous update.
    A, B, c : ndarray, shapes (ns, ns), (ns, nu), (ns,)
        The sample model; ``u`` (nu,) the input applied since.
    bias_col : int
        Index of the input offset ``d`` in ``z`` (``N - nu``).
    Hm : ndarray, shape (ny, N)
        Measurement map; ``R`` (ny,) and ``Qd`` (N,) the diagonal measurement and process
        noise covariances; ``y`` (ny,) the measurement.

    Returns
    -------
    x, P : ndarray
        Updated estimate and covariance (Joseph form ``(I - K Hm) P (I - K Hm)' + K R K'``).
    ok : bool
        False when the innovation covariance is not positive definite.
    """
    N = x.shape[0]
    ns, nu = B.shape
    ny = Hm.shape[0]
    F = np.zeros((N, N))
    for i in range(N):
        F[i, i] = 1.0
    for i in range(ns):
        for j in range(ns):
            F[i, j] = A[i, j]
        for j in range(nu):
            F[i, bias_col + j] = -B[i, j]
    xp = x.copy()
    for i in range(ns):
        t = c[i]
        for j in range(ns):
            t += A[i, j] * x[j]
        for j in range(nu):
            t += B[i, j] * (u[j] - x[bias_col + j])
        xp[i] = t
    T = np.empty((N, N))
    _matmul(F, P, T, True)
    Pp = np.empty((N, N))
    _matmul(F, np.ascontiguousarray(T.T), Pp, True)  # F (F P)' = F P F' (P symmetric)
    for i in range(N):
        Pp[i, i] += Qd[i]
    PHt = np.empty((N, ny))
    _matmul_structured_b(Pp, np.ascontiguousarray(Hm.T), PHt)
    S = np.empty((ny, ny))
    _matmul(Hm, PHt, S, True)
    for i in range(ny):
        S[i, i] += R[i]
    X = np.ascontiguousarray(PHt.T)  # becomes S^-1 PHt' = K' (ny, N)
    if not _spd_solve_rows(S, X):
        return xp, Pp, False
    inn = y.copy()  # innovation y - Hm x
    for i in range(ny):
        for k in range(N):
            if Hm[i, k] != 0.0:
                inn[i] -= Hm[i, k] * xp[k]
    xn = xp.copy()
    for j in range(ny):
        for i in range(N):
            xn[i] += X[j, i] * inn[j]
    K = np.ascontiguousarray(X.T)
    IKH = np.empty((N, N))
    _matmul_structured_b(K, Hm, IKH)
    for i in range(N):
        for j in range(N):
            IKH[i, j] = (1.0 if i == j else 0.0) - IKH[i, j]
    _matmul(IKH, Pp, T)
    Pn = np.empty((N, N))
    _matmul(T, np.ascontiguousarray(IKH.T), Pn)
    for i in range(N):
        for k in range(ny):
            K[i, k] *= R[k]
    KRK = np.empty((N, N))
    _matmul(K, X, KRK)
    for i in range(N):
        for j in range(N):
            Pn[i, j] += KRK[i, j]
    return xn, Pn, True


@njit(cache=True)
def _spd_solve_rows(M, X):
    """Solve ``M Y = X`` in place (X (d, k) becomes Y) for SPD ``M`` (d, d), row by row.

    Cholesky ``M = L L'``, then both substitutions on whole rows of ``X`` (the loops run
    along the ``k`` right-hand sides). Returns False when ``M`` is not positive definite.
    """
    d, k = X.shape
    L, _, ok = cholesky_factor(M)
    if not ok:
        return False
    for i in range(d):  # L Z = X
        for p in range(i):
            a = L[i, p]
            for c in range(k):
                X[i, c] -= a * X[p, c]
        inv = 1.0 / L[i, i]
        for c in range(k):
            X[i, c] *= inv
    for i in range(d - 1, -1, -1):  # L' Y = Z
        for p in range(i + 1, d):
            a = L[p, i]
            for c in range(k):
                X[i, c] -= a * X[p, c]
        inv = 1.0 / L[i, i]
        for c in range(k):
            X[i, c] *= inv
    return True


@njit(cache=True)
def picard_window(s0, nodes, Kx, u, tau_max, h, g, C0, C1, C2, offset, ax, pt, mass, com, inertia, tau_ext,
                  S, Dm, J, tol, max_passes, torques):
    """One window of :class:`flexctl.core.integrator.TrapezoidWindowIntegrator`: Picard passes.

    Each pass evaluates :func:`rigid_body_terms` at the ``nodes`` (``b`` less ``tau_ext``) and
    sweeps :func:`trapezoid_sweep` over them, until the node change (the largest angle
    change plus ``h`` times the largest link-speed change, over nodes 1 .. m) is below
    ``tol`` or ``max_passes`` are spent; a failed sweep sets nodes 1 .. m to NaN and stops.
    The same arithmetic as the integrator's Python loop, bit for bit (no Coulomb friction:
    the caller keeps the Python loop for it).

    Parameters
    ----------
    s0 : ndarray (4n,)
    nodes : ndarray (m+1, 4n)
        The predicted nodes; overwritten with the window's nodes.
    Kx, u, tau_max : ndarray (n, 4n), (m, n), (n,)
        As :func:`trapezoid_sweep`; ``torques`` (m, n) filled with the last pass's torques.

    Returns
    -------
    passes : int
    converged : bool
    """
    M1, N = nodes.shape
    n = N // 4
    new = np.empty_like(nodes)
    q2 = np.empty((M1, n))
    qd2 = np.empty((M1, n))
    qdd2 = np.zeros((M1, n))
    p = 0
    while p < max_passes:
        p += 1
        for r in range(M1):
            for k in range(n):
                q2[r, k] = nodes[r, k]
                qd2[r, k] = nodes[r, 2 * n + k]
        H, b = rigid_body_terms(q2, qd2, qdd2, g, True, C0, C1, C2, offset, ax, pt, mass, com, inertia)
        for r in range(M1):
            for k in range(n):
                b[r, k] = b[r, k] - tau_ext[k]
        ok = trapezoid_sweep(s0, H, b, Kx, u, tau_max, S, Dm, J, h, new, torques)
        if not ok:
            for r in range(1, M1):
                for c in range(N):
                    new[r, c] = np.nan
        dq = 0.0
        dv = 0.0
        nan = False
        for r in range(1, M1):  # as numpy's max: a NaN makes the change NaN
            for k in range(n):
                a = abs(new[r, k] - nodes[r, k])
                v = abs(new[r, 2 * n + k] - nodes[r, 2 * n + k])
                nan = nan or a != a or v != v
                dq = a if a > dq else dq
                dv = v if v > dv else dv
        change = np.nan if nan else dq + h * dv
        for r in range(M1):
            for c in range(N):
                nodes[r, c] = new[r, c]
        if not ok or not np.isfinite(change):
            return p, False
        if change < tol:
            return p, True
    return p, False


@njit(cache=True)
def encoder_window(s0, sp, ff, offs, meas, count_rad, kp, kd, tau_max, h, g, C0, C1, C2, offset, ax, pt, mass, com,
                   inertia, tau_ext, S, Dm, J, tol, max_passes, last, has_last):
    """PD updates on encoder measurements, one trapezoidal sub-step each (``flexctl.sim.disturbances``).

    The compiled form of the loop the runner otherwise takes update by update, with the same
    arithmetic: per update ``i`` the measurement (``meas`` for ``i = 0``, as the sensing
    committed it; then ``round((angle + offset) / c) * c`` and backward differences over
    ``h``), the PD torque ``-kp (theta - sp) - kd theta' + ff`` (clipped at ``tau_max``), and
    one sub-step of :class:`flexctl.core.integrator.TrapezoidWindowIntegrator` (prediction
    from ``last``, Picard passes on :func:`rigid_body_terms` and :func:`trapezoid_sweep` until
    the node change is below ``tol``). No Coulomb friction (the caller keeps the Python loop
    for it).

    Parameters
    ----------
    s0 : ndarray (4n,)
    sp, ff : ndarray (L, n)
        Set point and feed-forward of each update; ``offs`` (L, 2, n) the measurement
        offsets (theta, q).
    meas : ndarray (4, n)
        Update 0's measured ``(q, q', theta, theta')``; overwritten with the last update's.
    last : ndarray (2, 4n)
        The previous sub-step's nodes (used if ``has_last``); overwritten with this window's last.

    Returns
    -------
    state : ndarray (4n,)
    passes : int
    converged : bool
    """
    L, n = sp.shape
    N = 4 * n
    Kx = np.zeros((n, N))
    u = np.empty((1, n))
    nodes = np.empty((2, N))
    torques = np.empty((1, n))
    no_limit = np.full(n, np.inf)  # the sweep's own clip: the PD torque above is already clipped
    s = s0.copy()
    passes, converged = 0, True
    for i in range(L):
        if i > 0:
            for k in range(n):
                qm = np.round((s[k] + offs[i, 1, k]) / count_rad) * count_rad
                tm = np.round((s[n + k] + offs[i, 0, k]) / count_rad) * count_rad
                meas[1, k] = (qm - meas[0, k]) / h
                meas[3, k] = (tm - meas[2, k]) / h
                meas[0, k] = qm
                meas[2, k] = tm
        for k in range(n):
            t = -kp[k] * (meas[2, k] - sp[i, k]) - kd[k] * meas[3, k] + ff[i, k]
            if t > tau_max[k]:
                t = tau_max[k]
            elif t < -tau_max[k]:
                t = -tau_max[k]
            u[0, k] = t
        near = has_last
        if near:  # as np.max(np.abs(last[-1] - s)) <= 1e-6, a NaN anywhere meaning no
            for c in range(N):
                if not abs(last[1, c] - s[c]) <= 1e-6:
                    near = False
                    break
        for c in range(N):
            nodes[0, c] = s[c]
            nodes[1, c] = s[c] + (last[1, c] - last[0, c]) if near else s[c]
        p, ok_window = picard_window(s, nodes, Kx, u, no_limit, h, g, C0, C1, C2, offset, ax, pt, mass, com,
                                     inertia, tau_ext, S, Dm, J, tol, max_passes, torques)
        for r in range(2):
            for c in range(N):
                last[r, c] = nodes[r, c]
        has_last = True
        passes += p
        converged = converged and ok_window
        for c in range(N):
            s[c] = nodes[1, c]
    return s, passes, converged


def _lean_cache_loading(dispatchers: list) -> None:
    """Load the cached machine code of ``dispatchers`` without numba's compiler refresh (module doc)."""
    try:
        from numba.core.runtime import nrt
    except ImportError:  # pragma: no cover - another numba layout: numba's own loader stays
        return
    for disp in dispatchers:
        cache = getattr(disp, "_cache", None)
        full = getattr(cache, "load_overload", None)
        if full is None or not all(hasattr(cache, a) for a in ("_load_overload", "_guard_against_spurious_io_errors")):
            continue  # pragma: no cover

        def lean(sig, target_context, cache=cache, full=full):
            try:
                nrt.rtsys.initialize(target_context)
                with cache._guard_against_spurious_io_errors():
                    cres = cache._load_overload(sig, target_context)
            except Exception:  # any doubt: numba's own loader decides
                cres = None
            return cres if cres is not None else full(sig, target_context)

        cache.load_overload = lean


_lean_cache_loading([rigid_body_terms, cholesky_resolve, cholesky_solve, cholesky_factor, spd_solve, trapezoid_sweep,
                     block_toeplitz, toeplitz_apply, _cross, _matmul, modal_prep, _compose, closed_loop_sample,
                     modal_substep, kalman_step, _spd_solve_rows, picard_window,
                     _matmul_structured_b, condense_affine, condensed_qp, unconstrained_qp, encoder_window])


@njit(cache=True)
def _servo_substep(p, v, x, c, g, r, k, db, h, dt):
    """One semi-implicit Euler sub-step of the deadband servo with play (see :func:`deadband_servo`)."""
    e = c - p
    if abs(e) < db:
        drive = 0.0
    else:
        drive = min(max(g * e, -r), r)
    v = v + (drive - v) * k
    p = p + v * dt
    return p, v, min(max(x, p - h), p + h)


@njit(cache=True)
def deadband_servo(p, v, x, c, gain, rate, k, deadband, half, dt, steps, still):
    """A deadband servo with play under constant commands for ``steps`` sub-steps (flexctl.hw.landing).

    Per element ``i`` (all arrays (m,), float64): ``e = c - p`` on the servo output ``p``;
    drive 0 inside the deadband, else ``clip(gain e, +-rate)``; ``v += (drive - v) k``;
    ``p += v dt`` (semi-implicit Euler, ``k = min(1, dt / lag)``); the link ``x`` moves only
    when one side of the play pushes it, ``x = clip(x, p - half, p + half)`` (``half`` the
    half play, 0: rigid). ``p``, ``v`` and ``x`` are updated in place.
    Returns (m,) int64: the number of sub-steps after which ``|v|`` stays below ``still``.
    """
    m = p.size
    moving = np.zeros(m, np.int64)
    for i in range(m):
        pi, vi, xi, ci, g, r, ki, db, h = p[i], v[i], x[i], c[i], gain[i], rate[i], k[i], deadband[i], half[i]
        last = 0
        for s in range(steps):
            pi, vi, xi = _servo_substep(pi, vi, xi, ci, g, r, ki, db, h, dt)
            if abs(vi) >= still:
                last = s + 1
        p[i] = pi
        v[i] = vi
        x[i] = xi
        moving[i] = last
    return moving


@njit(cache=True)
def servo_response(c, gain, rate, k, deadband, half, dt, p0, resets, reset_to):
    """The deadband servo of :func:`deadband_servo` along a varying command (flexctl.hw.fit).

    ``c`` (b, n): the command per parameter set and sub-step; ``gain``, ``rate``, ``k``,
    ``deadband``, ``half`` (b,) as in :func:`deadband_servo`; ``p0`` (b,): start angle at
    rest. ``resets`` (r,) int64 sub-step indices, ascending, where the link is moved to
    ``reset_to`` (r,) with the output keeping its place in the play and the velocity kept.
    Returns (b, n): the link angle at the start of each sub-step.
    """
    b, n = c.shape
    out = np.empty((b, n))
    for i in range(b):
        p = p0[i]
        x = p0[i]
        v = 0.0
        g, r, ki, db, h = gain[i], rate[i], k[i], deadband[i], half[i]
        nxt = 0
        for m in range(n):
            while nxt < resets.size and resets[nxt] == m:
                p += reset_to[nxt] - x
                x = reset_to[nxt]
                nxt += 1
            out[i, m] = x
            p, v, x = _servo_substep(p, v, x, c[i, m], g, r, ki, db, h, dt)
    return out
