"""Protocol: round trips, CRC, resynchronisation, pyserial loop://."""

import random
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from p3dof.driver import protocol as P


def test_crc_check_value():
    assert P.crc16(b"123456789") == 0x29B1


@given(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=P.MAX_PAYLOAD))
def test_frame_round_trip(t, seq, payload):
    f = P.encode_frame(t, seq, payload)
    assert len(f) == P.OVERHEAD + len(payload)
    parser = P.Parser()
    assert parser.feed(f) == [P.Frame(t, seq, payload)]
    assert parser.crc_errors == parser.framing_errors == 0


@given(st.lists(st.integers(-32768, 32767), min_size=3, max_size=3), st.integers(0, 255))
def test_setpoint_round_trip(steps, seq):
    (f,) = P.Parser().feed(P.encode_setpoint(seq, steps))
    assert f.type == P.MsgType.SETPOINT and P.decode_setpoint(f.payload) == tuple(steps)


@given(
    st.tuples(*[st.integers(-32768, 32767)] * 6),
    st.integers(0, 255),
    st.tuples(*[st.integers(0, 65535)] * 3),
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
    st.integers(0, 255),
)
def test_status_round_trip(pt, flags, errs, acc, lost, last):
    s = P.Status(pt[:3], pt[3:], flags, *errs, acc, lost, last)
    (f,) = P.Parser().feed(s.encode(9))
    assert P.Status.decode(f.payload) == s


def test_config_and_hello_round_trip():
    c = P.Config(200, 16, 400, 3200, 20000, 250)
    (f,) = P.Parser().feed(c.encode(1))
    assert P.Config.decode(f.payload) == c
    h = P.HelloReply(1, (0, 1, 2), 0x0F, 3)
    (f,) = P.Parser().feed(h.encode(2))
    assert P.HelloReply.decode(f.payload) == h
    with pytest.raises(P.ProtocolError, match="expected"):
        P.Config.decode(b"\0" * 3)


def test_encode_errors():
    with pytest.raises(P.ProtocolError):
        P.encode_frame(1, 256)
    with pytest.raises(P.ProtocolError):
        P.encode_frame(1, 0, b"x" * (P.MAX_PAYLOAD + 1))
    with pytest.raises(P.ProtocolError):
        P.encode_setpoint(0, [0, 0, 40000])


def test_crc_rejects_every_single_bit_error():
    frame = P.encode_setpoint(77, [123, -45, 200])
    good = P.encode_frame(P.MsgType.STATUS_REQUEST, 78)
    for bit in range(16, len(frame) * 8):  # every bit after the sync bytes
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        body, crc = bytes(bad[2:-2]), struct.unpack("<H", bad[-2:])[0]
        assert P.crc16(body) != crc, bit
        parser = P.Parser()
        # a corrupted LEN makes the parser wait for up to MAX_PAYLOAD more bytes before the CRC
        # check fails; padding lets it get there and rescan
        frames = parser.feed(bytes(bad) + good + b"\0" * (P.MAX_PAYLOAD + P.OVERHEAD))
        assert frames == [P.Frame(P.MsgType.STATUS_REQUEST, 78, b"")], bit  # the bad one never comes out
        assert parser.crc_errors + parser.length_errors + parser.framing_errors > 0


def test_resynchronises_after_garbage_and_split_frames():
    rng = random.Random(4)
    frames = [P.encode_setpoint(i, [i, -i, 2 * i]) for i in range(200)]
    stream = bytearray()
    for f in frames:
        stream += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 12)))
        if rng.random() < 0.1:
            stream += P.SYNC  # fake sync in the garbage
        stream += f
    parser = P.Parser()
    got = []
    i = 0
    while i < len(stream):  # random chunk sizes, frames split anywhere
        n = rng.randrange(1, 9)
        got += parser.feed(bytes(stream[i : i + n]))
        i += n
    assert [P.decode_setpoint(f.payload) for f in got] == [(i, -i, 2 * i) for i in range(200)]
    assert parser.framing_errors > 0


def test_budget_for_500_hz_at_115200():
    assert P.frame_bytes(P.MsgType.SETPOINT) == 13
    assert P.max_setpoint_rate(115200) >= 500
    assert round(P.max_setpoint_rate(115200)) == 886


def test_pyserial_loop_url_round_trip():
    serial = pytest.importorskip("serial")
    port = serial.serial_for_url("loop://", timeout=0.1)
    frames = [P.encode_setpoint(i, [i, i, i]) for i in range(20)]
    port.write(b"".join(frames))
    data = port.read(len(frames) * 13)
    port.close()
    assert [f.seq for f in P.Parser().feed(data)] == list(range(20))


@pytest.mark.parametrize(
    "steps", [(1.7, 0, 0), (0, float("nan"), 0), (0, 0, float("inf")), (True, 0, 0), ("3", 0, 0), b"abc", "abc", (0, 0)]
)
def test_setpoints_that_do_not_round_trip_are_refused(steps):
    """What is sent must be what was asked: 1.7 steps is refused, never truncated to 1."""
    with pytest.raises(P.ProtocolError, match="int16 step counts"):
        P.encode_setpoint(0, steps)


@given(st.tuples(*[st.integers(-32768, 32767)] * 3))
def test_integral_setpoints_of_any_numeric_type_encode_exactly(steps):
    import numpy as np

    for form in (steps, tuple(float(x) for x in steps), np.array(steps, dtype=np.int64), np.array(steps, float)):
        frame = P.encode_setpoint(1, form)
        assert P.decode_setpoint(frame[5:-2]) == steps
