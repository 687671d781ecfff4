"""Serial transport on pyserial (the only module importing ``serial``).

:func:`open_port` opens a port 8N1 without flow control, with DTR and RTS set *low
before* the open so pyserial never raises them (the ESP32 LeArm board may reset on
DTR/RTS), takes an exclusive lock, flushes stale input, and turns every failure into
a :class:`flexctl.errors.HardwareError` that says what to do: missing, busy
(another program holds the lock), forbidden (permissions) or not a serial port.
Note: on Linux the kernel itself raises DTR/RTS when a tty is opened unless
``hupcl`` is off (``stty -F PORT -hupcl``); see docs/hardware.md.
"""

from __future__ import annotations

import errno
import time

import serial

from flexctl.errors import HardwareError

__all__ = ["SerialPort", "open_port", "describe_open_error"]

_MISSING = {errno.ENOENT, errno.ENODEV, errno.ENXIO}
_FORBIDDEN = {errno.EACCES, errno.EPERM}
_BUSY = {errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK}


def describe_open_error(label: str, port: str, exc: BaseException) -> str:
    """A one-paragraph message for a failed open of ``port``."""
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code in _MISSING or "No such file" in text:
        return (f"{label} port {port} does not exist. Is the device plugged in and powered? "
                "List candidates with `ls /dev/ttyUSB* /dev/ttyACM* /dev/rfcomm*`.")
    if code in _FORBIDDEN or "Permission denied" in text:
        return (f"{label} port {port}: permission denied. Add your user to the 'dialout' group "
                "(`sudo usermod -aG dialout $USER`, then log in again) or fix the device's mode.")
    if code in _BUSY or "exclusively lock" in text:
        return (f"{label} port {port} is busy: another program holds it (a serial monitor, "
                "another flexctl, ModemManager). Close it and retry.")
    return f"cannot open {label} port {port}: {text}"


class SerialPort:
    """A thin, non-blocking wrapper around an open :class:`serial.Serial`.

    Parameters
    ----------
    ser : serial.Serial
        An open port.
    label : str
        Human name used in messages ("arm", "sensor 'forearm'").
    """

    def __init__(self, ser: serial.Serial, label: str) -> None:
        self._ser = ser
        self.label = label
        self.path = ser.port
        self.bytes_written = 0
        self.bytes_read = 0

    def write(self, data: bytes) -> None:
        """Write all of ``data``; raise :class:`HardwareError` on failure or timeout."""
        try:
            n = self._ser.write(data)
        except serial.SerialTimeoutException:
            raise HardwareError(f"{self.label} port {self.path}: write timed out (device not "
                                "reading? cable unplugged?)") from None
        except (serial.SerialException, OSError) as exc:
            raise HardwareError(f"{self.label} port {self.path}: write failed: {exc}") from None
        self.bytes_written += len(data) if n is None else n

    def read_available(self) -> bytes:
        """Every byte received so far, without waiting (``b""`` when none)."""
        try:
            n = self._ser.in_waiting
            data = self._ser.read(n) if n else b""
        except (serial.SerialException, OSError) as exc:
            raise HardwareError(f"{self.label} port {self.path}: read failed (device "
                                f"disconnected?): {exc}") from None
        self.bytes_read += len(data)
        return data

    def read_for(self, seconds: float, until=None) -> bytes:
        """Read for up to ``seconds``; stop early once ``until(buffer)`` is true."""
        end = time.monotonic() + seconds
        buf = bytearray()
        while True:
            buf += self.read_available()
            if until is not None and until(bytes(buf)):
                break
            if time.monotonic() >= end:
                break
            time.sleep(0.002)
        return bytes(buf)

    def close(self) -> None:
        """Close the port (errors on close are ignored: the port is gone either way)."""
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass


def open_port(port: str, baud: int, *, label: str, write_timeout_s: float = 1.0,
              serial_factory=serial.Serial) -> SerialPort:
    """Open ``port`` at ``baud`` 8N1 for the bench (see module docstring).

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, ``/dev/rfcomm0``, a pty).
    baud : int
    label : str
        Name used in error messages.
    write_timeout_s : float
        A write that cannot complete in this time raises :class:`HardwareError`.
    serial_factory : callable
        Builds the unopened ``serial.Serial`` (tests substitute a fake).

    Raises
    ------
    HardwareError
        Missing, busy, forbidden, or not a serial port.
    """
    ser = serial_factory()
    ser.port = port
    ser.baudrate = baud
    ser.bytesize = serial.EIGHTBITS
    ser.parity = serial.PARITY_NONE
    ser.stopbits = serial.STOPBITS_ONE
    ser.xonxoff = False
    ser.rtscts = False
    ser.dsrdtr = False
    ser.timeout = 0
    ser.write_timeout = write_timeout_s
    ser.exclusive = True
    ser.dtr = False  # set before open: pyserial then never asserts them
    ser.rts = False
    try:
        ser.open()
    except (serial.SerialException, OSError, ValueError) as exc:
        raise HardwareError(describe_open_error(label, port, exc)) from None
    try:
        ser.reset_input_buffer()
    except (serial.SerialException, OSError, ValueError) as exc:
        try:
            ser.close()
        except (serial.SerialException, OSError):
            pass
        raise HardwareError(f"{label} port {port} is not a usable serial port: {exc}") from None
    return SerialPort(ser, label)
