"""Deadband-aware landing: the last fraction of a degree of a bench move.

A hobby servo does not drive while its error is inside its deadband ``db``; leaving the
band its drive jumps to ``gain * db`` and the motor/load lag ``L`` carries the joint on
after the drive stops. A joint at rest therefore sits anywhere up to ``db`` from its
command, where it sits depends on how it came, and a command change smaller than the
band moves nothing while a slightly larger one moves the joint by much more than the
change (a step of ``db + eps`` from the band's edge lands about
``eps + sqrt(2 gain db L eps)`` further on). A linear model with an input bias cannot
describe that; this module simulates the identified servo itself (``hw identify``:
``gain = 1 / time_constant_s``, ``rate_limit_deg_s``, ``motor_lag_s``, ``deadband_deg``,
``dead_time_s``)::

    e = c + o - p,   v_drive = 0 if |e| < db else clip(gain e, +-rate),
    L v' = v_drive - v,   p' = v

with ``c`` the set point sent (reaching the servo the model's delay later), ``o`` the
joint's offset (calibration residual, gravity sag) and ``p`` the joint angle. Given a
play ``b`` between the servo's output and the link (``backlash``, from ``hw identify``'s
``backlash_deg``), ``p`` is the output and the link ``x`` moves only when one
side of the play pushes it, ``x = clip(x, p - b/2, p + b/2)``; the joint angle is then
``x`` (:class:`Landing` keeps the link as ``p`` and the output as ``m``), and the MPC's
bias carries the side of the play (its servo has none).

:class:`Landing` runs that simulation alongside the bench on the set points actually
sent, and for the sensed joints:

* **tracks** the sensors while a joint moves (``track_gain`` of the difference per
  period): over a long move the simulation drifts from the servo, and where the joint
  enters its band decides where it rests;
* **captures** a joint near the end of its move: once holding the set point sent last
  would let the simulated joint rest within ``landing_capture_deg`` of the target (and
  it is slower than ``landing_capture_speed_deg_s``), the MPC's output for that joint is
  replaced by the set point, among those a whole number of pulse steps (one microsecond)
  away, whose simulated landing is closest to the target, held from then on;
* **at rest** (the simulation slower than the rest speed, the measured joint slow over
  :data:`~flexctl.hw.strategies.REST_WINDOW` periods) re-anchors the simulation by the
  difference between the measured and the simulated angles averaged over that window
  (``o`` and ``p`` move together, so where the joint sits inside its band stays what the
  simulation predicts; a joint still creeping its last hundredths is judged already);
  after a move of its own it first takes the offset that explains where that move ends
  (how far a move from rest goes shows where the joint sat inside its band before it);
  and if the joint's predicted rest is farther than ``landing_tol_deg`` from its target
  it holds the pulse-grid set point whose simulated landing is closest;
* gives the MPC its state (angle, speed, and the offset as the input bias), so the
  plan of the next move starts where the joint really is.

A new target hands the joint back to the MPC. The accuracy this buys depends on the
identified deadband, lag and dead time; on the bench emulator after ``hw calibrate`` and
``hw identify`` every segment of five seeded runs settled within 0.1 deg (docs/hardware.md).
"""

from __future__ import annotations

import numpy as np

from flexctl.control.servo_model import ServoModel
from flexctl.core.kernels import deadband_servo

__all__ = ["simulate_servo", "Landing"]


def simulate_servo(p: np.ndarray, v: np.ndarray, c: np.ndarray, gain: np.ndarray, rate: np.ndarray,
                   lag: np.ndarray, deadband: np.ndarray, dt_s: float, steps: int,
                   still_rad_s: float | None = None, *, link: np.ndarray | None = None,
                   backlash: np.ndarray | float = 0.0) -> tuple[np.ndarray, ...]:
    """The deadband servo (module docstring) under a constant command for ``steps`` sub-steps.

    Parameters
    ----------
    p, v : ndarray (...)
        Servo output angle (rad) and speed (rad/s); any shape, broadcast with the others.
    c : ndarray (...)
        What the servo sees, offset included (rad).
    gain, rate, lag, deadband : ndarray (...)
        Position-loop gain (1/s), top speed (rad/s), motor lag (s, > 0), deadband (rad).
    dt_s : float
        Sub-step (s); semi-implicit Euler like the emulator.
    steps : int
    still_rad_s : float, optional
        Also return the number of sub-steps after which the speed stays below this.
    link : ndarray (...), optional
        The link angle (rad), within ``backlash / 2`` of ``p``; None: ``p`` (rigid).
    backlash : ndarray (...) or float
        Total play between the servo output and the link (rad): the link moves only when
        one side of it pushes (0: rigid).

    Returns
    -------
    p, v, link : ndarray
        After ``steps * dt_s`` seconds.
    moving : ndarray of int, only with ``still_rad_s``
    """
    link = p if link is None else link
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                   for x in (p, v, link, c, gain, rate, lag, deadband, backlash)))
    shape = arrays[0].shape
    p, v, x, c, gain, rate, lag, deadband, backlash = (np.ascontiguousarray(a, dtype=float).ravel().copy()
                                                       for a in arrays)
    moving = deadband_servo(p, v, x, c, gain, rate, np.minimum(1.0, dt_s / lag), deadband, 0.5 * backlash,
                            float(dt_s), int(steps), -1.0 if still_rad_s is None else float(still_rad_s))
    out = (p.reshape(shape), v.reshape(shape), x.reshape(shape))
    return out if still_rad_s is None else out + (moving.reshape(shape),)


class Landing:
    """The deadband servo simulated on the sent set points: tracked, captured, landed (module docstring).

    Parameters
    ----------
    model : ServoModel
        The identified servo (``lag_s`` > 0 and ``deadband`` > 0 on the joints it lands).
    pulse_step : ndarray (n,)
        The set-point change of one pulse step per joint (rad).
    q0 : ndarray (n,)
        Start at rest here (rad), set point ``q0`` held.
    tol_rad : float
        Joints resting within this of their target are left alone.
    rest_rad_s : float
        A simulated joint slower than this counts as landed (the end of a move's ``busy``).
    window : int
        Periods the rest comparison averages over (:meth:`at_rest`).
    search : int
        Candidates ``-search .. search`` pulse steps around the held set point.
    settle_s : float
        Simulated time a candidate gets to come to rest.
    dt_s : float
        Simulation sub-step (s).
    track_gain : float
        Share of the measured difference taken per period while a joint moves (:meth:`track`).
    track_speed_rad_s : float
        :meth:`track` acts only while the simulated joint is faster than this.
    backlash : ndarray (n,), optional
        Total play between each servo's output and its link (rad; None: the model's
        ``backlash``, which ``hw identify`` fits). The simulation then carries the servo
        output :attr:`m` beside the link :attr:`p` (the MPC's joint), starting in the
        middle of the play.
    """

    def __init__(self, model: ServoModel, pulse_step: np.ndarray, q0: np.ndarray, *, tol_rad: float,
                 rest_rad_s: float, window: int, search: int = 12, settle_s: float = 0.4, dt_s: float = 0.002,
                 track_gain: float = 0.1, track_speed_rad_s: float = np.radians(5.0),
                 backlash: np.ndarray | None = None) -> None:
        self.model = model
        T = model.period_s
        self.sub = max(1, int(round(T / dt_s)))
        self.dt = T / self.sub
        self.gain = model.gain
        self.rate = model.rate
        self.lag = np.maximum(model.lag_s, 1e-6)
        self.deadband = model.deadband
        self.active = model.deadband > 0.0  # a lag of 0 (first order) is simulated as the limit dt / lag -> 1
        self.step = np.asarray(pulse_step, dtype=float)
        self.tol = float(tol_rad)
        self.still = float(rest_rad_s)
        self.window = int(window)
        self.search = int(search)
        self.settle_steps = int(round(settle_s / self.dt))
        self.track_gain = float(track_gain)
        self.track_speed = float(track_speed_rad_s)
        n = model.n
        q0 = np.array(q0, dtype=float)
        self.p, self.v, self.o = q0.copy(), np.zeros(n), np.zeros(n)
        self.backlash = (np.asarray(model.backlash, dtype=float).copy() if backlash is None
                         else np.asarray(backlash, dtype=float).copy())
        self.m = q0.copy()  # the servo output; the link p moves when one side of the play pushes it
        self._delay = model.delay
        self._split = np.rint(model.frac * self.sub).astype(int)  # sub-steps of a period on the older set point
        self._reach = self._delay + (self._split > 0)  # periods until a set point is all the servo gets
        self._queue = [q0.copy() for _ in range(int(self._reach.max()) + 1)]  # set points sent, newest first
        self._p_hist = [q0.copy() for _ in range(self.window)]  # simulated angles of the last periods
        self.hold = np.full(n, np.nan)  # the landing set point per joint (nan: the MPC's)
        self._last = np.full((n, 4), np.nan)  # the last move from rest: predicted rest, set point held, new one,
        # and where the servo output sat in the play
        self.busy = np.zeros(n, dtype=int)  # periods the last move needs to slow below rest_rad_s (delay included)
        # load the compiled kernel now, before the run's first period (0.1-0.2 s from numba's cache)
        simulate_servo(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, self.dt, 1, still_rad_s=1.0, link=0.0, backlash=0.0)

    def _args(self, idx: np.ndarray) -> tuple:
        """The servo parameters of joints ``idx`` for :func:`simulate_servo`."""
        return self.gain[idx], self.rate[idx], self.lag[idx], self.deadband[idx], self.dt

    def _period(self, state: tuple, idx: np.ndarray, old: np.ndarray, new: np.ndarray) -> tuple:
        """One period of joints ``idx`` from ``state`` = (output, speed, link): the older set point for
        the model's fraction of it, then the newer."""
        split = self._split[idx]
        args, play = self._args(idx), self.backlash[idx]
        for k in np.unique(split):
            on = split == k
            c_old, c_new = np.where(on, old, np.nan), np.where(on, new, np.nan)
            m, v, x = state
            s1 = simulate_servo(m, v, c_old, *args, int(k), link=x, backlash=play) if k else state
            s1 = simulate_servo(s1[0], s1[1], c_new, *args, self.sub - int(k), link=s1[2], backlash=play)
            state = tuple(np.where(on, a1, a) for a1, a in zip(s1, state))
        return state

    def advance(self, u: np.ndarray) -> None:
        """One period of the simulation; ``u`` (rad) the set points sent this period."""
        self._queue = [np.array(u, dtype=float)] + self._queue[:-1]
        idx = np.arange(self.model.n)
        self.m, self.v, self.p = self._period((self.m, self.v, self.p), idx, self._sent(idx, -2), self._sent(idx, -1))

    def _sent(self, idx: np.ndarray, i: int, later: np.ndarray | None = None) -> np.ndarray:
        """The newer set point joints ``idx`` get in period ``i`` counted from the next (offset included).

        The queue's entry ``delay - 1 - i`` while that is a set point already sent, ``later``
        (offset included) after: ``i = -1`` is the period just sent's, as :meth:`advance` sees it.
        """
        top = len(self._queue) - 1
        c = np.array([self._queue[min(d - 1 - i, top)][j] if i < d else np.nan
                      for j, d in zip(idx, self._delay[idx])])
        return c + self.o[idx] if later is None else np.where(np.isnan(c), later, c + self.o[idx])

    def track(self, q: np.ndarray, measured: np.ndarray) -> None:
        """This period's measured ``q`` (rad): pull the simulated joints towards it while they move.

        By ``track_gain`` of the difference per period, on the sensed joints the
        simulation has faster than ``track_speed_rad_s``: over a long move the simulation
        drifts from the servo (timing, the model's errors), and where it enters the band
        sets where it rests. Slower, the difference is left to :meth:`at_rest`.
        """
        on = measured & self.active & (np.abs(self.v) > self.track_speed)
        pull = np.where(on, self.track_gain * (q - self.p), 0.0)
        self.p, self.m = self.p + pull, self.m + pull
        self._p_hist = self._p_hist[1:] + [self.p.copy()]

    def release(self, mask: np.ndarray) -> None:
        """Hand the joints in ``mask`` back to the MPC (a new target)."""
        self.hold = np.where(mask, np.nan, self.hold)
        self._last[mask] = np.nan

    def at_rest(self, rest: np.ndarray, q_mean: np.ndarray, target: np.ndarray, held: np.ndarray) -> np.ndarray:
        """Joints ``rest`` (nearly) at rest: re-anchor, learn from the last move, correct; return those moved.

        ``q_mean`` (n,) is the measured angle averaged over the last ``window`` periods
        (rad): the simulation moves (with its offset) by its difference from the
        simulated angles over the same periods, so a joint still creeping the last
        hundredths of a degree can be judged already. ``held`` (n,) is the set point
        the servos hold now (rad); a new one is in :attr:`hold`.
        """
        rest = rest & self.active
        innov = np.where(rest, q_mean - np.mean(self._p_hist, axis=0), 0.0)
        self.o = self.o + innov
        self.p, self.m = self.p + innov, self.m + innov
        self._p_hist = [p + innov for p in self._p_hist]
        self._explain(rest)
        self.hold = np.where(rest, held, self.hold)  # at rest the joint keeps its set point
        final = self.p.copy()
        idx = np.flatnonzero(rest)
        if idx.size:
            final[idx] = self._predict(idx, held[idx][None, :])[0][0]
        far = rest & (np.abs(target - final) > self.tol)
        new = self._choose(far, target, held, np.abs(target - final))
        self._last[new] = np.stack([final[new], held[new], self.hold[new], (self.m - self.p)[new]], axis=1)
        return new

    def capture(self, mask: np.ndarray, target: np.ndarray, held: np.ndarray, within_rad: float) -> np.ndarray:
        """Take over the joints in ``mask`` still moving towards their target, if the landing is near.

        When holding ``held`` (rad) lets the simulated joint rest within ``within_rad`` of
        its target, the set point with the closest simulated landing from the current
        (moving) state is held from now on. Returns the joints taken over.
        """
        idx = np.flatnonzero(mask & self.active & np.isnan(self.hold))
        if idx.size == 0:
            return np.zeros_like(mask)
        p_hold, _, _ = self._predict(idx, held[idx][None, :])
        near = np.zeros_like(mask)
        near[idx] = np.abs(p_hold[0] - target[idx]) < within_rad
        self.hold = np.where(near, held, self.hold)
        self._choose(near, target, held, np.full(held.shape, np.inf))
        return near

    def _predict(self, idx: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, ...]:
        """Rest angle, final speed and sub-steps in motion of joints ``idx`` under held set points ``cand`` (m, k).

        From the simulation's current state; the set points already sent reach the servo
        first (the model's delay), then each candidate is held.
        """
        c_all = cand + self.o[idx]
        state = tuple(np.broadcast_to(a[idx], c_all.shape).copy() for a in (self.m, self.v, self.p))
        for i in range(int(self._reach[idx].max())):
            state = self._period(state, idx, self._sent(idx, i - 1, c_all), self._sent(idx, i, c_all))
        _, v, p, moving = simulate_servo(*state[:2], c_all, *self._args(idx), self.settle_steps,
                                         still_rad_s=self.still, link=state[2], backlash=self.backlash[idx])
        return p, v, moving

    def _choose(self, mask: np.ndarray, target: np.ndarray, held: np.ndarray, now: np.ndarray) -> np.ndarray:
        """For the joints in ``mask``: hold the candidate set point whose simulated landing is closest to target.

        Candidates are ``held`` plus ``-search .. search`` pulse steps; only a landing
        closer than ``now`` (rad, the miss without a move) is taken. Returns the joints given a new set point.
        """
        new = np.zeros_like(mask)
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return new
        n = np.arange(-self.search, self.search + 1, dtype=float)[:, None]  # (m, 1)
        cand = held[idx] + n * self.step[idx]  # (m, joints)
        p_end, _, moving = self._predict(idx, cand)
        miss = np.abs(p_end - target[idx]) + 1e-9 * np.abs(n)  # ties: the smaller change
        best = np.argmin(miss, axis=0)
        cols = np.arange(idx.size)
        better = miss[best, cols] < now[idx]
        moved = idx[better]
        new[moved] = True
        self.hold[moved] = cand[best[better], cols[better]]
        self.busy[moved] = np.ceil(moving[best[better], cols[better]] / self.sub).astype(int) + self._reach[moved]
        return new

    def _explain(self, rest: np.ndarray, grid: int = 61) -> None:
        """After a move of its own from rest: the offset that explains where it ends.

        How far a move from rest goes shows where the joint sat inside its band before it
        (the displacement grows with how far past the band's edge the new set point
        reached): the offset is chosen on a grid over that position so that the move,
        simulated from its start, ends where the re-anchored simulation now says it ends.
        """
        done = rest & ~np.isnan(self._last[:, 0])
        for j in np.flatnonzero(done):
            p0, held, new, gap = self._last[j]
            ends = self._predict(np.array([j]), np.array([[new]]))[0][0, 0]
            db = self.deadband[j]
            o = p0 + gap - held + np.linspace(-db, db, grid)  # in-band position e0 = held + o - (p0 + gap)
            _, _, p_end = simulate_servo(np.full(grid, p0 + gap), 0.0, new + o, *self._args(np.array([j])),
                                         self.settle_steps, link=p0, backlash=self.backlash[j])
            i = int(np.argmin(np.abs(p_end - ends) + 1e-9 * np.abs(o - self.o[j])))
            self.o[j] = o[i] + (ends - p_end[i])
        self._last[done] = np.nan
