"""iRacing: the live SDK memory map (``iracing://``) and recorded ``.ibt`` files (``ibt://PATH``).

Layout (iRacing's ``irsdk_defines.h``, little-endian; also in ``docs/telemetry.md``). Both the
memory map ``Local\\IRSDKMemMapFileName`` and an ``.ibt`` file start with ``irsdk_header`` (112
bytes): ``int32 ver, status`` (bit 0: connected), ``tickRate`` [Hz], ``sessionInfoUpdate,
sessionInfoLen, sessionInfoOffset`` (a YAML text), ``numVars, varHeaderOffset, numBuf, bufLen``,
two pad ints, then 4 ``irsdk_varBuf`` of 16 bytes: ``int32 tickCount, bufOffset``, two pad ints.
``numVars`` ``irsdk_varHeader`` of 144 bytes at ``varHeaderOffset``: ``int32 type`` (0 char,
1 bool, 2 int, 3 bitfield, 4 float, 5 double), ``int32 offset`` (in a data row), ``int32
count``, ``bool countAsTime`` + 3 pad bytes, ``char name[32], desc[64], unit[32]``. The data is
self-describing: variables are found by name.

* live: ``numBuf`` (3) rotating rows of ``bufLen`` bytes; the newest is the one with the highest
  ``tickCount``, re-checked after the copy (a torn copy is read again);
* ``.ibt``: ``irsdk_diskSubHeader`` (32 bytes) follows the header: ``time_t sessionStartDate``,
  ``double sessionStartTime, sessionEndTime``, ``int32 sessionLapCount, sessionRecordCount``; the
  ``sessionRecordCount`` rows of ``bufLen`` bytes follow each other from ``varBuf[0].bufOffset``.

Variables read: ``SessionTime`` [s], ``LongAccel``, ``LatAccel``, ``VertAccel`` [m/s^2, "including
gravity"], ``RollRate``, ``PitchRate``, ``YawRate`` [rad/s], ``Roll``, ``Pitch``, ``Yaw`` [rad],
``Speed`` [m/s]; ``IsOnTrack``, ``IsInGarage``, ``OnPitRoad``, ``IsReplayPlaying`` for the state
(not on track or in the garage: menu; a replay: paused; pit road: in the pits). The first five are
required. iRacing's car axes are x forward, y left, z up, ISO 8855's own, and the attitude is in
the same convention (``Roll`` > 0 right side down, ``Pitch`` > 0 nose down; the rates and angles go
through unchanged).

Gravity. The three accelerations include gravity the way an accelerometer does (a car at rest on
the level reads ``VertAccel`` = +9.81 m/s^2), so on a slope or a banking part of gravity is in
``LongAccel`` and ``LatAccel`` too (a 2 deg grade: 3.5 % of g). p3dof takes it off all three with
the car's attitude: gravity in the car axes is g (sin pitch, -cos pitch sin roll, -cos pitch cos
roll), and the acceleration is the reading plus that: ``LongAccel + g sin(Pitch)``, ``LatAccel - g
cos(Pitch) sin(Roll)``, ``VertAccel - g cos(Pitch) cos(Roll)``. Without ``Roll``/``Pitch`` in the data
they count as 0 (the vertical loses g, as before). The signs are checked against a live dump of
every variable of a parked car (speed 0.001 m/s; a published table found in the public code index):
``Pitch`` 0.0071268, ``Roll`` -0.0135654 rad with ``LongAccel`` -0.06995, ``LatAccel`` -0.13333,
``VertAccel`` 9.80547 m/s^2, which are gravity's reaction at that attitude (-g sin(Pitch) = -0.06989,
g cos(Pitch) sin(Roll) = -0.13302, g cos(Pitch) cos(Roll) = 9.80551): the decoder makes them 0
within 0.001 m/s^2 (tested).
"""

from __future__ import annotations

import math
import os
import struct
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from p3dof.files import require_regular_file
from p3dof.telemetry.replay import ReplaySource
from p3dof.telemetry.sample import G, GameState, TelemetryError, TelemetrySample, validate
from p3dof.telemetry.shm import SharedMemorySource

__all__ = [
    "IRSDK_MAP",
    "IRacingSource",
    "IbtSource",
    "IrsdkVar",
    "decode_row",
    "gravity_in_car",
    "parse_header",
    "parse_var_headers",
    "read_ibt",
    "row_of",
    "write_ibt",
    "write_irsdk",
]

IRSDK_MAP = "Local\\IRSDKMemMapFileName"
HEADER = struct.Struct("<10i2i")  # 48 bytes, then 4 varBufs
VARBUF = struct.Struct("<2i2i")  # 16 bytes
HEADER_SIZE = HEADER.size + 4 * VARBUF.size  # 112
DISK_SUB = struct.Struct("<qddii")  # 32 bytes
VAR_HEADER = struct.Struct("<3i?3x32s64s32s")  # 144 bytes
TYPES = {0: ("c", 1), 1: ("?", 1), 2: ("i", 4), 3: ("I", 4), 4: ("f", 4), 5: ("d", 8)}
REQUIRED = ("SessionTime", "LongAccel", "LatAccel", "VertAccel", "Speed")
OPTIONAL: tuple[str, ...] = (
    "RollRate",
    "PitchRate",
    "YawRate",
    "Roll",
    "Pitch",
    "Yaw",
    "IsOnTrack",
    "IsInGarage",
    "OnPitRoad",
    "IsReplayPlaying",
    "RPM",
    "Gear",
)


@dataclass(frozen=True)
class IrsdkVar:
    name: str
    type: int
    offset: int
    count: int = 1
    unit: str = ""
    desc: str = ""


@dataclass(frozen=True)
class Header:
    ver: int
    status: int
    tick_rate: int
    num_vars: int
    var_header_offset: int
    num_buf: int
    buf_len: int
    bufs: tuple[tuple[int, int], ...]  # (tickCount, bufOffset)


def parse_header(data: bytes) -> Header:
    """The ``irsdk_header`` at the start of ``data``.

    Raises:
        TelemetryError: ``bad_size`` (too short), ``malformed`` (counts out of range).
    """
    if len(data) < HEADER_SIZE:
        raise TelemetryError("bad_size", f"iRacing header needs {HEADER_SIZE} bytes, got {len(data)}")
    v = HEADER.unpack_from(data)
    bufs = tuple(VARBUF.unpack_from(data, HEADER.size + i * VARBUF.size)[:2] for i in range(4))
    h = Header(v[0], v[1], v[2], v[6], v[7], v[8], v[9], bufs)
    if not (0 <= h.num_vars <= 4096 and 1 <= h.num_buf <= 4 and 0 < h.buf_len <= 1 << 20 and h.var_header_offset >= 0):
        raise TelemetryError(
            "malformed", f"iRacing header with {h.num_vars} vars, {h.num_buf} buffers of {h.buf_len} B"
        )
    return h


def parse_var_headers(data: bytes, h: Header) -> dict[str, IrsdkVar]:
    """The variables by name (``data`` holds the var headers at ``h.var_header_offset``)."""
    end = h.var_header_offset + h.num_vars * VAR_HEADER.size
    if len(data) < end:
        raise TelemetryError("bad_size", f"iRacing variable headers end at byte {end}; have {len(data)}")
    out = {}
    for i in range(h.num_vars):
        typ, off, count, _t, name, desc, unit = VAR_HEADER.unpack_from(data, h.var_header_offset + i * VAR_HEADER.size)
        if typ not in TYPES or not 0 <= off <= h.buf_len - TYPES[typ][1] * max(1, count):
            continue  # a variable p3dof cannot read: skipped, never misread
        n = name.split(b"\0")[0].decode("latin-1")
        out[n] = IrsdkVar(
            n, typ, off, count, unit.split(b"\0")[0].decode("latin-1"), desc.split(b"\0")[0].decode("latin-1")
        )
    missing = [r for r in REQUIRED if r not in out]
    if missing:
        raise TelemetryError("missing_vars", f"iRacing data without {', '.join(missing)}")
    return out


def _value(row: bytes, var: IrsdkVar) -> float:
    code, _size = TYPES[var.type]
    (x,) = struct.unpack_from("<" + code, row, var.offset)
    return float(x[0]) if isinstance(x, bytes) else float(x)


def gravity_in_car(roll: float, pitch: float) -> tuple[float, float, float]:
    """Gravity in ISO car axes [m/s^2] for the attitude ``roll`` (> 0 right side down) and ``pitch``
    (> 0 nose down) [rad]: (g sin pitch, -g cos pitch sin roll, -g cos pitch cos roll)."""
    cp = math.cos(pitch)
    return (G * math.sin(pitch), -G * cp * math.sin(roll), -G * cp * math.cos(roll))


def decode_row(row: bytes, variables: dict[str, IrsdkVar]) -> TelemetrySample:
    """One data row -> sample (conventions: module docstring)."""
    v = {n: _value(row, variables[n]) for n in (*REQUIRED, *OPTIONAL) if n in variables}
    if not all(math.isfinite(x) for x in v.values()):
        bad = ", ".join(n for n, x in v.items() if not math.isfinite(x))
        raise TelemetryError("nonfinite", f"iRacing: non-finite {bad}")
    g = v.get
    if not g("IsOnTrack", 1.0) or g("IsInGarage", 0.0):
        state = GameState.MENU
    elif g("IsReplayPlaying", 0.0):
        state = GameState.PAUSED
    elif g("OnPitRoad", 0.0):
        state = GameState.IN_PIT
    else:
        state = GameState.DRIVING
    roll, pitch = g("Roll", 0.0), g("Pitch", 0.0)
    gx, gy, gz = gravity_in_car(roll, pitch)
    return TelemetrySample(
        t=v["SessionTime"],
        accel=(v["LongAccel"] + gx, v["LatAccel"] + gy, v["VertAccel"] + gz),
        angular_velocity=(g("RollRate", 0.0), g("PitchRate", 0.0), g("YawRate", 0.0)),
        orientation=(roll, pitch, g("Yaw", 0.0)),
        speed=abs(v["Speed"]),
        state=state,
        rpm=v["RPM"] if "RPM" in v and 0 <= v["RPM"] <= 30000 else None,
        gear=int(v["Gear"]) if "Gear" in v and -1 <= v["Gear"] <= 12 else None,
    )


class IRacingSource(SharedMemorySource):
    """The live iRacing SDK memory map: a sample per new tick of the simulation (60 Hz)."""

    game = "iRacing"
    url = "iracing://"
    mappings = {IRSDK_MAP: 1164 * 1024}

    def __init__(self, url: str = "", views: Any = None, directory: str | None = None) -> None:
        super().__init__(url, views, directory)
        self._vars: dict[str, IrsdkVar] | None = None
        self._layout_key: tuple[int, int, int] | None = None
        self._last_tick: int | None = None
        self.torn = 0

    def read(self, now: float) -> list[TelemetrySample]:
        try:
            h = parse_header(self.view(IRSDK_MAP, 0, HEADER_SIZE))
        except TelemetryError:
            return []  # not written yet (zeros): iRacing is not running or not on track
        if not h.status & 1:
            self._last_tick = None
            return []  # not connected: the pipeline says "waiting for iRacing"
        key = (h.num_vars, h.var_header_offset, h.buf_len)
        if key != self._layout_key:
            try:
                self._vars = parse_var_headers(
                    self.view(IRSDK_MAP, 0, h.var_header_offset + h.num_vars * VAR_HEADER.size), h
                )
            except TelemetryError as e:
                self.stats.received += 1
                self._reject(e.reason, str(e))
                return []
            self._layout_key = key
        assert self._vars is not None
        for _ in range(3):
            tick, off = max(h.bufs[: h.num_buf])
            if tick == self._last_tick:
                return []
            row = self.view(IRSDK_MAP, off, h.buf_len)
            h2 = parse_header(self.view(IRSDK_MAP, 0, HEADER_SIZE))
            if (tick, off) in h2.bufs[: h2.num_buf]:
                break
            self.torn += 1  # the buffer was rewritten while it was copied
            h = h2
        else:
            return []
        self._last_tick = tick
        ok = self._ingest(decode_row, row, self._vars, restart_gap=1.0)
        return [ok] if ok else []


def read_ibt(path: str | os.PathLike) -> tuple[list[TelemetrySample], Counter]:
    """The samples of an ``.ibt`` file and the rows rejected, by reason.

    Raises:
        TelemetryError: ``missing_file`` / ``unreadable``; ``bad_size``, ``malformed``,
            ``missing_vars`` for a file that is not an iRacing telemetry file.
    """
    p = Path(path)
    try:
        data = require_regular_file(p).read_bytes()
    except FileNotFoundError:
        raise TelemetryError("missing_file", f"{p}: no such .ibt file") from None
    except OSError as e:
        raise TelemetryError("unreadable", f"{p}: {e.strerror or e}") from None
    h = parse_header(data)
    if len(data) < HEADER_SIZE + DISK_SUB.size:
        raise TelemetryError("bad_size", f"{p}: too short for an .ibt file")
    _date, _t0, _t1, _laps, records = DISK_SUB.unpack_from(data, HEADER_SIZE)
    variables = parse_var_headers(data, h)
    start = h.bufs[0][1]
    available = max(0, (len(data) - start) // h.buf_len) if start >= 0 else 0
    rejected: Counter = Counter()
    if records > available:
        rejected["truncated"] += records - available
        records = available
    out: list[TelemetrySample] = []
    last_t = None
    for i in range(max(0, records)):
        row = data[start + i * h.buf_len : start + (i + 1) * h.buf_len]
        try:
            s = decode_row(row, variables)
            validate(s, last_t)
        except TelemetryError as e:
            rejected[e.reason] += 1
            continue
        out.append(s)
        last_t = s.t
    return out, rejected


class IbtSource(ReplaySource):
    """``ibt://PATH``: an iRacing telemetry file replayed on the session clock (any OS)."""

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> IbtSource:
        u = urlparse(url)
        path = (u.netloc + u.path) if u.netloc else u.path
        if not path:
            raise TelemetryError(
                "missing_file", "ibt:// needs a file, e.g. ibt://C:/Users/me/Documents/iRacing/telemetry/x.ibt"
            )
        samples, rejected = read_ibt(path)
        if not samples:
            raise TelemetryError("empty_recording", f"{path}: no valid telemetry rows ({dict(rejected) or 'none'})")
        return cls(samples, url, rejected)


# ------------------------------------------------------------------------- writer (tests, fakes)
def row_of(s: TelemetrySample) -> dict[str, float]:
    """The iRacing variables of an ISO sample (the decoder's inverse: gravity put back on all three
    accelerations with the sample's attitude)."""
    ax, ay, az = s.accel
    wx, wy, wz = s.angular_velocity
    roll, pitch, yaw = s.orientation
    gx, gy, gz = gravity_in_car(roll, pitch)
    return {
        "SessionTime": s.t,
        "LongAccel": ax - gx,
        "LatAccel": ay - gy,
        "VertAccel": az - gz,
        "RollRate": wx,
        "PitchRate": wy,
        "YawRate": wz,
        "Roll": roll,
        "Pitch": pitch,
        "Yaw": yaw,
        "Speed": s.speed,
        "IsOnTrack": float(s.state != GameState.MENU),
        "IsReplayPlaying": float(s.state == GameState.PAUSED),
        "OnPitRoad": float(s.state == GameState.IN_PIT),
    }


def write_ibt(path: str | os.PathLike, samples: list[TelemetrySample]) -> Path:
    """Write ``samples`` as an ``.ibt`` file (``p3dof fake-game ibt``, tests).

    Raises:
        OutputError: The file cannot be written.
    """
    from p3dof.exceptions import OutputError

    p = Path(path)
    try:
        p.write_bytes(write_irsdk([row_of(s) for s in samples], disk=True))
    except OSError as e:
        raise OutputError(f"cannot write {p}: {e.strerror or e}") from None
    return p


STANDARD_VARS: tuple[tuple[str, int, str], ...] = (
    ("SessionTime", 5, "s"),
    ("LongAccel", 4, "m/s^2"),
    ("LatAccel", 4, "m/s^2"),
    ("VertAccel", 4, "m/s^2"),
    ("RollRate", 4, "rad/s"),
    ("PitchRate", 4, "rad/s"),
    ("YawRate", 4, "rad/s"),
    ("Roll", 4, "rad"),
    ("Pitch", 4, "rad"),
    ("Yaw", 4, "rad"),
    ("Speed", 4, "m/s"),
    ("IsOnTrack", 1, ""),
    ("IsInGarage", 1, ""),
    ("OnPitRoad", 1, ""),
    ("IsReplayPlaying", 1, ""),
    ("Gear", 2, ""),
    ("RPM", 4, "revs/min"),
)


def write_irsdk(
    rows: list[dict[str, float]],
    variables: tuple[tuple[str, int, str], ...] = STANDARD_VARS,
    disk: bool = True,
    status: int = 1,
    tick: int = 1,
) -> bytearray:
    """An ``.ibt`` file (``disk``) or a live memory map with ``rows`` (dicts of variable values;
    live: the last row is the newest buffer, at ``tick``), laid out as the SDK documents."""
    varlist, off = [], 0
    for name, typ, unit in variables:
        varlist.append(IrsdkVar(name, typ, off, 1, unit))
        off += TYPES[typ][1]
    buf_len = (off + 15) // 16 * 16
    var_off = HEADER_SIZE + (DISK_SUB.size if disk else 0)
    session = b"---\nWeekendInfo:\n TrackName: p3dof\n...\n"
    sess_off = var_off + len(varlist) * VAR_HEADER.size
    data_off = (sess_off + len(session) + 15) // 16 * 16
    nbuf = 1 if disk else 3
    size = data_off + buf_len * (len(rows) if disk else nbuf)
    out = bytearray(size)
    HEADER.pack_into(out, 0, 2, status, 60, 1, len(session), sess_off, len(varlist), var_off, nbuf, buf_len, 0, 0)
    for i in range(4):
        if i < nbuf:
            t = 0 if disk else tick - (nbuf - 1 - i)
            VARBUF.pack_into(out, HEADER.size + i * VARBUF.size, t, data_off + (0 if disk else i * buf_len), 0, 0)
    if disk:
        DISK_SUB.pack_into(out, HEADER_SIZE, 1700000000, 0.0, 0.0, 1, len(rows))
    for i, v in enumerate(varlist):
        VAR_HEADER.pack_into(
            out, var_off + i * VAR_HEADER.size, v.type, v.offset, 1, False, v.name.encode(), b"", v.unit.encode()
        )
    out[sess_off : sess_off + len(session)] = session
    placed = rows if disk else rows[-nbuf:]
    for r, values in enumerate(placed):
        base = data_off + r * buf_len if disk else data_off + (nbuf - len(placed) + r) * buf_len
        for v in varlist:
            x = values.get(v.name, 0)
            code = TYPES[v.type][0]
            val: Any = bytes([int(x)]) if code == "c" else bool(x) if code == "?" else int(x) if code in "iI" else x
            struct.pack_into("<" + code, out, base + v.offset, val)
    return out
