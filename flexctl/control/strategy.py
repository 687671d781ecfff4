"""The strategy interface shared by the simulation runner and the LeArm bench loop.

A *strategy* is the layer above a bottom layer that tracks set points. Once per sample
it receives an :class:`Observation` and returns a :class:`Command`:

* in the simulation (:func:`flexctl.sim.runner.simulate`) the bottom layer is the joint
  PD, ``tau = Kp (theta_set - theta) - Kd theta' + tau_ff`` at every PD update;
* on the bench (:class:`flexctl.hw.loop.Bench`) it is each servo's own position loop,
  which takes a set point and no torque (``tau_ff`` must be None there).

Before a run the runner calls ``reset(ctx)``. Every context has ``dt_s`` (the sample
T), ``k_max`` (the last sample) and ``target_q`` (rows = samples ``0 .. k_max + pad``,
rad, the target holding after the end); the simulation's
:class:`flexctl.sim.runner.StrategyContext` adds the controller's robot model and the PD
gains, the bench's :class:`flexctl.hw.strategies.BenchContext` the servo model, the
joint limits and which joints the sensors measure. A strategy that needs only what all
contexts have (such as :class:`PDStrategy`) runs on both. Where a strategy may run is
said by its registration (:func:`flexctl.experiments.strategies.register`: a factory per
side).

The bench also logs what a strategy reports each period (``log_columns`` and
``log_values()``, e.g. its learned offsets) and ends a run early once ``finished`` is
true (its bring-up programs); :class:`StrategyBase` gives every strategy these parts
with their neutral values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Observation", "Command", "Context", "Strategy", "StrategyBase", "PDStrategy"]


@dataclass(frozen=True)
class Observation:
    """What a strategy measures at sample k (angles possibly corrupted; rad, rad/s)."""

    k: int
    t_s: float
    q: np.ndarray
    qd: np.ndarray
    theta: np.ndarray
    thetad: np.ndarray

    @property
    def state(self) -> np.ndarray:
        """Measured ``[q, theta, q', theta']`` (4n,)."""
        return np.concatenate([self.q, self.theta, self.qd, self.thetad])


@dataclass(frozen=True)
class Command:
    """What a strategy asks of the bottom layer for one sample.

    Attributes
    ----------
    theta_set : ndarray, shape (n,)
        Motor-angle set points (rad), held over the sample.
    tau_ff : ndarray, shape (n,), optional
        Feed-forward motor torque (N m) added to the PD torque at every PD update
        of the sample; None means zero.
    """

    theta_set: np.ndarray
    tau_ff: np.ndarray | None = None


class Context(Protocol):
    """What every run context offers a strategy (see the module docstring)."""

    dt_s: float
    k_max: int
    target_q: np.ndarray


class Strategy(Protocol):
    """Strategy interface: the layer above the bottom layer (an MPC, a baseline, or nothing)."""

    name: str
    log_columns: tuple[str, ...]
    """Names of the values :meth:`log_values` returns (the bench log's last columns)."""

    @property
    def finished(self) -> bool:
        """True ends a bench run before its last period (a program that has played out)."""
        ...

    def reset(self, ctx: Context) -> None:
        ...

    def command(self, obs: Observation) -> Command:
        """Set points (and optional feed-forward torque) for the coming sample."""
        ...

    def stats(self) -> dict:
        ...

    def log_values(self) -> list[float]:
        """This period's values of :attr:`log_columns` (after :meth:`command`)."""
        ...


class StrategyBase:
    """The neutral parts of :class:`Strategy`: no log columns, never finished early, no stats."""

    log_columns: tuple[str, ...] = ()

    @property
    def finished(self) -> bool:
        return False

    def log_values(self) -> list[float]:
        return []

    def stats(self) -> dict:
        return {}


class PDStrategy(StrategyBase):
    """The paper's baseline: ``theta_set(k) = q_d(kT)`` (docs/control.md).

    In the simulation the joint PD tracks it; on the bench the servos' own loops do.
    """

    name = "pd"

    def reset(self, ctx: Context) -> None:
        self._q = ctx.target_q

    def command(self, obs: Observation) -> Command:
        return Command(self._q[obs.k])
