"""DCS World through the bundled exporter script (``dcs://[HOST]:7788``).

DCS has no telemetry output of its own; its export API runs a Lua script every frame. p3dof ships
``p3dof/data/p3dof_export.lua`` (install: ``docs/telemetry.md``, or ``p3dof dcs-export --to DIR``)
that sends one text datagram per frame::

    p3dof-dcs 1 T LAT LON ALT HEADING PITCH BANK TAS
    p3dof-dcs 1 menu

with the model time T [s] (it stops while the sim is paused), the own aircraft's latitude and
longitude [deg] and altitude [m] from ``LoGetSelfData().LatLongAlt``, its true heading, pitch and
bank [rad] from ``LoGetSelfData()`` and the true airspeed [m/s] from ``LoGetTrueAirSpeed()``;
"menu" when there is no own aircraft. Time goes with 9 decimals and latitude and longitude with 12 (0.1 um): with
9, the rounding alone would make ~0.3 m/s^2 of acceleration noise at 100 Hz. Positions, not DCS's internal x/y/z, are sent because
latitude, longitude and altitude have no axis convention to get wrong: the velocity (north, east,
down) is their derivative on a sphere of radius 6371 km, and :mod:`p3dof.telemetry.flight` turns
the aircraft state into a sample (acceleration: the velocity's derivative; rates: the Euler-angle
derivatives).
"""

from __future__ import annotations

import math
import time

from p3dof.telemetry.base import UdpListener
from p3dof.telemetry.flight import FlightKinematics
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample

__all__ = ["DCS_EXPORT_LUA", "EARTH_RADIUS", "DcsSource", "encode_dcs"]

EARTH_RADIUS = 6371000.0
"""[m], for the velocity from latitude / longitude."""


def _export_path() -> str:
    from importlib.resources import files

    return str(files("p3dof") / "data" / "p3dof_export.lua")


DCS_EXPORT_LUA = _export_path()
"""Path of the bundled exporter script."""


class DcsSource(UdpListener):
    game = "DCS World (p3dof_export.lua)"
    default_port = 7788

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__(host, port, url)
        self._kin = FlightKinematics()
        self._pos: tuple[float, float, float, float] | None = None
        self._v = (0.0, 0.0, 0.0)

    def decode(self, data: bytes) -> TelemetrySample:
        arrival = time.monotonic() - self._t0
        try:
            words = data.decode("ascii").split()
        except UnicodeDecodeError:
            raise TelemetryError("malformed", "not a p3dof DCS datagram (not text)") from None
        if len(words) < 3 or words[0] != "p3dof-dcs":
            raise TelemetryError("malformed", "not a p3dof DCS datagram (no 'p3dof-dcs' prefix)")
        if words[1] != "1":
            raise TelemetryError("bad_format", f"p3dof DCS exporter format {words[1]!r}; this p3dof reads 1")
        if words[2] == "menu":
            self._pos = None
            self._kin.reset()
            return TelemetrySample(t=self._kin_t(arrival), state=GameState.MENU)
        if len(words) != 10:
            raise TelemetryError("malformed", f"p3dof DCS datagram with {len(words) - 2} values; expected 8")
        try:
            t, lat, lon, alt, hdg, pitch, bank, tas = (float(w) for w in words[2:])
        except ValueError:
            raise TelemetryError("malformed", "p3dof DCS datagram with a value that is not a number") from None
        if not all(math.isfinite(x) for x in (t, lat, lon, alt, hdg, pitch, bank, tas)):
            raise TelemetryError("nonfinite", "p3dof DCS datagram with a non-finite value")
        if abs(lat) > 90 or abs(lon) > 360:
            raise TelemetryError("out_of_range", f"latitude {lat} / longitude {lon} [deg]")
        first = self._pos is None
        p = self._pos
        if p is not None and t > p[0] and t - p[0] < self._kin.max_gap:
            dt = t - p[0]
            dlon = (lon - p[2] + 180.0) % 360.0 - 180.0
            self._v = (
                math.radians(lat - p[1]) * EARTH_RADIUS / dt,
                math.radians(dlon) * EARTH_RADIUS * math.cos(math.radians(lat)) / dt,
                -(alt - p[3]) / dt,
            )
        elif p is not None and t != p[0]:
            first = True  # a gap or a restart: no velocity yet
        self._pos = (t, lat, lon, alt)
        s = self._kin.sample(t, hdg, pitch, bank, self._v, None, tas)
        if first:
            self._kin.reset()  # the velocity is not known yet: derivatives start from the next one
            self._v = (0.0, 0.0, 0.0)
        return s

    def _kin_t(self, arrival: float) -> float:
        return self._last_t if self._last_t is not None else arrival


def encode_dcs(
    t: float, lat: float, lon: float, alt: float, heading: float, pitch: float, bank: float, tas: float
) -> bytes:
    """A datagram as the exporter script formats it (tests, fakes)."""
    return (
        f"p3dof-dcs 1 {t:.9f} {lat:.12f} {lon:.12f} {alt:.6f} {heading:.9f} {pitch:.9f} {bank:.9f} {tas:.3f}".encode()
    )
