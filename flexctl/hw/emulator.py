"""Bench emulator: a LeArm board, six servos and BWT901CL sensors on pseudo-terminals.

:class:`BenchPhysics` is the emulated bench, time-stepped in 1 ms steps and free of
I/O: the board (moves ramp the pulse linearly over their time, clamped to 20-30000 ms;
the action-group stop changes no move; unload; go home; version / read-back (Cmd 13 and
Cmd 21) / battery replies per board generation, after a reply latency), the servos
(:class:`flexctl.hw.servo.EmulatedServos`, per joint: a deadband growing with the gravity
load, top speed, motor lag, backlash, a servo sign; the command held per 20 ms PWM frame,
the *true* calibration and gravity sag of :class:`flexctl.config.hw.EmulatorConfig`) and the sensors (link pitch
from the true joints, delayed by the sensor latency, plus noise).

:class:`BenchEmulator` puts it on ``os.openpty`` pseudo-terminals in a thread: it
applies host commands after their 9600-baud wire time, streams 0x51-0x54 packets at
the configured rate (10 Hz until the host sends unlock + rate frames), and injects
:class:`Faults`. What it does not model: link dynamics coupling between joints,
supply sag, servo heating, Bluetooth dropouts other than ``silent-after``,
USB latency jitter.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexctl.config.hw import HwConfig
from flexctl.errors import HardwareError, InputError
from flexctl.hw import learm, witmotion
from flexctl.hw.servo import EmulatedServos
from flexctl.hw.setup import sensor_chain

__all__ = ["Faults", "parse_faults", "BenchPhysics", "BenchEmulator", "SimulatedBench", "FAULTS_HELP",
           "SERVO_FAMILY_RANGES", "draw_servo_family"]

FAULTS_HELP = (
    "Comma-separated faults: 'boot-text' (ASCII banner on the arm port before its first "
    "reply and on every sensor port when the host first talks), 'garbage' (bursts of random "
    "bytes, rich in 0x55, in every stream about 4 times a second), 'bad-checksum' (every 5th "
    "sensor packet with a wrong checksum), 'silent-after=SECONDS' or "
    "'silent-after=SECONDS:NAME' (all sensors, or sensor NAME, stop streaming SECONDS after "
    "the host first talks to the emulator).")

ARM_BOOT_TEXT = (b"\r\nESP-ROM:esp32s3-20210327\r\nbuild: Mar 27 2021\r\nrst:0x1 (POWERON)"
                 b"\r\nLeArm controller ready. Mode: PC (USB)\r\n")
SENSOR_BOOT_TEXT = b"\r\n+READY\r\nWT901BLE/BWT901CL SPP\r\nOK\r\n"
_PWM_FRAME_S = 0.020
_DT = 0.001


@dataclass(frozen=True)
class Faults:
    """Faults to inject (see :data:`FAULTS_HELP`)."""

    boot_text: bool = False
    garbage: bool = False
    bad_checksum: bool = False
    silent_after_s: float | None = None
    silent_sensor: str | None = None

    def to_dict(self) -> dict:
        return {"boot_text": self.boot_text, "garbage": self.garbage,
                "bad_checksum": self.bad_checksum, "silent_after_s": self.silent_after_s,
                "silent_sensor": self.silent_sensor}


def parse_faults(text: str | None, sensor_names: list[str] | tuple[str, ...] = ()) -> Faults:
    """Parse ``--faults`` (e.g. ``boot-text,garbage,silent-after=2.0``).

    Raises
    ------
    InputError
        Unknown fault, bad number, unknown sensor name.
    """
    kw: dict = {}
    for item in (p.strip() for p in (text or "").split(",")):
        if not item:
            continue
        key, _, value = item.partition("=")
        if key in ("boot-text", "garbage", "bad-checksum") and not value:
            kw[key.replace("-", "_")] = True
        elif key == "silent-after" and value:
            secs, _, name = value.partition(":")
            try:
                s = float(secs)
            except ValueError:
                raise InputError(f"--faults: silent-after needs seconds, got {secs!r}") from None
            if not (math.isfinite(s) and s >= 0.0):
                raise InputError(f"--faults: silent-after must be >= 0 s, got {secs!r}")
            if name and sensor_names and name not in sensor_names:
                raise InputError(f"--faults: unknown sensor {name!r} in silent-after; the config "
                                 f"names {', '.join(sensor_names)}")
            kw["silent_after_s"] = s
            kw["silent_sensor"] = name or None
        else:
            raise InputError(f"--faults: unknown fault {item!r}. {FAULTS_HELP}")
    return Faults(**kw)


#: The servo families the bench must serve (docs/hardware.md): per joint, drawn uniformly.
SERVO_FAMILY_RANGES = {"servo_gain_1_s": (5.0, 25.0), "motor_lag_s": (0.010, 0.070),
                       "deadband_deg": (0.05, 0.5), "rate_limit_deg_s": (100.0, 300.0),
                       "backlash_deg": (0.0, 0.3)}


def draw_servo_family(rng: np.random.Generator) -> dict:
    """One servo family: per joint (6 values each) a draw from :data:`SERVO_FAMILY_RANGES`.

    Returns a dict of ``hw.emulator`` fields (lists of six floats, rounded to 4 digits).
    """
    return {k: np.round(rng.uniform(lo, hi, 6), 4).tolist() for k, (lo, hi) in SERVO_FAMILY_RANGES.items()}


def _vec(x) -> np.ndarray:
    v = np.asarray(x, dtype=float)
    return np.full(6, float(v)) if v.ndim == 0 else v.reshape(6).copy()


class BenchPhysics:
    """The emulated bench without I/O (see module docstring). Time ``t`` in s.

    Parameters
    ----------
    hw : HwConfig
    rng : numpy.random.Generator
        Sensor noise.
    """

    def __init__(self, hw: HwConfig, rng: np.random.Generator) -> None:
        em = hw.emulator
        self.hw = hw
        self.rng = rng
        self.board = hw.board
        servos = [hw.servo_for_joint(j) for j in range(1, 7)]
        self.servo_id = np.array([s.servo_id for s in servos])
        self.nom_centre = np.array([s.centre_us for s in servos], float)
        sign = np.array([s.sign for s in servos], float)
        self.true_centre = self.nom_centre + np.asarray(em.centre_error_us, float)
        self.true_us_per_rad = (sign * np.asarray(em.servo_sign, float) * np.degrees([s.us_per_deg for s in servos])
                                * (1.0 + np.asarray(em.scale_error, float)))
        self.sag = np.radians(em.gravity_sag_deg)
        self.chain = list(hw.planar_chain)
        p0 = np.radians(em.start_pose_deg)
        start_pulse = np.rint(self.true_centre + self.true_us_per_rad * p0)
        # board ramp state per joint: from-pulse, to-pulse, start time, duration
        self._from = start_pulse.copy()
        self._to = start_pulse.copy()
        self._t0 = np.zeros(6)
        self._dur = np.full(6, 1e-9)
        self.servos = EmulatedServos(em.servo_gain_1_s, np.radians(_vec(em.rate_limit_deg_s)),
                                     em.motor_lag_s, np.radians(_vec(em.deadband_deg)), p0,
                                     backlash_rad=np.radians(_vec(em.backlash_deg)),
                                     deadband_load_rad=np.radians(_vec(em.deadband_load_deg)))
        self.reply_latency_s = em.read_back_latency_s
        self._chain_mask = np.isin(np.arange(1, 7), self.chain)
        self.t = 0.0
        self._pwm_next = 0.0
        self._cmd = self._command(self.board_pulse(0.0))
        self.estimator = sensor_chain(hw)
        self.latency = em.sensor_latency_s
        self.noise = math.radians(em.sensor_noise_deg)
        n_hist = int(round(max(self.latency, 0.0) / _DT)) + 3
        self._hist: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=n_hist)
        self._hist.append((0.0, self.servos.p.copy(), self.servos.v.copy()))
        self.counts = {"moves": 0, "action_stops": 0, "unloads": 0, "go_home": 0, "version": 0,
                       "read_back": 0, "battery": 0, "ignored": 0}

    # --- board ---------------------------------------------------------------------
    def board_pulse(self, t: float) -> np.ndarray:
        """The board's commanded pulses (joint order) at time ``t``."""
        frac = np.clip((t - self._t0) / self._dur, 0.0, 1.0)
        return self._from + (self._to - self._from) * frac

    def _ramp(self, joint_idx: int, pulse: float, time_ms: int, t: float) -> None:
        lo, hi = learm.MOTION_TIME_MS_RANGE
        cur = self.board_pulse(t)[joint_idx]
        self._from[joint_idx] = cur
        self._to[joint_idx] = float(pulse)
        self._t0[joint_idx] = t
        self._dur[joint_idx] = min(max(time_ms, lo), hi) / 1000.0

    def handle(self, frame, t: float) -> bytes | None:
        """Apply one decoded host command at time ``t``; return the reply bytes, if any.

        A command the board generation lacks is ignored (counted). The action-group stop
        (Cmd 7) stops a stored action group, and the emulated board runs none: it changes
        no servo move (as on the real board). An unload lets the servos go limp until their
        next move.
        """
        supported = learm.BOARD_COMMANDS[self.board]
        kind = {learm.Move: learm.CMD_MOVE, learm.ActionStop: learm.CMD_ACTION_STOP,
                learm.VersionQuery: learm.CMD_VERSION, learm.GoHome: learm.CMD_GO_HOME,
                learm.ReadBackQuery: learm.CMD_READ_BACK, learm.BatteryQuery: learm.CMD_BATTERY,
                learm.Unload: learm.CMD_UNLOAD, learm.PositionQuery: learm.CMD_POSITION_READ}[type(frame)]
        if kind not in supported:
            self.counts["ignored"] += 1
            return None
        if isinstance(frame, learm.Move):
            self.counts["moves"] += 1
            for sid, pulse in frame.pulses_us.items():
                idx = np.flatnonzero(self.servo_id == sid)
                if idx.size and 500 <= pulse <= 2500:
                    self._ramp(int(idx[0]), pulse, frame.time_ms, t)
                    self.servos.limp[int(idx[0])] = False
            return None
        if isinstance(frame, learm.ActionStop):
            self.counts["action_stops"] += 1
            return None
        if isinstance(frame, learm.Unload):
            self.counts["unloads"] += 1
            self.servos.limp |= np.isin(self.servo_id, frame.servo_ids)
            return None
        if isinstance(frame, learm.GoHome):
            self.counts["go_home"] += 1
            for i in range(6):
                self._ramp(i, 1500.0, 1500, t)
            return None
        if isinstance(frame, learm.VersionQuery):
            self.counts["version"] += 1
            return learm.encode_version_reply(1, self.hw.emulator.firmware_version)
        cur = np.rint(self.board_pulse(t)).astype(int)
        by_id = {int(self.servo_id[i]): int(cur[i]) for i in range(6)}
        if isinstance(frame, learm.ReadBackQuery):
            self.counts["read_back"] += 1
            return learm.encode_read_back_reply(by_id)
        if isinstance(frame, learm.PositionQuery):
            self.counts["read_back"] += 1
            return learm.encode_position_reply([(sid, by_id[sid]) for sid in frame.servo_ids])
        self.counts["battery"] += 1
        return learm.encode_battery_reply(self.hw.emulator.battery_mv)

    # --- servos ----------------------------------------------------------------------
    def _command(self, pulse: np.ndarray) -> np.ndarray:
        c = (pulse - self.true_centre) / self.true_us_per_rad
        pitch = 0.0
        out = c.copy()
        for j in self.chain:
            pitch += self.servos.p[j - 1]
            out[j - 1] -= self.sag[j - 1] * math.cos(pitch)
        return out

    def advance(self, t_to: float) -> None:
        """Integrate the servos up to ``t_to`` in 1 ms steps."""
        while self.t + _DT <= t_to + 1e-12:
            if self.t >= self._pwm_next:
                self._cmd = self._command(self.board_pulse(self.t))
                self._pwm_next += _PWM_FRAME_S
            pitch = np.cumsum(np.where(self._chain_mask, self.servos.p, 0.0))
            self.servos.step(self._cmd, _DT, np.where(self._chain_mask, np.cos(pitch), 0.0))
            self.t += _DT
            self._hist.append((self.t, self.servos.p.copy(), self.servos.v.copy()))

    @property
    def servo_command(self) -> np.ndarray:
        """The command (rad, joint order) the servos hold in the current PWM frame."""
        return self._cmd.copy()

    @property
    def joints(self) -> np.ndarray:
        """True joint angles (rad)."""
        return self.servos.p.copy()

    # --- sensors ---------------------------------------------------------------------
    def sensor_packets(self, name: str, bad_checksum: bool = False) -> bytes:
        """One sample of sensor ``name`` at the current time: 0x51, 0x52, 0x53, 0x54 packets."""
        p, v = self._hist[0][1], self._hist[0][2]  # the oldest entry is ~latency old
        pitch = self.estimator.pitches_from_joints(p)[name]
        rate = self.estimator.pitches_from_joints(v)[name]
        s = self.hw.sensors[name]
        sign = -s.sign if name in self.hw.emulator.reversed_sensors else s.sign
        reading = s.zero_deg + sign * math.degrees(pitch) + math.degrees(self.rng.normal(0.0, self.noise))
        others = [0.4 + self.rng.normal(0.0, 0.02), -0.3 + self.rng.normal(0.0, 0.02),
                  12.0 + 0.01 * self.t]
        axes = {"roll": others[0], "pitch": others[1], "yaw": others[2]}
        axes[s.axis] = reading
        angle = witmotion.encode_angle(axes["roll"], axes["pitch"], axes["yaw"], version=0x1234)
        if bad_checksum:
            angle = angle[:-1] + bytes([(angle[-1] + 1) & 0xFF])
        acc = witmotion.encode_accel(-math.sin(pitch), 0.0, math.cos(pitch))
        gyro = witmotion.encode_gyro(math.degrees(rate) * sign, 0.0, 0.0)
        mag = witmotion.encode_mag(1200, -300, 4100)
        return acc + gyro + angle + mag


@dataclass
class _SensorPort:
    name: str
    master: int
    slave: int
    path: str
    rate_hz: float = 10.0
    unlocked: bool = False
    next_t: float = 0.0
    samples: int = 0
    parser: witmotion.ConfigParser = field(default_factory=witmotion.ConfigParser)
    out: bytearray = field(default_factory=bytearray)
    silent: bool = False
    overflow_bytes: int = 0


def _open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line editing: the host sees bytes as sent
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class BenchEmulator:
    """The emulated bench on pseudo-terminals, run in a background thread.

    Parameters
    ----------
    hw : HwConfig
    faults : Faults
    rng : numpy.random.Generator
    on_event : callable, optional
        Called with a dict for notable events (host connected, stop received, rate
        changed, fault injected); called from the emulator thread.

    Attributes
    ----------
    ports : dict
        ``{"arm": path, "sensors": {name: path}}``.
    """

    def __init__(self, hw: HwConfig, faults: Faults | None = None,
                 rng: np.random.Generator | None = None,
                 on_event: Callable[[dict], None] | None = None) -> None:
        self.hw = hw
        self.faults = faults or Faults()
        self.rng = rng if rng is not None else np.random.default_rng(hw.emulator.seed)
        self.on_event = on_event
        self.physics = BenchPhysics(hw, self.rng)
        self._fds: list[int] = []
        try:
            am, aslv, apath = _open_pty()
            self._fds += [am, aslv]
            self._arm = (am, aslv, apath)
            self._sensors: dict[str, _SensorPort] = {}
            for name in hw.sensors:
                m, s, p = _open_pty()
                self._fds += [m, s]
                self._sensors[name] = _SensorPort(name, m, s, p)
        except OSError as exc:
            self._close_fds()
            raise HardwareError(f"cannot create pseudo-terminals for the emulator: {exc}") from None
        self.ports = {"arm": apath, "sensors": {n: sp.path for n, sp in self._sensors.items()}}
        self._arm_parser = learm.FrameParser("to_board")
        self._arm_queue: deque[tuple[float, bytes]] = deque()
        self._wire_free = 0.0
        self._arm_out = bytearray()
        self._arm_replies: deque[tuple[float, bytes]] = deque()
        self._arm_replied = False
        self._connect_t: float | None = None
        self._garbage_next = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self.error: BaseException | None = None
        self.events: list[dict] = []
        self.truth: list[tuple[float, np.ndarray]] = []
        self._lock = threading.RLock()

    # --- lifecycle -------------------------------------------------------------------
    def start(self) -> "BenchEmulator":
        """Start the emulator thread."""
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="flexctl-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the pseudo-terminals."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._close_fds()

    def __enter__(self) -> "BenchEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _close_fds(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = []

    @property
    def counts(self) -> dict:
        """Commands the board received so far (moves, stops, ...)."""
        with self._lock:
            return dict(self.physics.counts)

    def host_time_s(self) -> float | None:
        """Seconds since the host first talked to the emulator (the time base of :meth:`truth_array`)."""
        with self._lock:
            return None if self._connect_t is None else self._now() - self._connect_t

    def truth_array(self) -> np.ndarray:
        """Recorded true joint angles: (n, 7) array of [time_s since host connect, q1..q6 rad]."""
        with self._lock:
            rows = [[t, *q] for t, q in self.truth]
        return np.asarray(rows, dtype=float).reshape(-1, 7)

    def _event(self, kind: str, **data) -> None:
        ev = {"event": kind, "time_s": round(time.monotonic() - self._t0, 4), **data}
        with self._lock:
            self.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    # --- the loop --------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # report to the owner instead of dying silently
            self.error = exc
            self._event("error", message=f"{type(exc).__name__}: {exc}")

    def _now(self) -> float:
        return time.monotonic() - self._t0

    def _connected(self, t: float) -> None:
        if self._connect_t is not None:
            return
        self._connect_t = t
        self._event("host-connected")
        if self.faults.boot_text:
            for sp in self._sensors.values():
                sp.out += SENSOR_BOOT_TEXT
            self._event("fault", fault="boot-text")

    def _loop(self) -> None:
        arm_m = self._arm[0]
        masters = [arm_m] + [sp.master for sp in self._sensors.values()]
        by_fd = {sp.master: sp for sp in self._sensors.values()}
        last_truth = -1.0
        while not self._stop.is_set():
            readable, _, _ = select.select(masters, [], [], 0.001)
            t = self._now()
            for fd in readable:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    data = b""
                if not data:
                    continue
                self._connected(t)
                if fd == arm_m:
                    start = max(t, self._wire_free)
                    self._wire_free = start + len(data) * 10.0 / self.hw.arm_baud
                    self._arm_queue.append((self._wire_free, data))
                else:
                    self._sensor_input(by_fd[fd], data, t)
            with self._lock:
                self.physics.advance(t)
                while self._arm_queue and self._arm_queue[0][0] <= t:
                    _, data = self._arm_queue.popleft()
                    for frame in self._arm_parser.feed(data):
                        self._arm_frame(frame, t)
                while self._arm_replies and self._arm_replies[0][0] <= t:
                    self._arm_out += self._arm_replies.popleft()[1]
                if self._connect_t is not None and t - last_truth >= 0.005:
                    self.truth.append((t - self._connect_t, self.physics.joints))
                    last_truth = t
                self._sensor_output(t)
            self._flush(arm_m, self._arm_out)
            for sp in self._sensors.values():
                self._flush_sensor(sp)

    def _arm_frame(self, frame, t: float) -> None:
        reply = self.physics.handle(frame, t)
        if isinstance(frame, learm.ActionStop):
            self._event("action-stop")
        elif isinstance(frame, learm.Unload):
            self._event("unload", servo_ids=list(frame.servo_ids))
        elif isinstance(frame, learm.GoHome):
            self._event("go-home")
        if reply is None:
            return
        if not self._arm_replied and self.faults.boot_text:
            self._arm_out += ARM_BOOT_TEXT
        if self.faults.garbage:
            self._arm_out += self._garbage()
        self._arm_replied = True
        self._arm_replies.append((t + self.physics.reply_latency_s, reply))

    def _sensor_input(self, sp: _SensorPort, data: bytes, t: float) -> None:
        for fr in sp.parser.feed(data):
            if fr.reg == witmotion.REG_UNLOCK and fr.value == 0xB588:
                sp.unlocked = True
            elif fr.reg == witmotion.REG_RATE and sp.unlocked:
                rates = {v: k for k, v in witmotion.RATE_CODES.items()}
                if fr.value in rates:
                    sp.rate_hz = float(rates[fr.value])
                    self._event("sensor-rate", sensor=sp.name, rate_hz=sp.rate_hz)
            elif fr.reg == witmotion.REG_SAVE and sp.unlocked:
                self._event("sensor-save", sensor=sp.name)

    def _garbage(self) -> bytes:
        n = int(self.rng.integers(1, 40))
        g = bytearray(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        for i in self.rng.integers(0, n, max(1, n // 4)):
            g[int(i)] = 0x55  # header bytes make resynchronisation non-trivial
        if n > 2:
            g[1] = 0x53
        return bytes(g)

    def _sensor_output(self, t: float) -> None:
        f = self.faults
        if f.garbage and self._connect_t is not None and t >= self._garbage_next:
            self._garbage_next = t + 0.25
            for sp in self._sensors.values():
                sp.out += self._garbage()
        for sp in self._sensors.values():
            if t < sp.next_t:
                continue
            sp.next_t = max(sp.next_t + 1.0 / sp.rate_hz, t)
            silent = (f.silent_after_s is not None and self._connect_t is not None
                      and t - self._connect_t >= f.silent_after_s
                      and (f.silent_sensor is None or f.silent_sensor == sp.name))
            if silent:
                if not sp.silent:
                    sp.silent = True
                    self._event("fault", fault="silent", sensor=sp.name)
                continue
            sp.samples += 1
            bad = f.bad_checksum and sp.samples % 5 == 0
            sp.out += self.physics.sensor_packets(sp.name, bad_checksum=bad)

    def _flush(self, fd: int, buf: bytearray) -> int:
        if not buf:
            return 0
        try:
            n = os.write(fd, bytes(buf))
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError:
            n = len(buf)  # nobody listening: the bytes are lost, as on a real line
        del buf[:n]
        return n

    def _flush_sensor(self, sp: _SensorPort) -> None:
        self._flush(sp.master, sp.out)
        if len(sp.out) > 4096:  # no reader: drop the oldest, like a full UART FIFO
            sp.overflow_bytes += len(sp.out) - 4096
            del sp.out[:len(sp.out) - 4096]


class _SimArm:
    label = "arm"
    path = "simulated arm"

    def __init__(self, sim: "SimulatedBench") -> None:
        self.sim = sim

    def write(self, data: bytes) -> None:
        self.sim._arm_write(data)

    def read_available(self) -> bytes:
        out = bytes(self.sim._reply)
        self.sim._reply.clear()
        return out


class _SimSensor:
    def __init__(self, sim: "SimulatedBench", name: str) -> None:
        self.sim = sim
        self.name = name
        self.label = f"sensor {name!r}"
        self.path = f"simulated {name}"

    def write(self, data: bytes) -> None:
        """Configuration frames are accepted and ignored (the stream runs at ``hw.sensor_rate_hz``)."""

    def read_available(self) -> bytes:
        buf = self.sim._sensor_out[self.name]
        out = bytes(buf)
        buf.clear()
        return out


class SimulatedBench:
    """The emulated bench in simulated time, without pseudo-terminals or threads.

    For :class:`flexctl.hw.loop.Bench`: pass :attr:`arm`, :attr:`sensors`, :meth:`clock`
    and :meth:`sleep`; time advances only in :meth:`sleep`, so a run is deterministic and
    takes the CPU time of the loop, not the bench time. Host commands apply after their
    wire time at ``hw.arm_baud``; sensors stream at ``hw.sensor_rate_hz`` from the start;
    no faults. ``compute_s`` is charged as loop time on every clock read after a sleep
    (a stand-in for the host's work in a period).

    Parameters
    ----------
    hw : HwConfig
        The emulated bench (its ``emulator`` section is the truth).
    rng : numpy.random.Generator
    compute_s : float
    """

    def __init__(self, hw: HwConfig, rng: np.random.Generator, compute_s: float = 0.004) -> None:
        self.hw = hw
        self.physics = BenchPhysics(hw, rng)
        self.now = 0.0
        self.compute_s = compute_s
        self._charged = True
        self._queue: deque[tuple[float, bytes]] = deque()
        self._parser = learm.FrameParser("to_board")
        self._wire_free = 0.0
        self._reply = bytearray()
        self._replies: deque[tuple[float, bytes]] = deque()
        self._sensor_out = {n: bytearray() for n in hw.sensors}
        self._next_sample = 0.0
        self.arm = _SimArm(self)
        self.sensors = {n: _SimSensor(self, n) for n in hw.sensors}

    def _arm_write(self, data: bytes) -> None:
        start = max(self.now, self._wire_free)
        self._wire_free = start + len(data) * 10.0 / self.hw.arm_baud
        self._queue.append((self._wire_free, bytes(data)))

    def clock(self) -> float:
        """Simulated time (s)."""
        if not self._charged:
            self._charged = True
            self._advance(self.now + self.compute_s)
        return self.now

    def sleep(self, seconds: float) -> None:
        """Advance simulated time by ``seconds``."""
        self._advance(self.now + max(float(seconds), 0.0))
        self._charged = False

    def _advance(self, end: float) -> None:
        period = 1.0 / self.hw.sensor_rate_hz
        while True:
            t = min([end, self._next_sample] + ([self._queue[0][0]] if self._queue else [])
                    + ([self._replies[0][0]] if self._replies else []))
            self.physics.advance(t)
            self.now = t
            while self._queue and self._queue[0][0] <= t + 1e-12:
                for frame in self._parser.feed(self._queue.popleft()[1]):
                    reply = self.physics.handle(frame, t)
                    if reply is not None:
                        self._replies.append((t + self.physics.reply_latency_s, reply))
            while self._replies and self._replies[0][0] <= t + 1e-12:
                self._reply += self._replies.popleft()[1]
            if t >= self._next_sample - 1e-12:
                for n, buf in self._sensor_out.items():
                    buf += self.physics.sensor_packets(n)
                self._next_sample += period
            if t >= end - 1e-12:
                return
