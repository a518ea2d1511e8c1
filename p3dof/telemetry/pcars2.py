"""Project CARS 2 / Automobilista 2 UDP telemetry (``pcars2://[HOST]:5606``), SMS "Project CARS 2" protocol.

Layout (Slightly Mad Studios' ``SMS_UDP_Definitions.hpp``, UDP protocol version 2, "Project CARS 2"
setting in AMS2; little-endian, ``#pragma pack(1)``; also in ``docs/telemetry.md``). Revisions of
``sTelemetryData`` in use are told apart by the datagram's size:

* **559 bytes, patch 5** (the one AMS2 and the last pCARS2 patches send): tyretrack/server
  ``docs/SMS_UDP_Definitions.hpp`` (commit 91a0aba), ``struct sTelemetryData`` lines 55-132,
  ``sPacketSize = 559`` at line 57; after ``sTyreCompound[4][40]`` (378) come ``float
  sTurboBoostPressure`` at 538 (line 128), ``float sFullPosition[3]`` at 542 (line 129),
  ``uint8 sBrakeBias`` at 554 (line 130) and ``uint32 sTickCount`` at 555 (line 131);
* **538 bytes, patch 3**: saildeep/pcars2-udp ``SMS_UDP_Definitions.hpp`` (commit 68c25f7),
  ``sPacketSize = 538`` at line 57, the same fields ending with ``sTyreCompound``; also CrewChief
  V4's ``PCars2/PCars2UDPTelemetryDataStruct.cs``;
* **556 (or 555) bytes**, an interim revision: the same file at commit c80e6dd, ``sPacketSize =
  556`` at line 57 with fields through ``sBrakeBias`` (555 bytes), no ``sTickCount``; read too.

The fields read are at the same offsets in all of them (compiled from the headers with ``offsetof``):

* every packet starts with a 12-byte base: ``uint32 mPacketNumber``, ``uint32
  mCategoryPacketNumber``, ``uint8 mPartialPacketIndex``, ``uint8 mPartialPacketNumber``, ``uint8
  mPacketType``, ``uint8 mPacketVersion``;
* telemetry (``mPacketType`` 0): ``float sSpeed`` [m/s] at 36, ``uint16 sRpm`` at 40, ``uint8
  sGearNumGears`` at 45, ``float sOrientation[3]`` at 52 [rad], ``sLocalVelocity[3]`` at 64 [m/s],
  ``sWorldVelocity[3]`` at 76, ``sAngularVelocity[3]`` at 88 [rad/s], ``sLocalAcceleration[3]`` at
  100 [m/s^2], ``sWorldAcceleration[3]`` at 112, ``sSuspensionTravel[4]`` at 312 [m]; no time stamp
  in seconds (``sTickCount`` has no documented unit; p3dof uses the arrival time);
* game state (``mPacketType`` 4, 24 bytes): ``uint16 mBuildVersionNumber`` at 12, ``uint8
  mGameState`` at 14 whose low 3 bits are the game state (0 exited, 1 front end, 2 playing,
  3 paused, 4 in a menu with time ticking, 5 restarting, 6 replay, 7 front-end replay) and high
  bits the session state. Sent every 5-10 s and on every change.

A telemetry packet of any other size is rejected as ``bad_size`` (naming the sizes read); the
source says once which revision it reads (:attr:`PCars2Source.layout`, logged) and again if the
game changes it.

Axes. The spec gives no frame. Two public dashboards read the longitudinal acceleration as
``-LocalAcceleration[2]`` (forward is -Z), and CrewChief's pCARS2 spotter (which tells drivers on
which side a car is, so its geometry is checked by use) treats, at heading 0, -Z as ahead and +X as
the left: the world is left-handed with Y up, and the car's local frame is that frame turned with
the car. So ISO (forward, left, up) = (-Z, X, Y) for vectors, and for the angular velocity (an axial
vector, the mirror flips it) (wZ, -wX, -wY). If a game version disagrees, the cueing profile's
``invert_pitch`` / ``invert_roll`` flip a channel.
"""

from __future__ import annotations

import math
import struct
import time

from p3dof.telemetry.base import UdpListener, log
from p3dof.telemetry.sample import (
    GameState,
    TelemetryError,
    TelemetrySample,
    iso_from_xleft_yup_zback,
    require_finite,
    xleft_yup_zback_from_iso,
)

__all__ = [
    "GAME_STATES",
    "PCARS2_LAYOUTS",
    "PCARS2_TELEMETRY_SIZE",
    "PCars2Source",
    "decode_pcars2_telemetry",
    "encode_pcars2_state",
    "encode_pcars2_telemetry",
    "iso_to_pcars2",
]

BASE = struct.Struct("<IIBBBB")  # 12 bytes
VECTORS = struct.Struct("<18f")  # sOrientation .. sWorldAcceleration, from byte 52
SPEED_OFFSET = 36
VECTORS_OFFSET = 52
PCARS2_TELEMETRY_SIZE = 559
"""The size of the current (patch 5) telemetry packet [bytes], what the fake game sends."""
PCARS2_LAYOUTS = {559: "patch 5 (559 B)", 556: "interim (556 B)", 555: "interim (555 B)", 538: "patch 3 (538 B)"}
"""The telemetry revisions read, by datagram size."""
TICK_COUNT_OFFSET = 555  # uint32 sTickCount, patch 5 only
STATE_SIZE = 24
TELEMETRY, GAME_STATE = 0, 4
GAME_STATES = {
    0: GameState.MENU,  # exited
    1: GameState.MENU,  # front end
    2: GameState.DRIVING,
    3: GameState.PAUSED,
    4: GameState.MENU,  # in-game menu, time ticking
    5: GameState.PAUSED,  # restarting
    6: GameState.PAUSED,  # replay
    7: GameState.MENU,  # front-end replay
}


def decode_pcars2_telemetry(data: bytes, t: float, state: GameState = GameState.DRIVING) -> TelemetrySample:
    """A telemetry packet (type 0, 559, 556, 555 or 538 bytes) -> sample at arrival time ``t`` [s] (axes:
    module docstring).

    Raises:
        TelemetryError: ``bad_size``, ``bad_type``, ``nonfinite``.
    """
    if len(data) not in PCARS2_LAYOUTS:
        raise TelemetryError(
            "bad_size", f"pCARS2 telemetry of {len(data)} bytes; expected 559 (patch 5), 556/555 or 538 (patch 3)"
        )
    ptype = data[10]
    if ptype != TELEMETRY:
        raise TelemetryError("bad_type", f"pCARS2 packet type {ptype} is not telemetry (0)")
    (speed,) = struct.unpack_from("<f", data, SPEED_OFFSET)
    v = VECTORS.unpack_from(data, VECTORS_OFFSET)
    require_finite("pCARS2 telemetry", (speed, *v[:3], *v[9:15]))
    (rpm,) = struct.unpack_from("<H", data, 40)
    g = data[45] & 0x0F  # low nibble: gear (15 = reverse), high nibble: number of gears
    susp = struct.unpack_from("<4f", data, 312)  # sSuspensionTravel [m], FL FR RL RR
    ox, oy, oz = v[0:3]
    wx, wy, wz = v[9:12]
    ax, ay, az = v[12:15]
    accel, rates = iso_from_xleft_yup_zback((ax, ay, az), (wx, wy, wz))
    _, orientation = iso_from_xleft_yup_zback((0.0, 0.0, 0.0), (ox, oy, oz))  # angles as the rates
    return TelemetrySample(
        t=t,
        accel=accel,
        angular_velocity=rates,
        orientation=orientation,
        speed=abs(speed),
        state=state,
        rpm=float(rpm),
        gear=-1 if g == 15 else (g if g <= 12 else None),
        suspension=susp if all(math.isfinite(x) and abs(x) < 1.0 for x in susp) else None,
    )


class PCars2Source(UdpListener):
    """pCARS2 / AMS2 listener: telemetry packets become samples, game-state packets set the state
    (paused, menus, replays stop the motion); the other packet types are ignored."""

    game = "Project CARS 2 / AMS2"
    default_port = 5606

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__(host, port, url)
        self._state = GameState.DRIVING
        self.ignored = 0
        self.layout: str | None = None
        """The telemetry revision last read (a :data:`PCARS2_LAYOUTS` value), None before any."""

    @property
    def description(self) -> str:
        """The listener, and once telemetry arrived, the revision read ("..., patch 5 (559 B) telemetry")."""
        base = super().description
        return f"{base}, {self.layout} telemetry" if self.layout else base

    def handles(self, data: bytes) -> bool:
        if len(data) < BASE.size or data[10] == TELEMETRY:
            return False
        if data[10] == GAME_STATE:
            if len(data) != STATE_SIZE:
                self.stats.received += 1
                self._reject("bad_size", f"pCARS2 game state of {len(data)} bytes; expected {STATE_SIZE}")
            else:
                self._state = GAME_STATES[data[14] & 7]
            return True
        if data[10] <= 8:  # race, participants, timings, weather, names, time stats: not motion
            self.ignored += 1
            return True
        return False

    def decode(self, data: bytes) -> TelemetrySample:
        s = decode_pcars2_telemetry(data, time.monotonic() - self._t0, self._state)
        layout = PCARS2_LAYOUTS[len(data)]
        if layout != self.layout:
            log.info("%s: reading pCARS2 telemetry, %s layout", self.url, layout)
            self.layout = layout
        return s


# ------------------------------------------------------------------------- encoders (tests, fakes)
def encode_pcars2_telemetry(
    accel_local: tuple[float, float, float],
    angvel_local: tuple[float, float, float],
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0),
    speed: float = 0.0,
    packet: int = 0,
    size: int = PCARS2_TELEMETRY_SIZE,
) -> bytes:
    """A telemetry packet with the game's own local vectors (X, Y, Z; see the module docstring),
    ``size`` 559 (patch 5, with ``sTickCount`` = ``packet``) or 538 (patch 3)."""
    if size not in PCARS2_LAYOUTS:
        raise ValueError(f"pCARS2 telemetry is {sorted(PCARS2_LAYOUTS)} bytes, not {size}")
    b = bytearray(size)
    BASE.pack_into(b, 0, packet, packet, 1, 1, TELEMETRY, 2)
    struct.pack_into("<f", b, SPEED_OFFSET, speed)
    world_v = (0.0, 0.0, -speed)
    VECTORS.pack_into(b, VECTORS_OFFSET, *orientation, 0.0, 0.0, -speed, *world_v, *angvel_local, *accel_local, 0, 0, 0)
    if size == 559:
        struct.pack_into("<I", b, TICK_COUNT_OFFSET, packet & 0xFFFFFFFF)
    return bytes(b)


def encode_pcars2_state(game_state: int, packet: int = 0, session_state: int = 5) -> bytes:
    """A 24-byte game-state packet (``game_state`` 0..7 as in :data:`GAME_STATES`)."""
    b = bytearray(STATE_SIZE)
    BASE.pack_into(b, 0, packet, packet, 1, 1, GAME_STATE, 2)
    struct.pack_into("<HB", b, 12, 1234, (game_state & 7) | (session_state << 4))
    return bytes(b)


def iso_to_pcars2(s: TelemetrySample) -> tuple[tuple[float, float, float], ...]:
    """The game's local (accel, angular velocity, orientation) of an ISO sample (the decoder's inverse)."""
    acc, w = xleft_yup_zback_from_iso(s.accel, s.angular_velocity)
    _, ori = xleft_yup_zback_from_iso((0.0, 0.0, 0.0), s.orientation)
    return acc, w, ori
