"""X-Plane 11 / 12 UDP "DATA" output (``xplane://[HOST]:49000``).

Layout (X-Plane's Data Output, "Network via UDP"; little-endian): the 4 bytes ``DATA``, one byte
(an internal index, any value), then one 36-byte record per row ticked in *Settings > Data Output*:
``int32 index`` and 8 ``float32`` values (-999 where a slot is unused). The rows p3dof reads
(numbers and slots as X-Plane lists them in that screen; the same indices and slots ArduPilot's
X-Plane bridge reads, ArduPilot/ardupilot ``libraries/SITL/SIM_XPlane.cpp``, ``enum`` of DATA frame
types and ``XPlane::receive_data``):

=====  ==============================  ===================================================
row    name                            slots used
=====  ==============================  ===================================================
1      Times                           [1] total flight time [s] (stops while paused)
3      Speeds                          [2] true airspeed [kt]
4      Mach, VVI, g-load               [4] Gload normal, [5] Gload axial, [6] Gload side [g]
16     Angular velocities              X-Plane 11: [0] Q, [1] P, [2] R [rad/s] (pitch, roll, yaw
                                       rates); X-Plane 12: [0] P, [1] Q, [2] R [deg/s]
17     Pitch, roll, & headings         [0] pitch, [1] roll, [2] true heading [deg]
21     Location, velocity, distance    [3] vX, [4] vY, [5] vZ [m/s] in OpenGL local axes
                                       (x east, y up, z south)
=====  ==============================  ===================================================

Two sets of rows give the acceleration:

* **rows 3, 4, 16, 17** (the set motion software asks for): the g-loads of row 4, which X-Plane
  computes in the flight model. They are ``sim/flightmodel/forces/g_nrml``, ``g_axil``,
  ``g_side`` ("total g-forces on the plane as a multiple, downward / along the plane / sideways",
  X-Plane's DataRefs.txt): the specific force (what an accelerometer reads: 1 g normal sitting level)
  in the aircraft axes x right, y up, z aft, in g. The signs, checked against public readers:
  normal +1 level and + "right" for side (ArduPilot ``SIM_XPlane.cpp``, ``case Gload``:
  ``accel_body.z = -normal``, ``accel_body.y = +side`` in forward-right-down axes), and axial
  + backwards, i.e. forward = -axial (RomanLut/INAV-X-Plane-HITL ``src/simData.cpp`` line 325,
  "forward - positive" sent as ``-g_axil``; walmis/VPforce-TelemFFB's deceleration effect reads
  ``-Gaxil`` as the forward acceleration; ArduPilot's ``+axial`` disagrees, with its EKF fed fake
  data by default). Gravity is taken off with the attitude of row 17: in forward-right-down axes
  a = f + g (-sin theta, sin phi cos theta, cos phi cos theta). Row 4 and row 17 are required
  for this set; 3 and 16 are used when ticked;
* **rows 17 and 21**: the acceleration is the derivative of the velocity (noisier at 20-50 Hz).

When both sets are there the g-loads are used. A packet with neither (no row 17, or neither 4 nor
21) is rejected as ``missing_rows``, naming the rows to tick. Row 1 is optional (without it the
arrival time is the clock and pause is not seen); without 16 the rates are the Euler-angle
derivatives.

Row 16 changed with X-Plane 12: ArduPilot's bridge reads it as (Q, P, R) in rad/s before version 12
and (P, Q, R) in deg/s from 12 on (``case AngularVelocities``, keyed on the version it asks X-Plane
for). A DATA packet does not say the version, so :class:`XPlaneSource` tells the two apart by which
agrees with the attitude's own rates (row 17 differentiated) while the aircraft turns
(:class:`Row16Layout`); until it knows, the rates are row 17's derivatives, never a guess. Tick the
rows' "Network via UDP" boxes, set the destination to this machine and port
49000 (or the port in the URL) and the rate to 50-99 packets per second. Conversions:
:mod:`p3dof.telemetry.flight` (aviation conventions).
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import replace

from p3dof.telemetry.base import UdpListener, log
from p3dof.telemetry.flight import FlightKinematics, wrap_pi
from p3dof.telemetry.sample import G, GameState, TelemetryError, TelemetrySample, require_finite

__all__ = [
    "RATES_XP11",
    "RATES_XP12",
    "XPLANE_ROWS",
    "Row16Layout",
    "XPlaneSource",
    "decode_xplane",
    "encode_xplane",
    "gloads_of",
    "row16_rates",
]

RECORD = struct.Struct("<i8f")  # 36 bytes
XPLANE_ROWS = {"times": 1, "speeds": 3, "gloads": 4, "angular_velocities": 16, "attitude": 17, "velocity": 21}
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


MISSING_ROWS_HINT = (
    "tick 'Network via UDP' for rows 3 (Speeds), 4 (Mach, VVI, g-load), 16 (Angular velocities) and 17 "
    "(Pitch, roll, & headings) in Settings > Data Output (rows 17 and 21 also work), and 1 (Times) to see pauses"
)


RATES_XP11 = "Q, P, R in rad/s (X-Plane 11)"
RATES_XP12 = "P, Q, R in deg/s (X-Plane 12)"


def row16_rates(vals: tuple[float, ...], layout: str) -> tuple[float, float, float]:
    """Row 16's body rates (p, q, r) [rad/s] in the ``layout`` (:data:`RATES_XP11` or :data:`RATES_XP12`)."""
    if layout == RATES_XP12:
        return (vals[0] * _D, vals[1] * _D, vals[2] * _D)
    return (vals[1], vals[0], vals[2])


def decode_xplane(
    data: bytes, kin: FlightKinematics, arrival: float, rates16: str | None = RATES_XP11
) -> TelemetrySample:
    """A DATA packet -> sample (``kin`` keeps the previous state for the derivatives): the g-loads
    of row 4 when ticked, else the derivative of row 21's velocity (module docstring); the rates
    from row 16 read in the layout ``rates16`` (None: not used, row 17's derivatives instead).

    Raises:
        TelemetryError: ``bad_header``, ``bad_size``, ``missing_rows`` (naming the rows to tick),
            ``nonfinite``.
    """
    rows = parse_xplane(data)
    gload = 4 in rows
    if 17 not in rows or not (gload or 21 in rows):
        missing = [r for r in (4, 17) if r not in rows]
        raise TelemetryError(
            "missing_rows", f"X-Plane DATA without row(s) {', '.join(map(str, missing))}: {MISSING_ROWS_HINT}"
        )
    att = rows[17]
    t = rows[1][1] if 1 in rows else arrival
    theta, phi, psi = att[0] * _D, att[1] * _D, att[2] * _D
    if 21 in rows:
        vel = rows[21]
        v_ned = (-vel[5], vel[3], -vel[4])  # OpenGL (x east, y up, z south) -> north, east, down
    else:  # the g-loads give the acceleration; the velocity is not used (kept as it was)
        v_ned = kin.prev[4] if kin.prev is not None else (0.0, 0.0, 0.0)
    rates = row16_rates(rows[16], rates16) if 16 in rows and rates16 is not None else None  # (p, q, r)
    speed = rows[3][2] * KT if 3 in rows else None
    s = kin.sample(t, psi, theta, phi, v_ned, rates, speed)
    if gload:
        g = rows[4]
        require_finite("X-Plane g-loads", (g[4], g[5], g[6]))
        f = (-g[5] * G, g[6] * G, -g[4] * G)  # specific force, forward-right-down [m/s^2]
        ct = math.cos(theta)
        a = (f[0] - G * math.sin(theta), f[1] + G * math.sin(phi) * ct, f[2] + G * math.cos(phi) * ct)
        if s.state != GameState.PAUSED:
            s = replace(s, accel=(a[0], -a[1], -a[2]))
    return s


class Row16Layout:
    """Which of row 16's layouts the sim sends (:data:`RATES_XP11` or :data:`RATES_XP12`), told by
    comparing both readings with the body rates of row 17's attitude, differentiated (standard
    Euler kinematics, as :mod:`~p3dof.telemetry.flight` uses): over every ``window`` packets in which
    the aircraft turns (faster than ``min_rate`` [rad/s]), the layout whose squared error is under a
    quarter of the other's is taken. ``layout`` is None until then."""

    def __init__(self, window: int = 25, min_rate: float = 0.05) -> None:
        self.window = window
        self.min_rate = min_rate
        self.layout: str | None = None
        self._prev: tuple[float, float, float, float] | None = None
        self._err = {RATES_XP11: 0.0, RATES_XP12: 0.0}
        self._n = 0

    def update(self, rows: dict[int, tuple[float, ...]], t: float) -> str | None:
        """Feed one packet's rows (sim time ``t`` [s]); the layout now known (or None)."""
        if 16 not in rows or 17 not in rows:
            return self.layout
        att = rows[17]
        cur = (t, att[2] * _D, att[0] * _D, att[1] * _D)  # t, psi, theta, phi
        if not all(math.isfinite(x) and abs(x) < 1e6 for x in (*cur, *rows[16][:3])):
            return self.layout  # a garbled packet: the decoder rejects it; not a reference
        prev, self._prev = self._prev, cur
        if prev is None:
            return self.layout
        dt = cur[0] - prev[0]
        if not 1e-3 < dt < 0.5:
            return self.layout
        dpsi, dth, dph = (wrap_pi(cur[i] - prev[i]) / dt for i in (1, 2, 3))
        _, _, th, ph = cur
        d = (
            dph - dpsi * math.sin(th),
            dth * math.cos(ph) + dpsi * math.cos(th) * math.sin(ph),
            -dth * math.sin(ph) + dpsi * math.cos(th) * math.cos(ph),
        )
        if math.sqrt(sum(x * x for x in d)) < self.min_rate:
            return self.layout
        for name in self._err:
            self._err[name] += sum((a - b) * (a - b) for a, b in zip(row16_rates(rows[16], name), d))
        self._n += 1
        if self._n >= self.window:
            a, b = self._err[RATES_XP11], self._err[RATES_XP12]
            best = RATES_XP11 if a < 0.25 * b else RATES_XP12 if b < 0.25 * a else None
            if best is not None and best != self.layout:
                log.info("X-Plane row 16 (angular velocities) reads as %s", best)
                self.layout = best
            self._err = {RATES_XP11: 0.0, RATES_XP12: 0.0}
            self._n = 0
        return self.layout


class XPlaneSource(UdpListener):
    game = "X-Plane 11/12 (Data Output)"
    default_port = 49000

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__(host, port, url)
        self._kin = FlightKinematics()
        self.row16 = Row16Layout()

    def decode(self, data: bytes) -> TelemetrySample:
        arrival = time.monotonic() - self._t0
        rows = parse_xplane(data)
        self.row16.update(rows, rows[1][1] if 1 in rows else arrival)
        return decode_xplane(data, self._kin, arrival, self.row16.layout)


def encode_xplane(rows: dict[int, tuple[float, ...]]) -> bytes:
    """A DATA packet with ``rows`` ({index: up to 8 values}, the rest -999) (tests, fakes)."""
    out = [b"DATA*"]
    for idx, vals in rows.items():
        v = list(vals) + [-999.0] * (8 - len(vals))
        out.append(RECORD.pack(idx, *v))
    return b"".join(out)


def gloads_of(accel_iso: tuple[float, float, float], theta: float, phi: float) -> tuple[float, float, float]:
    """Row 4's (normal, axial, side) g-loads [g] of a car-axes acceleration ``accel_iso`` (ISO,
    gravity excluded) [m/s^2] at pitch ``theta`` and bank ``phi`` [rad] (aviation signs): the
    decoder's inverse (the fake game, tests)."""
    ct = math.cos(theta)
    a = (accel_iso[0], -accel_iso[1], -accel_iso[2])  # forward, right, down
    f = (a[0] + G * math.sin(theta), a[1] - G * math.sin(phi) * ct, a[2] - G * math.cos(phi) * ct)
    return (-f[2] / G, -f[0] / G, f[1] / G)
