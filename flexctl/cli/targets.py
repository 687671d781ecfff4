"""Resolve the target trajectory a config asks for (``sim.target``)."""

from __future__ import annotations

from flexctl.config.schema import FlexctlConfig
from flexctl.errors import ConfigError


def resolve_target(cfg: FlexctlConfig) -> dict:
    """Keyword arguments for :func:`flexctl.experiments.scenario.build_scenario`.

    ``times``: nothing to do (the scenario builds the 3-5-3 at the given times);
    ``plan_file``: load ``plan.json`` (relative to the config's folder);
    ``plan``: plan inline with the config's ``plan`` section.
    """
    sim = cfg.sim
    if sim is None or sim.target.kind == "times":
        return {}
    raise ConfigError(cfg.source_file or "<config>",
                      [f"sim.target.kind: {sim.target.kind!r} is not available yet"])
