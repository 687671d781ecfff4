"""Fits of the bring-up runs: servo calibration from rest poses, servo model from steps and ramps.

Both read the bench log of a :mod:`flexctl.hw.script` program (as columns by name, see
:meth:`flexctl.hw.loop.Bench.columns`), angles in rad inside.

Calibration (:func:`fit_calibration`)
    The sensors are the angle reference (a BWT901CL measures its pitch against gravity;
    its ``zero_deg`` and ``sign`` are taken from the config). For each sensed joint and
    each labelled rest window ``w`` with pulse ``p_w``, mean measured joint angle ``y_w``
    and link pitch ``P_w``::

        y_w = (p_w - centre) / (sign * us_per_rad) - sag * cos(P_w)

    plus ``delta * side_w`` is linear in ``(1 / (sign us_per_rad), -centre / (sign
    us_per_rad), delta, -sag)``: one least-squares solve. ``side_w`` is -1 for a pose
    reached from below, +1 from above: the servo's deadband leaves the joint off its
    command by an amount that depends on the way it came (``approach_offset_deg`` =
    ``delta``); every pose is visited from both sides, so this term separates cleanly.
    ``sag`` is fitted only when the link pitch varied enough
    (``std cos P >= 0.02``) and ``fit_sag`` is set; otherwise it is 0.

Servo model (:func:`fit_servo_model`)
    Per sensed joint, the logged pulses are turned into the servo's command with the
    config's calibration, delayed by a dead time ``d`` and ramped over one period (the
    board's move time). The joint's experiments (the steps, the ramp and the frequency
    sweep) are simulated as one run from rest at the angle measured before the first step,
    with the grey-box servo ``v_cmd = clip(gain (c - p), +-vmax)`` (zero inside a
    deadband), a velocity lag ``v' = (v_cmd - v) / lag`` and ``p' = v`` (2 ms steps, the
    compiled :func:`flexctl.core.kernels.servo_response`), and compared with the measured
    joint angle. A joint that has not settled when the next step comes carries its motion
    into it; at each step the simulated joint is moved to the angle measured there, so a
    rest a deadband or play left off does not leak into the next step. Two nuisances are
    fitted with the servo: the command offset (what the calibration left), and per step a
    shift of its dead time within +-20 ms, because a hobby servo reads its command once per
    20 ms PWM frame, so when a step reaches it varies by up to a frame (a play taken up
    after a reversal delays a step too). The reported dead time is the mean over the steps,
    ``dead_time_spread_s`` their range.

    Two robust fits (soft-L1 loss beyond 0.5 deg, so a stalled host period does not steer
    them) by :func:`scipy.optimize.least_squares`: the first-order model (``lag = 0``: the
    bench MPC's model) and the one with the lag; the lag is reported only if it lowers the
    RMS residual by at least 5 %. The lag and the dead time are told apart by the shape of
    the response: the lag rounds the start of every move and sets the closed loop's
    resonance, which the sweep (a chirp of ``sweep_amplitude_deg`` from ``sweep_start_hz``
    to ``sweep_end_hz``) probes; a dead time only delays. A lag of 15 ms or less on a fast
    loop is within the noise of a dead time, and is then left in it. A segment whose
    residual is more than 3 times the median segment's (and above 0.5 deg) is dropped and
    the fits repeated (at most half of them; ``segments_dropped`` in the report). The MPC's
    ``time_constant_s`` is ``1 / gain``, its ``rate_limit_deg_s`` is ``vmax``; the large step
    shows the rate limit only if the loop asks for more (``gain * step >= 1.2 vmax``,
    ``rate_limit_reached``); otherwise any ``vmax`` above what the loop asked fits, and
    ``1.2 gain * step`` is reported if the fit wandered above it.

    The deadband: where a joint stops after a step is set mostly by how fast it coasts into
    its band, so the steps hardly tell the band's width (a fit over them leaves it near its
    start). It comes from the program's slow staircase up and back down instead (phases
    5-8): going up the joint stops up to a deadband below its command, going down up to a
    deadband above it. That experiment is simulated as one segment with the gain and top
    speed of a first-order fit of the steps, the offset between command and angle (the
    calibration's residual error) projected out, and the deadband (and, as a nuisance, the
    dead time) searched on a grid (:func:`_deadband_from_staircase`); the steps are then
    fitted with that deadband held, and the staircase search repeated with the model kept
    (lag included). A log without the staircase (an older program) fits the deadband with
    the steps, as before.

    The play: the staircase's rest angles cannot tell a play ``b`` between servo output
    and link from the servo's own band ``db`` (a joint rests where a rigid servo with band
    ``db + b / 2`` rests, docs/hardware.md "Deadband or play"), so the staircase measures
    ``band = db + b / 2``. The motion can: after each reversal of the steps and the sweep
    the link waits while the output crosses the play. The play is searched on a grid of
    0.05 deg from 0 to ``min(2 band, 0.6 deg)`` with ``db = band - b / 2`` and the other
    parameters refitted (:func:`_play_profile`), and reported as ``backlash_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from flexctl.core.kernels import servo_response
from flexctl.hw.calibration import Calibration

__all__ = ["JointCalibrationFit", "fit_calibration", "JointModelFit", "fit_servo_model",
           "simulate_servo", "LAG_GAIN_MIN"]

#: The lag is kept only if it lowers the RMS residual by at least this fraction.
LAG_GAIN_MIN = 0.05
#: Starting values of the lag fit (s); the best of the three is kept.
LAG_STARTS_S = (0.02, 0.05, 0.1)
#: Residuals beyond this weigh less than quadratically (soft-L1 loss): a stalled host period
#: or a late sensor packet must not steer the fit.
ROBUST_SCALE_RAD = math.radians(0.5)
_DT = 0.002
#: The command offset is searched this far either side of where the joint rested before the
#: first step (rad): the deadband leaves that rest anywhere within its band.
OFFSET_SPAN_RAD = math.radians(3.0)
#: The large step shows the rate limit only if the loop asks for this much more speed at its start.
RATE_REACHED = 1.2
#: The play searched (rad): a grid of this step up to twice the staircase's band or this much.
PLAY_STEP_RAD = math.radians(0.05)
PLAY_MAX_RAD = math.radians(0.6)
#: A segment's dead time may differ from the first one's by this much (s): about a PWM frame.
SHIFT_MAX_S = 0.02
#: Deadbands tried by the deadband experiment's fit (from 0 to the staircase's half span).
DEADBAND_GRID = 61


def _chain_pitch(q: np.ndarray, chain: list[int]) -> np.ndarray:
    """Link pitch (n, 6) from joint angles (n, 6): cumulative sum along the chain, 0 elsewhere."""
    out = np.zeros_like(q)
    acc = np.zeros(q.shape[0])
    for j in chain:
        acc = acc + q[:, j - 1]
        out[:, j - 1] = acc
    return out


@dataclass(frozen=True)
class JointCalibrationFit:
    """One joint's calibration fit (units in the names).

    ``residual_deg`` per rest window is measured minus fitted angle; ``rms_deg`` their RMS.
    """

    joint: int
    centre_us: float
    sign: int
    us_per_deg: float
    gravity_sag_deg: float
    sag_fitted: bool
    approach_offset_deg: float
    windows: int
    pulse_span_us: float
    pitch_span_deg: float
    rms_deg: float
    max_abs_residual_deg: float
    residual_deg: list[float] = field(default_factory=list)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def fit_calibration(cols: dict[str, np.ndarray], joints: list[int], chain: list[int],
                    fit_sag: bool = True) -> list[JointCalibrationFit]:
    """Fit ``centre_us``, ``sign``, ``us_per_deg`` (and the sag) of each sensed joint.

    Parameters
    ----------
    cols : dict of column name -> (n,) array
        The calibration run's log (``program_label``, ``pulseN_us``, ``qN_est_deg``).
    joints : list of int
        Sensed joints (1-based).
    chain : list of int
        The planar chain (link pitch = sum of chain joints up to the link).
    fit_sag : bool

    Raises
    ------
    ValueError
        Fewer than three rest windows, or pulses that did not vary (nothing to fit).
    """
    label = cols["program_label"].astype(int)
    visits = sorted(v for v in set(label.tolist()) if v > 0)
    if len(visits) < 3:
        raise ValueError(f"only {len(visits)} rest windows in the log; the fit needs at least 3")
    q = np.column_stack([cols[f"q{j}_est_deg"] for j in range(1, 7)])
    pulses = np.column_stack([cols[f"pulse{j}_us"] for j in range(1, 7)])
    y = np.radians(np.array([q[label == v].mean(axis=0) for v in visits]))
    p = np.array([pulses[label == v][-1] for v in visits])
    pitch = _chain_pitch(y, chain)
    side = np.where(np.array(visits) % 2 == 1, -1.0, 1.0)  # odd visits come from below
    out = []
    for j in joints:
        i = j - 1
        if np.ptp(p[:, i]) <= 0.0:
            raise ValueError(f"joint {j}: the pulse did not change over the rest windows")
        cosp = np.cos(pitch[:, i])
        use_sag = fit_sag and float(np.std(cosp)) >= 0.02
        A = np.column_stack([p[:, i], np.ones(len(visits)), side] + ([cosp] if use_sag else []))
        theta, *_ = np.linalg.lstsq(A, y[:, i], rcond=None)
        alpha, beta = theta[0], theta[1]
        sag = -theta[3] if use_sag else 0.0
        res = np.degrees(y[:, i] - A @ theta)
        out.append(JointCalibrationFit(
            joint=j, centre_us=float(-beta / alpha), sign=1 if alpha > 0 else -1,
            us_per_deg=float(math.radians(1.0) / abs(alpha)), gravity_sag_deg=float(np.degrees(sag)),
            sag_fitted=use_sag, approach_offset_deg=float(np.degrees(theta[2])), windows=len(visits),
            pulse_span_us=float(np.ptp(p[:, i])),
            pitch_span_deg=float(np.degrees(np.ptp(pitch[:, i]))),
            rms_deg=float(np.sqrt(np.mean(res ** 2))), max_abs_residual_deg=float(np.max(np.abs(res))),
            residual_deg=res.tolist()))
    return out


def simulate_servo(t: np.ndarray, c: np.ndarray, gain: np.ndarray, vmax: np.ndarray, lag: np.ndarray,
                   deadband: np.ndarray, p0: float) -> np.ndarray:
    """The grey-box servo (module docstring), batched over parameter sets.

    Parameters
    ----------
    t : (n,) s, uniform with step ``_DT``
    c : (b, n) command (rad) per parameter set
    gain (1/s), vmax (rad/s), lag (s), deadband (rad) : (b,)
    p0 : float or (b,)
        Initial angle (rad), at rest.

    Returns
    -------
    (b, n) angle (rad)
    """
    return _response(c, gain, vmax, lag, deadband, p0, np.zeros(0, np.int64), np.zeros(0))


def _response(c, gain, vmax, lag, deadband, p0, resets, reset_to, play: float = 0.0) -> np.ndarray:
    """:func:`flexctl.core.kernels.servo_response` for (b,) or scalar parameters (lag in s, play in rad)."""
    b = c.shape[0]
    lag = np.broadcast_to(np.asarray(lag, float), (b,))
    k = np.where(lag > 0.0, np.minimum(1.0, _DT / np.maximum(lag, 1e-12)), 1.0)
    return servo_response(np.ascontiguousarray(c, dtype=float), *(np.broadcast_to(np.asarray(a, float), (b,)).copy()
                                                                  for a in (gain, vmax, k, deadband)),
                          np.full(b, 0.5 * play), _DT, np.broadcast_to(np.asarray(p0, float), (b,)).copy(), resets,
                          reset_to)


@dataclass(frozen=True)
class JointModelFit:
    """One joint's servo-model fit (units in the names; ``*_first_order`` = the MPC's model).

    ``dead_time_s`` is the mean over the steps, ``dead_time_spread_s`` the range of the
    steps' dead times; ``rate_limit_reached`` says whether the large step drove the servo
    into its rate limit (otherwise ``rate_limit_deg_s`` is at most 1.2 times the speed the
    loop asked for, a value the data do not pin).
    """

    joint: int
    time_constant_s: float
    rate_limit_deg_s: float
    motor_lag_s: float
    deadband_deg: float
    backlash_deg: float
    dead_time_s: float
    rms_deg: float
    rms_first_order_deg: float
    time_constant_first_order_s: float
    rate_limit_first_order_deg_s: float
    lag_kept: bool
    dead_time_spread_s: float
    rate_limit_reached: bool
    samples: int
    segments_dropped: int
    step_deg: float
    time_s: list[float] = field(default_factory=list, repr=False)
    measured_deg: list[float] = field(default_factory=list, repr=False)
    predicted_deg: list[float] = field(default_factory=list, repr=False)
    command_deg: list[float] = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()
                if k not in ("time_s", "measured_deg", "predicted_deg", "command_deg")}


class _Problem:
    """The data of one joint's experiments and the residual of a parameter vector.

    Parameter vector: gain (1/s), vmax (rad/s), lag (s), deadband (rad), dead time (s),
    command offset (rad: what the calibration left between command and angle). The
    experiment is simulated as one run from rest at the angle measured just before its
    first segment, through every segment (a step, the ramp, the sweep, until the next one):
    a joint that has not settled when the next step comes carries its motion into it.
    At each later segment's start the simulated link is moved to the angle measured there
    (``resets``), so a rest position a deadband or play left off does not leak into the next
    segment's fit.
    """

    def __init__(self, t_log: np.ndarray, cmd_log: np.ndarray, y: np.ndarray, seg: np.ndarray,
                 period_s: float, valid: np.ndarray | None = None) -> None:
        self.t_log = t_log - t_log[0]
        self.cmd = cmd_log
        self.y = y
        self.T = period_s
        starts = [int(k) for k in np.flatnonzero(np.diff(seg) != 0) + 1]
        self.segs = [(a, b) for a, b in zip(starts, starts[1:] + [len(seg)]) if b - a >= 5]
        self.p0 = np.array([np.mean(y[max(0, a - 3):a]) for a, _ in self.segs])
        #: the offset that puts the command before the first segment where the joint rests
        self.rest_offset = float(self.p0[0] - cmd_log[self.segs[0][0] - 1])
        self.t0 = self.t_log[self.segs[0][0] - 1]
        self.t = np.arange(0.0, self.t_log[self.segs[-1][1] - 1] - self.t0 + 2 * _DT, _DT)
        at = np.array([self.t_log[a - 1] - self.t0 for a, _ in self.segs[1:]])  # later segments' starts
        self.resets = np.searchsorted(self.t, at - 0.5 * _DT).astype(np.int64)
        self.reset_to = self.p0[1:].copy()
        edges = np.searchsorted(self.t, at)
        self.windows = list(zip([0, *edges], [*edges, self.t.size]))
        self.rows = np.concatenate([np.arange(a, b) for a, b in self.segs])
        #: the play between servo output and link (rad) the simulation assumes (profiled, not fitted)
        self.play = 0.0
        self.keep = np.ones(self.rows.size, dtype=bool) if valid is None else valid[self.rows]

    @property
    def n_params(self) -> int:
        """Length of a parameter vector: the six above and one timing shift per segment after the first."""
        return 6 + len(self.segs) - 1

    def simulate(self, X: np.ndarray) -> np.ndarray:
        """Predicted angles at the fitted log rows, (b, n_rows), for parameter rows ``X`` (b, 6 + shifts).

        Columns 6 on, where given, shift the dead time of segments 1, 2, ... (s): a hobby
        servo reads its command once per PWM frame, so when a step reaches it varies from
        step to step by up to a frame.
        """
        X = np.atleast_2d(X)
        c = np.empty((X.shape[0], self.t.size))
        for i, x in enumerate(X):
            shifts = np.zeros(len(self.segs))
            given = x[6:self.n_params]
            shifts[1:1 + given.size] = given
            for k, (lo, hi) in enumerate(self.windows):
                c[i, lo:hi] = np.interp(self.t0 + self.t[lo:hi], self.t_log + x[4] + shifts[k] + self.T, self.cmd)
            c[i] += x[5]
        p = _response(c, X[:, 0], X[:, 1], X[:, 2], X[:, 3], np.full(X.shape[0], self.p0[0]), self.resets,
                      self.reset_to, self.play)
        tq = self.t_log[self.rows] - self.t0
        return np.stack([np.interp(tq, self.t, pi) for pi in p])


def _fit(prob: _Problem, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, free: np.ndarray):
    """least_squares over the ``free`` parameters with a batched finite-difference Jacobian."""
    base = x0.copy()
    scale = np.concatenate([[1.0, 0.5, 0.01, 0.002, 0.005, 0.002], np.full(x0.size - 6, 0.005)])[free]

    def full(z):
        x = base.copy()
        x[free] = z
        return x

    y = prob.y[prob.rows]
    keep = prob.keep

    def fun(z):
        return (prob.simulate(full(z))[0] - y)[keep]

    def jac(z):
        h = 1e-3 * scale
        X = np.stack([full(z)] + [full(z + h[i] * np.eye(z.size)[i]) for i in range(z.size)])
        r = (prob.simulate(X) - y)[:, keep]
        return ((r[1:] - r[0]) / h[:, None]).T

    res = least_squares(fun, x0[free], jac=jac, bounds=(lo[free], hi[free]), x_scale=scale,
                        loss="soft_l1", f_scale=ROBUST_SCALE_RAD, max_nfev=60)
    x = full(res.x)
    r = fun(res.x)
    return x, float(np.sqrt(np.mean(r ** 2)))


def _drop_outlier_segments(prob: _Problem, x: np.ndarray) -> int:
    """Leave out segments whose RMS residual exceeds 3x the median segment's and 0.5 deg."""
    r = prob.simulate(x)[0] - prob.y[prob.rows]
    bounds = np.cumsum([0] + [b - a for a, b in prob.segs])
    rms = np.array([np.sqrt(np.mean(r[lo:hi][prob.keep[lo:hi]] ** 2)) if prob.keep[lo:hi].any() else 0.0
                    for lo, hi in zip(bounds[:-1], bounds[1:])])
    bad = (rms > 3.0 * np.median(rms)) & (rms > math.radians(0.5))
    if bad.sum() == 0 or bad.sum() > len(rms) // 2:
        return 0
    for k in np.flatnonzero(bad):
        prob.keep[bounds[k]:bounds[k + 1]] = False
    return int(bad.sum())


def _deadband_problem(t_all: np.ndarray, label: np.ndarray, pulses: np.ndarray, q: np.ndarray,
                      valid: np.ndarray, calib: Calibration, period_s: float, j: int,
                      start: int) -> tuple[_Problem, np.ndarray, float] | None:
    """Joint ``j``'s deadband experiment (phases 5-8) as one segment from rest at row ``start``.

    Returns ``(problem, rows of the staircase up and down, half its span in rad)``, or None
    when the log has no usable deadband experiment for the joint.
    """
    rows = np.flatnonzero(label // 10 == j)
    rows = rows[rows >= start]
    phase = label[rows] % 10
    stair = (phase >= 5) & (phase <= 8)
    if np.count_nonzero(stair) < 10:
        return None
    cmd = np.array([calib.to_angle(p)[j - 1] for p in pulses[rows]])
    prob = _Problem(t_all[rows], cmd, q[rows, j - 1], stair.astype(int), period_s, valid[rows])
    ph = phase[prob.rows]
    use = ((ph == 6) | (ph == 7)) & prob.keep
    span = 0.5 * float(np.ptp(cmd[stair]))
    if use.sum() < 10 or span <= 0.0:
        return None
    return prob, use, span


def _play_profile(prob: _Problem, x: np.ndarray, band: float, lo: np.ndarray, hi: np.ndarray,
                  free: np.ndarray) -> tuple[np.ndarray, float]:
    """The play (rad) that best explains the steps and the sweep, and the model refitted with it.

    ``band`` is the staircase's deadband, which a play ``b`` shares with the servo's own
    band ``db`` as ``band = db + b / 2`` (docs/hardware.md, "Deadband or play"): each
    play on the grid (0 to ``min(2 band, PLAY_MAX_RAD)``) is simulated with
    ``db = band - b / 2`` and the other ``free`` parameters refitted from the previous
    grid point's; the best is refined by a parabola through it and its neighbours. The
    steps and the sweep see a play where the link waits at each reversal while the
    output crosses it; the staircase's rest angles do not.
    """
    grid = np.arange(0.0, min(2.0 * band, PLAY_MAX_RAD) + 1e-12, PLAY_STEP_RAD)
    free = free.copy()
    free[3] = False
    fits, rms = [], []
    start = x.copy()
    for b in grid:
        prob.play = float(b)
        start[3] = max(band - 0.5 * b, 0.0)
        xb, rb = _fit(prob, start, lo, hi, free)
        fits.append(xb)
        rms.append(rb)
        if rb < 1.5 * min(rms):  # a fit that fell into another minimum does not start the next
            start = xb.copy()
    k = int(np.argmin(rms))
    b = float(grid[k])
    if 0 < k < grid.size - 1:
        lo_, mid, hi_ = np.square(rms[k - 1:k + 2])
        curv = lo_ - 2.0 * mid + hi_
        if curv > 0.0:
            b += 0.5 * (lo_ - hi_) / curv * PLAY_STEP_RAD
    prob.play = b
    best = fits[k].copy()
    best[3] = max(band - 0.5 * b, 0.0)
    return best, b


def _mean_dead_time(x: np.ndarray) -> float:
    """The dead time (s) averaged over the segments of a parameter vector (its shifts, module docstring)."""
    return float(x[4] + np.sum(x[6:]) / (x.size - 5))


def _deadband_from_staircase(prob: _Problem, use: np.ndarray, span_rad: float, x: np.ndarray) -> float:
    """The deadband (rad) that best explains the deadband experiment.

    ``prob``, ``use``, ``span_rad`` from :func:`_deadband_problem`. Gain, top speed and lag
    stay those of ``x``; deadband (``[0, span_rad]``) and dead time (``x``'s +-25 ms, a
    nuisance here: a delay looks like a deadband while the command moves) are searched on
    a grid (the simulation is not smooth in the deadband: a creep starts or not), the
    deadband refined by a parabola through the best point and its neighbours.
    The unknown command offset (the calibration's and the sag's share) is projected out:
    after the first leg the servo's response to a shifted command is the shifted
    response, so the best offset is the mean residual.
    """
    d_grid = np.linspace(0.0, span_rad, DEADBAND_GRID)
    t_grid = np.clip(_mean_dead_time(x) + np.linspace(-0.025, 0.025, 11), 0.0, None)
    X = np.tile(x[:6], (t_grid.size * d_grid.size, 1))
    X[:, 5] = prob.rest_offset
    X[:, 4] = np.repeat(t_grid, d_grid.size)
    X[:, 3] = np.tile(d_grid, t_grid.size)
    r = prob.y[prob.rows][use] - prob.simulate(X)[:, use]
    r -= r.mean(axis=1, keepdims=True)
    sse = np.sum(r ** 2, axis=1).reshape(t_grid.size, d_grid.size)
    it, idx = np.unravel_index(int(np.argmin(sse)), sse.shape)
    d = d_grid[idx]
    if 0 < idx < d_grid.size - 1:
        lo_, mid, hi_ = sse[it, idx - 1:idx + 2]
        curv = lo_ - 2.0 * mid + hi_
        if curv > 0.0:
            d += 0.5 * (lo_ - hi_) / curv * (d_grid[1] - d_grid[0])
    return float(d)


def fit_servo_model(cols: dict[str, np.ndarray], joints: list[int], calib: Calibration,
                    period_s: float, guess_time_constant_s: np.ndarray,
                    guess_rate_deg_s: np.ndarray) -> list[JointModelFit]:
    """Fit the servo model of each sensed joint from an identification run's log.

    Parameters
    ----------
    cols : dict of column name -> (n,) array
        ``t_s``, ``program_label``, ``pulseN_us``, ``qN_est_deg`` and the
        ``sensor_*_age_ms`` columns: rows after a stalled period (more than two periods
        since the previous row) or with a sensor reading older than two periods are left
        out of the residual (the simulation runs through them).
    joints : list of int
        Sensed joints (1-based).
    calib : Calibration
        Pulse -> command angle (the config's, with any calibration file applied).
    period_s : float
    guess_time_constant_s, guess_rate_deg_s : (6,)
        Starting values (the config's servo model).

    Raises
    ------
    ValueError
        A joint with fewer than 20 labelled rows (the run stopped early).
    """
    label = cols["program_label"].astype(int)
    t_all = cols["t_s"]
    pulses = np.column_stack([cols[f"pulse{j}_us"] for j in range(1, 7)])
    q = np.radians(np.column_stack([cols[f"q{j}_est_deg"] for j in range(1, 7)]))
    ages = [v for k, v in cols.items() if k.startswith("sensor_") and k.endswith("_age_ms")]
    fresh = np.all(np.column_stack(ages) <= 2000.0 * period_s, axis=1) if ages else np.ones(t_all.size, bool)
    gap = np.diff(t_all, prepend=t_all[0]) <= 2.0 * period_s
    valid_all = fresh & gap
    out = []
    for j in joints:
        rows = np.flatnonzero((label // 10 == j) & ((label % 10 <= 4) | (label % 10 == 9)))
        if rows.size < 20:
            raise ValueError(f"joint {j}: only {rows.size} rows of its experiments in the log")
        i = j - 1
        cmd = np.array([calib.to_angle(p)[i] for p in pulses[rows]])
        prob = _Problem(t_all[rows], cmd, q[rows, i], label[rows], period_s, valid_all[rows])
        x0 = np.array([1.0 / guess_time_constant_s[i], math.radians(guess_rate_deg_s[i]), 0.03,
                       math.radians(0.1), 0.03, prob.rest_offset])
        shifts = prob.n_params - 6
        x0 = np.concatenate([x0, np.zeros(shifts)])
        lo = np.concatenate([[0.5, math.radians(5.0), 0.0, 0.0, 0.0, prob.rest_offset - OFFSET_SPAN_RAD],
                             np.full(shifts, -SHIFT_MAX_S)])
        hi = np.concatenate([[200.0, math.radians(3000.0), 0.3, math.radians(3.0), 0.2,
                              prob.rest_offset + OFFSET_SPAN_RAD], np.full(shifts, SHIFT_MAX_S)])
        free1 = np.ones(prob.n_params, dtype=bool)
        free1[2] = False
        x0_1 = x0.copy()
        x0_1[2] = 0.0
        every = np.ones(prob.n_params, dtype=bool)

        def with_lag(start: np.ndarray) -> tuple[np.ndarray, float]:
            # a dead time can mimic a short lag: start from several lags, keep the best
            fits = [_fit(prob, np.concatenate([start[:2], [lag], start[3:]]), lo, hi, every)
                    for lag in LAG_STARTS_S]
            return min(fits, key=lambda f: f[1])

        staircase = _deadband_problem(t_all, label, pulses, q, valid_all, calib, period_s, j, rows[-3])
        x1, rms1 = _fit(prob, x0_1, lo, hi, free1)
        if staircase is not None:
            # the steps hardly move the deadband (where a joint stops is set by its coast):
            # take it from the staircase and fit the rest with it held
            x0[3] = x0_1[3] = _deadband_from_staircase(*staircase, x1)
            free1[3] = every[3] = False
            x1, rms1 = _fit(prob, x0_1, lo, hi, free1)
        x2, rms2 = with_lag(x0)
        dropped = _drop_outlier_segments(prob, x2)
        if dropped:  # a segment the model cannot follow (a stall at its step): fit without it
            x1, rms1 = _fit(prob, x1, lo, hi, free1)
            x2, rms2 = with_lag(x2)
        keep = rms2 <= (1.0 - LAG_GAIN_MIN) * rms1
        x = (x2 if keep else x1).copy()
        play = 0.0
        rms = rms2 if keep else rms1
        if staircase is not None:
            x[3] = _deadband_from_staircase(*staircase, x)
            x, play = _play_profile(prob, x, x[3], lo, hi, every if keep else free1)
            r = (prob.simulate(x)[0] - prob.y[prob.rows])[prob.keep]
            rms = float(np.sqrt(np.mean(r ** 2)))
        reached = bool(x[0] * np.ptp(cmd) >= RATE_REACHED * x[1])
        if not reached:  # any top speed above what the loop asked fits: report the bound, not a wander
            x[1] = min(x[1], RATE_REACHED * x[0] * np.ptp(cmd))
        pred = np.full(rows.size, math.nan)
        pred[prob.rows] = prob.simulate(x)[0]
        out.append(JointModelFit(
            joint=j, time_constant_s=float(1.0 / x[0]), rate_limit_deg_s=float(math.degrees(x[1])),
            motor_lag_s=float(x[2]) if keep else 0.0, deadband_deg=float(math.degrees(x[3])),
            backlash_deg=float(math.degrees(play)),
            dead_time_s=_mean_dead_time(x),
            rms_deg=float(math.degrees(rms)),
            rms_first_order_deg=float(math.degrees(rms1)),
            time_constant_first_order_s=float(1.0 / x1[0]),
            rate_limit_first_order_deg_s=float(math.degrees(x1[1])), lag_kept=bool(keep),
            dead_time_spread_s=float(np.ptp(np.concatenate([[0.0], x[6:]]))),
            rate_limit_reached=reached,
            samples=int(prob.keep.sum()), segments_dropped=dropped,
            step_deg=float(math.degrees(np.ptp(cmd))),
            time_s=prob.t_log.tolist(), measured_deg=np.degrees(prob.y).tolist(),
            predicted_deg=np.degrees(pred).tolist(), command_deg=np.degrees(cmd).tolist()))
    return out
