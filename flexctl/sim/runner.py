"""The closed-loop runner: strategy once per sample T, PD ``pd_substeps`` times per T, plant in between.

A *strategy* maps the measured state and the target preview to a :class:`Command`
once per sample: the motor set points ``theta_set`` and, optionally, a feed-forward
torque ``tau_ff``, both held over the sample while the bottom layer applies
``tau = Kp (theta_set - theta) - Kd theta' + tau_ff`` at every PD update (plain PD:
``tau_ff = 0``, paper eq. 14). The runner owns time, the simulated plant, the PD
bottom layer and the feedback-path corruption, so a new strategy plugs in without
touching it. Strategies see only the *model* (the nominal robot of the config),
never the simulated plant, which may differ from it. The interface (:class:`Observation`,
:class:`Command`, :class:`Strategy`, :class:`PDStrategy`) is :mod:`flexctl.control.strategy`,
shared with the LeArm bench loop; :class:`StrategyContext` is the simulation's context.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexctl.control.pd import PDGains, pd_feedback_matrix, pd_torque
from flexctl.control.strategy import Command, Observation, PDStrategy, Strategy
from flexctl.core.integrator import TrapezoidWindowIntegrator
from flexctl.core.kinematics import fk
from flexctl.core.plant import FlexibleJointPlant, split_state
from flexctl.errors import SimulationError
from flexctl.sim.disturbances import RunConditions
from flexctl.sim.feedback import FeedbackCorruption, NoCorruption
from flexctl.sim.metrics import sse_metrics

__all__ = ["Observation", "Command", "StrategyContext", "Strategy", "PDStrategy", "SimSettings", "SimResult",
           "simulate", "TargetFn"]

TargetFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""Target trajectory: times (m,) s -> (q_d, qd_d, qdd_d), each (m, n), holding the end point after the end."""


@dataclass(frozen=True)
class StrategyContext:
    """Everything fixed for a run, handed to :meth:`Strategy.reset`.

    ``model`` is the controller's model of the arm (the config's nominal robot), not
    necessarily the simulated plant. ``target_q`` etc. hold the target at samples
    ``0 .. k_max + horizon_pad`` (rows), so a strategy can look ``horizon_pad``
    samples beyond the end (the target holds).
    """

    model: FlexibleJointPlant
    gains: PDGains
    dt_s: float
    pd_substeps: int
    k_max: int
    target_q: np.ndarray
    target_qd: np.ndarray
    target_qdd: np.ndarray


@dataclass(frozen=True)
class SimSettings:
    """Run settings (paper 5.2 defaults): sample T, PD updates per T, samples, divergence bound."""

    dt_s: float = 0.02
    pd_substeps: int = 30
    k_max: int = 705
    angle_bound_rad: float = 4 * np.pi
    horizon_pad: int = 200


@dataclass
class SimResult:
    """A finished run: per-sample time series and summary metrics (SI units inside).

    Arrays have one row per sample k = 0..k_max: ``t`` (K,), ``target``, ``set_points``,
    ``q``, ``theta``, ``qd``, ``thetad``, ``tau`` (K, n) where ``tau`` is the torque
    at the first PD update of the sample.
    """

    strategy: str
    t: np.ndarray
    target: np.ndarray
    set_points: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    qd: np.ndarray
    thetad: np.ndarray
    tau: np.ndarray
    terminal_mm: np.ndarray
    target_terminal_mm: np.ndarray
    metrics: dict
    wall_time_s: float
    integrator: dict
    strategy_stats: dict = field(default_factory=dict)
    corruption: dict = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        """Simulated time / wall time (> 1 is faster than real time)."""
        return float(self.t[-1] / self.wall_time_s) if self.wall_time_s > 0 else float("inf")

    def to_dict(self) -> dict:
        """The run's summary (what goes into ``summary.json``)."""
        return {
            "strategy": self.strategy,
            "samples": int(self.t.size - 1),
            "duration_s": float(self.t[-1]),
            **self.metrics,
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.realtime_factor,
            "integrator": self.integrator,
            "strategy_stats": self.strategy_stats,
            "feedback_corruption": self.corruption,
        }

    def timeseries(self) -> tuple[list[str], np.ndarray]:
        """Header and rows of ``timeseries.csv`` (see README for the columns)."""
        n = self.q.shape[1]
        header = ["t_s"]
        blocks = [self.t[:, None]]
        for name, arr, unit in (("target", self.target, "rad"), ("set", self.set_points, "rad"),
                                ("theta", self.theta, "rad"), ("q", self.q, "rad"),
                                ("thetadot", self.thetad, "rad_s"), ("qdot", self.qd, "rad_s"),
                                ("tau", self.tau, "nm")):
            header += [f"{name}{i + 1}_{unit}" for i in range(n)]
            blocks.append(arr)
        header += ["x_mm", "y_mm", "z_mm", "target_x_mm", "target_y_mm", "target_z_mm"]
        blocks += [self.terminal_mm, self.target_terminal_mm]
        return header, np.hstack(blocks)


def _check_state(s: np.ndarray, n: int, k: int, t: float, bound: float) -> None:
    q, th, qd, thd = split_state(s, n)
    for name, arr in (("q", q), ("theta", th), ("qdot", qd), ("thetadot", thd)):
        bad = ~np.isfinite(arr)
        if np.any(bad):
            j = int(np.argmax(bad)) + 1
            raise SimulationError(f"simulation diverged at sample {k} (t = {t:.3f} s): {name}{j} "
                                  "is not finite; reduce gains or the step, or check the model")
    for name, arr in (("q", q), ("theta", th)):
        over = np.abs(arr) > bound
        if np.any(over):
            j = int(np.argmax(over)) + 1
            raise SimulationError(
                f"simulation diverged at sample {k} (t = {t:.3f} s): {name}{j} = "
                f"{np.degrees(arr[j - 1]):.1f} deg exceeds the bound +-{np.degrees(bound):.0f} deg "
                "(sim.angle_bound_deg)")


def simulate(
    plant: FlexibleJointPlant,
    gains: PDGains,
    target: TargetFn,
    strategy: Strategy,
    settings: SimSettings = SimSettings(),
    corruption: FeedbackCorruption | None = None,
    s0: np.ndarray | None = None,
    progress: Callable[[int, int], None] | None = None,
    model: FlexibleJointPlant | None = None,
    conditions: RunConditions | None = None,
) -> SimResult:
    """Run the closed loop for ``settings.k_max`` samples.

    Parameters
    ----------
    plant : FlexibleJointPlant
    gains : PDGains
        The bottom layer, identical for every strategy.
    target : TargetFn
        ``q_d(t)`` and its derivatives.
    strategy : Strategy
    settings : SimSettings
    corruption : FeedbackCorruption, optional
        Noise/disturbance on the measured angles (default: none).
    s0 : ndarray, shape (4n,), optional
        Initial state; default at rest at ``q_d(0)`` with the springs at equilibrium.
    progress : callable, optional
        Called as ``progress(k, k_max)`` after each sample.
    model : FlexibleJointPlant, optional
        The strategy's model of the arm (default: ``plant`` itself, a perfect model).
    conditions : RunConditions, optional
        Physical disturbances of the plant, encoder sensing and compute delay
        (:mod:`flexctl.sim.disturbances`); default none.

    Raises
    ------
    SimulationError
        Non-finite state or an angle beyond ``settings.angle_bound_rad``; names sample and joint.
    """
    n = plant.n
    T, m, K = settings.dt_s, settings.pd_substeps, settings.k_max
    h = T / m
    corruption = corruption or NoCorruption()
    t_all = np.arange(K + 1 + settings.horizon_pad) * T
    q_d, qd_d, qdd_d = (np.asarray(a, dtype=float) for a in target(t_all))
    ctx = StrategyContext(plant if model is None else model, gains, T, m, K, q_d, qd_d, qdd_d)
    strategy.reset(ctx)
    Kx = pd_feedback_matrix(gains)
    integ = TrapezoidWindowIntegrator(plant, h, m)
    hooks = (conditions or RunConditions()).start(plant, gains, h, m)
    s = plant.equilibrium(q_d[0]) if s0 is None else np.asarray(s0, dtype=float).copy()

    states = np.empty((K + 1, 4 * n))
    sets = np.empty((K + 1, n))
    taus = np.empty((K + 1, n))
    passes = np.zeros(K, dtype=int)
    unconverged = 0
    t_sub = np.arange(m) * h
    start = time.perf_counter()
    for k in range(K + 1):
        t = k * T
        s = hooks.enter(k * m, s)  # plant events due at the sample instant
        offs = corruption.offsets(t + t_sub, n)  # (m, 2, n): (theta, q) offsets at each PD update
        obs = Observation(k, t, *hooks.measure(k * m, s, offs[0]))
        cmd = strategy.command(obs)
        sp = np.asarray(cmd.theta_set, dtype=float)
        ff = np.zeros(n) if cmd.tau_ff is None else np.asarray(cmd.tau_ff, dtype=float)
        if sp.shape != (n,) or ff.shape != (n,) or not (np.all(np.isfinite(sp)) and np.all(np.isfinite(ff))):
            raise SimulationError(f"strategy {strategy.name!r} returned an invalid command at sample {k}: "
                                  f"theta_set {sp}, tau_ff {ff}")
        states[k], sets[k] = s, sp
        sp_m, ff_m = hooks.hold.push(k, sp, ff)  # (m, n) acting at each PD update (compute delay)
        taus[k] = pd_torque(gains, obs.theta, obs.thetad, sp_m[0], ff_m[0])
        if k == K:
            break
        if hooks.plain:
            u = gains.kp * (sp_m - offs[:, 0, :]) + ff_m  # feed-forward of tau = u - Kx s
            res = integ.step(s, Kx, u, gains.torque_limit)
            s, passes[k], ok = res.states[-1], res.passes, res.converged
        else:  # sub-windows at plant events, or PD update by PD update with encoder sensing
            s, passes[k], ok = hooks.advance(k, s, sp_m, ff_m, offs)
        unconverged += int(not ok)
        _check_state(s, n, k + 1, (k + 1) * T, settings.angle_bound_rad)
        if progress is not None:
            progress(k + 1, K)
    wall = time.perf_counter() - start

    q, th, qd, thd = (a.copy() for a in split_state(states, n))
    metrics = sse_metrics(plant.model, q, th, q_d[:K + 1])
    return SimResult(
        strategy=strategy.name,
        t=t_all[:K + 1].copy(),
        target=q_d[:K + 1].copy(),
        set_points=sets,
        q=q, theta=th, qd=qd, thetad=thd, tau=taus,
        terminal_mm=fk(plant.model, q)[0] * 1e3,
        target_terminal_mm=fk(plant.model, q_d[:K + 1])[0] * 1e3,
        metrics=metrics,
        wall_time_s=wall,
        integrator={"scheme": "trapezoid-window (Picard-iterated rigid-body terms)",
                    "substep_s": h, "passes_mean": float(passes.mean()) if K else 0.0,
                    "passes_max": int(passes.max()) if K else 0, "unconverged_windows": unconverged},
        strategy_stats=strategy.stats(),
        corruption=corruption.describe() if conditions is None else
        {**corruption.describe(), "conditions": conditions.describe()},
    )
