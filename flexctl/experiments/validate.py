"""Every semantic check a command makes before it runs, without running it (``flexctl check``).

A config that passes :func:`check_config` is accepted by ``plan``, ``simulate``,
``compare``, ``noise``, ``disturb`` and ``hw`` (ports and hardware aside): the same
builders run here, and every registered strategy runs its first ``_PROBE_SAMPLES`` closed-loop samples so a problem that
only shows when the controllers are built (a singular mass matrix, an MPC that cannot
be set up) is reported now, with exit code 2, instead of after a long run starts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flexctl.config.schema import FlexctlConfig
from flexctl.errors import ConfigError, FlexctlError, InputError

__all__ = ["check_config"]

_PROBE_SAMPLES = 10
"""Closed-loop samples each strategy runs in :func:`check_config` (0.2 s of the paper run)."""


def _fail(cfg: FlexctlConfig, field: str, msg: str) -> ConfigError:
    return ConfigError(cfg.source_file or "<config>", [f"{field}: {msg}"])


def check_config(cfg: FlexctlConfig) -> list[str]:
    """Run the semantic checks of every section ``cfg`` has; return what was checked.

    Raises
    ------
    ConfigError, InputError
        Exit code 2, naming the field; a planning or solver failure on a config that
        validates is reported as an :class:`InputError` naming the section.
    """
    from flexctl.experiments.cases import case_setup
    from flexctl.experiments.planning import problem_from_config
    from flexctl.experiments.runs import make_strategy, run_strategy, strategy_names
    from flexctl.experiments.scenario import scenario_from_config
    from flexctl.planning.exact import exact_optimum

    done: list[str] = []
    model = cfg.robot.to_model()
    done.append(f"robot {model.name!r}: {model.n} joints, physical masses and inertia")
    if cfg.plan is not None:
        try:
            exact_optimum(problem_from_config(cfg))
        except InputError as exc:
            raise _fail(cfg, "plan", str(exc)) from None
        done.append("plan: a feasible 3-5-3 exists within time_bounds_s")
    if cfg.sim is not None:
        try:
            sc = scenario_from_config(cfg)
        except ConfigError:
            raise
        except FlexctlError as exc:
            raise _fail(cfg, "sim.target", str(exc)) from None
        short = dataclasses.replace(sc, settings=dataclasses.replace(sc.settings, k_max=min(_PROBE_SAMPLES, sc.settings.k_max)))
        for name in strategy_names():
            try:
                res = run_strategy(short, make_strategy(name, short))
            except ConfigError:
                raise
            except FlexctlError as exc:
                raise _fail(cfg, "sim" if name == "pd" else "control",
                            f"the {name} strategy fails on its first samples: {exc}") from None
            except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as exc:
                raise _fail(cfg, "robot", f"the model is numerically degenerate for the {name} strategy "
                                          f"({type(exc).__name__}: {exc}); check masses, inertias, "
                                          "gear ratios and stiffness") from None
            if not np.all(np.isfinite(res.q)):
                raise _fail(cfg, "sim", f"the {name} strategy gives non-finite joint angles at once")
        done.append(f"sim: {sc.settings.k_max} samples of {sc.settings.dt_s} s; strategies "
                    f"{', '.join(strategy_names())} start")
        setup = case_setup(cfg, None, model.n)  # what `disturb` applies: its own checks, one code path
        done.append(f"cases: {', '.join(setup.names)} (what `flexctl disturb` applies) can be set up")
        if cfg.robust.cases:  # what `flexctl robust` applies to every draw
            case_setup(cfg, list(cfg.robust.cases), model.n)
            done.append(f"robust.cases: {', '.join(cfg.robust.cases)} can be set up")
    if cfg.hw is not None:
        from flexctl.experiments.strategies import strategy_settings

        strategy_settings(cfg.hw.strategies, "bench", file=cfg.source_file)
        done.append(f"hw: {len(cfg.hw.targets)} targets within the servo and robot limits")
    return done
