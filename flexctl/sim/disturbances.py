"""Physical disturbances of the simulated arm, realistic sensing and compute delay (docs/control.md).

Unlike the measurement corruptions of :mod:`flexctl.sim.feedback`, these change
what happens to the arm or when a command acts:

* :class:`ExternalTorque`: a torque on the links over a time window (it enters the
  link equation as ``+tau_ext``, see :mod:`flexctl.core.plant`);
* :class:`StateStep`: the true link and/or motor angles jump at an instant;
* :class:`PayloadChange`: the point mass at the terminal point changes at an instant;
* encoder sensing (:class:`flexctl.sim.feedback.EncoderSensing`);
* a compute delay: the command computed at sample ``t_k`` acts from ``t_k + delay``.

All instants are rounded to PD updates (``h = T / pd_substeps``). The runner
splits a sample into sub-windows at the PD updates where an event changes
something, calls :meth:`RunHooks.enter` at the start of each, and integrates every
sub-window with the plant's window integrator. A run works on a private copy of
the plant, so the scenario's plant is never changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexctl.control.pd import PDGains, pd_feedback_matrix, pd_torque
from flexctl.core.dynamics import Dynamics
from flexctl.core.integrator import TrapezoidWindowIntegrator
from flexctl.core.kernels import encoder_window
from flexctl.core.perturb import add_point_mass
from flexctl.core.plant import FlexibleJointPlant
from flexctl.sim.feedback import EncoderSensing, ExactSensing

__all__ = ["ExternalTorque", "StateStep", "PayloadChange", "RunConditions", "RunHooks", "CommandHold",
           "update_index"]

ENCODER_KERNEL = True
"""Run encoder windows in :func:`flexctl.core.kernels.encoder_window`; False: the Python loop it
is tested against (bit for bit)."""


def update_index(t_s: float, h: float) -> int:
    """The PD update nearest to ``t_s`` (ties round up)."""
    return int(math.floor(t_s / h + 0.5 + 1e-9))


@dataclass(frozen=True)
class ExternalTorque:
    """``torque_nm`` (n,) on the links during [start, start + duration) (rounded to PD updates)."""

    torque_nm: np.ndarray
    start_s: float
    duration_s: float

    def updates(self, h: float) -> tuple[int, ...]:
        return update_index(self.start_s, h), update_index(self.start_s + self.duration_s, h)

    def torque_at(self, j: int, h: float) -> np.ndarray | None:
        a, b = self.updates(h)
        return self.torque_nm if a <= j < b else None

    def describe(self) -> dict:
        return {"kind": "external_torque", "torque_nm": np.asarray(self.torque_nm).tolist(),
                "start_s": self.start_s, "duration_s": self.duration_s}


@dataclass(frozen=True)
class StateStep:
    """The true state jumps at ``t_s``: ``q += link_rad``, ``theta += motor_rad`` (each (n,)); velocities kept."""

    link_rad: np.ndarray
    motor_rad: np.ndarray
    t_s: float

    def updates(self, h: float) -> tuple[int, ...]:
        return (update_index(self.t_s, h),)

    def describe(self) -> dict:
        return {"kind": "state_step", "link_rad": np.asarray(self.link_rad).tolist(),
                "motor_rad": np.asarray(self.motor_rad).tolist(), "t_s": self.t_s}


@dataclass(frozen=True)
class PayloadChange:
    """The terminal point mass changes by ``delta_kg`` at ``t_s`` (> 0 picked up, < 0 dropped)."""

    delta_kg: float
    t_s: float

    def updates(self, h: float) -> tuple[int, ...]:
        return (update_index(self.t_s, h),)

    def describe(self) -> dict:
        return {"kind": "payload", "delta_kg": self.delta_kg, "t_s": self.t_s}


@dataclass(frozen=True)
class RunConditions:
    """Everything beyond measurement corruption that a run can be subjected to.

    Attributes
    ----------
    events : tuple
        :class:`ExternalTorque`, :class:`StateStep` and :class:`PayloadChange` entries.
    encoder_counts_per_rev : int, optional
        Quantise the measured angles and differentiate them (None: exact sensing).
    compute_delay_s : float
        Delay between a sample instant and the moment its command acts (s).
    """

    events: tuple = ()
    encoder_counts_per_rev: int | None = None
    compute_delay_s: float = 0.0

    def start(self, plant: FlexibleJointPlant, gains: PDGains, h: float, m: int) -> "RunHooks":
        """The per-run hooks (with their own copy of ``plant`` when events change it)."""
        return RunHooks(self, plant, gains, h, m)

    def describe(self) -> dict:
        return {"events": [e.describe() for e in self.events],
                "sensing": ({"kind": "exact"} if self.encoder_counts_per_rev is None else
                            {"kind": "encoder", "counts_per_rev": self.encoder_counts_per_rev}),
                "compute_delay_s": self.compute_delay_s}


class CommandHold:
    """Zero-order hold of the commands with a delay of ``delay_updates`` PD updates.

    The command of sample k acts from PD update ``k m + delay_updates``; until then
    the previous one holds, and the first command holds from the start.
    """

    def __init__(self, delay_updates: int, m: int) -> None:
        self.d = int(delay_updates)
        self.m = int(m)
        self._queue: list[tuple[int, np.ndarray, np.ndarray]] = []
        self._now: tuple[np.ndarray, np.ndarray] | None = None

    def push(self, k: int, sp: np.ndarray, ff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Set points and feed-forward acting at each PD update of sample k, both (m, n)."""
        m = self.m
        if self.d == 0:
            return np.tile(sp, (m, 1)), np.tile(ff, (m, 1))
        if self._now is None:
            self._now = (sp, ff)
        self._queue.append((k * m + self.d, sp, ff))
        sps, ffs = np.empty((m, sp.size)), np.empty((m, sp.size))
        for i in range(m):
            while self._queue and self._queue[0][0] <= k * m + i:
                _, a, b = self._queue.pop(0)
                self._now = (a, b)
            sps[i], ffs[i] = self._now
        return sps, ffs


@dataclass
class RunHooks:
    """One run's disturbance state, consulted by the runner per sample and per sub-window."""

    conditions: RunConditions
    base_plant: FlexibleJointPlant
    gains: PDGains
    h: float
    m: int
    plant: FlexibleJointPlant = field(init=False)

    def __post_init__(self) -> None:
        c, n = self.conditions, self.base_plant.n
        self.plant = self.base_plant.copy() if c.events else self.base_plant
        self.sensing = (ExactSensing(n) if c.encoder_counts_per_rev is None
                        else EncoderSensing(n, c.encoder_counts_per_rev, self.h))
        self.hold = CommandHold(update_index(c.compute_delay_s, self.h), self.m)
        self._changes = sorted({j for e in c.events for j in e.updates(self.h)})
        self._dyn: dict[float, Dynamics] = {0.0: self.base_plant.dyn}
        self._Kx = pd_feedback_matrix(self.gains)
        self._integ: dict[int, TrapezoidWindowIntegrator] = {}

    @property
    def plain(self) -> bool:
        """True when the runner's single-window fast path applies (no events, exact sensing)."""
        return not self.conditions.events and self.conditions.encoder_counts_per_rev is None

    def measure(self, j: int, s: np.ndarray, off: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(q, q', theta, theta')`` measured at PD update j (see the sensing classes)."""
        return self.sensing.measure(j, s, off)

    # -- plant events ---------------------------------------------------------------------------
    def enter(self, j: int, s: np.ndarray) -> np.ndarray:
        """Configure the plant for the window starting at PD update j; apply state steps due at j."""
        if not self.conditions.events:
            return s
        n, h = self.plant.n, self.h
        tau = np.zeros(n)
        payload = 0.0
        for e in self.conditions.events:
            if isinstance(e, ExternalTorque):
                t = e.torque_at(j, h)
                if t is not None:
                    tau = tau + t
            elif isinstance(e, PayloadChange):
                if j >= e.updates(h)[0]:
                    payload += e.delta_kg
            elif isinstance(e, StateStep) and j == e.updates(h)[0]:
                s = s.copy()
                s[:n] += e.link_rad
                s[n:2 * n] += e.motor_rad
        self.plant.tau_ext = tau
        if payload not in self._dyn:
            self._dyn[payload] = Dynamics(add_point_mass(self.base_plant.dyn.model, payload))
        self.plant.dyn = self._dyn[payload]
        return s

    # -- one sample -----------------------------------------------------------------------------
    def _integrator(self, length: int) -> TrapezoidWindowIntegrator:
        if length not in self._integ:
            self._integ[length] = TrapezoidWindowIntegrator(self.plant, self.h, length)
        return self._integ[length]

    def advance(self, k: int, s: np.ndarray, sp: np.ndarray, ff: np.ndarray,
                offs: np.ndarray) -> tuple[np.ndarray, int, bool]:
        """Integrate sample k from ``s`` (the runner has called :meth:`enter` for its first update).

        Parameters
        ----------
        sp, ff : ndarray, shape (m, n)
            Set point and feed-forward acting at each PD update (:class:`CommandHold`).
        offs : ndarray, shape (m, 2, n)
            Measurement offsets (theta, q) at each PD update.

        Returns
        -------
        state, passes, converged
            The state at the next sample, Picard passes summed over sub-windows, and
            whether every sub-window converged.
        """
        m, j0, g = self.m, k * self.m, self.gains
        passes, converged = 0, True
        cuts = [j - j0 for j in self._changes if j0 < j < j0 + m]
        bounds = [0, *cuts, m]
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a:
                s = self.enter(j0 + a, s)
            if self.conditions.encoder_counts_per_rev is None:
                u = g.kp * (sp[a:b] - offs[a:b, 0, :]) + ff[a:b]
                res = self._integrator(b - a).step(s, self._Kx, u, g.torque_limit)
                s, p, ok = res.states[-1], res.passes, res.converged
            else:
                s, p, ok = self._encoder_window(j0 + a, s, sp[a:b], ff[a:b], offs[a:b])
            passes, converged = passes + p, converged and ok
        return s, passes, converged

    def _encoder_window(self, j: int, s: np.ndarray, sp: np.ndarray, ff: np.ndarray,
                        offs: np.ndarray) -> tuple[np.ndarray, int, bool]:
        """A sub-window of L updates from update j with the PD on encoder measurements.

        The torque of each update depends on the quantised measurement of its node
        (a discontinuous function of the state), so the window is integrated one PD
        update at a time with that torque held. The loop below is the reference; without
        Coulomb friction the same arithmetic runs compiled (:func:`flexctl.core.kernels.
        encoder_window`, about 10x faster, equal bit for bit: tests/test_disturbances.py).
        """
        integ = self._integrator(1)
        if ENCODER_KERNEL and not self.plant.coulomb.any():  # the same arithmetic, compiled (about 10x faster)
            return self._encoder_window_compiled(j, s, sp, ff, offs, integ)
        zero, g = np.zeros_like(self._Kx), self.gains
        passes, converged = 0, True
        for i in range(sp.shape[0]):
            _, _, th, thd = self.sensing.measure(j + i, s, offs[i])
            res = integ.step(s, zero, pd_torque(g, th, thd, sp[i], ff[i])[None, :], None)
            s, passes, converged = res.states[-1], passes + res.passes, converged and res.converged
        return s, passes, converged

    def _encoder_window_compiled(self, j: int, s: np.ndarray, sp: np.ndarray, ff: np.ndarray, offs: np.ndarray,
                                 integ: TrapezoidWindowIntegrator) -> tuple[np.ndarray, int, bool]:
        """:meth:`_encoder_window` in one compiled call (:func:`flexctl.core.kernels.encoder_window`)."""
        sensing, g, n = self.sensing, self.gains, self.plant.n
        meas = np.array(sensing.measure(j, s, offs[0]), dtype=float)  # update j as the sensing commits it
        last = np.zeros((2, 4 * n)) if integ._last is None else np.array(integ._last, dtype=float)
        limit = np.full(n, np.inf) if g.torque_limit is None else np.broadcast_to(
            np.asarray(g.torque_limit, dtype=float), (n,)).copy()
        state, passes, converged = encoder_window(
            np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(sp, dtype=float),
            np.ascontiguousarray(ff, dtype=float), np.ascontiguousarray(offs, dtype=float), meas,
            sensing.count_rad, np.ascontiguousarray(g.kp, dtype=float), np.ascontiguousarray(g.kd, dtype=float),
            limit, integ.h, *self.plant.dyn.kernel_args,
            np.ascontiguousarray(self.plant.tau_ext, dtype=float), integ._S, integ._Dm, integ._J, integ.tol,
            integ.max_passes, last, integ._last is not None)
        integ._last = last
        sensing.commit(j + sp.shape[0] - 1, meas)
        return state, int(passes), bool(converged)
