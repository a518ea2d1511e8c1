"""Protocol v2: the device's maximum step rate in HELLO_REPLY, CONFIGURE refused above it, version
negotiation with v1 peers, ``Device.max_step_rate`` (emulator over TCP loopback)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from p3dof.driver import Device, DeviceError
from p3dof.driver import protocol as P
from p3dof.driver.emulated import MAX_STEP_RATE, EmulatedDevice
from p3dof.driver.emulator import Emulator

pytest.importorskip("serial")


def _frames(dev: EmulatedDevice, msg: P.MsgType, seq: int, payload: bytes = b"") -> list[P.Frame]:
    return P.Parser().feed(dev.receive(P.encode_frame(msg, seq, payload)))


@given(st.integers(0, 0xFFFFFFFF) | st.none(), st.sampled_from([1, 2]))
def test_hello_reply_round_trip(rate, version):
    h = P.HelloReply(version, (0, 2, 0), 0x1F, 3, rate)
    (f,) = P.Parser().feed(h.encode(3))
    assert P.HelloReply.decode(f.payload) == h
    assert len(f.payload) == (7 if rate is None else 11)


def test_hello_reply_of_another_length_is_malformed():
    for n in (0, 6, 8, 10, 12):
        with pytest.raises(P.ProtocolError, match="HELLO_REPLY"):
            P.HelloReply.decode(b"\0" * n)
    with pytest.raises(P.ProtocolError):
        P.HelloReply(2, (0, 2, 0), 0, 3, -1).encode(1)  # not a u32


def test_the_emulator_negotiates_the_version():
    dev = EmulatedDevice()
    (f,) = _frames(dev, P.MsgType.HELLO, 1, P.HELLO.pack(2))
    h = P.HelloReply.decode(f.payload)
    assert h.protocol == 2 and h.max_step_rate == MAX_STEP_RATE
    (f,) = _frames(dev, P.MsgType.HELLO, 2, P.HELLO.pack(1))  # a v1 host gets the v1 reply it can read
    assert len(f.payload) == P.HELLO_REPLY.size and P.HelloReply.decode(f.payload).protocol == 1
    old = EmulatedDevice(protocol_version=1)  # a v1 device answers v1 whatever it is asked
    (f,) = _frames(old, P.MsgType.HELLO, 1, P.HELLO.pack(2))
    assert P.HelloReply.decode(f.payload) == P.HelloReply(1, (0, 3, 0), old.capabilities, 3, None)


@pytest.mark.parametrize("rate", [1, 20_000, MAX_STEP_RATE])
def test_configure_accepts_rates_up_to_the_maximum(rate):
    dev = EmulatedDevice()
    cfg = P.Config(200, 16, 3000, rate, 1_000_000, 500)
    (f,) = _frames(dev, P.MsgType.CONFIGURE, 1, cfg.payload())
    assert f.type == P.MsgType.ACK and dev.config == cfg


def test_configure_refuses_a_rate_above_the_maximum():
    dev = EmulatedDevice(max_step_rate=12_000)
    before = dev.config
    (f,) = _frames(dev, P.MsgType.CONFIGURE, 1, P.Config(200, 16, 3000, 12_001, 1_000_000, 500).payload())
    assert f.type == P.MsgType.NACK and P.decode_nack(f.payload)[2] == P.Refusal.BAD_VALUE
    assert dev.config == before  # the previous configuration stays


def test_device_knows_the_max_step_rate_and_checks_its_configuration():
    with Emulator("tcp") as emu, Device(emu.url, config=P.Config(200, 16, 3000, 20_000, 1_000_000, 500)) as dev:
        assert dev.max_step_rate == MAX_STEP_RATE and dev.hello.protocol == P.PROTOCOL_VERSION
        assert dev.report().max_step_rate == MAX_STEP_RATE
        assert dev.device_config.max_speed == 20_000
    emu = Emulator("tcp", device=EmulatedDevice(max_step_rate=10_000))
    with emu:
        dev = Device(emu.url, config=P.Config(200, 16, 3000, 20_000, 1_000_000, 500))
        with pytest.raises(DeviceError, match=r"asks 20000 microsteps/s per motor.*at most 10000"):
            dev.open()
        # the device was not asked: it runs its previous configuration
        assert emu.device.config == P.Config() and not emu.device.enabled


def test_a_v1_device_still_works_without_a_step_rate():
    with Emulator("tcp", protocol_version=1) as emu, Device(emu.url) as dev:
        assert dev.hello.protocol == 1 and dev.max_step_rate is None
        assert dev.report().max_step_rate is None


@given(st.integers(0, 2_000_000), st.integers(1, 100_000))
def test_emulator_configure_is_acked_exactly_when_valid_and_within_the_rate(speed, limit):
    dev = EmulatedDevice(max_step_rate=limit)
    cfg = P.Config(200, 16, 3000, speed, 1_000_000, 500)
    payload = P.CONFIGURE.pack(*cfg.as_tuple())  # bypassing the host's own checks
    (f,) = _frames(dev, P.MsgType.CONFIGURE, 1, payload)
    ok = not cfg.problems() and speed <= limit
    assert f.type == (P.MsgType.ACK if ok else P.MsgType.NACK)
    assert (dev.config == cfg) == ok
