"""Run strategies on a scenario: the building block of simulate, compare, noise and disturb."""

from __future__ import annotations

from typing import Callable

from flexctl.experiments.scenario import Scenario
from flexctl.sim.feedback import FeedbackCorruption
from flexctl.sim.runner import PDStrategy, SimResult, Strategy, simulate

__all__ = ["make_strategy", "run_strategy", "STRATEGIES"]

STRATEGIES = ("pd", "hierarchical")


def make_strategy(name: str, sc: Scenario) -> Strategy:
    """``pd`` (set point = target) or ``hierarchical`` (MPC set points, config ``control.mpc``)."""
    if name == "pd":
        return PDStrategy()
    if name == "hierarchical":
        from flexctl.sim.strategies import HierarchicalStrategy

        return HierarchicalStrategy(sc.cfg.control.mpc)
    raise ValueError(f"unknown strategy {name!r}; expected one of {STRATEGIES}")


def run_strategy(sc: Scenario, strategy: Strategy, corruption: FeedbackCorruption | None = None,
                 progress: Callable[[int, int], None] | None = None) -> SimResult:
    """One closed-loop run of ``strategy`` on ``sc``."""
    return simulate(sc.plant, sc.gains, sc.target.evaluate, strategy, sc.settings, corruption,
                    progress=progress)
