"""p3dof serial protocol: pure encode/decode functions and a resynchronising stream parser.

Frame (all multi-byte fields little-endian), see ``docs/protocol.md``::

    0xA5 0x5A | LEN | TYPE | SEQ | PAYLOAD (LEN bytes) | CRC16

CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over LEN, TYPE, SEQ and PAYLOAD. 7 bytes of overhead;
a setpoint (3 x int16 microsteps) is a 13-byte frame: 886 frames/s at 115200 baud (8N1).
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from p3dof.exceptions import ProtocolError as ProtocolError  # re-exported: P.ProtocolError

PROTOCOL_VERSION = 3
"""The version this host speaks; v2 adds the device's maximum step rate to HELLO_REPLY, v3 the
SET_HOME message (each motor's home in steps and the homing parameters, from the rig file)."""
SUPPORTED_VERSIONS = (1, 2, 3)
"""Device versions the host works with (HELLO carries the host's version; a device answers in the
older of the two: a v3 device answers a v2 host in v2, a v1 device answers in v1 whatever it is
asked). SET_HOME is sent only on a v3 link."""
SYNC = b"\xa5\x5a"
HEADER = 5  # sync(2) + len + type + seq
OVERHEAD = HEADER + 2
MAX_PAYLOAD = 48


class MsgType(IntEnum):
    # host -> device
    HELLO = 0x01
    SETPOINT = 0x02
    ENABLE = 0x03
    DISABLE = 0x04
    HOME = 0x05
    PARK = 0x06
    ESTOP = 0x07
    CONFIGURE = 0x08
    STATUS_REQUEST = 0x09
    RESET_ESTOP = 0x0A
    CONFIG_REQUEST = 0x0B
    MANUAL = 0x0C  # u8 1: manual mode (the device watchdog is suspended, limits and e-stop stay), 0: leave
    SET_HOME = 0x0D  # v3: each motor's home [steps] and its homing parameters (HomeConfig)
    # device -> host
    HELLO_REPLY = 0x81
    STATUS = 0x82
    ACK = 0x83
    NACK = 0x84
    CONFIG = 0x85


class Refusal(IntEnum):
    """Why the device refused a command: the reason byte of a NACK (docs/protocol.md). The host
    raises :class:`p3dof.exceptions.DeviceRefusedError` with it as ``reason``."""

    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    OUT_OF_LIMITS = 3
    ESTOP_ACTIVE = 4
    NOT_ENABLED = 5
    VERSION_MISMATCH = 6
    NOT_CONFIGURED = 7
    BAD_VALUE = 8


class Flags(IntEnum):
    ENABLED = 0x01
    HOMED = 0x02
    ESTOP = 0x04
    WATCHDOG = 0x08
    LIMIT_HIT = 0x10
    CONFIGURED = 0x20
    MANUAL = 0x40
    HOMING = 0x80  # a homing sequence is running


class Capability(IntEnum):
    STATUS_STREAM = 0x01
    SOFT_LIMITS = 0x02
    WATCHDOG = 0x04
    HOMING = 0x08
    RETRANSMIT = 0x10  # a repeated command (same SEQ and TYPE as the last one) is re-answered, not re-run
    HOME_SWITCHES = 0x20  # HOME seeks a homing switch per motor; switches also stop motion as limit switches
    ESTOP_INPUT = 0x40  # a hardware e-stop input latches ESTOP in the device itself


COMMANDS = frozenset(
    {
        MsgType.HELLO,
        MsgType.ENABLE,
        MsgType.DISABLE,
        MsgType.HOME,
        MsgType.PARK,
        MsgType.ESTOP,
        MsgType.CONFIGURE,
        MsgType.RESET_ESTOP,
        MsgType.CONFIG_REQUEST,
        MsgType.MANUAL,
        MsgType.SET_HOME,
    }
)
"""Host -> device messages that are answered (ACK/NACK or HELLO_REPLY) and retried on timeout."""


# --------------------------------------------------------------------------- CRC
def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (check value of b"123456789" is 0x29B1): ``binascii.crc_hqx`` (in C)."""
    return binascii.crc_hqx(data, crc)


# ------------------------------------------------------------------------- frames
@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    payload: bytes = b""


def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    if not (isinstance(seq, int) and 0 <= seq <= 255):
        raise ProtocolError(f"seq must be 0..255, got {seq!r}")
    if not (isinstance(msg_type, int) and 0 <= msg_type <= 255):
        raise ProtocolError(f"type must be 0..255, got {msg_type!r}")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes([len(payload), int(msg_type), seq]) + bytes(payload)
    return SYNC + body + struct.pack("<H", crc16(body))


@dataclass
class Parser:
    """Feed bytes, get whole frames. Garbage, bad lengths and CRC failures are skipped and counted;
    after a bad frame the parser rescans from the byte after its sync, so a real frame hidden behind
    garbage is not lost."""

    crc_errors: int = 0
    framing_errors: int = 0  # bytes discarded while hunting for a sync
    length_errors: int = 0
    frames: int = 0
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes) -> list[Frame]:
        self._buf += data
        out = []
        buf = self._buf
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf.endswith(SYNC[:1]) else 0
                self.framing_errors += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                self.framing_errors += i
                del buf[:i]
            if len(buf) < HEADER:
                break
            n = buf[2]
            if n > MAX_PAYLOAD:
                self.length_errors += 1
                del buf[:1]
                continue
            total = HEADER + n + 2
            if len(buf) < total:
                break
            body = bytes(buf[2 : HEADER + n])
            (crc,) = struct.unpack_from("<H", buf, HEADER + n)
            if crc != crc16(body):
                self.crc_errors += 1
                del buf[:1]
                continue
            out.append(Frame(body[1], body[2], body[3:]))
            self.frames += 1
            del buf[:total]
        return out

    def reset(self) -> None:
        self._buf.clear()


# ----------------------------------------------------------------------- payloads
SETPOINT = struct.Struct("<3h")
HELLO = struct.Struct("<B")
HELLO_REPLY = struct.Struct("<B3BHB")  # protocol, fw major/minor/patch, capabilities, n_motors
HELLO_REPLY_V2 = struct.Struct("<I")  # v2 tail: max step rate per motor, all motors at once [microsteps/s]
CONFIGURE = struct.Struct("<HBhIIH")  # steps/rev, microsteps, soft limit [steps], speed, accel, watchdog [ms]
STATUS = struct.Struct("<3h3hBHHHIIB")  # positions, targets, flags, crc, framing, rejected, accepted, lost, last seq
STATUS_INPUTS = struct.Struct(
    "<BB"
)  # optional tail: inputs (bit n-1: switch n triggered, bit 3: e-stop), homing failed motor
ACK = struct.Struct("<BB")
CONFIG = struct.Struct("<BHBhIIH")  # request SEQ, then the CONFIGURE fields the device is running with
NACK = struct.Struct("<BBB")
SET_HOME = struct.Struct("<3h3h3H3H3H3H")  # home, switch at [steps]; seek, re-seek [steps/s]; back-off, travel [steps]


def _unpack(st: struct.Struct, payload: bytes, what: str) -> tuple[Any, ...]:
    if len(payload) != st.size:
        raise ProtocolError(f"{what} payload is {len(payload)} bytes, expected {st.size}")
    return st.unpack(payload)


def _pack(st: struct.Struct, what: str, *values: Any) -> bytes:
    """``st.pack`` that raises :class:`ProtocolError` (naming the message) for a value that is not an
    integer of the field's range (NaN, inf, too large, wrong type)."""
    try:
        return st.pack(*values)
    except (struct.error, TypeError, ValueError, OverflowError) as e:
        raise ProtocolError(f"{what}: cannot encode {values!r}: {e}") from None


def decode_config(payload: bytes) -> tuple[int, Config]:
    """CONFIG payload -> (SEQ of the CONFIG_REQUEST, the configuration the device runs with)."""
    seq, *fields = _unpack(CONFIG, payload, "CONFIG")
    return int(seq), Config(*fields)


def encode_config(seq: int, request_seq: int, cfg: Config) -> bytes:
    """A CONFIG frame (the device's answer to CONFIG_REQUEST)."""
    return encode_frame(MsgType.CONFIG, seq, _pack(CONFIG, "CONFIG", request_seq, *cfg.as_tuple()))


def decode_ack(payload: bytes) -> tuple[int, int]:
    """ACK payload -> (SEQ, TYPE) of the acknowledged command; :class:`ProtocolError` if malformed."""
    seq, typ = _unpack(ACK, payload, "ACK")
    return int(seq), int(typ)


def decode_nack(payload: bytes) -> tuple[int, int, Refusal]:
    """NACK payload -> (SEQ, TYPE, reason); :class:`ProtocolError` if malformed or the reason unknown."""
    seq, typ, reason = _unpack(NACK, payload, "NACK")
    try:
        return int(seq), int(typ), Refusal(reason)
    except ValueError:
        raise ProtocolError(f"NACK with unknown reason {reason}") from None


def pack_setpoint(steps: object) -> bytes:
    """SETPOINT payload: three int16 microstep counts.

    Raises:
        ProtocolError: Not three integers in the int16 range. A value that is not exactly an integer
            (1.7, NaN, "3", True) is refused, never truncated: what is sent must be what was asked.
    """
    bad = ProtocolError(f"setpoint must be 3 int16 step counts, got {steps!r}")
    if isinstance(steps, (str, bytes, bytearray, memoryview)):
        raise bad
    try:
        vals = list(steps)  # type: ignore[call-overload]
    except TypeError:
        raise bad from None
    s = []
    for x in vals:
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
            raise bad
        try:
            n = int(x)
        except (ValueError, OverflowError):  # NaN, inf
            raise bad from None
        if n != x:
            raise bad
        s.append(n)
    if len(s) != 3 or not all(-32768 <= x <= 32767 for x in s):
        raise ProtocolError(f"setpoint must be 3 int16 step counts, got {steps!r}")
    return _pack(SETPOINT, "SETPOINT", *s)


def encode_setpoint(seq: int, steps: object) -> bytes:
    """A whole SETPOINT frame."""
    return encode_frame(MsgType.SETPOINT, seq, pack_setpoint(steps))


def decode_setpoint(payload: bytes) -> tuple[int, int, int]:
    a, b, c = _unpack(SETPOINT, payload, "SETPOINT")
    return int(a), int(b), int(c)


@dataclass(frozen=True)
class Config:
    """Device configuration (CONFIGURE payload).

    Attributes:
        steps_per_rev: Full steps per revolution (200 for 1.8 deg).
        microsteps: Driver microstepping.
        soft_limit_steps: Symmetric soft limit [microsteps].
        max_speed: [microsteps/s].
        max_accel: [microsteps/s^2].
        watchdog_ms: No setpoint for this long -> the device eases home and flags WATCHDOG; 0 switches
            the watchdog off (firmware and emulator alike; a rig file must say ``"off"`` for that).
    """

    steps_per_rev: int = 200
    microsteps: int = 8
    soft_limit_steps: int = 200
    max_speed: int = 1600
    max_accel: int = 8000
    watchdog_ms: int = 500

    def problems(self) -> list[str]:
        """What is wrong with these values (empty when valid); a device NACKs such a CONFIGURE with
        ``BAD_VALUE``."""
        out = []
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in self.as_tuple())
        if not ints:
            return [f"every field must be an integer, got {self.as_tuple()!r}"]
        if not 1 <= self.steps_per_rev <= 10000:
            out.append(f"steps_per_rev {self.steps_per_rev} not in 1..10000")
        if self.microsteps not in (1, 2, 4, 8, 16, 32, 64, 128):
            out.append(f"microsteps {self.microsteps} not a power of two in 1..128")
        if not 1 <= self.soft_limit_steps <= 32767:
            out.append(f"soft_limit_steps {self.soft_limit_steps} not in 1..32767")
        if not 1 <= self.max_speed <= 1_000_000:
            out.append(f"max_speed {self.max_speed} not in 1..1000000 microsteps/s")
        if not 1 <= self.max_accel <= 100_000_000:
            out.append(f"max_accel {self.max_accel} not in 1..1e8 microsteps/s^2")
        if not 0 <= self.watchdog_ms <= 65535:
            out.append(f"watchdog_ms {self.watchdog_ms} not in 0..65535")
        return out

    def payload(self) -> bytes:
        """The CONFIGURE payload; :class:`ProtocolError` for values that are invalid."""
        bad = self.problems()
        if bad:
            raise ProtocolError("CONFIGURE: " + "; ".join(bad))
        return _pack(CONFIGURE, "CONFIGURE", *self.as_tuple())

    def encode(self, seq: int) -> bytes:
        return encode_frame(MsgType.CONFIGURE, seq, self.payload())

    def as_tuple(self) -> tuple[int, int, int, int, int, int]:
        return (
            self.steps_per_rev,
            self.microsteps,
            self.soft_limit_steps,
            self.max_speed,
            self.max_accel,
            self.watchdog_ms,
        )

    @classmethod
    def decode(cls, payload: bytes) -> Config:
        return cls(*_unpack(CONFIGURE, payload, "CONFIGURE"))


@dataclass(frozen=True)
class HomeConfig:
    """Protocol v3 SET_HOME payload: where crank 0 is and how to home, per motor, in the device's
    steps (the host converts the rig file's degrees with each motor's microsteps and gear).

    The device parks, homes without switches, eases out of a watchdog and reports HOMED at
    ``home``; homing with switches seeks each switch towards negative steps at ``seek_speed``,
    backs off ``backoff`` steps, re-seeks at ``reseek_speed``, sets the motor's count to
    ``switch_at`` where the switch opens and goes to ``home``; a motor that has travelled
    ``max_travel`` steps in one phase without its switch fails the homing (the drivers go limp).

    Attributes:
        home: Per motor, the step count of crank 0 (``Actuator.to_steps(0)``) [steps].
        switch_at: Per motor, the step count where its homing switch opens [steps]; must be below
            ``home`` (homing seeks towards negative steps).
        seek_speed, reseek_speed: [steps/s], 1 .. the device's maximum step rate.
        backoff: [steps] off the switch between the two approaches, >= 1 and below ``max_travel``.
        max_travel: [steps] of one seek before the motor's homing fails, >= 1.
    """

    home: tuple[int, int, int] = (0, 0, 0)
    switch_at: tuple[int, int, int] = (-210, -210, -210)
    seek_speed: tuple[int, int, int] = (400, 400, 400)
    reseek_speed: tuple[int, int, int] = (100, 100, 100)
    backoff: tuple[int, int, int] = (40, 40, 40)
    max_travel: tuple[int, int, int] = (1200, 1200, 1200)

    def as_tuple(self) -> tuple[int, ...]:
        return (*self.home, *self.switch_at, *self.seek_speed, *self.reseek_speed, *self.backoff, *self.max_travel)

    def problems(self, max_step_rate: int | None = None) -> list[str]:
        """What is wrong with these values (empty when valid); a device NACKs such a SET_HOME with
        ``BAD_VALUE``."""
        vals = self.as_tuple()
        if len(vals) != 18 or not all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            return [f"every field must be 3 integers, got {self!r}"]
        out = []
        top = 65535 if max_step_rate is None else max_step_rate
        for name, lo, hi in (
            ("home", -32768, 32767),
            ("switch_at", -32768, 32767),
            ("seek_speed", 1, top),
            ("reseek_speed", 1, top),
            ("backoff", 1, 65535),
            ("max_travel", 1, 65535),
        ):
            for n, v in enumerate(getattr(self, name), 1):
                if not lo <= v <= hi:
                    out.append(f"{name} of motor {n}: {v} not in {lo}..{hi}")
        for n, (b, t) in enumerate(zip(self.backoff, self.max_travel), 1):
            if b >= t:
                out.append(f"backoff of motor {n}: {b} steps is not below its max_travel ({t})")
        for n, (h, sw) in enumerate(zip(self.home, self.switch_at), 1):
            if sw >= h:
                out.append(
                    f"switch_at of motor {n}: {sw} steps is not below its home ({h}): homing seeks negative steps"
                )
        return out

    def payload(self) -> bytes:
        bad = self.problems()
        if bad:
            raise ProtocolError("SET_HOME: " + "; ".join(bad))
        return _pack(SET_HOME, "SET_HOME", *self.as_tuple())

    @classmethod
    def decode(cls, payload: bytes) -> HomeConfig:
        v = _unpack(SET_HOME, payload, "SET_HOME")
        return cls(v[0:3], v[3:6], v[6:9], v[9:12], v[12:15], v[15:18])


@dataclass(frozen=True)
class HelloReply:
    """The device's answer to HELLO.

    Attributes:
        protocol: The protocol version the device speaks on this link.
        firmware: (major, minor, patch).
        capabilities: :class:`Capability` bits.
        n_motors: Motor channels.
        max_step_rate: Protocol v2: the most microsteps/s the device gives each motor with all of
            them stepping at once (CONFIGURE refuses a higher max speed); None from a v1 device.
    """

    protocol: int
    firmware: tuple[int, int, int]
    capabilities: int
    n_motors: int
    max_step_rate: int | None = None

    def payload(self) -> bytes:
        base = _pack(HELLO_REPLY, "HELLO_REPLY", self.protocol, *self.firmware, self.capabilities, self.n_motors)
        if self.max_step_rate is None:
            return base
        return base + _pack(HELLO_REPLY_V2, "HELLO_REPLY", self.max_step_rate)

    def encode(self, seq: int) -> bytes:
        return encode_frame(MsgType.HELLO_REPLY, seq, self.payload())

    @classmethod
    def decode(cls, payload: bytes) -> HelloReply:
        """A v1 (7-byte) or v2 (11-byte) payload; :class:`ProtocolError` for any other length."""
        if len(payload) == HELLO_REPLY.size + HELLO_REPLY_V2.size:
            p, a, b, c, caps, n = HELLO_REPLY.unpack(payload[: HELLO_REPLY.size])
            (rate,) = HELLO_REPLY_V2.unpack(payload[HELLO_REPLY.size :])
            return cls(p, (a, b, c), caps, n, int(rate))
        p, a, b, c, caps, n = _unpack(HELLO_REPLY, payload, "HELLO_REPLY")
        return cls(p, (a, b, c), caps, n)


@dataclass(frozen=True)
class Status:
    """A STATUS report. ``inputs`` and ``homing_failed`` come in the optional 2-byte tail of devices
    with switches (30-byte payload); a 28-byte payload has them 0.

    Attributes:
        inputs: Bit n-1 set: homing/limit switch of motor n triggered (open); bit 3: e-stop input active.
        homing_failed: 0, or the motor (1..3) whose switch never triggered during the last HOME.
    """

    positions: tuple[int, int, int]
    targets: tuple[int, int, int]
    flags: int
    crc_errors: int
    framing_errors: int
    rejected: int
    accepted: int
    lost: int
    last_seq: int
    inputs: int = 0
    homing_failed: int = 0

    def has(self, flag: Flags) -> bool:
        return bool(self.flags & flag)

    def switch(self, motor: int) -> bool:
        """Whether motor ``motor``'s (1..3) switch reads triggered."""
        return bool(self.inputs & (1 << (motor - 1)))

    @property
    def estop_input(self) -> bool:
        return bool(self.inputs & 0x08)

    def payload(self, with_inputs: bool = False) -> bytes:
        base = _pack(
            STATUS,
            "STATUS",
            *self.positions,
            *self.targets,
            self.flags,
            self.crc_errors & 0xFFFF,
            self.framing_errors & 0xFFFF,
            self.rejected & 0xFFFF,
            self.accepted & 0xFFFFFFFF,
            self.lost & 0xFFFFFFFF,
            self.last_seq,
        )
        return base + (_pack(STATUS_INPUTS, "STATUS", self.inputs, self.homing_failed) if with_inputs else b"")

    def encode(self, seq: int, with_inputs: bool = False) -> bytes:
        return encode_frame(MsgType.STATUS, seq, self.payload(with_inputs))

    @classmethod
    def decode(cls, payload: bytes) -> Status:
        if len(payload) == STATUS.size + STATUS_INPUTS.size:
            v = STATUS.unpack(payload[: STATUS.size])
            inputs, failed = STATUS_INPUTS.unpack(payload[STATUS.size :])
        else:
            v = _unpack(STATUS, payload, "STATUS")
            inputs, failed = 0, 0
        return cls((v[0], v[1], v[2]), (v[3], v[4], v[5]), v[6], v[7], v[8], v[9], v[10], v[11], v[12], inputs, failed)


def frame_bytes(msg_type: MsgType) -> int:
    """Size on the wire of a frame of this type [bytes]."""
    sizes = {
        MsgType.SETPOINT: SETPOINT.size,
        MsgType.HELLO: HELLO.size,
        MsgType.CONFIGURE: CONFIGURE.size,
        MsgType.HELLO_REPLY: HELLO_REPLY.size,
        MsgType.STATUS: STATUS.size,
        MsgType.ACK: ACK.size,
        MsgType.NACK: NACK.size,
        MsgType.CONFIG: CONFIG.size,
        MsgType.SET_HOME: SET_HOME.size,
    }
    return OVERHEAD + sizes.get(msg_type, 0)


def max_setpoint_rate(baud: int, bits_per_byte: int = 10) -> float:
    """Setpoint frames per second a link can carry (8N1: 10 bits per byte)."""
    return baud / bits_per_byte / frame_bytes(MsgType.SETPOINT)
