"""The bench loop (docs/hardware.md): sensors -> joint estimate -> strategy -> limits -> LeArm move.

Every period ``T`` (``hw.period_s``, 0.02 s):

1. read every sensor port, parse the BWT901CL stream, keep the latest angle of each;
   a sensor silent for longer than ``sensor_timeout_s`` stops the run;
2. estimate the joints (:class:`flexctl.hw.sensor_chain.SensorChain`): sensed chain
   joints from the link pitches, the others from the servo model's prediction;
3. run the strategy (:mod:`flexctl.hw.strategies`, the simulation's strategy interface of
   :mod:`flexctl.control.strategy`) on the period's observation; the target of period k
   is the schedule's pose at ``k T`` (on the period grid, as in the simulation);
4. clamp to the joint limits, convert with the calibration, clamp to the pulse
   limits (:class:`flexctl.hw.calibration.Calibration`);
5. send one move with time ``T`` holding the servos whose pulse changed, at most as
   many as fit in ``T`` at the arm's baud rate (9600 baud carries 19 bytes in 20 ms:
   four servos); the others follow next period, largest change first, and are counted;
6. log the period (flushed at once).

Safety: any stop other than a normal end (sensor timeout, Ctrl-C, a port failure, a
safety limit, an unexpected error) sends a hold before returning: one move frame that
sets every servo to its joint's measured (or, without a sensor, modelled) position,
verified by the board's read-back (:meth:`Bench.send_hold`). A period that ends
after its deadline is an overrun: counted, the schedule skips ahead, never catches up.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from flexctl.errors import HardwareError
from flexctl.hw import learm, witmotion
from flexctl.hw.guard import SetpointGuard
from flexctl.hw.metrics import JointSummary, summarise
from flexctl.hw.strategies import BenchContext, BenchObservation
from flexctl.hw.rig import Rig

__all__ = ["Port", "LogSink", "BenchResult", "Bench", "BoardLink", "max_servos_per_move"]

STATUS_EXIT = {"completed": 0, "sensor_timeout": 7, "interrupted": 7, "hardware_error": 6, "setpoint_guard": 9}

#: Periods of target beyond the end of the run in :attr:`BenchContext.target_q` (the MPC's longest horizon).
TARGET_PAD = 100


class Port(Protocol):
    """What the bench needs from a serial port (see :class:`flexctl.hw.transport.SerialPort`)."""

    label: str
    path: str

    def write(self, data: bytes) -> None: ...

    def read_available(self) -> bytes: ...


class LogSink(Protocol):
    """Where the per-period rows go (see :class:`flexctl.io.runlog.RunLog`)."""

    def write(self, values: Sequence) -> None: ...


class _SensorTimeout(Exception):
    pass


class _GuardTrip(Exception):
    pass


def max_servos_per_move(period_s: float, baud: int) -> int:
    """How many servos one move may carry so that it fits in one period on the wire."""
    budget_bytes = period_s * baud / 10.0
    return max(1, min(6, int((budget_bytes - 7) // 3)))


class BoardLink:
    """Requests to the LeArm board and its replies (the handshake of a run, ``hw probe``).

    Parameters
    ----------
    arm : Port
    rig : Rig
        Board generation, baud rate and reply timeout (for the messages).
    parser : learm.FrameParser, optional
        Reply parser (kept by the caller to count dropped bytes).
    clock, sleep : callables
    """

    def __init__(self, arm: Port, rig: Rig, parser: learm.FrameParser | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 stop_requested: Callable[[], bool] | None = None) -> None:
        self.arm = arm
        self.rig = rig
        self.parser = parser if parser is not None else learm.FrameParser("to_host")
        self.clock = clock
        self.sleep = sleep
        self.stop_requested = stop_requested or (lambda: False)

    def request(self, frame: bytes, reply_type: type, what: str, board: str | None = None):
        """Send ``frame`` and wait for a ``reply_type`` frame; :class:`HardwareError` on timeout."""
        board = board or self.rig.board
        self.arm.write(frame)
        end = self.clock() + self.rig.reply_timeout_s
        while True:
            for f in self.parser.feed(self.arm.read_available()):
                if isinstance(f, reply_type):
                    return f
            if self.clock() >= end:
                hint = ("is it the ESP32 board switched to PC mode (press KEY1 once, two beeps)? "
                        "For the older LSC-6 board set hw.board: lsc6"
                        if board == "esp32" else
                        "is the LSC-6 board powered? For the ESP32 board set hw.board: esp32")
                raise HardwareError(f"no reply from the LeArm board on {self.arm.path} to the {what} "
                                    f"within {self.rig.reply_timeout_s} s ({self.rig.arm_baud} baud); "
                                    f"{hint}")
            if self.stop_requested():  # Ctrl-C while waiting for the board: stop at once
                raise KeyboardInterrupt
            self.sleep(0.002)

    def handshake(self, board: str, servo_id: np.ndarray) -> tuple[dict, np.ndarray | None]:
        """Query a ``board`` generation: (info dict, commanded pulses in joint order or None).

        ESP32: version (``servo_type``, ``version``) and read-back (Cmd 13, ``read_back_us``);
        LSC-6: battery (``battery_mv``) and position read (Cmd 21, ``read_back_us``). On PWM
        servos both read-backs report the board's commanded pulses, not the shafts' angles.
        """
        if board == "esp32":
            v = self.request(learm.encode_version_query(), learm.VersionReply, "version query", board)
            info = {"generation": "esp32", "servo_type": v.servo_type, "version": v.version}
        else:
            b = self.request(learm.encode_battery_query(), learm.BatteryReply, "battery query", board)
            info = {"generation": "lsc6", "battery_mv": b.millivolts}
        pulses = self.read_back(servo_id, board)
        info["read_back_us"] = pulses.astype(int).tolist()
        return info, pulses

    def read_back(self, servo_id: np.ndarray, board: str | None = None) -> np.ndarray:
        """The board's commanded pulses (us) of ``servo_id``, in that order: Cmd 13 (ESP32) or 21 (LSC-6)."""
        board = board or self.rig.board
        if board == "esp32":
            got = self.request(learm.encode_read_back(), learm.ReadBackReply, "read-back", board).pulses_us
        else:
            got = self.request(learm.encode_position_query([int(i) for i in servo_id]),
                               learm.PositionReply, "position read", board).pulses_us
        missing = [int(i) for i in servo_id if int(i) not in got]
        if missing:
            raise HardwareError(f"the board's read-back on {self.arm.path} lacks servo(s) {missing}")
        return np.array([got[int(i)] for i in servo_id], float)


@dataclass
class _Sensor:
    name: str
    port: Port
    parser: witmotion.StreamParser = field(default_factory=witmotion.StreamParser)
    angle_packets: int = 0
    last_time: float | None = None
    axis_deg: float = math.nan
    pitch: float = math.nan


@dataclass
class BenchResult:
    """Outcome of a bench run (also written as ``summary.json``).

    ``status`` is ``completed``, ``sensor_timeout``, ``interrupted``, ``hardware_error``
    or ``setpoint_guard``; :attr:`exit_code` maps it to 0, 7, 7, 6, 9. ``setpoints`` is the
    set-point guard's report (:mod:`flexctl.hw.guard`), ``hold`` the safe stop's.
    """

    status: str
    reason: str
    strategy: str
    dry_run: bool
    period_s: float
    periods: int
    duration_s: float
    overruns: int
    max_loop_ms: float
    deferred_servo_updates: int
    clamped_commands: int
    mpc_failures: int
    stop_sent: bool
    hold: dict
    setpoints: dict
    board: dict
    sensors: dict
    arm_dropped_bytes: int
    joints: list[JointSummary]
    log_rows: int
    strategy_stats: dict = field(default_factory=dict)

    @property
    def exit_code(self) -> int:
        return STATUS_EXIT[self.status]

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "joints"}
        d["exit_code"] = self.exit_code
        d["overrun_fraction"] = self.overruns / self.periods if self.periods else 0.0
        d["joints"] = [j.to_dict() for j in self.joints]
        d["metric_definitions"] = "see flexctl.hw.metrics (overshoot is past the settled value)"
        return d


class Bench:
    """One bench run. Build it, take :meth:`columns` for the log, then :meth:`run`.

    Parameters
    ----------
    rig : Rig
        The board, servos, sensors and schedule (:func:`flexctl.hw.setup.rig`;
        :func:`flexctl.hw.setup.bench` builds the whole run from the ``hw`` config section).
    strategy : strategy object
        A bench strategy (:func:`flexctl.experiments.strategies.make_bench_strategy` makes
        the registered ones), an object with the strategy interface of
        :mod:`flexctl.control.strategy` (``reset(ctx)``
        with a :class:`~flexctl.hw.strategies.BenchContext`, ``command(obs)`` with a
        :class:`~flexctl.hw.strategies.BenchObservation`; its ``log_columns`` and
        ``log_values()`` end each log row, a true ``finished`` ends the run early, as the
        bring-up programs of :mod:`flexctl.hw.script` do).
    arm : Port or None
        The LeArm board; None only with ``dry_run``.
    sensors : dict of name -> Port
        One port per configured sensor.
    fk : callable, optional
        ``fk(q_rad) -> xyz_m`` for logging the terminal point; omitted columns are nan.
    dry_run : bool
        Run the loop, compute and log everything, but never write to the arm port.
    clock, sleep : callables
        Time source and sleep (tests may substitute).
    on_event : callable, optional
        Receives one-line human messages (board found, sensor rate, ...).
    stop_requested : callable, optional
        Polled at the start of every period; True stops the run like Ctrl-C (the
        session sets it from SIGINT/SIGTERM so a period is never cut in half).
    """

    def __init__(self, rig: Rig, strategy, arm: Port | None, sensors: dict[str, Port], *,
                 fk: Callable[[np.ndarray], np.ndarray] | None = None, dry_run: bool = False,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 on_event: Callable[[str], None] | None = None,
                 stop_requested: Callable[[], bool] | None = None) -> None:
        missing = sorted(set(rig.sensors) - set(sensors))
        if missing:
            raise HardwareError(f"no port for sensor(s) {', '.join(missing)}")
        if arm is None and not dry_run:
            raise HardwareError("no arm port (only --dry-run runs without one)")
        self.rig = rig
        self.arm = arm
        self.dry_run = dry_run
        self.sensors = {n: _Sensor(n, sensors[n]) for n in rig.sensors}
        self.calib = rig.calibration
        self.model = rig.servo
        self.chain = rig.chain
        self.measured = self.chain.measured
        self.strategy = strategy
        self.fk = fk
        self.clock = clock
        self.sleep = sleep
        self.on_event = on_event or (lambda msg: None)
        self.stop_requested = stop_requested or (lambda: False)
        self.arm_parser = learm.FrameParser("to_host")
        self.budget = max_servos_per_move(rig.period_s, rig.arm_baud)
        self.time_ms = int(min(max(round(rig.period_s * 1000), learm.MOTION_TIME_MS_RANGE[0]),
                               learm.MOTION_TIME_MS_RANGE[1]))
        self.board_info: dict = {"generation": rig.board}
        g = rig.guard
        on = g.enabled and not dry_run  # a dry run moves nothing: its set points are reported, never stopped
        self.guard = SetpointGuard(g.max_reversal_deg if on else math.inf, g.max_excursion_deg if on else math.inf)
        self._hold_q: np.ndarray | None = None  # the model's joints once a move was sent (rad)
        self._last_sent = np.full(6, -1, dtype=int)
        self._rest_offset = np.zeros(6)
        self._still = np.zeros(6, dtype=int)
        self._rest_window: list[np.ndarray] = []

    # --- log layout --------------------------------------------------------------------
    def columns(self) -> list[str]:
        """CSV header of the run log: the simulation's ``{quantity}{joint}_{unit}`` style (joints 1..6)."""
        js = range(1, 7)
        cols = ["k", "t_s", "segment", "loop_ms", "overruns"]
        cols += [f"target{j}_deg" for j in js]
        cols += [f"set{j}_deg" for j in js]
        cols += [f"pulse{j}_us" for j in js]
        cols += [f"sent{j}" for j in js]
        cols += ["clamped"]
        for n in self.sensors:
            cols += [f"sensor_{n}_deg", f"sensor_{n}_age_ms"]
        cols += [f"q{j}_est_deg" for j in js]
        cols += [f"q{j}_measured" for j in js]  # 1: from the sensors, 0: the servo model's estimate only
        for n in self.sensors:
            cols += [f"sensor_{n}_dropped_bytes", f"sensor_{n}_bad_checksums"]
        cols += ["arm_dropped_bytes", "x_mm", "y_mm", "z_mm"]
        cols += list(self.strategy.log_columns)
        return cols

    # --- startup ---------------------------------------------------------------------
    def configure_sensors(self) -> None:
        if not self.rig.configure_sensors:
            return
        for s in self.sensors.values():
            s.port.write(witmotion.UNLOCK_FRAME)
        self.sleep(0.1)
        frame = witmotion.rate_frame(self.rig.sensor_rate_hz)
        for s in self.sensors.values():
            s.port.write(frame)
        self.sleep(0.1)
        self.on_event(f"sensors: output rate set to {self.rig.sensor_rate_hz} Hz (not saved)")

    def handshake(self) -> np.ndarray | None:
        """Talk to the board; return the six commanded pulses (joint order) if it can tell."""
        if self.dry_run or self.arm is None:
            self.board_info["handshake"] = "skipped (dry run)"
            return None
        link = BoardLink(self.arm, self.rig, self.arm_parser, self.clock, self.sleep, self.stop_requested)
        info, pulses = link.handshake(self.rig.board, self.calib.servo_id)
        self.board_info.update(info)
        if self.rig.board == "esp32":
            if info["servo_type"] != 1:
                self.on_event(f"warning: board reports servo type {info['servo_type']}, not 1 (PWM)")
            self.on_event(f"board: ESP32 generation, servo type {info['servo_type']}, "
                          f"firmware {info['version']}")
            return pulses
        self.on_event(f"board: LSC-6 generation, battery {info['battery_mv'] / 1000:.2f} V")
        if info["battery_mv"] < 6000:
            self.on_event("warning: battery below 6.0 V; servos may brown out")
        return pulses

    def poll_sensors(self, now: float) -> None:
        """Read every sensor port; a sensor's angle is the mean of the angle packets read now.

        At 100 Hz a sensor sends two packets per 20 ms period: their mean has half the
        noise variance of the latest one, at 5 ms more mean age (the dead time ``hw
        identify`` measures includes it). The mean is taken across the +-180 deg wrap.
        """
        for s in self.sensors.values():
            axes = [self.chain.sensor_axis_deg(s.name, pkt.roll_deg, pkt.pitch_deg, pkt.yaw_deg)
                    for pkt in s.parser.feed(s.port.read_available()) if isinstance(pkt, witmotion.Angle)]
            if axes:
                s.angle_packets += len(axes)
                s.last_time = now
                first = axes[0]
                s.axis_deg = first + float(np.mean([(a - first + 180.0) % 360.0 - 180.0 for a in axes]))
                s.pitch = self.chain.link_pitch(s.name, s.axis_deg)

    def wait_first_packets(self) -> None:
        start = self.clock()
        while True:
            now = self.clock()
            self.poll_sensors(now)
            waiting = [s for s in self.sensors.values() if s.last_time is None]
            if not waiting:
                return
            if now - start > self.rig.startup_timeout_s:
                s = waiting[0]
                raise HardwareError(
                    f"no angle packets from sensor {s.name!r} on {s.port.path} within "
                    f"{self.rig.startup_timeout_s} s ({s.parser.dropped_bytes} bytes dropped, "
                    f"{s.parser.bad_checksums} bad checksums): check the port, the baud rate "
                    f"({self.rig.sensor_baud[s.name]}) and that the sensor is on and paired")
            if self.stop_requested():  # Ctrl-C while waiting for the sensors: stop at once
                raise KeyboardInterrupt
            self.sleep(0.005)

    # --- the run -----------------------------------------------------------------------
    def _schedule(self, q0: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
        """Periods of the run, and per period (plus :data:`TARGET_PAD`) its segment and target (rad).

        Segment 0 is the lead-in (hold ``q0``), segment i the i-th target; period k takes the
        pose scheduled at ``k T``, clamped to the joint limits.
        """
        rig, T = self.rig, self.rig.period_s
        starts = np.cumsum([rig.lead_in_s] + [tg.hold_s for tg in rig.targets[:-1]])
        total = rig.lead_in_s + sum(tg.hold_s for tg in rig.targets)
        periods = max(1, int(math.ceil((total - 1e-6) / T)))
        k = np.arange(periods + TARGET_PAD)
        seg = np.searchsorted(starts, k * T + 1e-9, side="right")
        poses = np.vstack([q0] + [tg.pose for tg in rig.targets])
        return periods, seg, np.clip(poses[seg], self.calib.lower, self.calib.upper)

    def _send(self, want: np.ndarray, last: np.ndarray) -> np.ndarray:
        """Choose and send the servos of this period; return the bool mask sent."""
        changed = want != last
        sent = np.zeros(6, dtype=bool)
        if not changed.any():
            return sent
        prio = np.where(last < 0, np.inf, np.abs(want - last).astype(float))
        order = [j for j in np.argsort(-prio, kind="stable") if changed[j]][: self.budget]
        sent[order] = True
        if not self.dry_run and self.arm is not None:
            self.arm.write(learm.encode_move(
                [(int(self.calib.servo_id[j]), int(want[j])) for j in sorted(order)], self.time_ms))
        return sent

    def hold_setpoint(self) -> np.ndarray:
        """The set points (rad) that hold the joints where they are now (the safe stop's).

        A sensed joint: its freshest measured angle minus the offset between measured angle
        and set point it had when it last rested (calibration error and sag: what a servo
        holding a set point shows on the sensor), so a hold at rest changes nothing. (Moving
        the angle on by the measured speed over its age was tried: in a servo's overshoot the
        one-period speed is off by a factor 3 and the hold landed up to 2.7 deg away.)
        Without a sensor: the servo model's angle (driven with the pulses sent).
        """
        now = self.clock()
        try:  # the freshest sensor data
            self.poll_sensors(now)
        except HardwareError as exc:
            self.on_event(f"warning: sensors not read for the hold: {exc}")
        q = self.chain.estimate({n: s.pitch for n, s in self.sensors.items()}, self._hold_q)
        return np.where(self.measured, q - self._rest_offset, self._hold_q)

    def _track_rest(self, q_est: np.ndarray, applied: np.ndarray, changed: np.ndarray) -> None:
        """Keep the offset (measured - set point) of every sensed joint at rest.

        At rest: its set point unchanged for 0.3 s and its measured angle within 0.25 deg
        (the sensor noise) over the last 0.1 s.
        """
        self._still = np.where(changed, 0, self._still + 1)
        self._rest_window.append(q_est)
        n = int(round(0.1 / self.rig.period_s)) + 1
        if len(self._rest_window) > n:
            self._rest_window.pop(0)
        if len(self._rest_window) < n:
            return
        window = np.array(self._rest_window)
        still = np.ptp(window, axis=0) < math.radians(0.25)  # no motion beyond the sensor noise
        rest = (self._still >= int(round(0.3 / self.rig.period_s))) & self.measured & still
        self._rest_offset = np.where(rest, window.mean(axis=0) - applied, self._rest_offset)

    def send_hold(self) -> dict:
        """The safe stop: one move frame holding every servo where it is (docs/hardware.md).

        The hold angle of a sensed joint is its last measured estimate, of the others the
        servo model's (driven with the pulses sent); the move goes to all six servos with a
        time of one period (the set point jumps from the stale one to the joint, so the
        joint itself is asked to move by the estimate's error only). The board's read-back
        (Cmd 13 on the ESP32 board, Cmd 21 on the LSC-6) then verifies the commanded pulses.
        The action-group stop (Cmd 7) is never sent: it does not stop a servo move.

        Returns
        -------
        dict
            ``sent``, ``pulse_us`` (joint order), ``angle_deg``, ``verified`` (the read-back
            equals the hold), ``read_back_us`` or ``error``.
        """
        if self.dry_run or self.arm is None:
            return {"sent": False, "why": "dry run: nothing was commanded"}
        if self._hold_q is None:
            return {"sent": False, "why": "no move was sent yet: the servos hold the board's pulses"}
        cmd = self.calib.command(self.hold_setpoint())
        pulses = cmd.pulse_us.astype(int)
        out = {"sent": False, "pulse_us": pulses.tolist(), "angle_deg": np.degrees(cmd.angle).round(3).tolist()}
        # the servos whose stale pulse is farthest from the hold first, in frames of the period's budget
        # (a short frame is on the wire sooner); a servo already at its hold pulse is not sent
        need = np.abs(pulses - self._last_sent)
        order = [int(j) for j in np.argsort(-need, kind="stable") if need[j] > 0]
        try:
            for i in range(0, len(order), self.budget):
                chunk = sorted(order[i:i + self.budget])
                self.arm.write(learm.encode_move([(int(self.calib.servo_id[j]), int(pulses[j])) for j in chunk],
                                                 self.time_ms))
            out["sent"] = True
            link = BoardLink(self.arm, self.rig, self.arm_parser, self.clock, self.sleep)
            # read back once the hold is on the wire and the board's ramp has ended
            self.sleep(learm.move_frame_len(6) * 20.0 / self.rig.arm_baud + self.time_ms / 1000.0
                       + self.rig.period_s)
            rb = link.read_back(self.calib.servo_id).astype(int)
            out["read_back_us"] = rb.tolist()
            out["verified"] = bool(np.all(np.abs(rb - pulses) <= 1))
        except HardwareError as exc:
            out["error"] = str(exc)
            out["verified"] = False
            self.on_event(f"error: {'hold not verified' if out['sent'] else 'could not send the hold'}: {exc}")
        return out

    def run(self, log: LogSink) -> BenchResult:
        """Run the bench; never raises for a safety stop (see :class:`BenchResult`)."""
        t_begin = self.clock()
        series: dict[str, list] = {"t": [], "seg": [], "target": [], "q": []}
        state = {"k": 0, "overruns": 0, "max_loop": 0.0, "deferred": 0, "clamped": 0}
        status, reason = "completed", ""
        try:
            self._loop(log, series, state)
        except _SensorTimeout as exc:
            status, reason = "sensor_timeout", str(exc)
        except _GuardTrip as exc:
            status, reason = "setpoint_guard", str(exc)
        except KeyboardInterrupt:
            status, reason = "interrupted", "interrupted by the user (Ctrl-C)"
        except HardwareError as exc:
            status, reason = "hardware_error", str(exc)
        except BaseException:
            self.send_hold()
            raise
        hold = self.send_hold() if status != "completed" else {"sent": False, "why": "completed"}
        stop_sent = bool(hold["sent"])
        if status != "completed" and not self.dry_run:
            if stop_sent:
                reason += ("; hold sent to the arm (every servo to its measured position"
                           + (", verified by read-back)" if hold.get("verified") else ", NOT verified by read-back)"))
            else:
                reason += f"; no hold sent ({hold.get('why') or hold.get('error')})"
        joints = self._joint_summaries(series, status == "completed")
        stats = self.strategy.stats() if state["k"] else {}
        return BenchResult(
            status=status, reason=reason, strategy=self.strategy.name, dry_run=self.dry_run,
            period_s=self.rig.period_s, periods=state["k"], duration_s=self.clock() - t_begin,
            overruns=state["overruns"], max_loop_ms=state["max_loop"],
            deferred_servo_updates=state["deferred"], clamped_commands=state["clamped"],
            mpc_failures=int(stats.get("mpc", {}).get("fallbacks", 0)), stop_sent=stop_sent, hold=hold,
            setpoints=self.guard.report.to_dict(),
            board=self.board_info,
            sensors={n: {"port": s.port.path, "angle_packets": s.angle_packets,
                         "packets": s.parser.packets, "dropped_bytes": s.parser.dropped_bytes,
                         "bad_checksums": s.parser.bad_checksums,
                         "joint": self.chain.mounts[n].link} for n, s in self.sensors.items()},
            arm_dropped_bytes=self.arm_parser.dropped_bytes, joints=joints,
            log_rows=state["k"], strategy_stats=stats)

    def _joint_summaries(self, series: dict, completed: bool) -> list[JointSummary]:
        if len(series["t"]) < 2 or self.dry_run:  # a dry run never moved the arm: no step metrics
            return [JointSummary(j, bool(self.measured[j - 1])) for j in range(1, 7)]
        return summarise(np.array(series["t"]), np.array(series["seg"]),
                         np.degrees(np.array(series["target"])), np.degrees(np.array(series["q"])),
                         self.measured, self.rig.metrics, completed)

    def _loop(self, log: LogSink, series: dict, state: dict) -> None:
        rig, T = self.rig, self.rig.period_s
        self.configure_sensors()
        read_back = self.handshake()
        self.wait_first_packets()
        if read_back is not None:
            q_model = self.calib.to_angle(read_back)
            last_sent = read_back.astype(int)
        else:
            q_model = rig.start_pose.copy()
            last_sent = np.full(6, -1, dtype=int)
        pitch = {n: s.pitch for n, s in self.sensors.items()}
        q0 = self.chain.estimate(pitch, q_model)
        if read_back is not None:  # the servos rest at the read-back pulses: the sensors' offset from them
            self._rest_offset = np.where(self.measured, q0 - q_model, 0.0)
        q_model = q0.copy()
        periods, segments, targets = self._schedule(q0)
        self.strategy.reset(BenchContext(T, periods - 1, targets, q0.copy(), self.model, self.calib.lower.copy(),
                                         self.calib.upper.copy(), self.measured.copy(),
                                         1.0 / self.calib.us_per_rad))
        t0 = self.clock()
        deadline = t0
        k = 0
        applied, q_prev = q0.copy(), q0.copy()
        while True:
            if self.stop_requested():  # Ctrl-C / SIGTERM, acted on between periods
                raise KeyboardInterrupt
            tick = self.clock()
            t = tick - t0
            if k >= periods or self.strategy.finished:
                break
            self.poll_sensors(tick)
            for s in self.sensors.values():
                if tick - s.last_time > rig.sensor_timeout_s:
                    raise _SensorTimeout(
                        f"sensor {s.name!r} on {s.port.path} sent no angle packet for "
                        f"{tick - s.last_time:.2f} s (timeout {rig.sensor_timeout_s} s) at t = {t:.2f} s")
            for f in self.arm_parser.feed(self.arm.read_available() if self.arm is not None
                                          and not self.dry_run else b""):
                self.on_event(f"board sent an unexpected {type(f).__name__}")
            seg, target = int(segments[k]), targets[k]
            pitch = {n: s.pitch for n, s in self.sensors.items()}
            q_est = self.chain.estimate(pitch, q_model)
            qd = (q_est - q_prev) / T
            command = self.strategy.command(BenchObservation(k, t, q_est, qd, q_est, qd, self.measured, applied))
            if command.tau_ff is not None and np.any(command.tau_ff != 0.0):
                raise HardwareError(f"strategy {self.strategy.name!r} asks for a feed-forward torque; the "
                                    "LeArm servos take position set points only")
            u = np.asarray(command.theta_set, dtype=float)
            q_prev = q_est
            cmd = self.calib.command(u)
            state["clamped"] += int(cmd.clamped.any())
            sent = self._send(cmd.pulse_us, last_sent)
            state["deferred"] += int(np.count_nonzero(cmd.pulse_us != last_sent)) - int(sent.sum())
            last_sent = np.where(sent, cmd.pulse_us, last_sent)
            applied_before = applied
            applied = np.where(last_sent >= 0, self.calib.to_angle(last_sent), cmd.angle)
            trip = self.guard.update(seg, applied, target, q_est, applied_before)
            q_model = self.model.step(q_model, applied)
            self._last_sent = last_sent
            if sent.any() or self._hold_q is not None:
                self._hold_q = q_model
            self._track_rest(q_est, applied, sent)
            q_log = q_est
            tip = self.fk(q_log) * 1000.0 if self.fk is not None else np.full(3, math.nan)
            loop_ms = (self.clock() - tick) * 1000.0
            state["max_loop"] = max(state["max_loop"], loop_ms)
            row: list = [k, t, seg, loop_ms, state["overruns"]]
            row += np.degrees(target).tolist() + np.degrees(cmd.angle).tolist()
            row += last_sent.tolist() + [int(x) for x in sent] + [int(cmd.clamped.any())]
            for s in self.sensors.values():
                row += [s.axis_deg, (tick - s.last_time) * 1000.0]
            row += np.degrees(q_est).tolist()
            row += [int(m) for m in self.measured]
            for s in self.sensors.values():
                row += [s.parser.dropped_bytes, s.parser.bad_checksums]
            row += [self.arm_parser.dropped_bytes, *np.asarray(tip, float).tolist()]
            row += self.strategy.log_values()
            log.write(row)
            if trip is not None:  # after the row: the log shows the set point that tripped it
                raise _GuardTrip(trip)
            series["t"].append(t)
            series["seg"].append(seg)
            series["target"].append(target)
            series["q"].append(q_est)
            k += 1
            state["k"] = k
            deadline += T
            now = self.clock()
            if now > deadline:
                # overrun: start the next period at once and re-anchor the grid (no catch-up burst)
                state["overruns"] += 1
                deadline = now
                continue
            self.sleep(deadline - now)
