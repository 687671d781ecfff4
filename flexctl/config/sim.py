"""Simulation and robustness-case schemas (``sim:`` and ``cases:`` sections)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from flexctl.config.base import NonNegativeFinite, PositiveFinite, StrictModel
from flexctl.config.limits import MAX_DURATION_S, MAX_SEED

__all__ = ["TargetConfig", "SimConfig", "NoiseCase", "DisturbanceCase", "CasesConfig", "SweepConfig", "CompareConfig"]


class TargetConfig(StrictModel):
    """Where the joint target trajectory comes from.

    * ``times``: the 3-5-3 through ``plan`` waypoints at the given segment times;
    * ``plan_file``: a ``plan.json`` written by ``flexctl plan`` (path relative to the config);
    * ``plan``: plan inline with the ``plan`` section's settings.
    """

    kind: Literal["times", "plan_file", "plan"] = "times"
    times_s: Annotated[list[Annotated[float, Field(gt=0, le=MAX_DURATION_S, allow_inf_nan=False)]],
                      Field(min_length=3, max_length=3)] | None = None
    path: Annotated[str, Field(max_length=4096)] | None = None

    @model_validator(mode="after")
    def _check(self) -> "TargetConfig":
        if self.kind == "times" and self.times_s is None:
            raise ValueError("kind 'times' needs times_s: [t1, t2, t3] in seconds")
        if self.kind == "plan_file" and not self.path:
            raise ValueError("kind 'plan_file' needs path: the plan.json to follow")
        return self


class SimConfig(StrictModel):
    """Closed-loop simulation settings (paper 5.2)."""

    dt_s: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] = 0.02
    pd_substeps: Annotated[int, Field(ge=1, le=1000)] = 30
    k_max: Annotated[int, Field(ge=1)] | None = Field(
        None, description="Number of samples; default: the planned duration rounded up to dt_s")
    target: TargetConfig
    angle_bound_deg: Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)] = 720.0


class NoiseCase(StrictModel):
    """Case 1: uniform white noise on every measured angle, fresh at every PD update."""

    amplitude_rad: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.001
    seeds: Annotated[int, Field(ge=1, le=1000)] = 10
    seed: Annotated[int, Field(ge=0, le=MAX_SEED)] = 0


class DisturbanceCase(StrictModel):
    """Case 2: a constant offset on the measured angles for a time window."""

    amplitude_rad: float = Field(0.005, ge=-10.0, le=10.0, allow_inf_nan=False)
    start_s: Annotated[float, Field(ge=0, le=MAX_DURATION_S, allow_inf_nan=False)] = 5.0
    duration_s: Annotated[float, Field(gt=0, le=MAX_DURATION_S, allow_inf_nan=False)] = 1.0
    joints: Annotated[list[Annotated[int, Field(ge=1, le=6)]], Field(min_length=1, max_length=6)] = [1, 2, 3, 4, 5, 6]


class CasesConfig(StrictModel):
    noise: NoiseCase = NoiseCase()
    disturbance: DisturbanceCase = DisturbanceCase()


class SweepConfig(StrictModel):
    """Studies: the PD-bandwidth sweep of ``flexctl compare`` and the grid of ``flexctl sweep``."""

    w_rad_s: Annotated[list[Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)]],
                      Field(min_length=1, max_length=100)] = [15.0, 30.0, 60.0, 120.0]
    kind: Literal["pd_bandwidth"] = "pd_bandwidth"
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = Field(
        default_factory=dict,
        description="`flexctl sweep`: dotted config path -> the values it takes, e.g. "
                    "{control.pd.w_rad_s: [15, 30, 60], control.mpc.np: [10, 30]}; every combination "
                    "runs (--grid adds keys or replaces them)")


StrategyName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class CompareConfig(StrictModel):
    """Which strategies ``compare``, ``noise`` and ``disturb`` run, and the baseline of the improvements.

    Names are checked against the strategy registry when a command runs (``flexctl
    simulate --help`` lists them); the baseline is added when it is not in the list.
    """

    strategies: Annotated[list[StrategyName], Field(min_length=1, max_length=32)] = [
        "pd", "pd-gravity", "feedforward", "hierarchical", "hierarchical-ff"]
    baseline: StrategyName = "pd"
