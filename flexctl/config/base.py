"""Shared pydantic building blocks: strict models and finite, unit-named number types.

The modules that define config models do not use ``from __future__ import annotations``:
with it pydantic evaluates every field annotation from its text when a model class is
built, about an eighth of the config import on every command's start-up.

Every duration (a field named ``*_s``, rates such as ``*_rad_s`` aside) is bounded by
:data:`flexctl.config.limits.MAX_DURATION_S` and every scale factor (``*_scale``) by
:data:`~flexctl.config.limits.MAX_SCALE`, whatever section it is in.

Numbers and booleans are strict in every :class:`StrictModel`: ``true`` is not a number
(``sim.k_max: true`` would otherwise run one sample) and a boolean field takes only
``true`` or ``false`` (not ``1``, ``"yes"``). Other coercions of the YAML values (a
number written as text, ``1.0e4`` that YAML 1.1 reads as a string) are kept.
"""

import dataclasses
import types
import typing
from typing import Annotated, Any, Union

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from flexctl.config import limits

__all__ = [
    "StrictModel",
    "Finite",
    "PositiveFinite",
    "NonNegativeFinite",
    "Vec3",
    "Vec6",
    "PosVec6",
    "MAX_JOINTS",
    "JointVec",
    "PosJointVec",
    "NonNegJointVec",
    "settings_model",
]

_NUMBER, _BOOL = "number", "bool"
FIELD_MARK = "@field "
"""Starts a model-level message about one field (the loader puts the field into the path)."""


def _kinds(annotation: Any) -> set[str]:
    """What a field annotation holds at its top level and in its list items: numbers, booleans."""
    origin = typing.get_origin(annotation)
    if origin is Annotated:
        return _kinds(typing.get_args(annotation)[0])
    if origin in (Union, types.UnionType):
        return set().union(*(_kinds(a) for a in typing.get_args(annotation)))
    if origin in (list, tuple):
        return {f"item-{k}" for a in typing.get_args(annotation) if a is not Ellipsis for k in _kinds(a)
                if not k.startswith("item-")}
    if annotation is bool:
        return {_BOOL}
    if annotation in (int, float):
        return {_NUMBER}
    return set()


def _type_problem(value: Any, kinds: set[str], prefix: str = "") -> str | None:
    """Why ``value`` does not fit a strict number or boolean field (None when it fits or is not one)."""
    is_bool = isinstance(value, bool)
    if f"{prefix}{_NUMBER}" in kinds and f"{prefix}{_BOOL}" not in kinds and is_bool:
        return f"got {str(value).lower()} (a boolean); expected a number"
    if f"{prefix}{_BOOL}" in kinds and f"{prefix}{_NUMBER}" not in kinds and not is_bool and value is not None \
            and not isinstance(value, (list, dict)):
        return f"got {str(value)[:40]!r}; expected true or false"
    return None


_NOT_DURATIONS = ("_rad_s", "_deg_s", "_m_s", "_1_s")  # rates: per second, not seconds


def _numbers(value: Any) -> list[float]:
    """The numbers in a value and its nested lists (booleans and text are other checks' business)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [value]
    if isinstance(value, str) and len(value) < 40:  # YAML 1.1 reads 1e9 as text; pydantic makes it a number
        try:
            return [float(value)]
        except ValueError:
            return []
    if isinstance(value, list):
        return [x for v in value[:limits.MAX_LIST_ITEMS] for x in _numbers(v)]
    return []


def _bound_problem(key: str, value: Any) -> str | None:
    """A duration (a field ``*_s``) or a scale factor (``*_scale``) beyond the bounds of
    :mod:`flexctl.config.limits`, named with the value (shortened), or None."""
    if key.endswith("_s") and not key.endswith(_NOT_DURATIONS):
        bound, what = limits.MAX_DURATION_S, "a duration"
    elif key.endswith(("_rad_s", "_deg_s")):
        bound, what = limits.MAX_RATE, "a rate"
    elif key.endswith("_scale"):
        bound, what = limits.MAX_SCALE, "a scale factor"
    else:
        return None
    for x in _numbers(value):
        try:
            big = abs(x) > bound
        except OverflowError:  # an integer too large for a float
            big = True
        if big:
            return (f"got {limits.short_number(x)}; expected {what} of at most {limits.short_number(bound)} "
                    "(the bounds are listed in flexctl/config/limits.py)")
    return None


class StrictModel(BaseModel):
    """Base of every config model: unknown keys and NaN/inf are rejected; numbers and booleans are strict."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _strict_numbers_and_booleans(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        kinds = cls.__dict__.get("_flexctl_kinds")
        if kinds is None:
            kinds = {(f.alias or name): _kinds(f.annotation) for name, f in cls.model_fields.items()}
            kinds = {k: v for k, v in kinds.items() if v}
            type.__setattr__(cls, "_flexctl_kinds", kinds)
        for key, want in kinds.items():
            if key not in data:
                continue
            value = data[key]
            problem = _type_problem(value, want)
            if problem is None and isinstance(value, list):
                problem = next((p for p in (_type_problem(v, want, "item-") for v in value) if p), None)
            if problem:
                raise ValueError(f"{FIELD_MARK}{key}: {problem}")
        for key, value in data.items():
            problem = _bound_problem(key, value) if isinstance(key, str) else None
            if problem:
                raise ValueError(f"{FIELD_MARK}{key}: {problem}")
        return data


Finite = Annotated[float, Field(allow_inf_nan=False)]
PositiveFinite = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFinite = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Vec6 = Annotated[list[Finite], Field(min_length=6, max_length=6)]
PosVec6 = Annotated[list[PositiveFinite], Field(min_length=6, max_length=6)]

MAX_JOINTS = 12
"""Most joints a robot may have; per-joint lists are checked against the robot's count when loaded."""
JointVec = Annotated[list[Finite], Field(min_length=1, max_length=MAX_JOINTS)]
PosJointVec = Annotated[list[PositiveFinite], Field(min_length=1, max_length=MAX_JOINTS)]
NonNegJointVec = Annotated[list[NonNegativeFinite], Field(min_length=1, max_length=MAX_JOINTS)]


def settings_model(settings: type, name: str, module: str, doc: str | None = None) -> type[StrictModel]:
    """The config model of a settings dataclass: its fields, defaults, bounds and docs, validated strictly.

    ``settings`` is a frozen dataclass whose fields are made with
    :func:`flexctl.control.settings.setting` (the single definition of each setting); the
    model's ``model_dump()`` is the keyword set that builds it. Floats must be finite; a
    field's ``alias`` is its name in a file; the dataclass's own checks (``__post_init__``,
    e.g. one setting bounded by another) run when the model is validated. ``name`` and
    ``module`` are where the model is bound (so that it pickles, e.g. to Dask workers).
    """
    from flexctl.control.settings import alias_of, bounds_of, doc_of

    hints = typing.get_type_hints(settings)
    spec: dict[str, Any] = {}
    aliased = False
    for f in dataclasses.fields(settings):
        hint = hints[f.name]
        extra: dict[str, Any] = {"allow_inf_nan": False} if float in (hint, *typing.get_args(hint)) else {}
        alias = alias_of(f)
        if alias:
            extra["alias"], aliased = alias, True
        spec[f.name] = (hint, Field(f.default, description=doc_of(f) or None, **bounds_of(f), **extra))

    def _build(model):  # the dataclass's own checks, reported as a validation error of the section
        settings(**model.model_dump())
        return model

    base = StrictModel
    if aliased:
        base = type(f"_{name}Base", (StrictModel,), {"__module__": module,
                                                      "model_config": StrictModel.model_config
                                                      | {"populate_by_name": True}})
    model = create_model(name, __base__=base, __module__=module,
                         __validators__={"_settings_checks": model_validator(mode="after")(_build)}, **spec)
    model.__doc__ = doc or settings.__doc__
    return model
