"""Byte-exact BWT901CL packets and config frames (docs/hardware.md), and the stream parser's recovery."""

from __future__ import annotations

import struct

import pytest
from hypothesis import assume, given, settings, strategies as st

from flexctl.hw import witmotion as wm


def hx(s: str) -> bytes:
    return bytes.fromhex(s)


def test_checksum_is_low_byte_of_sum():
    body = bytes([0x55, 0x53]) + struct.pack("<hhhh", 100, -200, 32767, 0x1234)
    pkt = wm.encode_packet(0x53, (100, -200, 32767, 0x1234))
    assert pkt[:10] == body and pkt[10] == sum(body) & 0xFF and len(pkt) == 11


def test_angle_packet_byte_exact_and_scales():
    # 90 deg roll = 16384 raw, -45 deg pitch = -8192, yaw 0, version 0x0102
    pkt = wm.encode_angle(90.0, -45.0, 0.0, version=0x0102)
    assert pkt.hex(" ").upper() == "55 53 00 40 00 E0 00 00 02 01 CB"
    (a,) = wm.StreamParser().feed(pkt)
    assert a == wm.Angle(90.0, -45.0, 0.0, 0x0102)


def test_angle_wraps_like_the_sensor():
    (a,) = wm.StreamParser().feed(wm.encode_angle(180.0, 179.9, -180.0))
    assert a.roll_deg == -180.0 and a.yaw_deg == -180.0
    assert a.pitch_deg == pytest.approx(179.9, abs=0.006)


def test_other_packet_scales():
    p = wm.StreamParser()
    acc, gyro, mag = p.feed(wm.encode_accel(1.0, -0.5, 16.0, 25.0) + wm.encode_gyro(250.0, 0, -2000.0)
                            + wm.encode_mag(1200, -300, 4100))
    assert (acc.ax_g, acc.ay_g, acc.az_g, acc.temperature_c) == (1.0, -0.5, pytest.approx(16.0, abs=1e-3), 25.0)
    assert gyro.wx_deg_s == 250.0 and gyro.wz_deg_s == -2000.0
    assert (mag.hx, mag.hy, mag.hz) == (1200, -300, 4100)
    raw = wm.encode_accel(1.0, 0, 0)
    assert raw[1] == 0x51 and struct.unpack_from("<h", raw, 2)[0] == 2048  # 1 g = 32768/16


def test_config_frames_byte_exact():
    assert wm.UNLOCK_FRAME == hx("FF AA 69 88 B5")
    assert wm.SAVE_FRAME == hx("FF AA 00 00 00")
    assert wm.rate_frame(10) == hx("FF AA 03 06 00")
    assert wm.rate_frame(50) == hx("FF AA 03 08 00")
    assert wm.rate_frame(100) == hx("FF AA 03 09 00")
    with pytest.raises(ValueError):
        wm.rate_frame(33)
    frames = wm.ConfigParser().feed(b"junk" + wm.UNLOCK_FRAME + wm.rate_frame(100))
    assert frames == [wm.ConfigFrame(0x69, 0xB588), wm.ConfigFrame(0x03, 0x09)]


def test_bad_checksum_drops_one_byte_and_finds_the_next_packet():
    good = wm.encode_angle(10.0, 20.0, 30.0)
    bad = good[:-1] + bytes([(good[-1] + 1) & 0xFF])
    p = wm.StreamParser()
    out = p.feed(bad + good)
    assert out == [wm.Angle(*[round(v / (180 / 32768)) * (180 / 32768) for v in (10, 20, 30)], 0)]
    assert p.bad_checksums >= 1 and p.dropped_bytes == 11


def test_boot_text_with_capital_u_is_skipped():
    text = b"\r\n+READY\r\nUUUU UART OK\r\n"
    p = wm.StreamParser()
    out = p.feed(text + wm.encode_angle(1.0, 2.0, 3.0))
    assert len(out) == 1 and isinstance(out[0], wm.Angle)
    assert p.dropped_bytes == len(text)


packets = st.one_of(
    st.builds(wm.encode_angle, st.floats(-180, 180), st.floats(-90, 90), st.floats(-180, 180),
              st.integers(0, 0xFFFF)),
    st.builds(wm.encode_accel, st.floats(-16, 16), st.floats(-16, 16), st.floats(-16, 16)),
    st.builds(wm.encode_gyro, st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-2000, 2000)),
    st.builds(wm.encode_mag, st.integers(-32768, 32767), st.integers(-32768, 32767),
              st.integers(-32768, 32767)))
garbage = st.binary(max_size=30) | st.lists(st.sampled_from([0x55, 0x53, 0x51, 0x00, 0xFF]),
                                            max_size=20).map(bytes)


def _valid_windows(stream: bytes) -> set[int]:
    return {i for i in range(len(stream) - 10) if stream[i] == 0x55 and stream[i + 1] & 0xF0 == 0x50
            and sum(stream[i:i + 10]) & 0xFF == stream[i + 10]}


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(garbage, packets), max_size=10), garbage, st.integers(1, 23))
def test_parser_recovers_every_packet_embedded_in_garbage(items, tail, chunk):
    stream = b"".join(g + p for g, p in items) + tail
    starts, pos = [], 0
    for g, p in items:
        starts.append(pos + len(g))
        pos += len(g) + len(p)
    # Precondition: no checksum-valid 11-byte window *overlaps* a real packet without being
    # it (garbage can, with probability ~1/256 per candidate, forge one; then no parser can
    # tell which is real). Forged packets lying wholly inside garbage are allowed.
    real = set(starts)
    for w in _valid_windows(stream):
        if w not in real:
            assume(all(w + 11 <= s or w >= s + 11 for s in starts))
    p = wm.StreamParser()
    out = []
    for i in range(0, len(stream), chunk):
        out += p.feed(stream[i:i + chunk])
    ref = wm.StreamParser()
    expected = [ref.feed(pk)[0] for _, pk in items]
    it = iter(out)
    assert all(any(e == o for o in it) for e in expected), "a real packet was lost"
    assert p.dropped_bytes + 11 * len(out) + p.pending == len(stream)
    assert p.pending <= 10


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 50))
def test_parser_never_crashes_and_is_chunking_invariant(data, chunk):
    whole = wm.StreamParser()
    a = whole.feed(data)
    parts = wm.StreamParser()
    b = []
    for i in range(0, len(data), chunk):
        b += parts.feed(data[i:i + chunk])
    assert a == b
    assert (whole.dropped_bytes, whole.bad_checksums) == (parts.dropped_bytes, parts.bad_checksums)
