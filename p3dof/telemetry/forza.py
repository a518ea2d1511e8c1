"""Forza Motorsport / Horizon "Data Out" over UDP (``forza://[HOST]:PORT``, default port 5300).

Layout: ``docs/telemetry.md`` (Sled 232 B, Dash 311 B, FH4/FH5 324 B; the Sled block leads all three).
"""

from __future__ import annotations

import math
import struct

from p3dof.telemetry.base import UdpListener
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, require_finite

__all__ = ["FORZA_SIZES", "FORZA_SLED", "ForzaSource", "decode_forza", "encode_forza"]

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
    require_finite("Forza", v[2:17])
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
        rpm=v[4] if 0 <= v[4] <= 30000 else None,  # CurrentEngineRpm
    )


def encode_forza(
    ts_ms: int = 0,
    accel_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
    velocity_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
    angvel_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ypr: tuple[float, float, float] = (0.0, 0.0, 0.0),
    race_on: bool = True,
    size: int = 232,
) -> bytes:
    """Build a Forza packet in Forza's own axes (tests, fake games)."""
    vals: list[float] = [
        1 if race_on else 0,
        ts_ms,
        8000.0,
        800.0,
        3000.0,
        *accel_xyz,
        *velocity_xyz,
        *angvel_xyz,
        *ypr,
    ]
    vals += [0.0] * 36 + [1, 0, 0, 0, 6]
    return FORZA_SLED.pack(*vals).ljust(size, b"\x00")


class ForzaSource(UdpListener):
    game = "Forza (Data Out)"
    default_port = 5300

    def decode(self, data: bytes) -> TelemetrySample:
        return decode_forza(data)
