"""Shared result type of the stochastic optimisers (GA, PSO)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["ProgressFn", "OptimiserRun", "OptimiserHistory"]

ProgressFn = Callable[[int, int], None]
"""``progress(done, total)``: called by the optimisers after every generation/iteration."""


@dataclass(frozen=True)
class OptimiserRun:
    """Outcome of one GA or PSO run over a batch of ``P`` problems.

    Attributes
    ----------
    best_times_s : ndarray, shape (P, 3)
        Best individual per problem (fitness switching).
    best_total_time_s : ndarray, shape (P,)
    best_feasible : ndarray of bool, shape (P,)
    best_required_scale : ndarray, shape (P,)
    history_best_times_s : ndarray, shape (P, n_iter + 1, 3)
        Best individual after initialisation and after every generation/iteration.
    history_best_feasible : ndarray of bool, shape (P, n_iter + 1)
    history_best_required_scale : ndarray, shape (P, n_iter + 1)
    history_n_feasible : ndarray of int, shape (P, n_iter + 1)
    n_evaluations : int
    runtime_s : float
    """

    best_times_s: np.ndarray
    best_total_time_s: np.ndarray
    best_feasible: np.ndarray
    best_required_scale: np.ndarray
    history_best_times_s: np.ndarray
    history_best_feasible: np.ndarray
    history_best_required_scale: np.ndarray
    history_n_feasible: np.ndarray
    n_evaluations: int
    runtime_s: float

    def to_dict(self) -> dict:
        return {
            "best_times_s": self.best_times_s.tolist(),
            "best_total_time_s": self.best_total_time_s.tolist(),
            "best_feasible": self.best_feasible.tolist(),
            "best_required_scale": self.best_required_scale.tolist(),
            "n_evaluations": self.n_evaluations,
            "runtime_s": self.runtime_s,
        }


class OptimiserHistory:
    """Best individual per problem after every generation / iteration."""

    def __init__(self, P: int, n: int) -> None:
        self.times = np.zeros((P, n + 1, 3))
        self.feas = np.zeros((P, n + 1), dtype=bool)
        self.scale = np.zeros((P, n + 1))
        self.nfeas = np.zeros((P, n + 1), dtype=int)

    def record(self, k: int, X: np.ndarray, s: np.ndarray, order: np.ndarray) -> None:
        P = X.shape[0]
        best = order[:, 0]
        rows = np.arange(P)
        self.times[:, k] = X[rows, best]
        self.scale[:, k] = s[rows, best]
        self.feas[:, k] = s[rows, best] <= 1.0
        self.nfeas[:, k] = np.sum(s <= 1.0, axis=1)
