"""Particle swarm optimisation over the segment times (paper section 5.1).

Global-best PSO with the paper's settings: 20 particles, 50 iterations, inertia weight
decreasing linearly from ``w_max = 0.9`` to ``w_min = 0.4``, ``c1 = c2 = 2``. Each
particle's velocity update is

    v <- w v + c1 r1 (pbest - x) + c2 r2 (gbest - x),   r1, r2 ~ U(0, 1) per component,

then ``x <- x + v``. Personal and global bests use the same fitness switching as the GA
(:func:`flexctl.planning.problem.better`): feasible by total time, infeasible by the
required scale. What the paper does not state is chosen as common practice: positions
initialised uniformly in the time bounds, initial velocities uniform in
``+-velocity_clamp`` x range, velocities clamped to that, positions clipped to the bounds
(the clipped velocity component is zeroed).

Like the GA, one run optimises a :class:`~flexctl.planning.problem.ProblemBatch` of
independent problems side by side (paper mode: one swarm per joint).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from flexctl.planning.optimiser import OptimiserHistory, OptimiserRun, ProgressFn
from flexctl.planning.problem import ProblemBatch, better

__all__ = ["PSOSettings", "run_pso"]


@dataclass(frozen=True)
class PSOSettings:
    """PSO settings (defaults: the paper's section 5.1)."""

    particles: int = 20
    iterations: int = 50
    inertia_start: float = 0.9
    inertia_end: float = 0.4
    c1: float = 2.0
    c2: float = 2.0
    velocity_clamp: float = 0.2

    def __post_init__(self) -> None:
        if self.particles < 2:
            raise ValueError(f"particles must be >= 2, got {self.particles}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if not self.velocity_clamp > 0:
            raise ValueError(f"velocity_clamp must be > 0, got {self.velocity_clamp}")

    def to_dict(self) -> dict:
        return asdict(self)


def _value(x: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    feas = s <= 1.0
    return feas, np.where(feas, np.sum(x, axis=-1), s)


def run_pso(batch: ProblemBatch, settings: PSOSettings, rng: np.random.Generator,
            progress: ProgressFn | None = None) -> OptimiserRun:
    """Run the PSO on every problem of ``batch``.

    Parameters
    ----------
    batch : ProblemBatch
    settings : PSOSettings
    rng : numpy.random.Generator
        The only source of randomness.
    progress : callable (done, total), optional
        Called after every iteration.

    Returns
    -------
    OptimiserRun
    """
    t0 = time.perf_counter()
    n0 = batch.n_evaluations
    P, N, K = batch.size, settings.particles, settings.iterations
    lo, hi = batch.time_bounds_s
    vmax = settings.velocity_clamp * (hi - lo)
    x = rng.uniform(lo, hi, size=(P, N, 3))
    v = rng.uniform(-vmax, vmax, size=(P, N, 3))
    s = batch.required_scale(x)
    pbest, pbest_s = x.copy(), s.copy()
    pf, pv = _value(pbest, pbest_s)
    hist = OptimiserHistory(P, K)

    def gbest_index() -> np.ndarray:
        # best personal best per problem (feasible first, then value)
        key = np.where(pf, pv, np.inf)
        any_feas = np.any(pf, axis=1)
        return np.where(any_feas, np.argmin(key, axis=1), np.argmin(pv, axis=1))

    rows = np.arange(P)
    g = gbest_index()
    hist.record(0, pbest, pbest_s, g[:, None])
    hist.nfeas[:, 0] = np.sum(s <= 1.0, axis=1)
    for k in range(1, K + 1):
        w = settings.inertia_start + (settings.inertia_end - settings.inertia_start) * (k - 1) / max(K - 1, 1)
        gb = pbest[rows, g][:, None, :]
        r1 = rng.random((P, N, 3))
        r2 = rng.random((P, N, 3))
        v = w * v + settings.c1 * r1 * (pbest - x) + settings.c2 * r2 * (gb - x)
        v = np.clip(v, -vmax, vmax)
        x = x + v
        out = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        v = np.where(out, 0.0, v)
        s = batch.required_scale(x)
        f_new, v_new = _value(x, s)
        imp = better(f_new, v_new, pf, pv)
        pbest = np.where(imp[..., None], x, pbest)
        pbest_s = np.where(imp, s, pbest_s)
        pf, pv = _value(pbest, pbest_s)
        g = gbest_index()
        hist.record(k, pbest, pbest_s, g[:, None])
        hist.nfeas[:, k] = np.sum(s <= 1.0, axis=1)
        if progress is not None:
            progress(k, K)
    bt = pbest[rows, g]
    bs = pbest_s[rows, g]
    return OptimiserRun(best_times_s=bt, best_total_time_s=np.sum(bt, axis=-1),
                        best_feasible=bs <= 1.0, best_required_scale=bs,
                        history_best_times_s=hist.times, history_best_feasible=hist.feas,
                        history_best_required_scale=hist.scale, history_n_feasible=hist.nfeas,
                        n_evaluations=batch.n_evaluations - n0,
                        runtime_s=time.perf_counter() - t0)
