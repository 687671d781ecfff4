"""LeArm frames against an independent implementation: the PyPI ``xarm`` package (test-only).

``xarm.Controller`` builds the public LSC-series frames (move 3, battery 15, unload 20,
position read 21). Its serial device is replaced by an in-memory fake (``serial.Serial`` is
monkeypatched), so the bytes ``xarm`` writes are compared with flexctl's encoders, and
``xarm``'s own queries are answered by the emulated board (:class:`SimulatedBench`).
"""

from __future__ import annotations

import numpy as np
import pytest

from flexctl.config.hw import HwConfig
from flexctl.hw import learm
from flexctl.hw.emulator import SimulatedBench

import xarm  # the independent reference (test extra): a missing one fails, never skips


class _Wire:
    """An in-memory serial device: records what xarm writes, serves ``read(n)`` from ``replies``."""

    def __init__(self, answer=None) -> None:
        self.written = bytearray()
        self.replies = bytearray()
        self.answer = answer

    def flush(self) -> None:
        pass

    def write(self, data) -> int:
        self.written += bytes(data)
        if self.answer is not None:
            self.replies += self.answer(bytes(data))
        return len(data)

    def read(self, n: int) -> bytes:
        out = bytes(self.replies[:n])
        del self.replies[:n]
        return out


def _controller(monkeypatch, wire: _Wire):
    import serial

    monkeypatch.setattr(serial, "Serial", lambda *a, **k: wire)
    return xarm.Controller("COM_TEST")


@pytest.mark.parametrize("servos, duration", [([[1, 500]], 1000), ([[6, 1000], [3, 0], [2, 123]], 20),
                                              ([[k, 100 * k] for k in range(1, 7)], 30000)])
def test_move_frame_matches_xarm(monkeypatch, servos, duration):
    wire = _Wire()
    _controller(monkeypatch, wire).setPosition(servos, duration=duration)
    assert bytes(wire.written) == learm.encode_move([(i, p) for i, p in servos], duration)


@pytest.mark.parametrize("ids", [[1], [2, 5], [1, 2, 3, 4, 5, 6]])
def test_unload_frame_matches_xarm(monkeypatch, ids):
    wire = _Wire()
    _controller(monkeypatch, wire).servoOff(ids)
    assert bytes(wire.written) == learm.encode_unload(ids)


def test_unload_all_matches_xarm(monkeypatch):
    wire = _Wire()
    _controller(monkeypatch, wire).servoOff()
    assert bytes(wire.written) == learm.encode_unload(range(1, 7))


def test_battery_query_and_reply_match_xarm(monkeypatch):
    wire = _Wire(answer=lambda frame: learm.encode_battery_reply(7400) if frame[3:4] == b"\x0f" else b"")
    volts = _controller(monkeypatch, wire).getBatteryVoltage()
    assert bytes(wire.written) == learm.encode_battery_query()
    assert volts == pytest.approx(7.4)


@pytest.mark.parametrize("ids", [[3], [1, 4, 6]])
def test_position_query_matches_xarm_and_xarm_reads_our_reply(monkeypatch, ids):
    pulses = {1: 500, 3: 2400, 4: 611, 6: 999}  # xarm.Servo holds 0..1000 only
    wire = _Wire()
    ctl = _controller(monkeypatch, wire)
    wire.replies += learm.encode_position_reply([(i, pulses[i]) for i in ids])
    servos = [xarm.Servo(i) for i in ids]
    if len(ids) == 1:
        got = [ctl.getPosition(ids[0])]
        assert bytes(wire.written) == learm.encode_position_query(ids)
    else:
        ctl.getPosition(servos)
        got = [s.position for s in servos]
        assert bytes(wire.written) == learm.encode_position_query(ids)
    assert got == [pulses[i] for i in ids]


def _lsc6_bench() -> SimulatedBench:
    hw = HwConfig.model_validate({"board": "lsc6", "emulator": {"start_pose_deg": [0, 10, -20, 30, 0, 0]}})
    return SimulatedBench(hw, np.random.default_rng(0))


def test_emulated_board_answers_xarm(monkeypatch):
    sim = _lsc6_bench()

    def answer(frame: bytes) -> bytes:
        sim.arm.write(frame)
        sim.sleep(0.05)  # wire time and the board's reply latency
        return sim.arm.read_available()

    # xarm writes the header and the parameters separately: answer once a frame is complete
    pending = bytearray()

    def answer_frames(chunk: bytes) -> bytes:
        pending.extend(chunk)
        if len(pending) >= 4 and len(pending) >= pending[2] + 2:
            frame = bytes(pending)
            pending.clear()
            return answer(frame)
        return b""

    wire = _Wire(answer=answer_frames)
    ctl = _controller(monkeypatch, wire)
    assert ctl.getBatteryVoltage() == pytest.approx(sim.hw.emulator.battery_mv / 1000.0)
    expected = np.rint(sim.physics.board_pulse(sim.now)).astype(int)  # joint order; servo id = 7 - joint
    # one servo per query: xarm.Servo objects hold 0..1000 only, LeArm pulses are 500..2500
    assert [ctl.getPosition(i) for i in (1, 3, 5)] == [int(expected[6 - i]) for i in (1, 3, 5)]
    # xarm's move (its positions stop at 1000) is applied by the emulated board: servo 2 = joint 5
    ctl.setPosition([[2, 900]], duration=100)
    sim.sleep(0.3)
    assert sim.physics.board_pulse(sim.now)[4] == pytest.approx(900.0)
    assert ctl.getPosition(2) == 900
    ctl.servoOff([2])
    sim.sleep(0.05)
    assert sim.physics.counts["unloads"] == 1 and sim.physics.servos.limp[4]


def test_action_group_stop_leaves_a_move_running():
    """Cmd 7 stops a stored action group, not a servo move (the public protocol): the move goes on."""
    sim = _lsc6_bench()
    sim.arm.write(learm.encode_move({2: 1800}, 1000))
    sim.sleep(0.2)
    sim.arm.write(learm.encode_action_stop())
    sim.sleep(1.0)
    assert sim.physics.board_pulse(sim.now)[4] == pytest.approx(1800.0)
    assert sim.physics.counts["action_stops"] == 1


def test_commands_of_one_generation_are_ignored_by_the_other():
    for board, foreign in (("lsc6", learm.encode_read_back()), ("esp32", learm.encode_position_query([1]))):
        sim = SimulatedBench(HwConfig.model_validate({"board": board}), np.random.default_rng(0))
        sim.arm.write(foreign)
        sim.sleep(0.1)
        assert sim.arm.read_available() == b"" and sim.physics.counts["ignored"] == 1, board


def test_host_parser_reads_position_replies_split_anywhere():
    reply = learm.encode_position_reply([(2, 1234), (5, 600)])
    assert reply == bytes.fromhex("55 55 09 15 02 02 D2 04 05 58 02")
    for cut in range(1, len(reply)):
        p = learm.FrameParser("to_host")
        assert p.feed(reply[:cut]) + p.feed(reply[cut:]) == [learm.PositionReply({2: 1234, 5: 600})]
