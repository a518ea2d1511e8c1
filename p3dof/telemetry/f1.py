"""EA Sports / Codemasters F1 23, F1 24 and F1 25 UDP telemetry (``f1://[HOST]:20777``).

Layout (EA's published "F1 23/24/25 UDP Specification", little-endian, packed; also in
``docs/telemetry.md``):

* header, 29 bytes: ``uint16 packetFormat`` (2023/2024/2025), ``uint8 gameYear``, ``uint8
  gameMajorVersion``, ``uint8 gameMinorVersion``, ``uint8 packetVersion``, ``uint8 packetId``,
  ``uint64 sessionUID``, ``float sessionTime`` [s], ``uint32 frameIdentifier``, ``uint32
  overallFrameIdentifier``, ``uint8 playerCarIndex``, ``uint8 secondaryPlayerCarIndex``;
* Motion (packetId 0), 1349 bytes: the header and 22 ``CarMotionData`` of 60 bytes: ``float
  worldPosition[XYZ]`` [m], ``float worldVelocity[XYZ]`` [m/s], ``int16 worldForwardDir[XYZ]``,
  ``int16 worldRightDir[XYZ]`` (normalised, /32767), ``float gForceLateral, gForceLongitudinal,
  gForceVertical``, ``float yaw, pitch, roll`` [rad]. Sent only while the player is in control.
* Session (packetId 1): ``uint8 gamePaused`` at byte 43 (after weather, temperatures, laps, track
  length, session type, track, formula, time left, duration, pit speed limit; "network game only").
* Lap Data (packetId 2): 22 entries and 2 trailing bytes; the entry size follows from the packet
  size (50 bytes in F1 23, 57 in F1 24/25); ``uint8 pitStatus`` at byte 32 of an entry in F1 23 and 34
  in F1 24/25 (the delta-time fields gained minute parts).

The spec does not give the signs of the g-force fields, so p3dof does not use them: the car's
acceleration is the derivative of the documented world velocity, and its angular velocity the
derivative of the documented forward/right direction vectors, both projected onto the car's own
forward, left and up (up from forward x left, turned to point to world +Y): dot products only, so
no handedness or sign convention of the game enters. The first motion packet (and the first after
a flashback or a gap) gives zero acceleration and rates.
"""

from __future__ import annotations

import math
import struct

from p3dof.telemetry.base import UdpListener
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, require_finite

__all__ = [
    "F1_FORMATS",
    "HEADER",
    "MOTION_SIZE",
    "F1Source",
    "WorldVectorKinematics",
    "decode_header",
    "encode_f1_header",
    "encode_f1_lapdata",
    "encode_f1_motion",
    "encode_f1_session",
]

HEADER = struct.Struct("<HBBBBBQfIIBB")  # 29 bytes
CAR_MOTION = struct.Struct("<6f6h6f")  # 60 bytes
MOTION_SIZE = HEADER.size + 22 * CAR_MOTION.size  # 1349
F1_FORMATS = (2023, 2024, 2025)
PAUSED_OFFSET = 43
PIT_STATUS_OFFSET = {2023: 32, 2024: 34, 2025: 34}
LAP_ENTRY = {2023: 50, 2024: 57, 2025: 57}
_N = 1.0 / 32767.0


def decode_header(data: bytes) -> tuple[int, int, float, int]:
    """(packetFormat, packetId, sessionTime [s], playerCarIndex) of an F1 packet.

    Raises:
        TelemetryError: ``bad_size`` (shorter than the header), ``bad_format`` (not F1 23/24/25).
    """
    if len(data) < HEADER.size:
        raise TelemetryError("bad_size", f"F1 packet of {len(data)} bytes; the header alone is {HEADER.size}")
    v = HEADER.unpack_from(data, 0)
    fmt = v[0]
    if fmt not in F1_FORMATS:
        raise TelemetryError("bad_format", f"F1 packet format {fmt}; supported: {', '.join(map(str, F1_FORMATS))}")
    return fmt, v[5], v[7], v[10]


def _car(data: bytes, index: int) -> tuple[float, ...]:
    if not 0 <= index < 22:
        raise TelemetryError("malformed", f"player car index {index} (0..21)")
    return CAR_MOTION.unpack_from(data, HEADER.size + index * CAR_MOTION.size)


def _dot(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a: tuple[float, float, float]) -> tuple[float, float, float]:
    n = math.sqrt(_dot(a, a))
    if not n > 1e-6:
        raise TelemetryError("malformed", "a zero direction vector")
    return (a[0] / n, a[1] / n, a[2] / n)


def _basis(
    fwd: tuple[float, float, float], right: tuple[float, float, float]
) -> tuple[tuple[float, float, float], ...]:
    """The car's forward, left and up unit vectors in world coordinates (up points to world +Y)."""
    f = _unit(fwd)
    left = _unit((-right[0], -right[1], -right[2]))
    u = (f[1] * left[2] - f[2] * left[1], f[2] * left[0] - f[0] * left[2], f[0] * left[1] - f[1] * left[0])
    if u[1] < 0:
        u = (-u[0], -u[1], -u[2])
    return f, left, _unit(u)


class WorldVectorKinematics:
    """Accelerations and rates of a car from consecutive samples of its world velocity and its
    forward / right direction vectors (EGO-engine games: F1, DiRT, GRID). Dot products only, so no
    handedness or sign convention of the game's world enters; the world's up axis is +Y."""

    def __init__(self) -> None:
        self.prev: tuple[float, tuple[float, float, float], tuple[tuple[float, float, float], ...]] | None = None

    def reset(self) -> None:
        """Start the derivatives again (a flashback, a restart: the next sample gives zeros)."""
        self.prev = None

    def sample(
        self,
        t: float,
        vel: tuple[float, float, float],
        fwd: tuple[float, float, float],
        right: tuple[float, float, float],
        yaw: float,
        state: GameState,
    ) -> TelemetrySample:
        require_finite("world vectors", (t, *vel, *fwd, *right, yaw))
        if self.prev is not None and t < self.prev[0]:
            self.prev = None
        basis = _basis(fwd, right)
        f, left, u = basis
        accel = (0.0, 0.0, 0.0)
        rates = (0.0, 0.0, 0.0)
        prev = self.prev
        if prev is not None and 1e-4 < t - prev[0] < 0.5:
            dt = t - prev[0]
            a = tuple((vn - vp) / dt for vn, vp in zip(vel, prev[1]))
            accel = (_dot(a, f), _dot(a, left), _dot(a, u))  # type: ignore[arg-type]
            pf, pl, pu = prev[2]
            rates = (
                (_dot(pu, left) - _dot(pl, u)) / (2 * dt),  # about forward: roll, + right side down
                (_dot(pf, u) - _dot(pu, f)) / (2 * dt),  # about left: pitch, + nose down
                (_dot(pl, f) - _dot(pf, left)) / (2 * dt),  # about up: yaw, + to the left
            )
        self.prev = (t, vel, basis)
        roll = math.asin(max(-1.0, min(1.0, left[1])))  # left side up = right side down
        pitch = math.asin(max(-1.0, min(1.0, -f[1])))  # nose below the horizon
        return TelemetrySample(
            t=t,
            accel=accel,
            angular_velocity=rates,
            orientation=(roll, pitch, yaw),
            speed=math.sqrt(_dot(vel, vel)),
            state=state,
        )


class F1Source(UdpListener):
    """F1 23/24/25 listener: motion packets become samples; session and lap data set the state
    (paused, in the pits); other packet types are ignored."""

    game = "EA F1 23/24/25"
    default_port = 20777
    max_datagram = 4096

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__(host, port, url)
        self._kin = WorldVectorKinematics()
        self._paused = False
        self._in_pit = False
        self.ignored = 0

    def _state(self) -> GameState:
        if self._paused:
            return GameState.PAUSED
        return GameState.IN_PIT if self._in_pit else GameState.DRIVING

    def decode(self, data: bytes) -> TelemetrySample:
        _fmt, pid, t, player = decode_header(data)
        if pid != 0:
            raise TelemetryError("not_motion", f"packet id {pid}")
        if len(data) != MOTION_SIZE:
            raise TelemetryError("bad_size", f"F1 motion packet of {len(data)} bytes; expected {MOTION_SIZE}")
        c = _car(data, player)
        return self._kin.sample(  # a flashback (time going back) starts the derivatives again
            t,
            (c[3], c[4], c[5]),
            (c[6] * _N, c[7] * _N, c[8] * _N),
            (c[9] * _N, c[10] * _N, c[11] * _N),
            c[15],
            self._state(),
        )

    def _other(self, data: bytes) -> None:
        """Session and lap data: the paused / in-pit state (bad ones are counted rejections)."""
        try:
            fmt, pid, _t, player = decode_header(data)
        except TelemetryError as e:
            self.stats.received += 1
            self._reject(e.reason, str(e))
            return
        if pid == 1 and len(data) > PAUSED_OFFSET:
            self._paused = data[PAUSED_OFFSET] != 0
        elif pid == 2:
            entry = LAP_ENTRY[fmt]
            if len(data) == HEADER.size + 22 * entry + 2 and 0 <= player < 22:
                self._in_pit = data[HEADER.size + player * entry + PIT_STATUS_OFFSET[fmt]] != 0
            else:
                self.stats.received += 1
                self._reject("bad_size", f"F1 lap data of {len(data)} bytes")
                return
        self.ignored += pid not in (1, 2)

    def handles(self, data: bytes) -> bool:
        """Session and lap-data packets (any F1 packet that is not motion) set the state here."""
        if len(data) >= HEADER.size and data[6] != 0 and struct.unpack_from("<H", data)[0] in F1_FORMATS:
            self._other(data)
            return True
        return False


# ------------------------------------------------------------------------- encoders (tests, fakes)
def encode_f1_header(fmt: int, packet_id: int, session_time: float, player: int = 0, frame: int = 0) -> bytes:
    return HEADER.pack(fmt, fmt % 100, 1, 0, 1, packet_id, 0x1234, session_time, frame, frame, player, 255)


def encode_f1_motion(
    fmt: int,
    session_time: float,
    position: tuple[float, float, float],
    velocity: tuple[float, float, float],
    forward: tuple[float, float, float],
    right: tuple[float, float, float],
    g_force: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ypr: tuple[float, float, float] = (0.0, 0.0, 0.0),
    player: int = 0,
) -> bytes:
    """A motion packet with the player's car at ``player`` (the other 21 at rest)."""

    def q(v: tuple[float, float, float]) -> tuple[int, int, int]:
        return tuple(max(-32767, min(32767, round(x * 32767))) for x in v)  # type: ignore[return-value]

    cars = []
    for i in range(22):
        if i == player:
            cars.append(CAR_MOTION.pack(*position, *velocity, *q(forward), *q(right), *g_force, *ypr))
        else:
            cars.append(CAR_MOTION.pack(0, 0, 0, 0, 0, 0, 0, 0, 32767, 32767, 0, 0, 0, 0, 0, 0, 0, 0))
    return encode_f1_header(fmt, 0, session_time, player) + b"".join(cars)


def encode_f1_session(fmt: int, session_time: float, paused: bool) -> bytes:
    body = bytearray(753 - HEADER.size)
    body[PAUSED_OFFSET - HEADER.size] = 1 if paused else 0
    return encode_f1_header(fmt, 1, session_time) + bytes(body)


def encode_f1_lapdata(fmt: int, session_time: float, pit_status: int, player: int = 0) -> bytes:
    entry = LAP_ENTRY[fmt]
    body = bytearray(22 * entry + 2)
    body[player * entry + PIT_STATUS_OFFSET[fmt]] = pit_status
    return encode_f1_header(fmt, 2, session_time, player) + bytes(body)
