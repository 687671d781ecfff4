"""The ``cases:`` section as run inputs: measurement corruption plus physical disturbances and sensing.

:func:`case_setup` turns the named cases (default ``cases.apply``, the paper's Case 2)
into a :class:`CaseSetup`: a factory of fresh measurement corruptions (the same
draws for every strategy) and the :class:`~flexctl.sim.disturbances.RunConditions`
of the run. :func:`run_case` runs strategies under it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from flexctl.config.schema import FlexctlConfig
from flexctl.config.sim import CASE_NAMES
from flexctl.control.tracking import SensorModel
from flexctl.core.perturb import per_joint
from flexctl.errors import ConfigError
from flexctl.experiments.runs import make_strategy, run_strategy
from flexctl.experiments.scenario import Scenario
from flexctl.sim.disturbances import ExternalTorque, PayloadChange, RunConditions, StateStep
from flexctl.sim.feedback import Combined, FeedbackCorruption, StepDisturbance, UniformNoise
from flexctl.sim.runner import SimResult

__all__ = ["CaseSetup", "case_setup", "with_sensor", "run_case"]


@dataclass(frozen=True)
class CaseSetup:
    """What a set of cases does to a run.

    Attributes
    ----------
    names : tuple of str
        The cases applied.
    conditions : RunConditions
        Physical disturbances, sensing and compute delay.
    noise_amplitude_rad, noise_seed : float, int, optional
        Measurement noise (Case 1) when ``noise`` is applied.
    offset : StepDisturbance, optional
        Measurement offset (Case 2) when ``disturbance`` is applied.
    """

    names: tuple[str, ...]
    conditions: RunConditions
    noise_amplitude_rad: float | None = None
    noise_seed: int | None = None
    offset: StepDisturbance | None = None

    def corruption(self) -> FeedbackCorruption | None:
        """A fresh measurement corruption (noise restarts from its seed: the same draws for every strategy)."""
        parts = []
        if self.noise_amplitude_rad is not None:
            parts.append(UniformNoise(self.noise_amplitude_rad, np.random.default_rng(self.noise_seed),
                                      self.noise_seed))
        if self.offset is not None:
            parts.append(self.offset)
        if not parts:
            return None
        return parts[0] if len(parts) == 1 else Combined(tuple(parts))

    def sensor(self, dt_s: float, pd_substeps: int) -> SensorModel:
        """The measurement these cases declare (noise, encoder, compute delay) for a loop of sample
        ``dt_s`` with ``pd_substeps`` PD updates per sample."""
        c = self.conditions
        return SensorModel.from_sensing(dt_s / pd_substeps, self.noise_amplitude_rad, c.encoder_counts_per_rev,
                                        c.compute_delay_s)

    def describe(self) -> dict:
        c = self.corruption()
        return {"cases": list(self.names), "measurement": None if c is None else c.describe(),
                **self.conditions.describe()}


def _mask(joints: Sequence[int], n: int, file: str, where: str) -> np.ndarray:
    bad = [j for j in joints if j > n]
    if bad:
        raise ConfigError(file, [f"{where}.joints: joint {bad[0]} does not exist; the robot has {n} joints"])
    m = np.zeros(n)
    m[[j - 1 for j in joints]] = 1.0
    return m


def case_setup(cfg: FlexctlConfig, names: Sequence[str] | None = None, n: int = 6,
               noise_seed: int | None = None) -> CaseSetup:
    """The run inputs of the cases ``names`` (default ``cfg.cases.apply``).

    Parameters
    ----------
    cfg : FlexctlConfig
    names : sequence of str, optional
        Case names (see :data:`flexctl.config.sim.CASE_NAMES`); several combine.
    n : int
        Joint count of the robot.
    noise_seed : int, optional
        Seed of the noise case (default ``cases.noise.seed``).

    Raises
    ------
    ConfigError
        An unknown case name, a joint beyond the robot, or a payload drop larger than
        the plant's payload; naming the field.
    """
    file = cfg.source_file or "<config>"
    names = tuple(cfg.cases.apply if names is None else names)
    unknown = [x for x in names if x not in CASE_NAMES]
    if unknown:
        raise ConfigError(file, [f"cases.apply: unknown case {unknown[0]!r}; expected one of {list(CASE_NAMES)}"])
    c = cfg.cases
    events: list = []
    offset = None
    amp = seed = None
    if "noise" in names:
        amp, seed = c.noise.amplitude_rad, c.noise.seed if noise_seed is None else noise_seed
    if "disturbance" in names:
        d = c.disturbance
        _mask(d.joints, n, file, "cases.disturbance")
        offset = StepDisturbance(d.amplitude_rad, d.start_s, d.duration_s, tuple(d.joints))
    if "external_torque" in names:
        e = c.external_torque
        tau = per_joint(e.torque_nm, n, "torque_nm") * _mask(e.joints, n, file, "cases.external_torque")
        events.append(ExternalTorque(tau, e.start_s, e.duration_s))
    if "state_step" in names:
        st = c.state_step
        step = per_joint(st.amplitude_rad, n, "amplitude_rad") * _mask(st.joints, n, file, "cases.state_step")
        events.append(StateStep(step if st.move != "motor" else np.zeros(n),
                                step if st.move != "link" else np.zeros(n), st.t_s))
    if "payload" in names:
        p = c.payload
        if cfg.plant.payload_kg + p.delta_kg < 0:
            raise ConfigError(file, [f"cases.payload.delta_kg: got {p.delta_kg}; dropping more than the "
                                     f"plant carries (plant.payload_kg = {cfg.plant.payload_kg})"])
        events.append(PayloadChange(p.delta_kg, p.t_s))
    cond = RunConditions(tuple(events),
                         c.encoder.counts_per_rev if "encoder" in names else None,
                         c.compute_delay.delay_s if "compute_delay" in names else 0.0)
    return CaseSetup(names, cond, amp, seed, offset)


def with_sensor(sc: Scenario, setup: CaseSetup) -> Scenario:
    """``sc`` with the measurement ``setup`` declares (``Scenario.sensor``), for the strategies made for it."""
    return dataclasses.replace(sc, sensor=setup.sensor(sc.settings.dt_s, sc.settings.pd_substeps))


def run_case(sc: Scenario, setup: CaseSetup, strategies: Sequence[str],
             progress: Callable[[str, int, int], None] | None = None) -> dict[str, SimResult]:
    """Run each strategy on ``sc`` under ``setup`` (fresh, identical corruption draws for each).

    The strategies are made for ``sc`` with the sensing ``setup`` declares (``Scenario.sensor``).
    """
    sc = with_sensor(sc, setup)
    out = {}
    for name in strategies:
        cb = None if progress is None else (lambda k, K, name=name: progress(name, k, K))
        out[name] = run_strategy(sc, make_strategy(name, sc), setup.corruption(), cb, setup.conditions)
    return out
