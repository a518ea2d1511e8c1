"""Pure decoders from raw packets/pages to :class:`TelemetrySample` (testable from bytes).

Layouts: ``docs/telemetry.md`` (from ``shared/reference/telemetry-and-hardware.md``). All
little-endian. Sizes are asserted with ``struct.calcsize`` in the tests.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from .sample import GameState, TelemetryError, TelemetrySample

G = 9.80665

# ------------------------------------------------------------------ Assetto Corsa UDP
AC_PORT = 9996
AC_HANDSHAKE, AC_SUBSCRIBE_UPDATE, AC_SUBSCRIBE_SPOT, AC_DISMISS = 0, 1, 2, 3
AC_CLIENT = struct.Struct("<iii")  # identifier, version, operationId
AC_HANDSHAKE_RESPONSE = struct.Struct("<100s100sii100s100s")  # 408 bytes
# RTCarInfo, 328 bytes
AC_CARINFO = struct.Struct("<c3xi3f6?2x3f4i5fif" + "56f" + "2f3f")


@dataclass(frozen=True)
class AxisSigns:
    """Sign of each source axis when mapped onto ISO car axes (a setting: the games' docs are
    silent or contradictory). Default +1: see ``docs/telemetry.md`` for the reasoning."""

    longitudinal: float = 1.0
    lateral: float = 1.0
    vertical: float = 1.0


DEFAULT_SIGNS = AxisSigns()


def ac_client_packet(operation: int, identifier: int = 1, version: int = 1) -> bytes:
    return AC_CLIENT.pack(identifier, version, operation)


def _utf16(b: bytes) -> str:
    s = b.decode("utf-16-le", errors="replace")
    return s.split("%")[0].split("\x00")[0]


def decode_ac_handshake(data: bytes) -> dict:
    """Handshake response (408 bytes) -> car, driver, identifier, version, track, config."""
    if len(data) != AC_HANDSHAKE_RESPONSE.size:
        raise TelemetryError("bad_size", f"AC handshake response is {len(data)} bytes, expected 408")
    car, driver, ident, ver, track, cfg = AC_HANDSHAKE_RESPONSE.unpack(data)
    return {
        "car": _utf16(car),
        "driver": _utf16(driver),
        "identifier": ident,
        "version": ver,
        "track": _utf16(track),
        "config": _utf16(cfg),
    }


def decode_ac_carinfo(data: bytes, t: float, signs: AxisSigns = DEFAULT_SIGNS) -> TelemetrySample:
    """RTCarInfo (328 bytes) -> sample. ``t`` is the receive time [s] (the packet has lap times
    only). AC's UDP stream has no angular velocity or orientation: those are zero."""
    if len(data) != AC_CARINFO.size:
        raise TelemetryError("bad_size", f"RTCarInfo is {len(data)} bytes, expected {AC_CARINFO.size}")
    v = AC_CARINFO.unpack(data)
    if v[0] != b"a":
        raise TelemetryError("bad_identifier", f"RTCarInfo identifier {v[0]!r}, expected b'a'")
    if v[1] != AC_CARINFO.size:
        raise TelemetryError("bad_size", f"RTCarInfo size field {v[1]}, expected {AC_CARINFO.size}")
    speed_ms = v[4]
    in_pit = v[9]
    acc_vert, acc_horiz, acc_front = v[11], v[12], v[13]
    return TelemetrySample(
        t=t,
        accel=(signs.longitudinal * acc_front * G, signs.lateral * acc_horiz * G, signs.vertical * acc_vert * G),
        speed=speed_ms,
        state=GameState.IN_PIT if in_pit else GameState.DRIVING,
    )


def encode_ac_carinfo(
    speed_ms: float = 0.0,
    acc_g=(0.0, 0.0, 0.0),
    in_pit: bool = False,
    identifier: bytes = b"a",
    size: int | None = None,
) -> bytes:
    """Build an RTCarInfo packet (for tests and the fake server). ``acc_g`` = (vertical,
    horizontal, frontal) in g, in AC's field order."""
    vals = [identifier, AC_CARINFO.size if size is None else size, speed_ms * 3.6, speed_ms * 2.23694, speed_ms]
    vals += [False, False, False, False, bool(in_pit), False]
    vals += list(acc_g)
    vals += [0, 0, 0, 0]
    vals += [0.0] * 5 + [2, 0.3] + [0.0] * 56 + [0.0, 0.0] + [0.0] * 3
    return AC_CARINFO.pack(*vals)


def encode_ac_handshake(car="p3dof car", driver="p3dof", track="test track", config="") -> bytes:
    def f(s):
        return s.encode("utf-16-le").ljust(100, b"\x00")[:100]

    return AC_HANDSHAKE_RESPONSE.pack(f(car), f(driver), 4242, 1, f(track), f(config))


# ------------------------------------------------------------ Assetto Corsa shared memory
AC_PHYSICS = struct.Struct("<i3f2i2f3f3f" + "36f" + "2f3ff5f2if" + "40x" + "3f" + "260x" + "3f")
AC_PHYSICS_FIELDS = {
    "packetId": 0,
    "speedKmh": 28,
    "velocity": 32,
    "accG": 44,
    "heading": 208,
    "pitch": 212,
    "roll": 216,
    "localAngularVel": 296,
    "localVelocity": 568,
}
AC_GRAPHICS = struct.Struct("<ii")  # packetId, status
AC_STATUS = {
    0: GameState.MENU,
    1: GameState.PAUSED,
    2: GameState.DRIVING,
    3: GameState.PAUSED,
}  # OFF, REPLAY, LIVE, PAUSE


def decode_ac_physics(page: bytes, t: float, status: int = 2, signs: AxisSigns = DEFAULT_SIGNS) -> TelemetrySample:
    """Physics page (first 580 bytes) -> sample. ``status`` comes from the graphics page (AC_LIVE = 2).

    accG is in g, ordered (lateral, vertical, longitudinal) in AC's car frame (x right, y up, z
    forward); localAngularVel likewise (pitch, yaw, roll rates). Mapped onto ISO axes with the
    configurable ``signs``. AC's pitch/roll are mapped to the platform signs (nose down, right
    side down positive) with the same setting.
    """
    if len(page) < AC_PHYSICS.size:
        raise TelemetryError("bad_size", f"AC physics page is {len(page)} bytes, need >= {AC_PHYSICS.size}")
    off = AC_PHYSICS_FIELDS
    gx, gy, gz = struct.unpack_from("<3f", page, off["accG"])
    wx, wy, wz = struct.unpack_from("<3f", page, off["localAngularVel"])
    heading, pitch, roll = struct.unpack_from("<3f", page, off["heading"])
    (speed_kmh,) = struct.unpack_from("<f", page, off["speedKmh"])
    s = signs
    return TelemetrySample(
        t=t,
        accel=(s.longitudinal * gz * G, -s.lateral * gx * G, s.vertical * gy * G),
        angular_velocity=(s.longitudinal * wz, -s.lateral * wx, s.vertical * wy),
        orientation=(roll, -pitch, heading),
        speed=speed_kmh / 3.6,
        state=AC_STATUS.get(int(status), GameState.MENU),
    )


# ------------------------------------------------------------------------------ Forza
FORZA_SLED = struct.Struct("<iI3f3f3f3f3f" + "4f" * 9 + "5i")  # 232 bytes
FORZA_SIZES = {232: "sled", 311: "dash", 324: "fh4"}


def decode_forza(data: bytes, t: float | None = None) -> TelemetrySample:
    """Forza Data Out (Sled 232 B, Dash 311 B, FH4/FH5 324 B) -> sample.

    Forza's car frame is X right, Y up, Z forward; mapped to ISO as x = Z, y = -X, z = Y.
    Angular velocities (X pitch, Y yaw, Z roll) are mapped the same way with the handedness flip
    (Forza's frame is left-handed): roll rate = -wZ ... see ``docs/telemetry.md``. ``t`` defaults to
    TimestampMS / 1000.
    """
    kind = FORZA_SIZES.get(len(data))
    if kind is None:
        raise TelemetryError("bad_size", f"Forza packet of {len(data)} bytes; expected 232, 311 or 324")
    v = FORZA_SLED.unpack_from(data, 0)
    is_race_on, ts_ms = v[0], v[1]
    axr, ayu, azf = v[5], v[6], v[7]
    vx, vy, vz = v[8], v[9], v[10]
    wx_pitch, wy_yaw, wz_roll = v[11], v[12], v[13]
    yaw, pitch, roll = v[14], v[15], v[16]
    return TelemetrySample(
        t=ts_ms / 1000.0 if t is None else t,
        accel=(azf, -axr, ayu),
        angular_velocity=(-wz_roll, wx_pitch, -wy_yaw),
        orientation=(roll, pitch, yaw),
        speed=math.sqrt(vx * vx + vy * vy + vz * vz),
        state=GameState.DRIVING if is_race_on else GameState.PAUSED,
    )


def encode_forza(
    ts_ms: int = 0,
    accel_xyz=(0.0, 0.0, 0.0),
    velocity_xyz=(0.0, 0.0, 0.0),
    angvel_xyz=(0.0, 0.0, 0.0),
    ypr=(0.0, 0.0, 0.0),
    race_on: bool = True,
    size: int = 232,
) -> bytes:
    """Build a Forza packet in Forza's own axes (tests, fake games)."""
    vals = [1 if race_on else 0, ts_ms, 8000.0, 800.0, 3000.0, *accel_xyz, *velocity_xyz, *angvel_xyz, *ypr]
    vals += [0.0] * 36 + [1, 0, 0, 0, 6]
    return FORZA_SLED.pack(*vals).ljust(size, b"\x00")


# ------------------------------------------------------------------------------ OutSim
OUTSIM = struct.Struct("<I3f3f3f3f3i")  # 64 bytes; 68 with the optional int32 ID


def decode_outsim(data: bytes) -> TelemetrySample:
    """LFS/BeamNG OutSim (64 or 68 bytes) -> sample.

    OutSim gives AngVel and Accel in world axes (x east, y north, z up) with Heading (about z,
    0 = north), Pitch and Roll; they are rotated into car axes here.
    """
    if len(data) not in (64, 68):
        raise TelemetryError("bad_size", f"OutSim packet of {len(data)} bytes; expected 64 or 68")
    v = OUTSIM.unpack_from(data, 0)
    time_ms = v[0]
    w = v[1:4]
    heading, pitch, roll = v[4], v[5], v[6]
    a = v[7:10]
    vel = v[10:13]
    ch, sh = math.cos(heading), math.sin(heading)
    # car forward = (-sin h, cos h) in (east, north); car left = (-cos h, -sin h)
    fwd = (-sh, ch)
    left = (-ch, -sh)

    def to_car(vec):
        return (vec[0] * fwd[0] + vec[1] * fwd[1], vec[0] * left[0] + vec[1] * left[1], vec[2])

    return TelemetrySample(
        t=time_ms / 1000.0,
        accel=to_car(a),
        angular_velocity=to_car(w),
        orientation=(roll, -pitch, heading),
        speed=math.sqrt(sum(x * x for x in vel)),
    )


def encode_outsim(
    time_ms=0, angvel=(0.0, 0.0, 0.0), hpr=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), with_id=False
) -> bytes:
    b = OUTSIM.pack(time_ms, *angvel, *hpr, *accel, *vel, 0, 0, 0)
    return b + (struct.pack("<i", 7) if with_id else b"")
