"""The strategy registry: every name ``simulate``, ``compare``, ``noise``, ``disturb`` and studies accept.

A strategy is a class following :class:`flexctl.sim.runner.Strategy`; it becomes
available everywhere by one registration line here (or, for code outside flexctl,
a call to :func:`register`)::

    register("my-ctrl", lambda sc: MyStrategy(sc.target.derivatives), "one-line description")

A factory receives the :class:`~flexctl.experiments.scenario.Scenario` (config,
nominal model, gains, target) and returns a fresh strategy for one run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from flexctl.errors import InputError

if TYPE_CHECKING:  # this module stays light: the CLI lists the names without loading numpy/scipy
    from flexctl.config.control import MPCConfig
    from flexctl.control.estimator import EstimatorSettings
    from flexctl.control.mpc import MPCSettings
    from flexctl.experiments.scenario import Scenario
    from flexctl.sim.runner import Strategy

__all__ = ["StrategySpec", "register", "strategy_names", "strategy_specs", "make_strategy",
           "check_strategy_names", "mpc_settings", "estimator_settings"]


@dataclass(frozen=True)
class StrategySpec:
    """A registered strategy: its name, factory and a one-line description for help texts."""

    name: str
    factory: Callable[[Scenario], Strategy]
    summary: str


_REGISTRY: dict[str, StrategySpec] = {}


def register(name: str, factory: Callable[[Scenario], Strategy], summary: str) -> None:
    """Make ``name`` available to every command; re-registering a name replaces it."""
    if not name or any(c in name for c in " ,="):
        raise ValueError(f"strategy names must be non-empty without spaces, commas or '=': {name!r}")
    _REGISTRY[name] = StrategySpec(name, factory, summary)


def strategy_names() -> tuple[str, ...]:
    """Registered names, in registration order."""
    return tuple(_REGISTRY)


def strategy_specs() -> tuple[StrategySpec, ...]:
    return tuple(_REGISTRY.values())


def check_strategy_names(names: list[str] | tuple[str, ...], where: str) -> list[str]:
    """``names`` if all registered and none repeated, else :class:`InputError` naming ``where``."""
    known = strategy_names()
    bad = [n for n in names if n not in known]
    if bad:
        raise InputError(f"{where}: unknown strategy {', '.join(map(repr, bad))}; "
                         f"expected one of {', '.join(known)}")
    dup = sorted({n for n in names if list(names).count(n) > 1})
    if dup:
        raise InputError(f"{where}: strategy {', '.join(map(repr, dup))} given more than once")
    if not names:
        raise InputError(f"{where}: expected at least one strategy")
    return list(names)


def make_strategy(name: str, sc: Scenario) -> Strategy:
    """A fresh strategy ``name`` for a run on ``sc``."""
    check_strategy_names([name], "strategy")
    return _REGISTRY[name].factory(sc)


def _vec(x, n: int):
    import numpy as np

    if x is None:
        return None
    a = np.asarray(x, dtype=float)
    return np.full(n, float(a)) if a.ndim == 0 else a.reshape(n)


def mpc_settings(cfg: MPCConfig, n: int, dt_s: float) -> MPCSettings:
    """:class:`MPCSettings` from the config section (degrees and rates converted to SI per sample)."""
    import numpy as np

    from flexctl.control.mpc import MPCSettings

    rate = _vec(cfg.rate_limit_rad_s, n)
    lo, hi = np.radians(cfg.setpoint_bounds_deg)
    return MPCSettings(np_=cfg.np_, nc=cfg.nc, q_weight=_vec(cfg.q_weight, n), r_weight=_vec(cfg.r_weight, n),
                       u_lo=np.full(n, lo), u_hi=np.full(n, hi),
                       du_max=None if rate is None else rate * dt_s, on_failure=cfg.on_failure,
                       blocking=cfg.move_blocking)


def estimator_settings(cfg: MPCConfig) -> EstimatorSettings:
    from flexctl.control.estimator import EstimatorSettings

    e = cfg.estimator
    return EstimatorSettings(e.kind, e.angle_noise_std_rad, e.velocity_noise_std_rad_s,
                             e.process_accel_std_rad_s2, e.bias_walk_std_rad)


def _pd(sc: Scenario) -> Strategy:
    from flexctl.sim.runner import PDStrategy

    return PDStrategy()


def _pd_gravity(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import GravityPDStrategy

    return GravityPDStrategy(sc.target.derivatives, sc.cfg.control.baselines.reference_timing)


def _feedforward(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import FeedforwardStrategy

    return FeedforwardStrategy(sc.target.derivatives, sc.cfg.control.baselines.reference_timing)


def _hierarchical(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import HierarchicalStrategy

    mpc = sc.cfg.control.mpc
    return HierarchicalStrategy(mpc_settings(mpc, sc.model.n, sc.settings.dt_s), estimator_settings(mpc))


def _tracking_settings(sc: Scenario, preset: dict | None = None):
    from flexctl.control.tracking import TrackingSettings

    return TrackingSettings(**{**sc.cfg.control.mpc_ff.model_dump(), **(preset or {})})


def _hierarchical_ff(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import FeedforwardMPCStrategy

    mpc = sc.cfg.control.mpc
    return FeedforwardMPCStrategy(sc.target.derivatives, mpc_settings(mpc, sc.model.n, sc.settings.dt_s),
                                  _tracking_settings(sc), sc.cfg.control.baselines.reference_timing, sc.sensor)


def _hierarchical_ff_v1(sc: Scenario) -> Strategy:
    from flexctl.control.tracking import V1_PRESET
    from flexctl.sim.strategies import FeedforwardMPCStrategy

    mpc = sc.cfg.control.mpc
    return FeedforwardMPCStrategy(sc.target.derivatives, mpc_settings(mpc, sc.model.n, sc.settings.dt_s),
                                  _tracking_settings(sc, V1_PRESET), sc.cfg.control.baselines.reference_timing,
                                  sc.sensor, "hierarchical-ff-v1")


# the built-in strategies (factories import their modules when called)
register("pd", _pd, "the paper's baseline: set point = target, no model")
register("pd-gravity", _pd_gravity, "PD + gravity compensation and a deflection-corrected set point")
register("feedforward", _feedforward, "PD + flatness-based inverse dynamics of the flexible-joint model")
register("hierarchical", _hierarchical, "MPC set points over PD (the paper's strategy)")
register("hierarchical-ff", _hierarchical_ff,
         "MPC corrections of the flatness feed-forward over PD, disturbance-augmented filter")
register("hierarchical-ff-v1", _hierarchical_ff_v1,
         "hierarchical-ff as first built: noise estimated from the signal, no delay model, no trust bound")
