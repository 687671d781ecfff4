"""Planning-layer schema (``plan:`` section): waypoints, limits, GA/PSO settings."""

import math
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from flexctl.config.base import JointVec, PositiveFinite, PosJointVec, StrictModel, Vec3
from flexctl.config.limits import MAX_COUNT, MAX_DURATION_S, MAX_EVALUATIONS, MAX_SEED

__all__ = ["GAConfig", "PSOConfig", "PlanConfig"]


class GAConfig(StrictModel):
    """Genetic algorithm settings. ``preset: paper`` is the paper's (100, 50, 0.8, 0.5)."""

    preset: Literal["paper", "default"] = "default"
    population: Annotated[int, Field(ge=4, le=10_000)] | None = None
    generations: Annotated[int, Field(ge=1, le=MAX_COUNT)] | None = None
    crossover_rate: Annotated[float, Field(ge=0, le=1)] | None = None
    mutation_rate: Annotated[float, Field(ge=0, le=1)] | None = None

    @model_validator(mode="after")
    def _size(self) -> "GAConfig":
        n = (self.population or 100) * (self.generations or 50)
        if n > MAX_EVALUATIONS:
            raise ValueError(f"population x generations = {n}; expected at most {MAX_EVALUATIONS} evaluations")
        return self


class PSOConfig(StrictModel):
    """Particle swarm settings (paper 5.1 defaults)."""

    particles: Annotated[int, Field(ge=2, le=10_000)] = 20
    iterations: Annotated[int, Field(ge=1, le=MAX_COUNT)] = 50
    inertia_start: PositiveFinite = 0.9
    inertia_end: PositiveFinite = 0.4
    c1: PositiveFinite = 2.0
    c2: PositiveFinite = 2.0

    @model_validator(mode="after")
    def _size(self) -> "PSOConfig":
        n = self.particles * self.iterations
        if n > MAX_EVALUATIONS:
            raise ValueError(f"particles x iterations = {n}; expected at most {MAX_EVALUATIONS} evaluations")
        return self


Waypoints6 = Annotated[list[JointVec], Field(min_length=4, max_length=4,
                                             description="Exactly four joint-space points (deg), one angle per joint")]
Waypoints3 = Annotated[list[Vec3], Field(min_length=4, max_length=4,
                                         description="Exactly four Cartesian points (mm)")]


class PlanConfig(StrictModel):
    """The time-optimal 3-5-3 planning problem (docs/planning.md)."""

    waypoints_deg: Waypoints6 | None = None
    waypoints_mm: Waypoints3 | None = None
    v_max_rad_s: PositiveFinite | PosJointVec = 1.0
    a_max_rad_s2: PositiveFinite | PosJointVec | None = None
    j_max_rad_s3: PositiveFinite | PosJointVec | None = None
    method: Literal["ga", "pso", "exact"] = "ga"
    mode: Literal["paper", "sync"] = "sync"
    time_bounds_s: Annotated[list[Annotated[float, Field(gt=0, le=MAX_DURATION_S, allow_inf_nan=False)]],
                             Field(min_length=2, max_length=2)] = [0.05, 60.0]
    seed: Annotated[int, Field(ge=0, le=MAX_SEED)] = 0
    ga: GAConfig = GAConfig()
    pso: PSOConfig = PSOConfig()

    @field_validator("waypoints_deg", "waypoints_mm", mode="before")
    @classmethod
    def _four_points(cls, value: Any) -> Any:
        # the count gets a plain-words message; each point's values are checked by the types
        if isinstance(value, (list, tuple)) and len(value) != 4:
            raise ValueError(f"exactly 4 waypoints (start, via point 1, via point 2, end), got {len(value)}")
        return value

    @field_validator("v_max_rad_s", "a_max_rad_s2", "j_max_rad_s3", mode="before")
    @classmethod
    def _finite_limit(cls, value: Any) -> Any:
        # a non-finite scalar would otherwise be reported once per member of the union
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"a positive finite limit (one for all joints, or one per joint), got {value}")
        return value

    @model_validator(mode="after")
    def _check(self) -> "PlanConfig":
        if (self.waypoints_deg is None) == (self.waypoints_mm is None):
            raise ValueError("give exactly one of waypoints_deg (4 x 6 joint angles) or "
                             "waypoints_mm (4 x 3 Cartesian points)")
        lo, hi = self.time_bounds_s
        if not lo < hi:
            raise ValueError(f"time_bounds_s must be [low, high] with low < high, got {self.time_bounds_s}")
        return self
