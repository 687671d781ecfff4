"""The strategy registry: every strategy name of the simulation commands and of the bench.

A strategy is a class following :class:`flexctl.control.strategy.Strategy` (a
:class:`~flexctl.control.strategy.StrategyBase` subclass gets the neutral parts); it becomes
available everywhere by one registration line here (or, for code outside flexctl, a call
to :func:`register`)::

    register("my-ctrl", lambda sc, s: MyStrategy(s), "one-line description",
             bench=lambda hw, s: MyStrategy(s), settings=MySettings,
             tunables=(*PD_TUNABLES, Tunable("control.strategies.my-ctrl.gain", 0.1, 10.0, log=True)))

With ``settings`` (a :class:`flexctl.control.settings.Settings` dataclass whose fields are
made with :func:`~flexctl.control.settings.setting`) the strategy has its config section
without a change to the config schema: ``control.strategies.<name>`` for the simulation,
``hw.strategies.<name>`` for the bench, validated against those fields (bounds, defaults,
``__post_init__``) when the strategy is built and by ``flexctl check``; the factories then
receive the settings object as their second argument.

Each registration says where the strategy runs by the factories it gives: ``sim``
receives the :class:`~flexctl.experiments.scenario.Scenario` (config, nominal model,
gains, target) and returns a fresh strategy for one simulation run (``simulate``,
``compare``, ``noise``, ``disturb``, the studies and suites); ``bench`` receives the
validated ``hw:`` section (:class:`flexctl.config.hw.HwConfig`) and returns a fresh one
for a bench run (``flexctl hw run``, ``hw.strategy``). A bench factory of a layer above
this one (:mod:`flexctl.hw`) is named by its import path ``"module:function"`` and
imported when first used, so the simulation never loads the bench. One name is one
algorithm: ``hierarchical`` is the MPC that predicts the closed bottom layer and feeds
it set points, with the joint PD and the flexible-joint model in the simulation and the
servos' own loops and the servo model on the bench.

The registration also says whether the strategy is a ``baseline`` or an ``mpc`` (the
suite's "best baseline" is the best of the baselines) and which config values
``flexctl tune`` may search, with their ranges (:class:`Tunable`).
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Callable, Literal, get_args

from flexctl.errors import ConfigError, InputError

if TYPE_CHECKING:  # this module stays light: the CLI lists the names without loading numpy/scipy
    from flexctl.config.control import MPCConfig
    from flexctl.config.hw import HwConfig
    from flexctl.control.mpc import MPCSettings
    from flexctl.control.settings import EstimatorSettings
    from flexctl.control.strategy import Strategy
    from flexctl.experiments.scenario import Scenario

__all__ = ["StrategySpec", "Tunable", "PD_TUNABLES", "FAMILIES", "WHERE", "register", "strategy_spec",
           "strategy_names", "strategy_specs", "make_strategy", "make_bench_strategy", "check_strategy_names",
           "strategy_settings", "mpc_settings", "estimator_settings"]


FAMILIES = ("baseline", "mpc")
Where = Literal["sim", "bench"]
WHERE: tuple[str, ...] = get_args(Where)
"""Where a strategy can run: the simulation runner, the bench loop."""


@dataclass(frozen=True)
class Tunable:
    """A config value ``flexctl tune`` searches: dotted ``key`` (as ``--set``) within [low, high].

    ``log`` searches on a log scale; ``integer`` for whole numbers. ``when``, the dotted key of a
    boolean config value, searches it only where that value is true (a setting of an option).
    """

    key: str
    low: float
    high: float
    log: bool = False
    integer: bool = False
    when: str | None = None

    def __post_init__(self) -> None:
        if not self.low < self.high or (self.log and self.low <= 0):
            raise ValueError(f"tunable {self.key}: needs low < high (and low > 0 on a log scale)")

    def to_dict(self) -> dict:
        return {"key": self.key, "low": self.low, "high": self.high, "log": self.log, "integer": self.integer,
                "when": self.when}


PD_TUNABLES = (Tunable("control.pd.w_rad_s", 10.0, 80.0, log=True), Tunable("control.pd.zeta", 0.5, 2.0))
"""The bottom layer's bandwidth and damping: tunable for every strategy."""

BenchFactory = Callable[["HwConfig"], "Strategy"]


@dataclass(frozen=True)
class StrategySpec:
    """A registered strategy: name, factories per side, one-line description, family, tunable settings.

    ``factory`` builds it for a simulation run (None: bench only); ``bench`` for a bench
    run (a callable or a ``"module:function"`` path; None: simulation only); ``settings``
    the dataclass of its own config section (None: it has none). ``settle_mm``: the end-of-hold
    error (mm) its tuning requires on the train runs with exact sensing (None: no requirement).
    """

    name: str
    factory: Callable[[Scenario], Strategy] | None
    summary: str
    family: str = "baseline"
    tunables: tuple[Tunable, ...] = PD_TUNABLES
    bench: BenchFactory | str | None = None
    settings: type | None = None
    settle_mm: float | None = None

    @property
    def runs_on(self) -> tuple[str, ...]:
        """Where it runs, a subset of :data:`WHERE`."""
        return tuple(w for w, f in zip(WHERE, (self.factory, self.bench)) if f is not None)


_REGISTRY: dict[str, StrategySpec] = {}


def register(name: str, factory: Callable[..., Strategy] | None, summary: str, *,
             bench: BenchFactory | str | None = None, family: str = "baseline",
             tunables: tuple[Tunable, ...] = PD_TUNABLES, settings: type | None = None,
             settle_mm: float | None = None) -> None:
    """Make ``name`` available to every command where it can run; re-registering a name replaces it.

    ``factory`` builds it for the simulation and ``bench`` for the bench (either may be
    None, not both; ``bench`` may be a ``"module:function"`` path). ``family`` is
    ``baseline`` (no MPC) or ``mpc``; ``tunables`` are the settings ``flexctl tune``
    searches (default: the PD bandwidth and damping); ``settings`` the dataclass of the
    strategy's own config section (module docstring), passed to both factories. With
    ``settle_mm`` a tuning trial is ranked by its train runs with exact sensing that end the hold
    ``settle_mm`` or more off the target, after its failed runs and before its objective.
    """
    if not name or any(c in name for c in " ,=+"):
        raise ValueError(f"strategy names must be non-empty without spaces, commas, '=' or '+': {name!r}")
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    if factory is None and bench is None:
        raise ValueError(f"strategy {name!r}: give a simulation factory, a bench factory or both")
    if isinstance(bench, str) and (bench.count(":") != 1 or not all(bench.split(":"))):
        raise ValueError(f"strategy {name!r}: a bench factory path is 'module:function', got {bench!r}")
    if settings is not None and not (dataclasses.is_dataclass(settings) and hasattr(settings, "of")):
        raise ValueError(f"strategy {name!r}: settings must be a Settings dataclass, got {settings!r}")
    if settle_mm is not None and not settle_mm > 0:
        raise ValueError(f"strategy {name!r}: settle_mm must be > 0 or None, got {settle_mm!r}")
    _REGISTRY[name] = StrategySpec(name, factory, summary, family, tuple(tunables), bench, settings, settle_mm)


def strategy_spec(name: str, runs_on: Where = "sim", where: str = "strategy") -> StrategySpec:
    """The registration of ``name`` (:class:`InputError` naming ``where`` if unknown or not runnable ``runs_on``)."""
    check_strategy_names([name], where, runs_on)
    return _REGISTRY[name]


def strategy_names(runs_on: Where | None = "sim") -> tuple[str, ...]:
    """Registered names that run ``runs_on`` (None: all), in registration order."""
    return tuple(n for n, s in _REGISTRY.items() if runs_on is None or runs_on in s.runs_on)


def strategy_specs(runs_on: Where | None = "sim") -> tuple[StrategySpec, ...]:
    return tuple(_REGISTRY[n] for n in strategy_names(runs_on))


def check_strategy_names(names: list[str] | tuple[str, ...], where: str, runs_on: Where = "sim") -> list[str]:
    """``names`` if all registered for ``runs_on`` and none repeated, else :class:`InputError` naming ``where``."""
    known = strategy_names(runs_on)
    bad = [n for n in names if n not in known]
    if bad:
        other = [n for n in bad if n in _REGISTRY]
        side = {"sim": "in the simulation", "bench": "on the bench"}[runs_on]
        hint = f" ({', '.join(map(repr, other))} does not run {side})" if other else ""
        raise InputError(f"{where}: unknown strategy {', '.join(map(repr, bad))}{hint}; "
                         f"expected one of {', '.join(known)}")
    dup = sorted({n for n in names if list(names).count(n) > 1})
    if dup:
        raise InputError(f"{where}: strategy {', '.join(map(repr, dup))} given more than once")
    if not names:
        raise InputError(f"{where}: expected at least one strategy")
    return list(names)


_SECTION = {"sim": "control.strategies", "bench": "hw.strategies"}
_MODELS: dict[type, type] = {}


def strategy_settings(sections: dict[str, dict], runs_on: Where, name: str | None = None,
                      file: str | None = None):
    """Check the per-strategy config sections ``sections`` and return the settings of ``name``.

    ``sections`` is ``control.strategies`` (``runs_on="sim"``) or ``hw.strategies``
    (``"bench"``): every key must be a strategy registered with ``settings`` that runs there,
    every value valid for those settings. Returns ``name``'s settings object (its defaults
    where the section is absent), or None if ``name`` is None or has no settings.
    :class:`ConfigError` naming ``file`` and the field otherwise.
    """
    from flexctl.config.base import settings_model
    from flexctl.config.loader import validate

    where, file = _SECTION[runs_on], file or "the config"
    for key in sections:
        spec = _REGISTRY.get(key)
        if spec is None or runs_on not in spec.runs_on or spec.settings is None:
            why = ("a strategy without settings of its own" if spec is not None and runs_on in spec.runs_on else
                   f"not a strategy that runs {'in the simulation' if runs_on == 'sim' else 'on the bench'}")
            with_settings = [n for n in strategy_names(runs_on) if _REGISTRY[n].settings is not None]
            raise ConfigError(file, [f"{where}.{key}: {why}; expected one of {', '.join(with_settings) or 'none'}"])
    out = None
    for key, raw in sections.items():
        cls = _REGISTRY[key].settings
        model = _MODELS.setdefault(cls, settings_model(cls, f"{cls.__name__}Section", __name__))
        section = validate(raw, model, file, prefix=f"{where}.{key}")
        if key == name:
            out = cls.of(section)
    if out is None and name is not None and _REGISTRY[name].settings is not None:
        out = _REGISTRY[name].settings()
    return out


def make_strategy(name: str, sc: Scenario) -> Strategy:
    """A fresh strategy ``name`` for a simulation run on ``sc``."""
    spec = strategy_spec(name, "sim")
    settings = strategy_settings(sc.cfg.control.strategies, "sim", name, sc.cfg.source_file)
    return spec.factory(sc) if spec.settings is None else spec.factory(sc, settings)


def make_bench_strategy(name: str, hw: HwConfig, where: str = "strategy") -> Strategy:
    """A fresh strategy ``name`` for a bench run with the ``hw:`` section ``hw``."""
    spec = strategy_spec(name, "bench", where)
    settings = strategy_settings(hw.strategies, "bench", name)
    factory = spec.bench
    if isinstance(factory, str):
        module, attr = factory.split(":")
        factory = getattr(importlib.import_module(module), attr)
    return factory(hw) if spec.settings is None else factory(hw, settings)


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
    from flexctl.control.settings import EstimatorSettings

    return EstimatorSettings.of(cfg.estimator)


def _pd(_setup: Scenario | HwConfig) -> Strategy:
    from flexctl.control.strategy import PDStrategy

    return PDStrategy()


def _pd_gravity(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import GravityPDStrategy

    return GravityPDStrategy(sc.target.derivatives, sc.cfg.control.baselines.reference_timing)


def _feedforward(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import FeedforwardStrategy

    return FeedforwardStrategy(sc.target.derivatives, sc.cfg.control.baselines.reference_timing)


def _feedforward_i(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import FeedforwardIntegralStrategy

    b = sc.cfg.control.baselines
    return FeedforwardIntegralStrategy(sc.target.derivatives, b.reference_timing, b.integral_gain_per_s,
                                       b.integral_bound_rad)


def _torque_feedback(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import TorqueFeedbackStrategy

    b = sc.cfg.control.baselines
    return TorqueFeedbackStrategy(sc.target.derivatives, b.reference_timing, b.torque_feedback_gain)


def _hierarchical(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import HierarchicalStrategy

    mpc = sc.cfg.control.mpc
    return HierarchicalStrategy(mpc_settings(mpc, sc.model.n, sc.settings.dt_s), estimator_settings(mpc))


def _tracking_settings(sc: Scenario, preset: dict | None = None):
    from flexctl.control.settings import TrackingSettings

    return replace(TrackingSettings.of(sc.cfg.control.mpc_ff), **(preset or {}))


def _hierarchical_ff(sc: Scenario) -> Strategy:
    from flexctl.sim.strategies import FeedforwardMPCStrategy

    mpc = sc.cfg.control.mpc
    return FeedforwardMPCStrategy(sc.target.derivatives, mpc_settings(mpc, sc.model.n, sc.settings.dt_s),
                                  _tracking_settings(sc), sc.cfg.control.baselines.reference_timing, sc.sensor)


def _hierarchical_ff_v1(sc: Scenario) -> Strategy:
    from flexctl.control.settings import V1_PRESET
    from flexctl.sim.strategies import FeedforwardMPCStrategy

    mpc = sc.cfg.control.mpc
    return FeedforwardMPCStrategy(sc.target.derivatives, mpc_settings(mpc, sc.model.n, sc.settings.dt_s),
                                  _tracking_settings(sc, V1_PRESET), sc.cfg.control.baselines.reference_timing,
                                  sc.sensor, "hierarchical-ff-v1")


FF_MPC_TUNABLES = (*PD_TUNABLES, Tunable("control.mpc.r_weight", 1e-5, 1e-1, log=True),
                   Tunable("control.mpc_ff.torque_walk_std_nm", 1e-4, 1e-1, log=True),
                   Tunable("control.mpc_ff.process_accel_std_rad_s2", 5e-3, 5.0, log=True))
"""What ``flexctl tune`` searches for the hierarchies around the feed-forward."""
HFF_TUNABLES = (*FF_MPC_TUNABLES, Tunable("control.mpc_ff.speed_offset_walk_std_rad_s", 1e-6, 1e-3, log=True,
                                          when="control.mpc_ff.speed_offsets"))
"""``hierarchical-ff``'s: also the speed offsets' walk where ``speed_offsets`` is on."""

# the built-in strategies (factories import their modules when called)
register("pd", _pd, "the paper's baseline: set point = target, no model", bench=_pd)
register("pd-gravity", _pd_gravity, "PD + gravity compensation and a deflection-corrected set point")
register("feedforward", _feedforward, "PD + flatness-based inverse dynamics of the flexible-joint model")
register("feedforward-i", _feedforward_i, "feedforward + clamped integral action on the measured link error",
         tunables=(*PD_TUNABLES, Tunable("control.baselines.integral_gain_per_s", 0.1, 100.0, log=True)))
register("torque-feedback", _torque_feedback,
         "feedforward + sample-rate feedback of the measured spring torque K (theta - q)",
         tunables=(*PD_TUNABLES, Tunable("control.baselines.torque_feedback_gain", 0.0, 3.0)))
register("hierarchical", _hierarchical, "MPC set points over PD (the paper's strategy); on the bench over the servos",
         bench="flexctl.hw.setup:servo_hierarchical", family="mpc",
         tunables=(*PD_TUNABLES, Tunable("control.mpc.r_weight", 1e-5, 1e-1, log=True),
                   Tunable("control.mpc.estimator.process_accel_std_rad_s2", 5e-3, 5.0, log=True)))
register("hierarchical-ff", _hierarchical_ff,
         "MPC corrections of the flatness feed-forward over PD, disturbance-augmented filter", family="mpc",
         tunables=HFF_TUNABLES, settle_mm=0.01)
register("hierarchical-ff-v1", _hierarchical_ff_v1,
         "hierarchical-ff as first built: noise estimated from the signal, no delay model, no trust bound",
         family="mpc", tunables=FF_MPC_TUNABLES)
