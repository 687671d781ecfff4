"""Strategies above the PD bottom layer (the runner's :class:`~flexctl.sim.runner.Strategy` protocol).

``pd`` (:class:`flexctl.sim.runner.PDStrategy`), the model-based baselines of
:mod:`.baselines` and the MPC hierarchy of :mod:`.hierarchical`. They are named
and built from a scenario by the registry in :mod:`flexctl.experiments.strategies`.
"""

from flexctl.sim.strategies.baselines import (FeedforwardIntegralStrategy, FeedforwardStrategy, GravityPDStrategy,
                                              TorqueFeedbackStrategy)
from flexctl.sim.strategies.hierarchical import HierarchicalStrategy
from flexctl.sim.strategies.tracking import FeedforwardMPCStrategy

__all__ = ["FeedforwardStrategy", "FeedforwardIntegralStrategy", "TorqueFeedbackStrategy", "GravityPDStrategy", "HierarchicalStrategy", "FeedforwardMPCStrategy"]
