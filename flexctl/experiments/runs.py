"""Run strategies on a scenario: the building block of simulate, compare, noise and disturb."""

from __future__ import annotations

from typing import Callable

from flexctl.experiments.scenario import Scenario
from flexctl.experiments.strategies import make_strategy, strategy_names
from flexctl.sim.feedback import FeedbackCorruption
from flexctl.sim.runner import SimResult, Strategy, simulate

__all__ = ["make_strategy", "strategy_names", "run_strategy"]


def run_strategy(sc: Scenario, strategy: Strategy, corruption: FeedbackCorruption | None = None,
                 progress: Callable[[int, int], None] | None = None) -> SimResult:
    """One closed-loop run of ``strategy`` on ``sc``."""
    return simulate(sc.plant, sc.gains, sc.target.evaluate, strategy, sc.settings, corruption,
                    progress=progress)
