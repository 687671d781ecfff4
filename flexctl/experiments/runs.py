"""Run strategies on a scenario: the building block of simulate, compare, noise and disturb."""

from __future__ import annotations

from typing import Callable

from flexctl.experiments.scenario import Scenario
from flexctl.experiments.strategies import make_strategy, strategy_names
from flexctl.sim.disturbances import RunConditions
from flexctl.sim.feedback import FeedbackCorruption
from flexctl.sim.runner import SimResult, Strategy, simulate

__all__ = ["make_strategy", "strategy_names", "run_strategy"]


def run_strategy(sc: Scenario, strategy: Strategy, corruption: FeedbackCorruption | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 conditions: RunConditions | None = None) -> SimResult:
    """One closed-loop run of ``strategy`` on ``sc``.

    The simulated arm is ``sc.true_plant`` (the ``plant:`` section); the strategy
    sees the nominal ``sc.plant``. ``conditions`` adds physical disturbances,
    encoder sensing or a compute delay (see :func:`flexctl.experiments.cases.run_case`).
    """
    return simulate(sc.true_plant, sc.gains, sc.target.evaluate, strategy, sc.settings, corruption,
                    progress=progress, model=sc.plant, conditions=conditions)
