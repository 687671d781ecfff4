"""The bench loop (docs/hardware.md): sensors -> joint estimate -> strategy -> limits -> LeArm move.

Every period ``T`` (``hw.period_s``, 0.02 s):

1. read every sensor port, parse the BWT901CL stream, keep the latest angle of each;
   a sensor silent for longer than ``sensor_timeout_s`` stops the run;
2. estimate the joints (:class:`flexctl.hw.estimator.JointEstimator`): sensed chain
   joints from the link pitches, the others from the servo model's prediction;
3. run the strategy (:mod:`flexctl.hw.strategies`) on the current target pose;
4. clamp to the joint limits, convert with the calibration, clamp to the pulse
   limits (:class:`flexctl.hw.calibration.Calibration`);
5. send one move with time ``T`` holding the servos whose pulse changed, at most as
   many as fit in ``T`` at the arm's baud rate (9600 baud carries 19 bytes in 20 ms:
   four servos); the others follow next period, largest change first, and are counted;
6. log the period (flushed at once).

Safety: any stop other than a normal end (sensor timeout, Ctrl-C, a port failure, an
unexpected error) sends Stop (Cmd 7) to the arm before returning. A period that ends
after its deadline is an overrun: counted, the schedule skips ahead, never catches up.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from flexctl.config.hw import HwConfig
from flexctl.errors import HardwareError
from flexctl.hw import learm, witmotion
from flexctl.hw.calibration import Calibration
from flexctl.hw.estimator import JointEstimator
from flexctl.hw.metrics import JointSummary, summarise
from flexctl.hw.servo import ServoModel
from flexctl.hw.strategies import make_strategy

__all__ = ["Port", "LogSink", "BenchResult", "Bench", "BoardLink", "max_servos_per_move"]

STATUS_EXIT = {"completed": 0, "sensor_timeout": 7, "interrupted": 7, "hardware_error": 6}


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


def max_servos_per_move(period_s: float, baud: int) -> int:
    """How many servos one move may carry so that it fits in one period on the wire."""
    budget_bytes = period_s * baud / 10.0
    return max(1, min(6, int((budget_bytes - 7) // 3)))


class BoardLink:
    """Requests to the LeArm board and its replies (the handshake of a run, ``hw probe``).

    Parameters
    ----------
    arm : Port
    hw : HwConfig
        Baud rate and reply timeout (for the messages).
    parser : learm.FrameParser, optional
        Reply parser (kept by the caller to count dropped bytes).
    clock, sleep : callables
    """

    def __init__(self, arm: Port, hw: HwConfig, parser: learm.FrameParser | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 stop_requested: Callable[[], bool] | None = None) -> None:
        self.arm = arm
        self.hw = hw
        self.parser = parser if parser is not None else learm.FrameParser("to_host")
        self.clock = clock
        self.sleep = sleep
        self.stop_requested = stop_requested or (lambda: False)

    def request(self, frame: bytes, reply_type: type, what: str, board: str | None = None):
        """Send ``frame`` and wait for a ``reply_type`` frame; :class:`HardwareError` on timeout."""
        board = board or self.hw.board
        self.arm.write(frame)
        end = self.clock() + self.hw.reply_timeout_s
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
                                    f"within {self.hw.reply_timeout_s} s ({self.hw.arm_baud} baud); "
                                    f"{hint}")
            if self.stop_requested():  # Ctrl-C while waiting for the board: stop at once
                raise KeyboardInterrupt
            self.sleep(0.002)

    def handshake(self, board: str, servo_id: np.ndarray) -> tuple[dict, np.ndarray | None]:
        """Query a ``board`` generation: (info dict, commanded pulses in joint order or None).

        ESP32: version (``servo_type``, ``version``) and read-back (``read_back_us``);
        LSC-6: battery (``battery_mv``).
        """
        if board == "esp32":
            v = self.request(learm.encode_version_query(), learm.VersionReply, "version query", board)
            rb = self.request(learm.encode_read_back(), learm.ReadBackReply, "read-back", board)
            pulses = np.array([rb.pulses_us.get(int(sid), 0) for sid in servo_id], float)
            return ({"generation": "esp32", "servo_type": v.servo_type, "version": v.version,
                     "read_back_us": pulses.astype(int).tolist()}, pulses)
        b = self.request(learm.encode_battery_query(), learm.BatteryReply, "battery query", board)
        return {"generation": "lsc6", "battery_mv": b.millivolts}, None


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

    ``status`` is ``completed``, ``sensor_timeout``, ``interrupted`` or
    ``hardware_error``; :attr:`exit_code` maps it to 0, 7, 7, 6.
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
    board: dict
    sensors: dict
    arm_dropped_bytes: int
    joints: list[JointSummary]
    log_rows: int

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
    hw : HwConfig
    strategy : {"pd", "hierarchical"} or strategy object
        A name, or an object with the strategy interface of :mod:`flexctl.hw.strategies`
        (``reset``, ``update``, ``applied``, ``extras``, ``extra_columns``, ``failures``,
        ``name``); one with a true ``finished`` attribute ends the run early (the bring-up
        programs of :mod:`flexctl.hw.script`).
    arm : Port or None
        The LeArm board; None only with ``dry_run``.
    sensors : dict of name -> Port
        One port per configured sensor.
    robot_limits_deg : ndarray (6, 2), optional
        The robot model's joint limits, intersected with the servo limits.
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

    def __init__(self, hw: HwConfig, strategy, arm: Port | None, sensors: dict[str, Port], *,
                 robot_limits_deg: np.ndarray | None = None,
                 fk: Callable[[np.ndarray], np.ndarray] | None = None, dry_run: bool = False,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 on_event: Callable[[str], None] | None = None,
                 stop_requested: Callable[[], bool] | None = None) -> None:
        missing = sorted(set(hw.sensors) - set(sensors))
        if missing:
            raise HardwareError(f"no port for sensor(s) {', '.join(missing)}")
        if arm is None and not dry_run:
            raise HardwareError("no arm port (only --dry-run runs without one)")
        self.hw = hw
        self.arm = arm
        self.dry_run = dry_run
        self.sensors = {n: _Sensor(n, sensors[n]) for n in hw.sensors}
        self.calib = Calibration.from_config(hw, robot_limits_deg)
        self.model = ServoModel.from_config(hw.servo_model, hw.period_s)
        self.estimator = JointEstimator(hw)
        self.measured = self.estimator.measured
        self.strategy = (make_strategy(strategy, self.model, hw.mpc, self.calib.lower, self.calib.upper)
                         if isinstance(strategy, str) else strategy)
        self.fk = fk
        self.clock = clock
        self.sleep = sleep
        self.on_event = on_event or (lambda msg: None)
        self.stop_requested = stop_requested or (lambda: False)
        self.arm_parser = learm.FrameParser("to_host")
        self.budget = max_servos_per_move(hw.period_s, hw.arm_baud)
        self.time_ms = int(min(max(round(hw.period_s * 1000), learm.MOTION_TIME_MS_RANGE[0]),
                               learm.MOTION_TIME_MS_RANGE[1]))
        self.board_info: dict = {"generation": hw.board}

    # --- log layout --------------------------------------------------------------------
    def columns(self) -> list[str]:
        """CSV header of the run log (units in the names; joints 1..6)."""
        js = range(1, 7)
        cols = ["k", "time_s", "segment", "loop_ms", "overruns"]
        cols += [f"target_deg_j{j}" for j in js]
        cols += [f"setpoint_deg_j{j}" for j in js]
        cols += [f"pulse_us_j{j}" for j in js]
        cols += [f"sent_j{j}" for j in js]
        cols += ["clamped"]
        for n in self.sensors:
            cols += [f"sensor_deg_{n}", f"sensor_age_ms_{n}"]
        cols += [f"q_est_deg_j{j}" for j in js]
        for n in self.sensors:
            cols += [f"dropped_bytes_{n}", f"bad_checksums_{n}"]
        cols += ["arm_dropped_bytes", "tip_x_mm", "tip_y_mm", "tip_z_mm"]
        cols += list(self.strategy.extra_columns)
        return cols

    # --- startup ---------------------------------------------------------------------
    def configure_sensors(self) -> None:
        if not self.hw.configure_sensors:
            return
        for s in self.sensors.values():
            s.port.write(witmotion.UNLOCK_FRAME)
        self.sleep(0.1)
        frame = witmotion.rate_frame(self.hw.sensor_rate_hz)
        for s in self.sensors.values():
            s.port.write(frame)
        self.sleep(0.1)
        self.on_event(f"sensors: output rate set to {self.hw.sensor_rate_hz} Hz (not saved)")

    def handshake(self) -> np.ndarray | None:
        """Talk to the board; return the six commanded pulses (joint order) if it can tell."""
        if self.dry_run or self.arm is None:
            self.board_info["handshake"] = "skipped (dry run)"
            return None
        link = BoardLink(self.arm, self.hw, self.arm_parser, self.clock, self.sleep, self.stop_requested)
        info, pulses = link.handshake(self.hw.board, self.calib.servo_id)
        self.board_info.update(info)
        if self.hw.board == "esp32":
            if info["servo_type"] != 1:
                self.on_event(f"warning: board reports servo type {info['servo_type']}, not 1 (PWM)")
            self.on_event(f"board: ESP32 generation, servo type {info['servo_type']}, "
                          f"firmware {info['version']}")
            return pulses
        self.on_event(f"board: LSC-6 generation, battery {info['battery_mv'] / 1000:.2f} V")
        if info["battery_mv"] < 6000:
            self.on_event("warning: battery below 6.0 V; servos may brown out")
        return None

    def poll_sensors(self, now: float) -> None:
        for s in self.sensors.values():
            for pkt in s.parser.feed(s.port.read_available()):
                if isinstance(pkt, witmotion.Angle):
                    s.angle_packets += 1
                    s.last_time = now
                    s.axis_deg = self.estimator.sensor_axis_deg(s.name, pkt.roll_deg, pkt.pitch_deg,
                                                                pkt.yaw_deg)
                    s.pitch = self.estimator.link_pitch(s.name, s.axis_deg)

    def wait_first_packets(self) -> None:
        start = self.clock()
        while True:
            now = self.clock()
            self.poll_sensors(now)
            waiting = [s for s in self.sensors.values() if s.last_time is None]
            if not waiting:
                return
            if now - start > self.hw.startup_timeout_s:
                s = waiting[0]
                raise HardwareError(
                    f"no angle packets from sensor {s.name!r} on {s.port.path} within "
                    f"{self.hw.startup_timeout_s} s ({s.parser.dropped_bytes} bytes dropped, "
                    f"{s.parser.bad_checksums} bad checksums): check the port, the baud rate "
                    f"({self.hw.sensors[s.name].baud}) and that the sensor is on and paired")
            if self.stop_requested():  # Ctrl-C while waiting for the sensors: stop at once
                raise KeyboardInterrupt
            self.sleep(0.005)

    # --- the run -----------------------------------------------------------------------
    def _schedule(self) -> tuple[np.ndarray, list[np.ndarray]]:
        starts = [self.hw.lead_in_s]
        for tg in self.hw.targets[:-1]:
            starts.append(starts[-1] + tg.hold_s)
        targets = [np.radians(tg.pose_deg) for tg in self.hw.targets]
        return np.array(starts), targets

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

    def send_stop(self) -> bool:
        if self.dry_run or self.arm is None:
            return False
        try:
            self.arm.write(learm.encode_stop())
            return True
        except HardwareError as exc:
            self.on_event(f"error: could not send Stop: {exc}")
            return False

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
        except KeyboardInterrupt:
            status, reason = "interrupted", "interrupted by the user (Ctrl-C)"
        except HardwareError as exc:
            status, reason = "hardware_error", str(exc)
        except BaseException:
            self.send_stop()
            raise
        stop_sent = self.send_stop() if status != "completed" else False
        if status != "completed" and not self.dry_run:
            reason += "; Stop (Cmd 7) sent to the arm" if stop_sent else "; Stop could NOT be sent"
        joints = self._joint_summaries(series, status == "completed")
        return BenchResult(
            status=status, reason=reason, strategy=self.strategy.name, dry_run=self.dry_run,
            period_s=self.hw.period_s, periods=state["k"], duration_s=self.clock() - t_begin,
            overruns=state["overruns"], max_loop_ms=state["max_loop"],
            deferred_servo_updates=state["deferred"], clamped_commands=state["clamped"],
            mpc_failures=self.strategy.failures, stop_sent=stop_sent, board=self.board_info,
            sensors={n: {"port": s.port.path, "angle_packets": s.angle_packets,
                         "packets": s.parser.packets, "dropped_bytes": s.parser.dropped_bytes,
                         "bad_checksums": s.parser.bad_checksums,
                         "joint": self.hw.sensors[n].link} for n, s in self.sensors.items()},
            arm_dropped_bytes=self.arm_parser.dropped_bytes, joints=joints,
            log_rows=state["k"])

    def _joint_summaries(self, series: dict, completed: bool) -> list[JointSummary]:
        if len(series["t"]) < 2 or self.dry_run:  # a dry run never moved the arm: no step metrics
            return [JointSummary(j, bool(self.measured[j - 1])) for j in range(1, 7)]
        return summarise(np.array(series["t"]), np.array(series["seg"]),
                         np.degrees(np.array(series["target"])), np.degrees(np.array(series["q"])),
                         self.measured, self.hw.metrics, completed)

    def _loop(self, log: LogSink, series: dict, state: dict) -> None:
        hw, T = self.hw, self.hw.period_s
        self.configure_sensors()
        read_back = self.handshake()
        self.wait_first_packets()
        if read_back is not None:
            q_model = self.calib.to_angle(read_back)
            last_sent = read_back.astype(int)
        else:
            q_model = np.radians(hw.start_pose_deg)
            last_sent = np.full(6, -1, dtype=int)
        pitch = {n: s.pitch for n, s in self.sensors.items()}
        q0 = self.estimator.estimate(pitch, q_model)
        q_model = q0.copy()
        self.strategy.reset(q0)
        starts, targets = self._schedule()
        total = hw.lead_in_s + sum(tg.hold_s for tg in hw.targets)
        t0 = self.clock()
        deadline = t0
        k = 0
        while True:
            if self.stop_requested():  # Ctrl-C / SIGTERM, acted on between periods
                raise KeyboardInterrupt
            tick = self.clock()
            t = tick - t0
            if t >= total - 1e-6 or getattr(self.strategy, "finished", False):
                break
            self.poll_sensors(tick)
            for s in self.sensors.values():
                if tick - s.last_time > hw.sensor_timeout_s:
                    raise _SensorTimeout(
                        f"sensor {s.name!r} on {s.port.path} sent no angle packet for "
                        f"{tick - s.last_time:.2f} s (timeout {hw.sensor_timeout_s} s) at t = {t:.2f} s")
            for f in self.arm_parser.feed(self.arm.read_available() if self.arm is not None
                                          and not self.dry_run else b""):
                self.on_event(f"board sent an unexpected {type(f).__name__}")
            seg = int(np.searchsorted(starts, t, side="right"))
            target = q0 if seg == 0 else targets[seg - 1]
            target = np.clip(target, self.calib.lower, self.calib.upper)
            pitch = {n: s.pitch for n, s in self.sensors.items()}
            q_est = self.estimator.estimate(pitch, q_model)
            u = self.strategy.update(target, q_est, self.measured)
            cmd = self.calib.command(u)
            state["clamped"] += int(cmd.clamped.any())
            sent = self._send(cmd.pulse_us, last_sent)
            state["deferred"] += int(np.count_nonzero(cmd.pulse_us != last_sent)) - int(sent.sum())
            last_sent = np.where(sent, cmd.pulse_us, last_sent)
            applied = np.where(last_sent >= 0, self.calib.to_angle(last_sent), cmd.angle)
            self.strategy.applied(applied)
            q_model = self.model.step(q_model, applied)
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
            for s in self.sensors.values():
                row += [s.parser.dropped_bytes, s.parser.bad_checksums]
            row += [self.arm_parser.dropped_bytes, *np.asarray(tip, float).tolist()]
            row += self.strategy.extras()
            log.write(row)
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
