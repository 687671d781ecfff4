"""Every controller setting is defined once and every config field reaches the domain object it sets.

The config sections ``control.mpc.estimator`` and ``control.mpc_ff`` are generated from the
settings dataclasses (:mod:`flexctl.control.settings`), as are the bench's ``hw.mpc``,
``hw.metrics``, ``hw.guard``, ``hw.calibrate`` and ``hw.identify``
(:mod:`flexctl.hw.settings`); the others (``control.pd``,
``control.mpc``, ``control.baselines``) are translated by the scenario and the strategy
registry. For each field, a value other than its default is set the way a user sets it
(``--set``), the scenario and the strategies that read the section are built through the
registry, and the objects they hold (settings, gains, horizons) must differ from those
built with the default: a field that no object picks up fails.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace
import json
import typing

import numpy as np
import pytest
from pydantic import ValidationError

from flexctl.config.control import ControlConfig, EstimatorConfig, MPCConfig, TrackingConfig
from flexctl.config.hw import BenchMPCConfig, CalibrateConfig, GuardConfig, IdentifyConfig, MetricsConfig
from flexctl.config.schema import load_config
from flexctl.control.settings import EstimatorSettings, TrackingSettings
from flexctl.experiments.scenario import build_scenario
from flexctl.experiments.strategies import make_bench_strategy, make_strategy
from flexctl.hw.settings import BenchMPCSettings, CalibrateSettings, GuardSettings, IdentifySettings, MetricsSettings
from tests.conftest import PAPER_CFG, ROOT

#: Which registered strategies read each section.
READERS = {"pd": ("pd",), "mpc": ("hierarchical", "hierarchical-ff"), "mpc.estimator": ("hierarchical",),
           "baselines": ("feedforward", "feedforward-i", "torque-feedback"), "mpc_ff": ("hierarchical-ff",)}
PAIRED = {"kp": "kd", "kd": "kp"}  # given together or not at all


def _other(info, default):
    """A valid value other than ``default`` for a field (from its annotation and bounds)."""
    ann = info.annotation
    args = typing.get_args(ann)
    if typing.get_origin(ann) is typing.Literal:
        return next(a for a in args if a != default)
    if ann is bool:
        return not default
    if isinstance(default, list):
        return [v * 0.9 for v in default]
    if default is None:  # optional per-joint vectors or optional positive numbers
        inner = [typing.get_args(a)[0] if typing.get_origin(a) is typing.Annotated else a for a in args]
        return [2.0] * 6 if any(typing.get_origin(a) is list for a in inner) else 1.0
    if isinstance(default, int) and not isinstance(default, bool):
        return default + 1
    lo = next((getattr(m, a) for m in info.metadata for a in ("gt", "ge") if getattr(m, a, None) is not None), None)
    hi = next((getattr(m, a) for m in info.metadata for a in ("lt", "le") if getattr(m, a, None) is not None), None)
    if default == 0.0:
        return 0.5 * hi if hi is not None else 0.1
    value = 1.5 * default
    if hi is not None and value >= hi:
        value = 0.5 * (default + (lo if lo is not None else 0.0))
    return value


def _fingerprint(obj, depth: int = 0):
    """What an object holds, comparable: dataclass fields, attributes and arrays, callables left out."""
    if depth > 3 or callable(obj) and not hasattr(obj, "__dict__"):
        return None
    if isinstance(obj, np.ndarray):
        return ("array", obj.shape, obj.tobytes())
    if isinstance(obj, (int, float, str, bool, type(None))):
        return obj
    if isinstance(obj, (list, tuple)):
        return tuple(_fingerprint(v, depth + 1) for v in obj)
    if isinstance(obj, dict):
        return tuple(sorted((k, _fingerprint(v, depth + 1)) for k, v in obj.items()))
    if dataclasses.is_dataclass(obj):
        return tuple((f.name, _fingerprint(getattr(obj, f.name), depth + 1)) for f in dataclasses.fields(obj))
    if hasattr(obj, "__dict__"):
        return tuple(sorted((k, _fingerprint(v, depth + 1)) for k, v in vars(obj).items()
                            if not callable(v) or hasattr(v, "__dict__")))
    return None


def _built(overrides: list[str]):
    cfg = load_config(PAPER_CFG, ["sim.k_max=20", *overrides])
    sc = build_scenario(cfg)
    return {"scenario": _fingerprint((sc.gains, sc.settings)),
            **{name: _fingerprint(make_strategy(name, sc)) for names in READERS.values() for name in names}}


def _fields():
    sections = {"pd": ControlConfig.model_fields["pd"].annotation, "mpc": MPCConfig,
                "mpc.estimator": EstimatorConfig, "baselines": ControlConfig.model_fields["baselines"].annotation,
                "mpc_ff": TrackingConfig}
    for section, model in sections.items():
        for name, info in model.model_fields.items():
            if name == "estimator":  # a section of its own
                continue
            yield pytest.param(section, info.alias or name, info, id=f"{section}.{info.alias or name}")


_DEFAULT: dict = {}


@pytest.mark.parametrize(("section", "key", "info"), list(_fields()))
def test_every_config_field_reaches_the_domain(section, key, info):
    if not _DEFAULT:
        _DEFAULT.update(_built([]))
    sets = [f"control.{section}.{key}={json.dumps(_other(info, info.default))}"]
    if key in PAIRED:  # explicit gains come as a pair
        sets = [f"control.pd.{k}={json.dumps([40.0] * 6 if k == 'kp' else [4.0] * 6)}" for k in ("kp", "kd")]
    changed = _built(sets)
    readers = ("scenario", *READERS[section])
    assert any(changed[r] != _DEFAULT[r] for r in readers), f"control.{section}.{key} reaches none of {readers}"


@pytest.mark.parametrize("info", [pytest.param(i, id=i.alias or n) for n, i in BenchMPCConfig.model_fields.items()])
def test_every_bench_mpc_field_reaches_the_bench_strategy(info):
    """``hw.mpc``: each field, set in the config, reaches the settings of the registry's bench hierarchy."""
    key = info.alias or next(n for n, i in BenchMPCConfig.model_fields.items() if i is info)
    name = next(n for n, i in BenchMPCConfig.model_fields.items() if i is info)
    value = _other(info, info.default)
    if name == "nc":  # bounded by np
        value = info.default - 1
    hw = load_config(ROOT / "configs" / "learm.yaml", [f"hw.mpc.{key}={json.dumps(value)}"]).hw
    built = make_bench_strategy("hierarchical", hw).cfg
    assert getattr(built, name) == value and built == replace(BenchMPCSettings(), **{name: value})


GENERATED = [(EstimatorSettings, EstimatorConfig), (TrackingSettings, TrackingConfig),
             (BenchMPCSettings, BenchMPCConfig), (MetricsSettings, MetricsConfig), (GuardSettings, GuardConfig),
             (CalibrateSettings, CalibrateConfig), (IdentifySettings, IdentifyConfig)]


@pytest.mark.parametrize(("settings", "model"), GENERATED, ids=[m.__name__ for _, m in GENERATED])
def test_generated_section_builds_its_settings(settings, model):
    """The config model is the settings dataclass's own fields: same names, and a dumped model builds it."""
    assert list(model.model_fields) == [f.name for f in dataclasses.fields(settings)]
    assert settings.of(model()) == settings()
    for f in dataclasses.fields(settings):  # one description, in the dataclass, shown by `flexctl schema`
        assert model.model_fields[f.name].description == f.metadata["doc"]


def test_cross_field_rules_of_a_settings_dataclass_are_config_errors():
    with pytest.raises(ValidationError, match=r"nc \(6\) must not exceed np \(5\)"):
        BenchMPCConfig(np=5, nc=6)
    with pytest.raises(ValidationError, match=r"less than or equal to 100"):
        BenchMPCConfig(np=101)


def test_generated_section_enforces_the_bounds_and_types():
    with pytest.raises(ValidationError, match="greater than 1"):
        TrackingConfig(gate_sigma=0.5)
    with pytest.raises(ValidationError, match="finite"):
        TrackingConfig(bias_cap_nm=float("inf"))
    with pytest.raises(ValidationError, match="true or false"):
        TrackingConfig(trust="yes")
    with pytest.raises(ValidationError, match="Extra inputs"):
        EstimatorConfig(angle_noise_std=1e-3)
    with pytest.raises(ValidationError, match="'kalman' or 'none'"):
        EstimatorConfig(kind="ekf")
