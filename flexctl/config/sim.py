"""Simulation and robustness-case schemas (``sim:`` and ``cases:`` sections)."""

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from flexctl.config.base import MAX_JOINTS, NonNegativeFinite, PositiveFinite, StrictModel
from flexctl.config.limits import MAX_DURATION_S, MAX_SEED

__all__ = ["TargetConfig", "SimConfig", "NoiseCase", "DisturbanceCase", "ExternalTorqueCase", "StateStepCase",
           "PayloadCase", "EncoderCase", "ComputeDelayCase", "CasesConfig", "CaseName", "CASE_NAMES", "SweepConfig",
           "CompareConfig"]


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
    joints: Annotated[list[Annotated[int, Field(ge=1, le=MAX_JOINTS)]], Field(min_length=1, max_length=MAX_JOINTS)] = [
        1, 2, 3, 4, 5, 6]


Joints = Annotated[list[Annotated[int, Field(ge=1, le=MAX_JOINTS)]], Field(min_length=1, max_length=MAX_JOINTS)]
PerJoint = Annotated[float, Field(allow_inf_nan=False)] | Annotated[
    list[Annotated[float, Field(allow_inf_nan=False)]], Field(min_length=1, max_length=MAX_JOINTS)]


class ExternalTorqueCase(StrictModel):
    """A physical torque on the links (not a measurement error) during [start, start + duration).

    ``torque_nm`` (one value for each of ``joints``, or one value per joint of which those of
    ``joints`` act) enters the link equation ``H q'' + C q' + G = K (theta - q) + tau_ext``:
    a positive value pushes the link towards positive angles. Start and end are
    rounded to PD updates.
    """

    torque_nm: PerJoint = 10.0
    start_s: NonNegativeFinite = 5.0
    duration_s: PositiveFinite = 1.0
    joints: Joints = [1, 2, 3, 4, 5, 6]


class StateStepCase(StrictModel):
    """A step of the true arm state: link and motor angles of ``joints`` jump by ``amplitude_rad`` at ``t_s``.

    Velocities are unchanged. ``move`` selects what jumps: ``both`` (the whole joint,
    spring deflection unchanged), ``link`` or ``motor`` only. ``t_s`` is rounded to a PD update.
    """

    amplitude_rad: PerJoint = 0.005
    t_s: NonNegativeFinite = 5.0
    joints: Joints = [1, 2, 3, 4, 5, 6]
    move: Literal["both", "link", "motor"] = "both"


class PayloadCase(StrictModel):
    """The point mass at the terminal point changes by ``delta_kg`` at ``t_s`` (> 0 picked up, < 0 dropped).

    The plant's payload after the change (``plant.payload_kg + delta_kg``) must be >= 0.
    """

    delta_kg: float = Field(1.0, allow_inf_nan=False)
    t_s: NonNegativeFinite = 5.0


class EncoderCase(StrictModel):
    """Encoder quantisation of every measured angle (link and motor).

    Measured angle ``round(angle / c) * c`` with ``c = 2 pi / counts_per_rev``
    (after any noise or offset); measured velocities are backward differences of the
    quantised angles over one PD update (instead of exact velocities).
    """

    counts_per_rev: Annotated[int, Field(ge=2, le=2 ** 40)] = 4096


class ComputeDelayCase(StrictModel):
    """The set point computed from the measurement at t_k takes effect at t_k + ``delay_s``.

    Rounded to whole PD updates; the previous command holds until then (the first
    command holds from t = 0).
    """

    delay_s: NonNegativeFinite = 0.01


CaseName = Literal["noise", "disturbance", "external_torque", "state_step", "payload", "encoder",
                   "compute_delay"]
CASE_NAMES: tuple[str, ...] = CaseName.__args__


class CasesConfig(StrictModel):
    """Disturbances and sensing conditions (docs/control.md). ``apply`` lists what ``flexctl disturb`` runs.

    ``noise`` and ``disturbance`` are the paper's Case 1 and Case 2 (measurement
    noise and a measurement offset). The others are physical disturbances of the
    simulated arm (``external_torque``, ``state_step``, ``payload``) and realistic
    sensing and computing (``encoder``, ``compute_delay``); each takes effect only
    when named in ``apply`` (or by a command option), never merely by being configured.
    """

    noise: NoiseCase = NoiseCase()
    disturbance: DisturbanceCase = DisturbanceCase()
    external_torque: ExternalTorqueCase = ExternalTorqueCase()
    state_step: StateStepCase = StateStepCase()
    payload: PayloadCase = PayloadCase()
    encoder: EncoderCase = EncoderCase()
    compute_delay: ComputeDelayCase = ComputeDelayCase()
    apply: Annotated[list[CaseName], Field(min_length=1)] = ["disturbance"]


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
