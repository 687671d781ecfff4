"""Genetic algorithm and particle swarm over the 3-5-3 segment times (paper 3.2-3.3 and 5.1).

Both optimise a :class:`~flexctl.planning.problem.ProblemBatch`: ``P`` independent
problems side by side (paper mode: one per joint, then Step 8 takes the maximum of
each segment time; synchronised mode: one problem over all joints), every
population evaluated in one vectorised call with exact peaks. Fitness switching as
the paper's section 3.3: an infeasible individual is ranked by its violation (the
required scale ``s(t)``, i.e. peak speed over V_max with only speed limits), a
feasible one by its total time, and any feasible individual beats every infeasible
one.

Randomness comes from the ``numpy.random.Generator`` passed in, in a fixed order, so
a run is reproducible bit for bit from its seed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from flexctl.planning.problem import ProblemBatch, better, rank_order

__all__ = ["GASettings", "PSOSettings", "GA_PRESETS", "SearchResult", "run_ga", "run_pso"]


@dataclass(frozen=True)
class GASettings:
    """Real-coded GA settings.

    ``population``, ``generations``, ``crossover_rate`` (uniform/mask crossover of a
    pair) and ``mutation_rate`` (probability that an individual has one gene mutated)
    are the paper's parameters. Beyond the paper: ``elite`` best individuals survive
    unchanged; ``tournament`` is the selection tournament size; mutation multiplies a
    time by ``exp(sigma N(0, 1))`` with ``sigma`` falling linearly from
    ``mutation_sigma`` to ``mutation_sigma * final_sigma_ratio``; ``init`` is
    ``"uniform"`` (the paper: uniform in the time bounds) or ``"log"`` (log-uniform);
    ``repair`` scales every individual onto the limit boundary (Lamarckian: by the
    scaling law this is the best total time for its segment-time *ratio*, so the GA
    searches the ratios).
    """

    population: int = 100
    generations: int = 50
    crossover_rate: float = 0.8
    mutation_rate: float = 0.5
    elite: int = 1
    tournament: int = 2
    mutation_sigma: float = 0.5
    final_sigma_ratio: float = 0.1
    init: str = "uniform"
    repair: bool = False

    def to_dict(self) -> dict:
        return dict(self.__dict__)


GA_PRESETS = {
    # the paper's settings (section 5.1); operators as described in section 3.3
    "paper": GASettings(),
    # the project's default: same budget, plus scaling repair, elitism and a shrinking
    # multiplicative mutation, which reaches the exact optimum to well under 0.1 %
    "default": GASettings(population=100, generations=50, crossover_rate=0.8, mutation_rate=0.5,
                          elite=2, tournament=3, mutation_sigma=0.4, final_sigma_ratio=0.005,
                          init="log", repair=True),
}


@dataclass(frozen=True)
class PSOSettings:
    """PSO settings (paper 5.1): particles, iterations, inertia falling linearly, c1, c2.

    ``v_max_fraction`` clamps each velocity component to that fraction of the time range.
    """

    particles: int = 20
    iterations: int = 50
    inertia_start: float = 0.9
    inertia_end: float = 0.4
    c1: float = 2.0
    c2: float = 2.0
    v_max_fraction: float = 0.2

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class SearchResult:
    """Best individual of each problem of the batch and the convergence history.

    Attributes
    ----------
    times_s : ndarray, shape (P, 3)
    total_time_s : ndarray, shape (P,)
    feasible : ndarray of bool, shape (P,)
    violation : ndarray, shape (P,)
        Required scale of the best individual (<= 1 when feasible).
    history_total_s : ndarray, shape (generations + 1, P)
        Best feasible total time after each generation (nan while none is feasible).
    history_violation : ndarray, shape (generations + 1, P)
        Best violation after each generation (the fitness while infeasible).
    history_times_s : ndarray, shape (generations + 1, P, 3)
        The best individual after each generation.
    evaluations : int
    runtime_s : float
    """

    times_s: np.ndarray
    total_time_s: np.ndarray
    feasible: np.ndarray
    violation: np.ndarray
    history_total_s: np.ndarray
    history_violation: np.ndarray
    history_times_s: np.ndarray
    evaluations: int
    runtime_s: float


def _fitness(batch: ProblemBatch, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(feasible, total, violation) of times (P, M, 3) under the limits and the time bounds."""
    lo, hi = batch.time_bounds_s
    s = batch.required_scale(times)
    in_bounds = np.all((times >= lo) & (times <= hi), axis=-1)
    feasible = (s <= 1.0) & in_bounds
    return feasible, times.sum(axis=-1), s


def _record(pop: np.ndarray, feas: np.ndarray, total: np.ndarray, viol: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    best_total = np.where(feas.any(axis=1), np.where(feas, total, np.inf).min(axis=1), np.nan)
    best = rank_order(feas, total, viol)[:, 0]
    return best_total, viol.min(axis=1), pop[np.arange(pop.shape[0]), best]


def run_ga(batch: ProblemBatch, settings: GASettings, rng: np.random.Generator,
           progress: Callable[[int, int], None] | None = None) -> SearchResult:
    """The GA of paper section 3.3 (steps 1-7) on every problem of ``batch`` at once.

    ``progress(done, total)`` is called after each generation.
    """
    t0 = time.perf_counter()
    P, M, G = batch.size, settings.population, settings.generations
    lo, hi = batch.time_bounds_s
    if settings.init == "log":
        pop = np.exp(rng.uniform(np.log(lo), np.log(hi), size=(P, M, 3)))
    else:
        pop = rng.uniform(lo, hi, size=(P, M, 3))  # step 1: random in the search space
    feas, total, viol = _fitness(batch, pop)
    if settings.repair:
        pop, viol = batch.repair_by_scaling(pop, viol)
        feas, total, viol = _fitness(batch, pop)
    hist_t, hist_v, hist_x = np.empty((G + 1, P)), np.empty((G + 1, P)), np.empty((G + 1, P, 3))
    hist_t[0], hist_v[0], hist_x[0] = _record(pop, feas, total, viol)
    rows = np.arange(P)[:, None]
    n_elite = min(settings.elite, M)
    for g in range(G):
        order = rank_order(feas, total, viol)  # best first (fitness switching)
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(M)[None].repeat(P, 0), axis=1)
        # tournament selection on rank (lower is better)
        cand = rng.integers(0, M, size=(P, M, settings.tournament))
        best_of = np.argmin(rank[rows[..., None], cand], axis=2)
        winners = np.take_along_axis(cand, best_of[..., None], axis=2)[..., 0]
        parents = pop[rows, winners]
        # uniform (mask) crossover of consecutive pairs
        children = parents.copy()
        half = M // 2
        a, b = parents[:, 0:2 * half:2], parents[:, 1:2 * half:2]
        do = rng.random((P, half, 1)) < settings.crossover_rate
        mask = rng.random((P, half, 3)) < 0.5
        children[:, 0:2 * half:2] = np.where(do & mask, b, a)
        children[:, 1:2 * half:2] = np.where(do & mask, a, b)
        # mutation: one gene of an individual, multiplicative (times stay positive)
        sigma = settings.mutation_sigma * (1.0 - (1.0 - settings.final_sigma_ratio) * g / max(G - 1, 1))
        hit = rng.random((P, M)) < settings.mutation_rate
        gene = rng.integers(0, 3, size=(P, M))
        factor = np.exp(sigma * rng.standard_normal((P, M)))
        sel = np.nonzero(hit)
        children[sel[0], sel[1], gene[sel]] *= factor[sel]
        # times outside the search space (incl. the singular t <= 0) are regenerated
        bad = np.any((children < lo) | (children > hi) | ~np.isfinite(children), axis=-1)
        if np.any(bad):
            children[bad] = rng.uniform(lo, hi, size=(int(bad.sum()), 3))
        # elitism: the best individuals replace the first children
        if n_elite:
            children[:, :n_elite] = pop[rows, order[:, :n_elite]]
        pop = children
        feas, total, viol = _fitness(batch, pop)
        if settings.repair:
            pop, viol = batch.repair_by_scaling(pop, viol)
            feas, total, viol = _fitness(batch, pop)
        hist_t[g + 1], hist_v[g + 1], hist_x[g + 1] = _record(pop, feas, total, viol)
        if progress is not None:
            progress(g + 1, G)
    best = rank_order(feas, total, viol)[:, 0]
    idx = (np.arange(P), best)
    return SearchResult(pop[idx], total[idx], feas[idx], viol[idx], hist_t, hist_v, hist_x,
                        batch.n_evaluations, time.perf_counter() - t0)


def run_pso(batch: ProblemBatch, settings: PSOSettings, rng: np.random.Generator,
            progress: Callable[[int, int], None] | None = None) -> SearchResult:
    """Particle swarm optimisation (paper 5.1) with the same fitness switching as the GA."""
    t0 = time.perf_counter()
    P, N, K = batch.size, settings.particles, settings.iterations
    lo, hi = batch.time_bounds_s
    vmax = settings.v_max_fraction * (hi - lo)
    x = rng.uniform(lo, hi, size=(P, N, 3))
    v = rng.uniform(-vmax, vmax, size=(P, N, 3))
    feas, total, viol = _fitness(batch, x)
    val = np.where(feas, total, viol)
    pb_x, pb_f, pb_v = x.copy(), feas.copy(), val.copy()
    rows = np.arange(P)
    g_i = rank_order(pb_f, np.where(pb_f, pb_v, 0.0), np.where(pb_f, 0.0, pb_v))[:, 0]
    hist_t, hist_v, hist_x = np.empty((K + 1, P)), np.empty((K + 1, P)), np.empty((K + 1, P, 3))
    hist_t[0], hist_v[0], hist_x[0] = _record(x, feas, total, viol)
    for k in range(K):
        w = settings.inertia_start + (settings.inertia_end - settings.inertia_start) * k / max(K - 1, 1)
        gx = pb_x[rows, g_i][:, None, :]
        r1, r2 = rng.random((P, N, 3)), rng.random((P, N, 3))
        v = np.clip(w * v + settings.c1 * r1 * (pb_x - x) + settings.c2 * r2 * (gx - x), -vmax, vmax)
        x = x + v
        out = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        v = np.where(out, 0.0, v)  # stop at the wall
        feas, total, viol = _fitness(batch, x)
        val = np.where(feas, total, viol)
        imp = better(feas, val, pb_f, pb_v)
        pb_x = np.where(imp[..., None], x, pb_x)
        pb_f = np.where(imp, feas, pb_f)
        pb_v = np.where(imp, val, pb_v)
        g_i = rank_order(pb_f, np.where(pb_f, pb_v, 0.0), np.where(pb_f, 0.0, pb_v))[:, 0]
        bt = np.where(pb_f.any(axis=1), np.where(pb_f, pb_v, np.inf).min(axis=1), np.nan)
        hist_t[k + 1], hist_v[k + 1] = bt, viol.min(axis=1)
        hist_x[k + 1] = pb_x[rows, g_i]
        if progress is not None:
            progress(k + 1, K)
    bx = pb_x[rows, g_i]
    s = batch.required_scale(bx[:, None, :])[:, 0]
    return SearchResult(bx, bx.sum(axis=1), pb_f[rows, g_i], s, hist_t, hist_v, hist_x,
                        batch.n_evaluations, time.perf_counter() - t0)
