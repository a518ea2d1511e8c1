"""Live for Speed / BeamNG.drive OutSim over UDP (``outsim://[HOST]:PORT``, default port 4123).

Layout: ``docs/telemetry.md`` (64 bytes, 68 with the optional ID).
"""

from __future__ import annotations

import math
import struct

from p3dof.telemetry.base import UdpListener
from p3dof.telemetry.sample import TelemetryError, TelemetrySample, require_finite

__all__ = ["OUTSIM", "OutSimSource", "decode_outsim", "encode_outsim"]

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
    require_finite("OutSim", v[1:13])
    time_ms = v[0]
    w = v[1:4]
    heading, pitch, roll = v[4], v[5], v[6]
    a = v[7:10]
    vel = v[10:13]
    ch, sh = math.cos(heading), math.sin(heading)
    # car forward = (-sin h, cos h) in (east, north); car left = (-cos h, -sin h)
    fwd = (-sh, ch)
    left = (-ch, -sh)

    def to_car(vec: tuple[float, ...]) -> tuple[float, float, float]:
        return (vec[0] * fwd[0] + vec[1] * fwd[1], vec[0] * left[0] + vec[1] * left[1], vec[2])

    return TelemetrySample(
        t=time_ms / 1000.0,
        accel=to_car(a),
        angular_velocity=to_car(w),
        orientation=(roll, -pitch, heading),
        speed=math.sqrt(sum(x * x for x in vel)),
    )


def encode_outsim(
    time_ms: int = 0,
    angvel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    hpr: tuple[float, float, float] = (0.0, 0.0, 0.0),
    accel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
    with_id: bool = False,
) -> bytes:
    """Build an OutSim packet (tests, fake games): world-axes vectors, heading/pitch/roll [rad]."""
    b = OUTSIM.pack(time_ms, *angvel, *hpr, *accel, *vel, 0, 0, 0)
    return b + (struct.pack("<i", 7) if with_id else b"")


class OutSimSource(UdpListener):
    game = "LFS / BeamNG (OutSim)"
    default_port = 4123

    def decode(self, data: bytes) -> TelemetrySample:
        return decode_outsim(data)
