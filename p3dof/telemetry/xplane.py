"""X-Plane 11 / 12 UDP "DATA" output (``xplane://[HOST]:49000``).

Layout (X-Plane's Data Output, "Network via UDP"; little-endian): the 4 bytes ``DATA``, one byte
(an internal index, any value), then one 36-byte record per row ticked in *Settings > Data Output*:
``int32 index`` and 8 ``float32`` values (-999 where a slot is unused). The rows p3dof reads
(numbers and slots as X-Plane 11/12 list them in that screen):

=====  ==============================  ===================================================
row    name                            slots used
=====  ==============================  ===================================================
1      Times                           [1] total flight time [s] (stops while paused)
3      Speeds                          [2] true airspeed [kt]
16     Angular velocities              [0] Q, [1] P, [2] R [rad/s] (pitch, roll, yaw rates)
17     Pitch, roll, & headings         [0] pitch, [1] roll, [2] true heading [deg]
21     Location, velocity, distance    [3] vX, [4] vY, [5] vZ [m/s] in OpenGL local axes
                                       (x east, y up, z south)
=====  ==============================  ===================================================

Rows 17 and 21 are required (a packet without them is rejected as ``missing_rows``); 1, 3 and 16
are optional (without 1 the arrival time is the clock and pause is not seen; without 16 the rates
are the Euler-angle derivatives). Tick the rows' "Network via UDP" boxes, set the destination to
this machine and port 49000 (or the port in the URL) and the rate to 50-99 packets per second.
Conversions: :mod:`p3dof.telemetry.flight` (aviation conventions).
"""

from __future__ import annotations

import math
import struct
import time

from .base import UdpListener
from .flight import FlightKinematics
from .sample import TelemetryError, TelemetrySample

__all__ = ["XPLANE_ROWS", "XPlaneSource", "decode_xplane", "encode_xplane"]

RECORD = struct.Struct("<i8f")  # 36 bytes
XPLANE_ROWS = {"times": 1, "speeds": 3, "angular_velocities": 16, "attitude": 17, "velocity": 21}
KT = 0.514444
_D = math.pi / 180.0


def parse_xplane(data: bytes) -> dict[int, tuple[float, ...]]:
    """The rows of a DATA packet: {index: 8 values}.

    Raises:
        TelemetryError: ``bad_header``, ``bad_size``.
    """
    if data[:4] != b"DATA":
        raise TelemetryError("bad_header", "not an X-Plane DATA packet")
    body = len(data) - 5
    if body <= 0 or body % RECORD.size:
        raise TelemetryError("bad_size", f"X-Plane DATA of {len(data)} bytes; expected 5 + 36 per row")
    rows = {}
    for off in range(5, len(data), RECORD.size):
        idx, *vals = RECORD.unpack_from(data, off)
        rows[idx] = tuple(vals)
    return rows


def decode_xplane(data: bytes, kin: FlightKinematics, arrival: float) -> TelemetrySample:
    """A DATA packet -> sample (``kin`` keeps the previous state for the derivatives)."""
    rows = parse_xplane(data)
    missing = [r for r in (17, 21) if r not in rows]
    if missing:
        raise TelemetryError(
            "missing_rows",
            f"X-Plane DATA without row(s) {', '.join(map(str, missing))}: tick rows 1, 3, 16, 17 and 21 "
            "for 'Network via UDP' in Settings > Data Output",
        )
    att, vel = rows[17], rows[21]
    t = rows[1][1] if 1 in rows else arrival
    v_ned = (-vel[5], vel[3], -vel[4])  # OpenGL (x east, y up, z south) -> north, east, down
    rates = (rows[16][1], rows[16][0], rows[16][2]) if 16 in rows else None  # (P, Q, R)
    speed = rows[3][2] * KT if 3 in rows else None
    return kin.sample(t, att[2] * _D, att[0] * _D, att[1] * _D, v_ned, rates, speed)


class XPlaneSource(UdpListener):
    game = "X-Plane 11/12 (Data Output)"
    default_port = 49000

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__(host, port, url)
        self._kin = FlightKinematics()

    def decode(self, data: bytes) -> TelemetrySample:
        return decode_xplane(data, self._kin, time.monotonic() - self._t0)


def encode_xplane(rows: dict[int, tuple[float, ...]]) -> bytes:
    """A DATA packet with ``rows`` ({index: up to 8 values}, the rest -999) (tests, fakes)."""
    out = [b"DATA*"]
    for idx, vals in rows.items():
        v = list(vals) + [-999.0] * (8 - len(vals))
        out.append(RECORD.pack(idx, *v))
    return b"".join(out)
