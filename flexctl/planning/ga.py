"""Genetic algorithm over the segment times (paper section 3.3, steps 1-7).

One GA run optimises a :class:`~flexctl.planning.problem.ProblemBatch` of ``P``
independent problems side by side (paper mode: one single-joint problem per joint;
synchronised mode: one problem with every joint), each with its own population, all
evaluated in one vectorised call per generation. Every random number comes from the
``numpy.random.Generator`` passed in.

Chromosome: the three segment times ``(t1, t2, t3)`` (s), within ``time_bounds_s``.

Generation loop (steps 2-7): evaluate (exact peaks, eq. 7-9 and 12) -> rank with
fitness switching (feasible by total time, eq. 11; infeasible by the required scale,
i.e. peak speed over V_max) -> keep ``elitism`` best -> tournament selection ->
crossover with probability ``crossover_rate`` per pair -> mutation with probability
``mutation_rate`` per gene -> bound handling -> next population (step 6).

Presets
-------
``paper``
    The paper's settings: population 100, 50 generations, crossover rate 0.8 with a
    random binary mask (uniform crossover), mutation rate 0.5. What the paper does not
    state is chosen as a plain real-coded GA: uniform initialisation in the bounds,
    binary tournaments, one elite, additive Gaussian mutation with a standard deviation
    of 10 % of the bound range shrinking linearly to 0 over the run, and individuals
    with a non-positive time (which would make eq. 7 singular) regenerated uniformly,
    others clipped into the bounds.
``default``
    The project's own settings, tuned to reach the exact optimum reliably: times coded
    by their logarithm, log-uniform initialisation, every child *repaired by scaling*
    (the scaling law puts it exactly on the limit boundary, so every individual is
    feasible and the search runs over the ratios ``t1:t2:t3``), blend (BLX-0.5)
    crossover, log-normal mutation whose step shrinks geometrically, tournaments of 3,
    two elites; population 40, 60 generations.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from typing import Literal

import numpy as np

from flexctl.planning.optimiser import OptimiserHistory, OptimiserRun, ProgressFn
from flexctl.planning.problem import ProblemBatch, rank_order

__all__ = ["GASettings", "GA_PRESETS", "ga_settings", "run_ga"]


@dataclass(frozen=True)
class GASettings:
    """GA settings (see the module docstring for the two presets).

    Attributes
    ----------
    preset : str
        Name of the preset these settings started from.
    population, generations : int
    crossover_rate : float
        Probability that a selected pair is recombined.
    mutation_rate : float
        Probability that a gene is mutated.
    crossover : {"mask", "blend"}
        Uniform (random binary mask) crossover, or BLX-``blend_alpha`` in log space.
    mutation : {"gaussian", "lognormal"}
        Additive Gaussian with sigma = ``mutation_scale`` x bound range (shrinking
        linearly to ``mutation_scale_end`` x range), or multiplicative log-normal with
        log-sigma shrinking geometrically from ``mutation_scale`` to ``mutation_scale_end``.
    tournament : int
        Tournament size of the selection.
    elitism : int
        Best individuals copied unchanged into the next generation.
    repair : {"none", "scale"}
        ``scale``: every individual is rescaled onto the limit boundary (Lamarckian).
    init : {"uniform", "loguniform"}
    out_of_bounds : {"regenerate", "clip"}
        What happens to a child with a non-positive time (``regenerate``: the paper's
        rule) or outside the bounds (always clipped).
    """

    preset: str = "default"
    population: int = 40
    generations: int = 60
    crossover_rate: float = 0.9
    mutation_rate: float = 0.3
    crossover: Literal["mask", "blend"] = "blend"
    blend_alpha: float = 0.5
    mutation: Literal["gaussian", "lognormal"] = "lognormal"
    mutation_scale: float = 0.3
    mutation_scale_end: float = 1e-4
    tournament: int = 3
    elitism: int = 2
    repair: Literal["none", "scale"] = "scale"
    init: Literal["uniform", "loguniform"] = "loguniform"
    out_of_bounds: Literal["regenerate", "clip"] = "clip"

    def __post_init__(self) -> None:
        if self.population < 4:
            raise ValueError(f"population must be >= 4, got {self.population}")
        if self.generations < 1:
            raise ValueError(f"generations must be >= 1, got {self.generations}")
        if not (0 <= self.crossover_rate <= 1 and 0 <= self.mutation_rate <= 1):
            raise ValueError("crossover_rate and mutation_rate must be in [0, 1]")
        if not 0 <= self.elitism < self.population:
            raise ValueError(f"elitism must be in [0, population), got {self.elitism}")
        if self.tournament < 1:
            raise ValueError(f"tournament must be >= 1, got {self.tournament}")

    def to_dict(self) -> dict:
        return asdict(self)


GA_PRESETS: dict[str, GASettings] = {
    "paper": GASettings(
        preset="paper", population=100, generations=50, crossover_rate=0.8, mutation_rate=0.5,
        crossover="mask", mutation="gaussian", mutation_scale=0.1, mutation_scale_end=0.0,
        tournament=2, elitism=1, repair="none", init="uniform", out_of_bounds="regenerate"),
    "default": GASettings(),
}


def ga_settings(preset: str = "default", **overrides: object) -> GASettings:
    """The named preset with ``overrides`` (None values ignored) applied."""
    if preset not in GA_PRESETS:
        raise ValueError(f"unknown GA preset {preset!r}; expected one of {sorted(GA_PRESETS)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return replace(GA_PRESETS[preset], **changes)


def _rank(X: np.ndarray, s: np.ndarray) -> np.ndarray:
    feasible = s <= 1.0
    total = np.sum(X, axis=-1)
    return rank_order(feasible, total, s)


def _evaluate(batch: ProblemBatch, X: np.ndarray, repair: str) -> tuple[np.ndarray, np.ndarray]:
    s = batch.required_scale(X)
    if repair == "scale":
        X, s = batch.repair_by_scaling(X, s)
    return X, s


def run_ga(batch: ProblemBatch, settings: GASettings, rng: np.random.Generator,
           progress: ProgressFn | None = None) -> OptimiserRun:
    """Run the GA on every problem of ``batch`` (paper 3.3, steps 1-7).

    Parameters
    ----------
    batch : ProblemBatch
        ``P`` problems optimised side by side.
    settings : GASettings
    rng : numpy.random.Generator
        The only source of randomness.
    progress : callable (done, total), optional
        Called after every generation.

    Returns
    -------
    OptimiserRun
    """
    t0 = time.perf_counter()
    n0 = batch.n_evaluations
    P, M, G = batch.size, settings.population, settings.generations
    lo, hi = batch.time_bounds_s
    llo, lhi = np.log(lo), np.log(hi)

    def random_times(shape: tuple[int, ...]) -> np.ndarray:
        if settings.init == "loguniform":
            return np.exp(rng.uniform(llo, lhi, size=shape))
        return rng.uniform(lo, hi, size=shape)

    # step 1: initial population
    X = random_times((P, M, 3))
    X, s = _evaluate(batch, X, settings.repair)
    order = _rank(X, s)
    hist = OptimiserHistory(P, G)
    hist.record(0, X, s, order)
    rows = np.arange(P)[:, None]
    E = settings.elitism
    n_children = M - E
    n_pairs = (n_children + 1) // 2
    for g in range(1, G + 1):
        frac = (g - 1) / max(G - 1, 1)
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(M)[None, :].repeat(P, 0), axis=1)
        # step 5: selection (tournaments on rank: lower is better)
        cand = rng.integers(0, M, size=(P, 2 * n_pairs, settings.tournament))
        win = np.take_along_axis(cand, np.argmin(rank[rows[..., None], cand], axis=-1)[..., None],
                                 axis=-1)[..., 0]
        parents = X[rows, win]                                          # (P, 2 n_pairs, 3)
        A, B = parents[:, 0::2], parents[:, 1::2]
        # crossover
        do_x = rng.random((P, n_pairs, 1)) < settings.crossover_rate
        if settings.crossover == "mask":
            mask = rng.random((P, n_pairs, 3)) < 0.5
            C1 = np.where(do_x & mask, B, A)
            C2 = np.where(do_x & mask, A, B)
        else:
            la, lb = np.log(A), np.log(B)
            lmin, lmax = np.minimum(la, lb), np.maximum(la, lb)
            d = lmax - lmin
            a = settings.blend_alpha
            u1 = rng.uniform(-a, 1 + a, size=(P, n_pairs, 3))
            u2 = rng.uniform(-a, 1 + a, size=(P, n_pairs, 3))
            C1 = np.where(do_x, np.exp(lmin + u1 * d), A)
            C2 = np.where(do_x, np.exp(lmin + u2 * d), B)
        children = np.concatenate([C1, C2], axis=1)[:, :n_children]
        # mutation
        mut = rng.random(children.shape) < settings.mutation_rate
        z = rng.standard_normal(children.shape)
        if settings.mutation == "gaussian":
            sigma = (settings.mutation_scale
                     + (settings.mutation_scale_end - settings.mutation_scale) * frac) * (hi - lo)
            children = np.where(mut, children + sigma * z, children)
        else:
            s0, s1 = settings.mutation_scale, max(settings.mutation_scale_end, 1e-300)
            sigma = s0 * (s1 / s0) ** frac
            children = np.where(mut, children * np.exp(sigma * z), children)
        # bounds: regenerate singular (non-positive / non-finite) individuals, clip the rest
        bad = np.any(~np.isfinite(children) | (children <= 0.0), axis=-1)
        if np.any(bad):
            if settings.out_of_bounds == "regenerate":
                children[bad] = random_times((int(np.sum(bad)), 3))
            else:
                children[bad] = np.where(np.isfinite(children[bad]) & (children[bad] > 0),
                                         children[bad], lo)
        children = np.clip(children, lo, hi)
        children, s_c = _evaluate(batch, children, settings.repair)
        # step 6: next population = elites + children
        elite = order[:, :E]
        X = np.concatenate([X[rows, elite], children], axis=1)
        s = np.concatenate([s[rows, elite], s_c], axis=1)
        order = _rank(X, s)
        hist.record(g, X, s, order)
        if progress is not None:
            progress(g, G)
    best = order[:, 0]
    r1 = np.arange(P)
    bt = X[r1, best]
    bs = s[r1, best]
    return OptimiserRun(best_times_s=bt, best_total_time_s=np.sum(bt, axis=-1),
                        best_feasible=bs <= 1.0, best_required_scale=bs,
                        history_best_times_s=hist.times, history_best_feasible=hist.feas,
                        history_best_required_scale=hist.scale, history_n_feasible=hist.nfeas,
                        n_evaluations=batch.n_evaluations - n0,
                        runtime_s=time.perf_counter() - t0)
