"""Byte-exact LeArm frames (docs/hardware.md) and the resynchronising frame parser."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from flexctl.hw import learm


def hx(s: str) -> bytes:
    return bytes.fromhex(s)


def test_move_matches_spec_example():
    # docs/hardware.md: moves servo 1 to 2000 us in 1000 ms
    assert learm.encode_move({1: 2000}, 1000) == hx("55 55 08 03 01 E8 03 01 D0 07")


def test_move_layout_several_servos():
    frame = learm.encode_move([(6, 1500), (5, 500), (3, 2500)], 20)
    # Len = 3*count + 5, 16-bit little-endian values
    assert frame == hx("55 55 0E 03 03 14 00 06 DC 05 05 F4 01 03 C4 09")
    assert len(frame) == learm.move_frame_len(3) == 16


@pytest.mark.parametrize("fn, expected", [
    (learm.encode_action_stop, "55 55 02 07"),
    (learm.encode_version_query, "55 55 02 01"),
    (learm.encode_go_home, "55 55 02 0C"),
    (learm.encode_read_back, "55 55 02 0D"),
    (learm.encode_battery_query, "55 55 02 0F"),
])
def test_no_param_commands(fn, expected):
    assert fn() == hx(expected)


def test_replies_byte_exact():
    assert learm.encode_version_reply(1, 3) == hx("55 55 04 01 01 03")
    assert learm.encode_battery_reply(7400) == hx("55 55 04 0F E8 1C")
    rb = learm.encode_read_back_reply({i: 1500 + i for i in range(1, 7)})
    assert rb[:4] == hx("55 55 14 0D")
    assert len(rb) == 0x14 + 2
    assert rb[4:7] == hx("01 DD 05")  # id 1, 1501 little-endian


@pytest.mark.parametrize("args", [({}, 100), ({7: 1500}, 100), ({1: 70000}, 100), ({1: 1500}, -1),
                                  ([(1, 1500), (1, 1600)], 100)])
def test_move_rejects_bad_arguments(args):
    with pytest.raises(ValueError):
        learm.encode_move(*args)


def test_public_lsc_commands_byte_exact():
    # the public LSC-series protocol: 20 = unload (count, ids), 21 = position read (count, ids)
    assert learm.encode_unload([1, 2, 3, 4, 5, 6]) == hx("55 55 09 14 06 01 02 03 04 05 06")
    assert learm.encode_position_query([5]) == hx("55 55 04 15 01 05")
    assert learm.encode_position_reply({5: 1500}) == hx("55 55 06 15 01 05 DC 05")
    with pytest.raises(ValueError):
        learm.encode_position_query([1, 1])


def test_board_generations():
    # the LSC-series commands only on the LSC-6, the ESP32 board's own only there
    assert learm.CMD_POSITION_READ in learm.BOARD_COMMANDS["lsc6"]
    assert learm.CMD_POSITION_READ not in learm.BOARD_COMMANDS["esp32"]
    assert learm.CMD_UNLOAD not in learm.BOARD_COMMANDS["esp32"]
    assert learm.CMD_READ_BACK not in learm.BOARD_COMMANDS["lsc6"]
    assert learm.CMD_READ_BACK in learm.BOARD_COMMANDS["esp32"]
    assert learm.CMD_BATTERY not in learm.BOARD_COMMANDS["esp32"]
    assert learm.CMD_BATTERY in learm.BOARD_COMMANDS["lsc6"]
    assert learm.CMD_VERSION not in learm.BOARD_COMMANDS["lsc6"]


def test_host_parser_skips_boot_text_and_decodes_replies():
    p = learm.FrameParser("to_host")
    boot = b"\r\nESP-ROM:esp32s3\r\nUUU LeArm ready\r\n"
    data = boot + learm.encode_version_reply(1, 3) + b"\x55" + learm.encode_battery_reply(7400)
    frames = p.feed(data)
    assert frames == [learm.VersionReply(1, 3), learm.BatteryReply(7400)]
    assert p.dropped_bytes == len(boot) + 1


def test_board_parser_decodes_commands_split_anywhere():
    stream = (learm.encode_move({1: 2000}, 1000) + learm.encode_action_stop() + learm.encode_read_back()
              + learm.encode_move({6: 1200, 2: 1800}, 20))
    for cut in range(1, len(stream)):
        p = learm.FrameParser("to_board")
        frames = p.feed(stream[:cut]) + p.feed(stream[cut:])
        assert frames == [learm.Move(1000, {1: 2000}), learm.ActionStop(), learm.ReadBackQuery(),
                          learm.Move(20, {6: 1200, 2: 1800})], cut
        assert p.dropped_bytes == 0


def test_parser_rejects_wrong_length_by_dropping_one_byte():
    p = learm.FrameParser("to_host")
    # a version reply with Len 5 is not a version reply
    assert p.feed(hx("55 55 05 01 01 03 00") + learm.encode_version_reply(1, 2)) == [learm.VersionReply(1, 2)]
    assert p.dropped_bytes == 7


frames_to_board = st.one_of(
    st.builds(lambda d, t: learm.encode_move(d, t),
              st.dictionaries(st.integers(1, 6), st.integers(0, 0xFFFF), min_size=1, max_size=6),
              st.integers(0, 0xFFFF)),
    st.sampled_from([learm.encode_action_stop(), learm.encode_version_query(), learm.encode_go_home(),
                     learm.encode_read_back(), learm.encode_battery_query()]),
    st.builds(learm.encode_unload, st.lists(st.integers(1, 6), min_size=1, max_size=6, unique=True)),
    st.builds(learm.encode_position_query, st.lists(st.integers(1, 6), min_size=1, max_size=6, unique=True)))


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=20).filter(lambda b: b"\x55" not in b), frames_to_board),
                max_size=8), st.integers(1, 17))
def test_board_parser_recovers_frames_between_ascii_noise(items, chunk):
    stream = b"".join(g + f for g, f in items)
    p = learm.FrameParser("to_board")
    out = []
    for i in range(0, len(stream), chunk):
        out += p.feed(stream[i:i + chunk])
    expected = learm.FrameParser("to_board")
    want = [expected.feed(f)[0] for _, f in items]
    assert out == want
    assert p.dropped_bytes == sum(len(g) for g, _ in items)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_parsers_never_crash(data):
    for d in ("to_host", "to_board"):
        p = learm.FrameParser(d)
        p.feed(data)
        assert p.dropped_bytes + p.pending <= len(data)
