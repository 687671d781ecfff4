"""Bench strategies: what set point each joint's servo gets every period.

Which strategies run on the bench is said by the one strategy registry
(:mod:`flexctl.experiments.strategies`, ``strategy_names("bench")``); they follow the
strategy interface of the simulation (:mod:`flexctl.control.strategy`):
``reset(ctx)`` with a :class:`BenchContext`, then once per period ``command(obs) ->
Command`` with a :class:`BenchObservation`. The bottom layer is each servo's own position
loop, which takes set points only (``Command.tau_ff`` stays None).

``pd``
    The simulation's :class:`flexctl.control.strategy.PDStrategy` itself: the target
    goes straight to the servos (docs/control.md: ``theta_set = q_d``). The sensors are
    logged but not fed back.

``hierarchical``
    The paper's hierarchy on the servos (:class:`ServoHierarchicalStrategy`, the bench
    factory :func:`flexctl.hw.setup.servo_hierarchical` of the registry's ``hierarchical``): the
    simulation's MPC class, :class:`flexctl.control.mpc.SetpointMPC`, predicting with
    the servo model (:class:`flexctl.control.servo_model.ServoModel`: first-order lag,
    input bias as a constant state) instead of the arm's closed loop. Cost over ``np``
    steps, per joint::

        sum_m  q (x(m) - r)^2  +  s (x(m) - x(m-1))^2      +  sum_{m<nc} R (u(m) - u(m-1))^2

    subject to the joint limits on ``u`` and the model's rate limit on the predicted
    motion ``|x(m) - x(m-1)| <= rate T`` (the MPC's output-move options ``dy_weight = s``
    and ``dy_max = rate T``: linear constraints, so the linear model stays valid; the
    target is held over the horizon). The speed term ``s`` makes the plan decelerate
    before the target: the servo's unmodelled inertia then has little speed left to
    overshoot with. With an identified servo (lag or dead time) and ``drive_limit`` (the
    default) the plan also keeps each servo's drive inside its rate limit,
    ``|u_in(m) + b - x(m)| <= rate / gain`` with ``u_in`` the set point the servo gets in
    period ``m`` (:meth:`ServoModel.drive_limit`, the MPC's ``mixed`` limits): the model's
    drive ``gain * error`` is not clipped at the rate limit, so without it a set point far
    ahead of a servo that rings on its own planned a braking the saturated servo could not
    follow. The estimator (:class:`BiasEstimator`) runs the model open loop on
    the set points actually sent and learns the input bias ``b`` (``x+ = a x + (1-a)(u +
    b)``) from the sensors while the model is at rest, which removes calibration error
    and gravity sag (offset-free tracking); during motion the measurement differs from
    the first-order model mainly by the unmodelled lag, not by a bias. Two refinements
    for servos with a deadband (both off unless configured): with
    ``bias_rest_measured_deg_s`` the bias also waits until the *measured* joint has
    stopped (its speed over :data:`REST_WINDOW` periods), so it does not wind up while the
    servo, late behind the model, is still creeping into place; and when the target
    changes the bias restarts from its persistent part ``b_slow += bias_carry * (bias -
    b_slow)`` (``bias_carry`` 1 keeps it all): what the deadband left at the last rest
    depends on the way the joint came, and the next move usually comes from the other
    side. With a servo model from ``hw identify`` (motor lag, dead time: the MPC then
    predicts with the identified servo, :mod:`flexctl.control.servo_model`) and ``rest_step``
    off, the identified deadband also re-signs its share of the bias at each new target, ``b += (s_last -
    s_new) deadband`` with ``s`` the way the joint comes (+1 up, -1 down): a servo stops up
    to a deadband short of its command on the side it came from.

    With an identified servo model (not first order) and ``rest_step`` (the default) the
    bias is learned in *rest steps* instead of the per-period gain and the re-signing: a
    servo at rest inside its deadband does not answer command changes smaller than the
    band, so a small-gain integrator needs most of a hold to push it through, and a bias
    learned while the joint still moves (the model at rest, the servo late behind it)
    takes the transient for an offset. So the bias is updated only when the model is
    slower than ``rest_step_model_deg_s`` and the measured joint (over
    :data:`REST_WINDOW` periods, once the window holds measurements only) slower than
    ``rest_step_measured_deg_s``; it then takes
    the whole averaged innovation at once (if above ``rest_step_tol_deg``) and waits for
    the servo to answer (the model's delay, ``rest_step_wait`` times its lag plus time
    constant, and a rest window) before the next step. The way-dependent share is learned
    by the steps themselves: on the emulator a joint that came from below often stops
    *above* its command (it coasts through the band), so a fixed re-signing by the
    deadband has the wrong size and even sign there.

    With an identified servo model that has a deadband (a lag or not), and
    ``landing`` (the default), the sensed joints are landed instead
    (:mod:`flexctl.hw.landing`): a simulation of the deadband servo itself follows the
    sensors, gives the MPC its state, takes each joint over near the end of its move with
    the pulse-grid set point that lands it closest to the target, and corrects from rest
    in whole pulse steps; the rest steps then serve the joints without a deadband only.
    A failed solve continues the previous plan (its next move, then the target) and is
    counted (never a silent guess).

    With an identified servo model (lag or dead time) the set point is also boxed along
    the segment's path (:class:`SetpointPath`, ``path_margin_deg`` / ``path_back_deg``):
    with a dead time the MPC's cheap set point otherwise rang at the Nyquist rate by tens
    of degrees (docs/hardware.md); the box rules that out whatever the servo.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from flexctl.control.estimator import Estimator
from flexctl.control.mpc import MPCSettings, SetpointMPC
from flexctl.control.servo_model import ServoModel
from flexctl.control.strategy import Command, Observation, StrategyBase
from flexctl.hw.landing import Landing
from flexctl.hw.settings import BenchMPCSettings

__all__ = ["BenchContext", "BenchObservation", "BiasEstimator", "ServoHierarchicalStrategy",
           "REST_WINDOW"]

#: Periods over which the measured joint speed is taken for ``bias_rest_measured_deg_s``.
REST_WINDOW = 5


@dataclass(frozen=True)
class BenchContext:
    """What a bench run gives its strategy at :meth:`reset` (the bench's ``StrategyContext``).

    Attributes
    ----------
    dt_s : float
        The bench period T (s).
    k_max : int
        The last period of the run.
    target_q : ndarray (k_max + 1 + pad, 6)
        Target of every period (rad, within the joint limits), holding after the end.
    q0 : ndarray (6,)
        Joint estimate at the start (rad).
    servo : ServoModel
        The controller's servo model (``hw.servo_model``).
    lower, upper : ndarray (6,)
        Joint limits (rad) the set points are clamped to.
    measured : ndarray (6,) bool
        Joints whose angle the sensors measure.
    pulse_step : ndarray (6,), optional
        The set-point change of one pulse microsecond per joint (rad); None if unknown.
    """

    dt_s: float
    k_max: int
    target_q: np.ndarray
    q0: np.ndarray
    servo: ServoModel
    lower: np.ndarray
    upper: np.ndarray
    measured: np.ndarray
    pulse_step: np.ndarray | None = None


@dataclass(frozen=True)
class BenchObservation(Observation):
    """The bench's observation at period k (rad, rad/s).

    ``q`` is the joint estimate (:class:`flexctl.hw.sensor_chain.SensorChain`: sensed
    joints from the sensors, the others from the servo model), ``qd`` its change over the
    last period divided by T. A servo has no elastic element between its motor and the
    joint that the bench could sense, so ``theta``/``thetad`` equal ``q``/``qd``.
    ``measured`` (6,) bool marks the sensed joints; ``applied`` (6,) holds the set points
    the servos actually received last period (after the limits, whole-microsecond pulses
    and the serial budget; at k = 0 the start estimate).
    """

    measured: np.ndarray
    applied: np.ndarray


class BiasEstimator(Estimator):
    """The hierarchical bench strategy's estimator: servo model open loop plus an input bias.

    :meth:`correct` takes the period's joint estimate ``q`` (6,) (rad, sensed joints from
    the sensors, the rest the model's) and returns the MPC state (:meth:`ServoModel.state`);
    :meth:`predict` runs the model across the period under the set points actually sent;
    :meth:`retarget` is told each period's target before :meth:`correct`.

    Parameters
    ----------
    model : ServoModel
    cfg : BenchMPCSettings
        ``bias_*`` settings (module docstring).
    q0 : ndarray (6,)
        Start at rest here (rad) with no bias.
    measured : ndarray (6,) of bool
        The sensed joints; only they learn a bias.
    """

    def __init__(self, model: ServoModel, cfg: BenchMPCSettings, q0: np.ndarray, measured: np.ndarray) -> None:
        self.model = model
        self.cfg = cfg
        self.measured = np.asarray(measured, dtype=bool).reshape(model.n)
        self.z = model.initial(q0)
        self._x_prev = model.position(self.z).copy()
        self.bias = np.zeros(model.n)
        self._bias_slow = np.zeros(model.n)
        self._target: np.ndarray | None = None
        self._q_hist = [self._x_prev.copy()] * (REST_WINDOW + 1)
        self._x_hist = list(self._q_hist)  # the model's angles over the same periods
        self._way = np.zeros(model.n)  # the way each joint came last (+1 up, -1 down, 0 unknown)
        self._rest_step = cfg.rest_step and not model.first_order
        self._wait = np.zeros(model.n, dtype=int)
        self._seen = 0
        response = model.lag_s + 1.0 / model.gain  # lag + time constant (s)
        self._settle = (model.delay + np.ceil(cfg.rest_step_wait * response / model.period_s).astype(int)
                        + REST_WINDOW)

    @property
    def x(self) -> np.ndarray:
        """The model's joint angles (rad)."""
        return self.model.position(self.z)

    def predict(self, u: np.ndarray, model=None) -> None:
        """One period of the model under the set points ``u`` (rad) actually sent."""
        self._x_prev = self.x
        self.z = self.model.advance(self.z, np.asarray(u, dtype=float), self.bias)

    def observe(self, q_est: np.ndarray) -> np.ndarray:
        """Record this period's estimate without learning; return the MPC state (:meth:`ServoModel.state`)."""
        self._q_hist = self._q_hist[1:] + [q_est.copy()]
        self._x_hist = self._x_hist[1:] + [self.x]
        return self.model.state(self.z, self.bias)

    def rest_mean(self) -> np.ndarray:
        """The estimate averaged over the last :data:`REST_WINDOW` periods (rad)."""
        return np.mean(self._q_hist[1:], axis=0)

    def measured_speed(self) -> np.ndarray:
        """The estimate's speed over the last :data:`REST_WINDOW` periods (rad/s)."""
        return np.abs(self._q_hist[-1] - self._q_hist[0]) / (REST_WINDOW * self.model.period_s)

    def retarget(self, target: np.ndarray) -> None:
        """This period's target (rad); a new one keeps only the bias's persistent part (module docstring)."""
        target = np.array(target, dtype=float)
        if not self._rest_step and self._target is not None and np.any(target != self._target):
            self._bias_slow += self.cfg.bias_carry * (self.bias - self._bias_slow)
            self.bias = self._bias_slow.copy()
            # and re-sign the deadband's share for the way the joint comes now
            way = np.where(target != self._target, np.sign(target - self.x), self._way)
            self.bias += (self._way - way) * self.model.deadband
            self._way = way
        self._target = target

    def correct(self, y: np.ndarray) -> np.ndarray:
        """Learn from this period's joint estimate ``y`` (6,); return the model state for the MPC."""
        q_est = np.array(y, dtype=float)
        self._q_hist = self._q_hist[1:] + [q_est.copy()]
        self._x_hist = self._x_hist[1:] + [self.x]
        if self._rest_step:
            self.bias = self._step()
            return self.model.state(self.z, self.bias)
        T = self.model.period_s
        rest = self.measured & (np.abs(self.x - self._x_prev) / T < np.radians(self.cfg.bias_rest_deg_s))
        if self.cfg.bias_rest_measured_deg_s is not None:
            rest &= self.measured_speed() < np.radians(self.cfg.bias_rest_measured_deg_s)
        innov = np.where(rest, q_est - self.x, 0.0)
        lim = np.radians(self.cfg.bias_limit_deg)
        self.bias = np.clip(self.bias + self.cfg.bias_gain * innov, -lim, lim)
        return self.model.state(self.z, self.bias)

    def describe(self) -> dict:
        return {"kind": "servo model + input bias", "final_bias_deg": np.degrees(self.bias).tolist()}

    def _step(self) -> np.ndarray:
        """The bias after this period's rest step (module docstring), clamped to ``bias_limit_deg``."""
        T = self.model.period_s
        self._wait = np.maximum(self._wait - 1, 0)
        self._seen += 1
        if self._seen <= REST_WINDOW:  # the window holds measurements only from now on
            return self.bias
        model_speed = np.abs(self.x - self._x_prev) / T
        rest = (self.measured & (self._wait == 0) & (model_speed < np.radians(self.cfg.rest_step_model_deg_s))
                & (self.measured_speed() < np.radians(self.cfg.rest_step_measured_deg_s)))
        innov = self.rest_mean() - np.mean(self._x_hist[1:], axis=0)  # both over the same window
        step = rest & (np.abs(innov) > np.radians(self.cfg.rest_step_tol_deg))
        self._wait = np.where(step, self._settle, self._wait)
        lim = np.radians(self.cfg.bias_limit_deg)
        return np.clip(self.bias + np.where(step, innov, 0.0), -lim, lim)


def servo_mpc_settings(cfg: BenchMPCSettings, model: ServoModel, lower: np.ndarray, upper: np.ndarray) -> MPCSettings:
    """The bench MPC's :class:`MPCSettings` (the input itself held from ``nc`` on)."""
    n = model.n
    return MPCSettings(np_=cfg.np_, nc=cfg.nc, q_weight=np.full(n, cfg.q_weight), r_weight=np.full(n, cfg.r_weight),
                       u_lo=np.asarray(lower, float), u_hi=np.asarray(upper, float), on_failure="hold",
                       blocking="setpoint",
                       dy_weight=np.full(n, cfg.speed_weight) if cfg.speed_weight > 0.0 else None,
                       dy_max=model.max_move,
                       mixed=model.drive_limit() if cfg.drive_limit and not model.first_order else None)


class SetpointPath:
    """The MPC's set-point box per period: along the segment's path, never back by more than a margin.

    Within a target segment a joint's set point stays inside the hull of the set point at
    the segment's start and the set point that holds the target (``target - bias``), widened
    by ``margin``, and never moves back, against the way to the target, by more than
    ``margin`` from the farthest it has been: set-point chatter and excursions are ruled
    out by construction, whatever the servo (docs/hardware.md). The box always contains
    the previous set point, so the QP stays feasible.

    Parameters
    ----------
    margin : float
        rad.
    lower, upper : ndarray (n,)
        Joint limits (rad).
    n : int
        Joints.
    """

    def __init__(self, margin: float, lower: np.ndarray, upper: np.ndarray, n: int, back: float | None = None) -> None:
        self.margin = float(margin)
        self.back = self.margin if back is None else float(back)
        self.lower = np.asarray(lower, float)
        self.upper = np.asarray(upper, float)
        self.n = n
        self._target: np.ndarray | None = None

    def bounds(self, target: np.ndarray, state: np.ndarray, u_prev: np.ndarray) -> dict:
        """``u_lo`` and ``u_hi`` (n,) for this period; ``state``'s bias is ``state[2n:3n]``."""
        n, m, bk = self.n, self.margin, self.back
        goal = np.asarray(target, float) - np.asarray(state, float)[2 * n:3 * n]
        u_prev = np.asarray(u_prev, float)
        if self._target is None or np.any(target != self._target):
            self._target = np.array(target, dtype=float)
            self._start = u_prev.copy()
            self._far = u_prev.copy()
        up = goal >= self._start
        self._far = np.where(up, np.maximum(self._far, u_prev), np.minimum(self._far, u_prev))
        hull_lo, hull_hi = np.minimum(self._start, goal) - m, np.maximum(self._start, goal) + m
        lo = np.where(up, np.maximum(hull_lo, self._far - bk), hull_lo)
        hi = np.where(up, hull_hi, np.minimum(hull_hi, self._far + bk))
        lo = np.clip(np.minimum(lo, u_prev), self.lower, self.upper)
        hi = np.clip(np.maximum(hi, u_prev), self.lower, self.upper)
        return {"u_lo": lo, "u_hi": hi}


class ServoHierarchicalStrategy(StrategyBase):
    """MPC over the servo model with a sensor-learned input bias (see module docstring).

    Parameters
    ----------
    cfg : BenchMPCSettings
    """

    name = "hierarchical"
    log_columns: tuple[str, ...] = tuple(f"bias{j}_deg" for j in range(1, 7)) + ("mpc_ok",)

    def __init__(self, cfg: BenchMPCSettings) -> None:
        self.cfg = cfg

    def reset(self, ctx: BenchContext) -> None:
        self.ctx = ctx
        self.mpc = SetpointMPC(ctx.servo, servo_mpc_settings(self.cfg, ctx.servo, ctx.lower, ctx.upper))
        # a throwaway solve loads the compiled kernels and the QP solver now (0.1 s), not in period 0
        SetpointMPC(ctx.servo, self.mpc.s).step(ctx.servo.state(ctx.servo.initial(ctx.q0), np.zeros(ctx.servo.n)),
                                                np.tile(ctx.target_q[0], (self.cfg.np_, 1)), np.asarray(ctx.q0, float))
        self.estimator = BiasEstimator(ctx.servo, self.cfg, ctx.q0, ctx.measured)
        self.u_prev = np.array(ctx.q0, dtype=float)
        self.last_ok = True
        self._problem = self.mpc.problem
        m = self.cfg.path_margin_deg
        self._path = (None if ctx.servo.first_order or m is None else
                      SetpointPath(np.radians(m), ctx.lower, ctx.upper, ctx.servo.n,
                                   np.radians(self.cfg.path_back_deg)))
        self.landing = None
        if self.cfg.landing and ctx.pulse_step is not None:
            landing = Landing(ctx.servo, ctx.pulse_step, ctx.q0, tol_rad=np.radians(self.cfg.landing_tol_deg),
                              rest_rad_s=np.radians(self.cfg.rest_step_model_deg_s), window=REST_WINDOW)
            landing.active &= np.asarray(ctx.measured, bool)
            if np.any(landing.active):
                self.landing = landing
                self._wait = np.zeros(ctx.servo.n, dtype=int)
                self._target = np.array(ctx.target_q[0], dtype=float)
                self._seen = 0

    def command(self, obs: BenchObservation) -> Command:
        if obs.k > 0:
            self.estimator.predict(obs.applied)
            if self.landing is not None:
                self.landing.advance(obs.applied)
        self.u_prev = np.array(obs.applied, dtype=float)
        target = self.ctx.target_q[obs.k]
        q = np.asarray(obs.q, dtype=float)
        measured = np.asarray(obs.measured, bool)
        if self.landing is None:
            self.estimator.retarget(target)
            state = self.estimator.correct(q)
        else:
            state = self._land(target, q, measured)
        box = None if self._path is None else self._path.bounds(target, state, self.u_prev)
        if box is not None:
            self.mpc.problem = replace(self._problem, **box)
        step = self.mpc.step(state, np.tile(target, (self.cfg.np_, 1)), self.u_prev)
        self.last_ok = not step.fallback
        u = np.array(step.u0, dtype=float)
        if box is not None:  # a failed solve continues its previous plan, which may lie outside the box
            u = np.clip(u, box["u_lo"], box["u_hi"])
        if self.landing is not None:
            u = np.where(np.isnan(self.landing.hold), u, self.landing.hold)
        return Command(u)

    def _land(self, target: np.ndarray, q: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Capture and rest events of the landing (:mod:`flexctl.hw.landing`); returns the MPC state.

        The landed joints' MPC state is the landing simulation's (angle, speed, offset as
        the input bias), which follows the sensors during a move; the others' the estimator's.
        """
        lan, est, cfg = self.landing, self.estimator, self.cfg
        state = est.observe(q)
        lan.track(q, measured)
        changed = target != self._target
        self._target = np.array(target, dtype=float)
        lan.release(changed)
        # a new target: the joint cannot count as at rest before the MPC's move is under way
        self._wait = np.where(changed, est._settle, np.maximum(self._wait - 1, 0))
        self._seen += 1
        if self._seen > REST_WINDOW:
            took = lan.capture((self._wait == 0) & (np.abs(lan.v) < np.radians(cfg.landing_capture_speed_deg_s)),
                               target, self.u_prev, np.radians(cfg.landing_capture_deg))
            self._wait = np.where(took, lan.busy + REST_WINDOW, self._wait)
            rest = (measured & lan.active & (self._wait == 0)
                    & (np.abs(lan.v) < np.radians(cfg.rest_step_model_deg_s))
                    & (est.measured_speed() < np.radians(cfg.rest_step_measured_deg_s)))
            if np.any(rest):
                moved = lan.at_rest(rest, est.rest_mean(), target, self.u_prev)
                self._wait = np.where(moved, lan.busy + REST_WINDOW, np.where(rest, REST_WINDOW, self._wait))
        n = self.ctx.servo.n
        on = lan.active
        state = state.copy()
        state[:n] = np.where(on, lan.p, state[:n])
        state[n:2 * n] = np.where(on, lan.v, state[n:2 * n])
        # the MPC's servo has no play: its bias puts the link where the output's side of the play leaves it
        state[2 * n:3 * n] = np.where(on, lan.o + lan.p - lan.m, state[2 * n:3 * n])
        return state

    def log_values(self) -> list[float]:
        """The learned input bias per joint (deg) and whether the last solve succeeded."""
        bias = self.estimator.bias
        if self.landing is not None:
            bias = np.where(self.landing.active, self.landing.o, bias)
        return [*np.degrees(bias).tolist(), 1.0 if self.last_ok else 0.0]

    def stats(self) -> dict:
        return {"mpc": self.mpc.stats(), "estimator": self.estimator.describe()}

