"""Shared pydantic building blocks: strict models and finite, unit-named number types.

The modules that define config models do not use ``from __future__ import annotations``:
with it pydantic evaluates every field annotation from its text when a model class is
built, about an eighth of the config import on every command's start-up.
"""

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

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
]


class StrictModel(BaseModel):
    """Base of every config model: unknown keys and NaN/inf are rejected."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True,
                              frozen=True)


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
