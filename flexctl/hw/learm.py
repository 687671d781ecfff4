"""LeArm servo-board protocol (docs/hardware.md): pure bytes in, bytes out, no I/O.

Frame: ``0x55 0x55 Len Cmd params...`` with ``Len = len(params) + 2``; 16-bit values
little-endian; no checksum. Host -> board commands:

====  ==================  ==========================================  ===============
Cmd   name                params                                      boards
====  ==================  ==========================================  ===============
1     version query       (none); reply ``55 55 04 01 type ver``      esp32
3     move                count, time_ms u16, (id, pulse u16)*        esp32, lsc6
7     action-group stop   (none): stops a stored action group; it     esp32, lsc6
                          does NOT stop a servo move (never used to
                          stop the arm: the hold is a move frame)
12    go home             (none)                                      esp32
13    read back           (none); reply ``55 55 14 0D (id u16)*6``    esp32
15    battery             (none); reply ``55 55 04 0F mV u16``        lsc6
20    unload servos       count, id*: servos go limp                  lsc6
21    position read       count, id*; reply count, (id, pulse u16)*   lsc6
====  ==================  ==========================================  ===============

Commands 3, 7, 15, 20 and 21 are those of the public LSC-series protocol (the PyPI
``xarm`` package and ccourson/LewanSoul-xArm agree on them; ``tests/hw/test_xarm_protocol.py``
checks the frames byte for byte against ``xarm``). 1, 12 and 13 are the ESP32 board's,
for which no public implementation exists to check against; each is sent only to that
generation. On PWM servos a read-back (13 or 21) reports the board's commanded pulse,
not the shaft angle.

Example (docs/hardware.md): ``55 55 08 03 01 E8 03 01 D0 07`` moves servo 1 to 2000 us in 1000 ms.

Without a checksum, :class:`FrameParser` accepts a frame only when its ``Len`` is the
one its ``Cmd`` must have in the parser's direction; anything else drops one byte
and rescans (the ESP32 board prints ASCII boot text on the same port).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Literal, Mapping

__all__ = [
    "HEADER",
    "CMD_VERSION",
    "CMD_MOVE",
    "CMD_ACTION_STOP",
    "CMD_GO_HOME",
    "CMD_READ_BACK",
    "CMD_BATTERY",
    "CMD_UNLOAD",
    "CMD_POSITION_READ",
    "BOARD_COMMANDS",
    "MOTION_TIME_MS_RANGE",
    "move_frame_len",
    "encode_move",
    "encode_action_stop",
    "encode_unload",
    "encode_position_query",
    "encode_position_reply",
    "encode_version_query",
    "encode_go_home",
    "encode_read_back",
    "encode_battery_query",
    "encode_version_reply",
    "encode_read_back_reply",
    "encode_battery_reply",
    "Move",
    "ActionStop",
    "Unload",
    "PositionQuery",
    "PositionReply",
    "VersionQuery",
    "GoHome",
    "ReadBackQuery",
    "BatteryQuery",
    "VersionReply",
    "ReadBackReply",
    "BatteryReply",
    "FrameParser",
]

HEADER = b"\x55\x55"
CMD_VERSION = 1
CMD_MOVE = 3
CMD_ACTION_STOP = 7
CMD_GO_HOME = 12
CMD_READ_BACK = 13
CMD_BATTERY = 15
CMD_UNLOAD = 20
CMD_POSITION_READ = 21

#: Commands each board generation understands (host -> board).
BOARD_COMMANDS: dict[str, frozenset[int]] = {
    "esp32": frozenset({CMD_VERSION, CMD_MOVE, CMD_ACTION_STOP, CMD_GO_HOME, CMD_READ_BACK}),
    "lsc6": frozenset({CMD_MOVE, CMD_ACTION_STOP, CMD_BATTERY, CMD_UNLOAD, CMD_POSITION_READ}),
}
#: The board clamps a move's time to this range (ms).
MOTION_TIME_MS_RANGE = (20, 30000)
_N_SERVOS = 6


def _u16(value: int, what: str) -> bytes:
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"{what} must be an int, got {type(value).__name__}")
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"{what} must fit in 16 bits (0..65535), got {value}")
    return value.to_bytes(2, "little")


def _frame(cmd: int, params: bytes = b"") -> bytes:
    return HEADER + bytes([len(params) + 2, cmd]) + params


def move_frame_len(count: int) -> int:
    """Total bytes on the wire of a move frame for ``count`` servos (``Len + 2``)."""
    return 3 * count + 5 + 2


def encode_move(pulses_us: Mapping[int, int] | Iterable[tuple[int, int]], time_ms: int) -> bytes:
    """Move (Cmd 3): servos to ``pulse_us`` in ``time_ms``.

    Parameters
    ----------
    pulses_us : mapping or iterable of (servo_id, pulse_us)
        Servo ids 1..6 (each at most once), pulses as integer microseconds (u16).
    time_ms : int
        Motion time, u16 (the board clamps it to 20-30000 ms).

    Raises
    ------
    ValueError
        No servo, a repeated or out-of-range id, or a value that does not fit u16.
    """
    items = list(pulses_us.items() if isinstance(pulses_us, Mapping) else pulses_us)
    if not items:
        raise ValueError("a move needs at least one servo")
    seen: set[int] = set()
    body = bytearray([len(items)]) + _u16(time_ms, "time_ms")
    for sid, pulse in items:
        if not isinstance(sid, int) or not 1 <= sid <= _N_SERVOS:
            raise ValueError(f"servo id must be 1..{_N_SERVOS}, got {sid!r}")
        if sid in seen:
            raise ValueError(f"servo id {sid} appears twice in one move")
        seen.add(sid)
        body += bytes([sid]) + _u16(pulse, f"pulse of servo {sid}")
    return _frame(CMD_MOVE, bytes(body))


def encode_action_stop() -> bytes:
    """Action-group stop (Cmd 7): ``55 55 02 07``. Stops a stored action group, not a move."""
    return _frame(CMD_ACTION_STOP)


def _ids(servo_ids: Iterable[int], what: str) -> bytes:
    ids = [int(i) for i in servo_ids]
    if not ids or len(set(ids)) != len(ids) or not all(1 <= i <= _N_SERVOS for i in ids):
        raise ValueError(f"{what} needs distinct servo ids 1..{_N_SERVOS}, got {ids}")
    return bytes([len(ids), *ids])


def encode_unload(servo_ids: Iterable[int]) -> bytes:
    """Unload (Cmd 20, LSC-6 board): ``55 55 Len 14 count id*``; the servos go limp."""
    return _frame(CMD_UNLOAD, _ids(servo_ids, "an unload"))


def encode_position_query(servo_ids: Iterable[int]) -> bytes:
    """Position read (Cmd 21, LSC-6 board): ``55 55 Len 15 count id*``."""
    return _frame(CMD_POSITION_READ, _ids(servo_ids, "a position read"))


def encode_position_reply(pulses_us: Mapping[int, int] | Iterable[tuple[int, int]]) -> bytes:
    """Board -> host position reply ``55 55 Len 15 count (id, pulse u16)*`` (in query order)."""
    items = list(pulses_us.items() if isinstance(pulses_us, Mapping) else pulses_us)
    body = _ids([sid for sid, _ in items], "a position reply")[:1]  # the count
    body += b"".join(bytes([sid]) + _u16(int(p), f"pulse of servo {sid}") for sid, p in items)
    return _frame(CMD_POSITION_READ, body)


def encode_version_query() -> bytes:
    """Version query (Cmd 1, ESP32 board): ``55 55 02 01``."""
    return _frame(CMD_VERSION)


def encode_go_home() -> bytes:
    """Go home (Cmd 12, ESP32 board): ``55 55 02 0C``."""
    return _frame(CMD_GO_HOME)


def encode_read_back() -> bytes:
    """Read back the six commanded pulses (Cmd 13, ESP32 board): ``55 55 02 0D``."""
    return _frame(CMD_READ_BACK)


def encode_battery_query() -> bytes:
    """Battery voltage (Cmd 15, LSC-6 board): ``55 55 02 0F``."""
    return _frame(CMD_BATTERY)


def encode_version_reply(servo_type: int, version: int) -> bytes:
    """Board -> host version reply ``55 55 04 01 type ver`` (type 1 = PWM servos)."""
    for v, what in ((servo_type, "servo_type"), (version, "version")):
        if not 0 <= v <= 0xFF:
            raise ValueError(f"{what} must be a byte, got {v}")
    return _frame(CMD_VERSION, bytes([servo_type, version]))


def encode_read_back_reply(pulses_us: Mapping[int, int]) -> bytes:
    """Board -> host read-back reply ``55 55 14 0D`` then (id, pulse u16) for servos 1..6."""
    if sorted(pulses_us) != list(range(1, _N_SERVOS + 1)):
        raise ValueError(f"read-back reply needs servos 1..6, got {sorted(pulses_us)}")
    body = b"".join(bytes([sid]) + _u16(pulses_us[sid], f"pulse of servo {sid}")
                    for sid in range(1, _N_SERVOS + 1))
    return _frame(CMD_READ_BACK, body)


def encode_battery_reply(millivolts: int) -> bytes:
    """Board -> host battery reply ``55 55 04 0F`` mV (u16)."""
    return _frame(CMD_BATTERY, _u16(millivolts, "millivolts"))


# --- decoded frames ------------------------------------------------------------------


@dataclass(frozen=True)
class Move:
    """A decoded move command: ``pulses_us`` maps servo id -> pulse."""

    time_ms: int
    pulses_us: dict[int, int]


@dataclass(frozen=True)
class ActionStop:
    """A decoded action-group stop (Cmd 7)."""


@dataclass(frozen=True)
class Unload:
    """A decoded unload command: ``servo_ids`` go limp."""

    servo_ids: tuple[int, ...]


@dataclass(frozen=True)
class PositionQuery:
    """A decoded position read (Cmd 21) of ``servo_ids``."""

    servo_ids: tuple[int, ...]


@dataclass(frozen=True)
class PositionReply:
    """The board's pulses of the servos asked for (Cmd 21; the commanded pulse on PWM servos)."""

    pulses_us: dict[int, int]


@dataclass(frozen=True)
class VersionQuery:
    """A decoded version query."""


@dataclass(frozen=True)
class GoHome:
    """A decoded go-home command."""


@dataclass(frozen=True)
class ReadBackQuery:
    """A decoded read-back query."""


@dataclass(frozen=True)
class BatteryQuery:
    """A decoded battery query."""


@dataclass(frozen=True)
class VersionReply:
    """Board version: ``servo_type`` 1 = PWM servos."""

    servo_type: int
    version: int


@dataclass(frozen=True)
class ReadBackReply:
    """The board's six commanded pulses (not a measurement on PWM servos)."""

    pulses_us: dict[int, int]


@dataclass(frozen=True)
class BatteryReply:
    """Battery voltage in millivolts (LSC-6 board)."""

    millivolts: int


def _decode_to_board(cmd: int, params: bytes):
    if cmd == CMD_MOVE:
        count = params[0]
        time_ms = int.from_bytes(params[1:3], "little")
        pulses: dict[int, int] = {}
        for i in range(count):
            off = 3 + 3 * i
            pulses[params[off]] = int.from_bytes(params[off + 1:off + 3], "little")
        return Move(time_ms, pulses)
    if cmd == CMD_UNLOAD:
        return Unload(tuple(params[1:1 + params[0]]))
    if cmd == CMD_POSITION_READ:
        return PositionQuery(tuple(params[1:1 + params[0]]))
    return {CMD_ACTION_STOP: ActionStop, CMD_VERSION: VersionQuery, CMD_GO_HOME: GoHome,
            CMD_READ_BACK: ReadBackQuery, CMD_BATTERY: BatteryQuery}[cmd]()


def _decode_to_host(cmd: int, params: bytes):
    if cmd == CMD_VERSION:
        return VersionReply(params[0], params[1])
    if cmd == CMD_BATTERY:
        return BatteryReply(int.from_bytes(params[0:2], "little"))
    if cmd == CMD_POSITION_READ:
        return PositionReply({params[1 + 3 * i]: int.from_bytes(params[2 + 3 * i:4 + 3 * i], "little")
                              for i in range(params[0])})
    pulses = {params[3 * i]: int.from_bytes(params[3 * i + 1:3 * i + 3], "little")
              for i in range(_N_SERVOS)}
    return ReadBackReply(pulses)


def _expected_len_to_board(cmd: int, first_param: int | None) -> int | None:
    """The Len a host->board frame with ``cmd`` must have (None: not a valid frame)."""
    if cmd in (CMD_ACTION_STOP, CMD_VERSION, CMD_GO_HOME, CMD_READ_BACK, CMD_BATTERY):
        return 2
    if cmd in (CMD_MOVE, CMD_UNLOAD, CMD_POSITION_READ):
        if first_param is None:
            return -1  # need more bytes to tell
        if not 1 <= first_param <= _N_SERVOS:
            return None
        return 3 * first_param + 5 if cmd == CMD_MOVE else first_param + 3
    return None


def _expected_len_to_host(cmd: int, first_param: int | None) -> int | None:
    """The Len a board->host frame with ``cmd`` must have (None: not a valid frame, -1: unknown yet)."""
    if cmd == CMD_POSITION_READ:
        if first_param is None:
            return -1
        return 3 * first_param + 3 if 1 <= first_param <= _N_SERVOS else None
    return {CMD_VERSION: 4, CMD_READ_BACK: 20, CMD_BATTERY: 4}.get(cmd)


@dataclass
class FrameParser:
    """Incremental LeArm frame parser that skips non-frame bytes and counts them.

    Parameters
    ----------
    direction : {"to_host", "to_board"}
        ``to_host`` parses board replies (the host side), ``to_board`` parses host
        commands (the emulator side).

    Attributes
    ----------
    dropped_bytes : int
        Bytes discarded while searching for a valid frame (boot text, garbage).
    frames : int
        Frames decoded.
    """

    direction: Literal["to_host", "to_board"] = "to_host"
    dropped_bytes: int = 0
    frames: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)

    def __post_init__(self) -> None:
        if self.direction not in ("to_host", "to_board"):
            raise ValueError(f"direction must be 'to_host' or 'to_board', got {self.direction!r}")

    def _drop(self, n: int) -> None:
        del self._buf[:n]
        self.dropped_bytes += n

    def feed(self, data: bytes) -> list:
        """Add ``data`` and return every complete frame decoded so far, in order."""
        self._buf += data
        out = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # keep a trailing 0x55 that may start the next header
                keep = 1 if buf[-1:] == b"\x55" else 0
                if len(buf) - keep:
                    self._drop(len(buf) - keep)
                return out
            if start:
                self._drop(start)
            if len(buf) < 4:
                return out
            length, cmd = buf[2], buf[3]
            first = buf[4] if len(buf) > 4 else None
            expected = _expected_len_to_board if self.direction == "to_board" else _expected_len_to_host
            want = expected(cmd, first)
            if want == -1:
                return out
            if want is None or length != want:
                self._drop(1)
                continue
            total = length + 2
            if len(buf) < total:
                return out
            params = bytes(buf[4:total])
            del buf[:total]
            self.frames += 1
            if self.direction == "to_board":
                out.append(_decode_to_board(cmd, params))
            else:
                out.append(_decode_to_host(cmd, params))

    @property
    def pending(self) -> int:
        """Bytes buffered but not yet decoded or dropped."""
        return len(self._buf)
