"""DiRT Rally 2.0, DiRT 4, DiRT Rally and GRID "extradata" UDP (``codemasters://[HOST]:20777``).

Layout (Codemasters' legacy UDP packet, as published for F1 2016/2017 and used by the DiRT games
with ``extradata="3"`` in ``hardware_settings_config.xml``; little-endian 32-bit floats; the field
list with its comments is transcribed in several public dashboards, e.g. ``UDPPacket`` in an
"MFC CM Dirt Rally client"; also in ``docs/telemetry.md``):

==========  =====================================================================
floats      field
==========  =====================================================================
0           ``m_time`` [s] (session clock)
1-3         lap time [s], lap distance, total distance [m]
4-6         world position x, y, z [m]
7           ``m_speed`` [m/s]
8-10        world velocity ``m_xv, m_yv, m_zv`` [m/s]
11-13       ``m_xr, m_yr, m_zr``: world-space *right* direction (unit vector)
14-16       ``m_xd, m_yd, m_zd``: world-space *forward* direction (unit vector)
17-32       suspension position / velocity, wheel speeds, throttle, steer, brake, clutch
33          gear; 34-35 ``m_gforce_lat``, ``m_gforce_lon`` (signs undocumented: unused)
36-46       lap, engine rate, ..., fuel
47          ``m_in_pits`` (0 none, 1 pitting, 2 in the pit area)
48-65       sector, sector times, brake temperatures, tyre pressures, ..., max gears
==========  =====================================================================

``extradata=3`` sends these 66 floats (264 bytes); F1 2016/2017's legacy mode sends 70 (280 bytes,
four more at the end). Set ``<udp enabled="true" extradata="3" ip="127.0.0.1" port="20777"
delay="1" />`` (``delay`` in frames: 1 = every frame).

As for F1 (:mod:`p3dof.telemetry.f1`), the car's acceleration and rates are derivatives of the
documented world velocity and direction vectors, projected on the car's own axes by dot products, so
no sign convention of the game enters; the g-force fields are not used. The packet has no heading,
so the sample's yaw is 0 (the cueing does not use it). The games send nothing while paused (the
pipeline's "no data" watchdog parks the platform).
"""

from __future__ import annotations

import struct

from p3dof.telemetry.base import UdpListener
from p3dof.telemetry.f1 import WorldVectorKinematics
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample

__all__ = ["CODEMASTERS_SIZES", "CodemastersSource", "decode_codemasters", "encode_codemasters"]

CODEMASTERS_SIZES = {264: 66, 280: 70}
"""Datagram size [bytes] -> number of floats (DiRT extradata=3, F1 2016/2017 legacy)."""
IN_PITS = 47


def decode_codemasters(data: bytes, kin: WorldVectorKinematics) -> TelemetrySample:
    """A legacy extradata packet -> sample (``kin`` holds the previous packet for the derivatives).

    Raises:
        TelemetryError: ``bad_size``, ``nonfinite``, ``malformed`` (a zero direction vector).
    """
    n = CODEMASTERS_SIZES.get(len(data))
    if n is None:
        raise TelemetryError("bad_size", f"Codemasters packet of {len(data)} bytes; expected 264 (extradata=3) or 280")
    v = struct.unpack_from(f"<{n}f", data)
    in_pits = v[IN_PITS]
    state = GameState.IN_PIT if in_pits == in_pits and in_pits >= 0.5 else GameState.DRIVING
    return kin.sample(v[0], (v[8], v[9], v[10]), (v[14], v[15], v[16]), (v[11], v[12], v[13]), 0.0, state)


class CodemastersSource(UdpListener):
    game = "DiRT / GRID (Codemasters extradata=3)"
    default_port = 20777

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__(host, port, url)
        self._kin = WorldVectorKinematics()

    def decode(self, data: bytes) -> TelemetrySample:
        return decode_codemasters(data, self._kin)


def encode_codemasters(
    t: float,
    velocity: tuple[float, float, float],
    right: tuple[float, float, float],
    forward: tuple[float, float, float],
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    in_pits: float = 0.0,
    n: int = 66,
) -> bytes:
    """A legacy packet of ``n`` floats (66 = extradata 3) in the game's world frame (tests, fakes)."""
    v = [0.0] * n
    v[0] = t
    v[4:7] = position
    v[7] = (velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2) ** 0.5
    v[8:11] = velocity
    v[11:14] = right
    v[14:17] = forward
    v[IN_PITS] = in_pits
    return struct.pack(f"<{n}f", *v)
