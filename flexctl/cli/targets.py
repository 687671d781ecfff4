"""Resolve the target trajectory a config asks for (``sim.target``)."""

from __future__ import annotations

from flexctl.config.schema import FlexctlConfig
from flexctl.experiments.planning import plan_from_config, target_from_plan
from flexctl.io.planio import load_plan


def resolve_target(cfg: FlexctlConfig) -> dict:
    """Keyword arguments for :func:`flexctl.experiments.scenario.build_scenario`.

    ``times``: nothing to do (the scenario builds the 3-5-3 at the given times);
    ``plan_file``: load ``plan.json`` (relative to the config's folder);
    ``plan``: plan inline with the config's ``plan`` section.
    """
    sim = cfg.sim
    if sim is None or sim.target.kind == "times":
        return {}
    if sim.target.kind == "plan_file":
        path = cfg.base_dir / sim.target.path
        traj, data = load_plan(path)
        return {"target": traj, "target_source": {"kind": "plan_file", "path": str(path),
                                                  "method": data.get("method"), "seed": data.get("seed")}}
    traj, source = target_from_plan(plan_from_config(cfg))
    return {"target": traj, "target_source": source}
