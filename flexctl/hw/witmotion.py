"""WitMotion BWT901CL packet stream and configuration frames (docs/hardware.md): pure bytes, no I/O.

Output packets are 11 bytes: ``0x55, type, four int16 little-endian, checksum`` with
``checksum = sum(first 10 bytes) & 0xFF``. Types decoded here:

====  ==================  ==============================================  ============
type  packet              values                                          4th value
====  ==================  ==============================================  ============
0x51  acceleration        raw / 32768 * 16 g                              temperature
0x52  angular velocity    raw / 32768 * 2000 deg/s                        voltage/temp
0x53  angle               roll, pitch, yaw = raw / 32768 * 180 deg        version
0x54  magnetometer        raw counts                                      temperature
====  ==================  ==============================================  ============

Other types 0x50-0x5F with a good checksum (time, quaternion, ...) come back as
:class:`OtherPacket`. :class:`StreamParser` resynchronises on anything else by
dropping **one** byte and rescanning (0x55 also occurs inside payloads, and ASCII
``U`` is 0x55), and counts what it dropped.

Configuration frames (host -> sensor) are ``FF AA reg lo hi`` with no checksum, sent
about 100 ms apart: unlock ``FF AA 69 88 B5``, output rate ``FF AA 03 rr 00``, save
``FF AA 00 00 00``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

__all__ = [
    "PACKET_LEN",
    "TYPE_ACCEL",
    "TYPE_GYRO",
    "TYPE_ANGLE",
    "TYPE_MAG",
    "RATE_CODES",
    "UNLOCK_FRAME",
    "SAVE_FRAME",
    "checksum",
    "encode_packet",
    "encode_accel",
    "encode_gyro",
    "encode_angle",
    "encode_mag",
    "config_frame",
    "rate_frame",
    "Acceleration",
    "AngularVelocity",
    "Angle",
    "Magnetometer",
    "OtherPacket",
    "StreamParser",
    "ConfigFrame",
    "ConfigParser",
]

PACKET_LEN = 11
HEAD = 0x55
TYPE_ACCEL = 0x51
TYPE_GYRO = 0x52
TYPE_ANGLE = 0x53
TYPE_MAG = 0x54
#: Output rate (Hz) -> register 0x03 value.
RATE_CODES: dict[float, int] = {0.2: 0x01, 0.5: 0x02, 1: 0x03, 2: 0x04, 5: 0x05, 10: 0x06,
                                20: 0x07, 50: 0x08, 100: 0x09}
REG_SAVE = 0x00
REG_RATE = 0x03
REG_UNLOCK = 0x69
UNLOCK_FRAME = bytes([0xFF, 0xAA, 0x69, 0x88, 0xB5])
SAVE_FRAME = bytes([0xFF, 0xAA, 0x00, 0x00, 0x00])

_ACC_SCALE_G = 16.0 / 32768.0
_GYRO_SCALE_DEG_S = 2000.0 / 32768.0
_ANGLE_SCALE_DEG = 180.0 / 32768.0
_I16 = struct.Struct("<hhhh")


def checksum(data: bytes) -> int:
    """Low byte of the sum of ``data`` (the first 10 bytes of a packet)."""
    return sum(data) & 0xFF


def _i16(value: int) -> int:
    if not -32768 <= value <= 32767:
        raise ValueError(f"raw value {value} does not fit int16")
    return value


def encode_packet(ptype: int, raw: tuple[int, int, int, int]) -> bytes:
    """An 11-byte packet of ``ptype`` with four raw int16 values and its checksum."""
    if not 0 <= ptype <= 0xFF:
        raise ValueError(f"packet type must be a byte, got {ptype}")
    body = bytes([HEAD, ptype]) + _I16.pack(*(_i16(int(v)) for v in raw))
    return body + bytes([checksum(body)])


def _scaled(value: float, scale: float) -> int:
    return max(-32768, min(32767, round(value / scale)))


def _angle_raw(angle_deg: float) -> int:
    """Angle to int16 with the sensor's wrap at +-180 deg (180 deg reads as -180)."""
    raw = round(angle_deg / _ANGLE_SCALE_DEG) % 65536
    return raw - 65536 if raw >= 32768 else raw


def encode_accel(ax_g: float, ay_g: float, az_g: float, temperature_c: float = 25.0) -> bytes:
    """Acceleration packet (0x51); values saturate at +-16 g."""
    return encode_packet(TYPE_ACCEL, (_scaled(ax_g, _ACC_SCALE_G), _scaled(ay_g, _ACC_SCALE_G),
                                      _scaled(az_g, _ACC_SCALE_G), round(temperature_c * 100)))


def encode_gyro(wx_deg_s: float, wy_deg_s: float, wz_deg_s: float, extra_raw: int = 0) -> bytes:
    """Angular-velocity packet (0x52); values saturate at +-2000 deg/s."""
    return encode_packet(TYPE_GYRO, (_scaled(wx_deg_s, _GYRO_SCALE_DEG_S),
                                     _scaled(wy_deg_s, _GYRO_SCALE_DEG_S),
                                     _scaled(wz_deg_s, _GYRO_SCALE_DEG_S), extra_raw))


def encode_angle(roll_deg: float, pitch_deg: float, yaw_deg: float, version: int = 0) -> bytes:
    """Angle packet (0x53); angles wrap at +-180 deg like the sensor's."""
    if not 0 <= version <= 0xFFFF:
        raise ValueError(f"version must be u16, got {version}")
    return encode_packet(TYPE_ANGLE, (_angle_raw(roll_deg), _angle_raw(pitch_deg),
                                      _angle_raw(yaw_deg), version - 65536 if version >= 32768 else version))


def encode_mag(hx: int, hy: int, hz: int, temperature_c: float = 25.0) -> bytes:
    """Magnetometer packet (0x54), raw counts."""
    return encode_packet(TYPE_MAG, (hx, hy, hz, round(temperature_c * 100)))


def config_frame(reg: int, value: int) -> bytes:
    """Configuration frame ``FF AA reg lo hi`` (no checksum)."""
    if not 0 <= reg <= 0xFF or not 0 <= value <= 0xFFFF:
        raise ValueError(f"register must be a byte and value u16, got reg={reg}, value={value}")
    return bytes([0xFF, 0xAA, reg, value & 0xFF, value >> 8])


def rate_frame(rate_hz: float) -> bytes:
    """Output-rate frame, e.g. ``FF AA 03 09 00`` for 100 Hz."""
    code = RATE_CODES.get(rate_hz)
    if code is None:
        raise ValueError(f"unsupported output rate {rate_hz} Hz; choose one of {sorted(RATE_CODES)}")
    return config_frame(REG_RATE, code)


# --- decoded packets ------------------------------------------------------------------


@dataclass(frozen=True)
class Acceleration:
    """0x51: acceleration in g; ``temperature_c`` from the 4th value (raw / 100)."""

    ax_g: float
    ay_g: float
    az_g: float
    temperature_c: float


@dataclass(frozen=True)
class AngularVelocity:
    """0x52: angular velocity in deg/s; ``extra_raw`` is the 4th value as sent."""

    wx_deg_s: float
    wy_deg_s: float
    wz_deg_s: float
    extra_raw: int


@dataclass(frozen=True)
class Angle:
    """0x53: Euler angles in deg, each in [-180, 180); ``version`` is the 4th value."""

    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    version: int

    def axis_deg(self, axis: str) -> float:
        """The angle on ``axis`` ("roll", "pitch" or "yaw")."""
        return {"roll": self.roll_deg, "pitch": self.pitch_deg, "yaw": self.yaw_deg}[axis]


@dataclass(frozen=True)
class Magnetometer:
    """0x54: magnetic field, raw counts."""

    hx: int
    hy: int
    hz: int
    temperature_c: float


@dataclass(frozen=True)
class OtherPacket:
    """A checksum-valid packet of a type this module does not decode (0x50-0x5F)."""

    ptype: int
    raw: tuple[int, int, int, int]


def _decode(ptype: int, raw: tuple[int, int, int, int]):
    a, b, c, d = raw
    if ptype == TYPE_ACCEL:
        return Acceleration(a * _ACC_SCALE_G, b * _ACC_SCALE_G, c * _ACC_SCALE_G, d / 100.0)
    if ptype == TYPE_GYRO:
        return AngularVelocity(a * _GYRO_SCALE_DEG_S, b * _GYRO_SCALE_DEG_S, c * _GYRO_SCALE_DEG_S, d)
    if ptype == TYPE_ANGLE:
        return Angle(a * _ANGLE_SCALE_DEG, b * _ANGLE_SCALE_DEG, c * _ANGLE_SCALE_DEG, d & 0xFFFF)
    if ptype == TYPE_MAG:
        return Magnetometer(a, b, c, d / 100.0)
    return OtherPacket(ptype, raw)


@dataclass
class StreamParser:
    """Incremental BWT901CL stream parser.

    Attributes
    ----------
    dropped_bytes : int
        Bytes discarded while resynchronising (garbage, boot text, bad packets).
    bad_checksums : int
        Candidate packets (0x55 + plausible type) whose checksum failed.
    packets : int
        Packets decoded.
    """

    dropped_bytes: int = 0
    bad_checksums: int = 0
    packets: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)

    def feed(self, data: bytes) -> list:
        """Add ``data`` and return every complete packet decoded so far, in order."""
        buf = self._buf
        buf += data
        out = []
        pos = 0
        n = len(buf)
        while True:
            head = buf.find(HEAD, pos)
            if head < 0:
                self.dropped_bytes += n - pos
                pos = n
                break
            self.dropped_bytes += head - pos
            pos = head
            if n - pos < 2:
                break
            ptype = buf[pos + 1]
            if ptype & 0xF0 != 0x50:
                pos += 1
                self.dropped_bytes += 1
                continue
            if n - pos < PACKET_LEN:
                break
            if checksum(buf[pos:pos + 10]) != buf[pos + 10]:
                self.bad_checksums += 1
                pos += 1
                self.dropped_bytes += 1
                continue
            out.append(_decode(ptype, _I16.unpack_from(buf, pos + 2)))
            self.packets += 1
            pos += PACKET_LEN
        del buf[:pos]
        return out

    @property
    def pending(self) -> int:
        """Bytes buffered but not yet decoded or dropped."""
        return len(self._buf)


@dataclass(frozen=True)
class ConfigFrame:
    """A decoded configuration frame ``FF AA reg value``."""

    reg: int
    value: int


@dataclass
class ConfigParser:
    """Sensor-side parser of ``FF AA reg lo hi`` frames (used by the emulator)."""

    dropped_bytes: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)

    def feed(self, data: bytes) -> list[ConfigFrame]:
        buf = self._buf
        buf += data
        out: list[ConfigFrame] = []
        while True:
            i = buf.find(b"\xff\xaa")
            if i < 0:
                keep = 1 if buf[-1:] == b"\xff" else 0
                self.dropped_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                return out
            self.dropped_bytes += i
            del buf[:i]
            if len(buf) < 5:
                return out
            out.append(ConfigFrame(buf[2], buf[3] | (buf[4] << 8)))
            del buf[:5]
