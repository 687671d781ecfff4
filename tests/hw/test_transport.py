"""pyserial transport: line settings, no DTR/RTS assertion, clear errors for bad ports."""

from __future__ import annotations

import errno
import os
import tty

import pytest
import serial

from flexctl.errors import HardwareError
from flexctl.hw.transport import open_port


class FakeSerial:
    """Records attribute writes in order, like an unopened serial.Serial."""

    def __init__(self, fail_errno: int | None = None) -> None:
        object.__setattr__(self, "log", [])
        object.__setattr__(self, "fail_errno", fail_errno)

    def __setattr__(self, name, value):
        self.log.append((name, value))
        object.__setattr__(self, name, value)

    def open(self):
        self.log.append(("open", None))
        if self.fail_errno is not None:
            raise serial.SerialException(self.fail_errno, f"could not open port {self.port}: "
                                         f"[Errno {self.fail_errno}] {os.strerror(self.fail_errno)}")

    def reset_input_buffer(self):
        self.log.append(("reset_input_buffer", None))

    def close(self):
        pass


def test_dtr_rts_are_low_before_open_and_never_touched_after():
    fake = FakeSerial()
    open_port("/dev/ttyFAKE", 9600, label="arm", serial_factory=lambda: fake)
    names = [n for n, _ in fake.log]
    i_open = names.index("open")
    assert ("dtr", False) in fake.log[:i_open] and ("rts", False) in fake.log[:i_open]
    assert not any(n in ("dtr", "rts") for n in names[i_open:])
    settings = dict(fake.log[:i_open])
    assert settings["baudrate"] == 9600 and settings["bytesize"] == 8
    assert settings["parity"] == "N" and settings["stopbits"] == 1
    assert not settings["xonxoff"] and not settings["rtscts"] and not settings["dsrdtr"]
    assert settings["exclusive"] is True and settings["timeout"] == 0
    assert "reset_input_buffer" in names[i_open:]


@pytest.mark.parametrize("code, needle", [(errno.EACCES, "permission denied"),
                                          (errno.ENOENT, "does not exist"),
                                          (errno.EBUSY, "busy"), (errno.EIO, "cannot open")])
def test_open_errors_are_explained(code, needle):
    with pytest.raises(HardwareError) as exc:
        open_port("/dev/ttyFAKE", 9600, label="arm", serial_factory=lambda: FakeSerial(code))
    assert needle in str(exc.value) and "/dev/ttyFAKE" in str(exc.value)
    assert exc.value.exit_code == 6


def test_missing_port_for_real():
    with pytest.raises(HardwareError, match="does not exist"):
        open_port("/dev/flexctl-no-such-port", 115200, label="sensor 'hand'")


def test_busy_port_for_real():
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    try:
        first = open_port(path, 9600, label="arm")
        with pytest.raises(HardwareError, match="busy"):
            open_port(path, 9600, label="arm")
        first.close()
        open_port(path, 9600, label="arm").close()  # free again once released
    finally:
        os.close(master)
        os.close(slave)


def test_not_a_serial_port(tmp_path):
    f = tmp_path / "plain"
    f.write_text("x")
    with pytest.raises(HardwareError, match="arm port"):
        open_port(str(f), 9600, label="arm")


def test_roundtrip_over_a_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        p = open_port(os.ttyname(slave), 115200, label="sensor")
        os.write(master, b"\x55\x53hello")
        assert p.read_for(1.0, until=lambda b: len(b) >= 7) == b"\x55\x53hello"
        p.write(b"\xff\xaa\x69\x88\xb5")
        assert os.read(master, 16) == b"\xff\xaa\x69\x88\xb5"
        p.close()
    finally:
        os.close(master)
        os.close(slave)
