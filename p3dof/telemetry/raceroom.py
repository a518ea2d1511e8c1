"""RaceRoom Racing Experience shared memory (``r3e-shm://``).

Layout: Sector3 Studios' sector3studios/r3e-api, ``sample-c/src/r3e.h``, ``#pragma pack(push, 1)``,
mapping ``$R3E``; also in ``docs/telemetry.md``. The mapping starts with ``int32 version_major``
(0) and ``version_minor`` (4), and the offsets of the fields read depend on them (each layout
compiled from its header revision with ``offsetof``, and asserted in the tests)::

    ====================  ============  =======================  =====================================
    ``r3e.h`` version     header        ``game_paused``,         ``r3e_playerdata player`` at: ticks,
    (commit)                            ``in_menus``, ``replay``  ``game_simulation_time``,
                                                                 ``local_velocity``,
                                                                 ``local_acceleration``,
                                                                 ``local_angular_velocity``
    ====================  ============  =======================  =====================================
    2.x (97d0e2c, 2.16)   9 int32       16, 20, 24               36: 36, 40, 96, 144, 264
    3.1, 3.2 (ad2b1f3)    9 int32       16, 20, 24               36: 36, 40, 96, 144, 264
    3.3 (d33ac98)         + game_mode   20, 24, 28               40: 40, 44, 100, 148, 268
    3.4, 3.5 (29a3e95)    + game_mode   20, 24, 28               40: 44, 48, 104, 152, 272
                          + user_id
    ====================  ============  =======================  =====================================

Version 3.1 is the one its commit calls "Breaks backward compatibility!"; ``int32 game_mode``
arrives at 16 in 3.3 (``r3e.h`` 3.5 line 672) and ``int32 user_id`` at the start of the player block
in 3.4 (line 279), each shifting every later offset by 4 bytes. A major version other than 2 or 3
is rejected (``bad_version``), never misread; a 3.x minor newer than 5 is read with the 3.5 layout
(and said). The source says which layout it reads (:attr:`R3ESharedMemorySource.layout`, logged).

Axes: the same header states the car's local frame ("From car center, +X=left, +Y=up, +Z=back.",
``r3e.h`` 3.5 line 908, present since 2015), rFactor 2's and Project CARS 2's: ISO (forward, left,
up) = (-z, x, y). The header gives no rotation sense for ``local_angular_velocity``; p3dof reads
it as ISI's left-handed convention (+x pitches up, +y yaws right, +z rolls right; see
:mod:`p3dof.telemetry.rfactor2`): rates (z, -x, -y).
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass
from typing import Any

from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, iso_from_xleft_yup_zback
from p3dof.telemetry.shm import SharedMemorySource

__all__ = [
    "R3E_LAYOUTS",
    "R3E_NAME",
    "R3ELayout",
    "R3ESharedMemorySource",
    "decode_r3e",
    "encode_r3e_page",
    "r3e_layout",
]

log = logging.getLogger("p3dof.telemetry")

R3E_NAME = "$R3E"
R3E_MAJOR = 3
"""The major version the game publishes today (what the fake writes)."""
R3E_MINOR = 5


@dataclass(frozen=True)
class R3ELayout:
    """Where the fields read sit in one ``r3e.h`` revision [byte offsets from the mapping's start]."""

    name: str
    paused: int
    ticks: int
    time: int
    local_velocity: int
    local_acceleration: int
    local_angular_velocity: int

    @property
    def size(self) -> int:
        """Bytes to read: through ``local_angular_velocity``."""
        return self.local_angular_velocity + 24


_V2 = R3ELayout("2.x", 16, 36, 40, 96, 144, 264)
R3E_LAYOUTS = {
    "2.x": _V2,
    "3.1": R3ELayout("3.1-3.2", 16, 36, 40, 96, 144, 264),
    "3.3": R3ELayout("3.3", 20, 40, 44, 100, 148, 268),
    "3.4": R3ELayout("3.4-3.5", 20, 44, 48, 104, 152, 272),
}
"""The layouts read, by the first ``r3e.h`` version that has them."""
PAGE = max(x.size for x in R3E_LAYOUTS.values())  # 296


def r3e_layout(major: int, minor: int) -> R3ELayout:
    """The layout of ``r3e.h`` version ``major.minor``.

    Raises:
        TelemetryError: ``bad_version``: a major version other than 2 or 3.
    """
    if major == 2:
        return R3E_LAYOUTS["2.x"]
    if major == 3:
        return R3E_LAYOUTS["3.4" if minor >= 4 else "3.3" if minor == 3 else "3.1"]
    raise TelemetryError("bad_version", f"R3E shared memory version {major}.{minor}; this p3dof reads versions 2 and 3")


def decode_r3e(page: bytes) -> TelemetrySample:
    """The first bytes of ``$R3E`` (through the player's ``local_angular_velocity``: 288 for
    version 2, 296 for 3.5) -> sample (time: ``game_simulation_time``)."""
    if len(page) < 8:
        raise TelemetryError("bad_size", f"R3E page of {len(page)} bytes; need the version at least")
    major, minor = struct.unpack_from("<ii", page)
    lay = r3e_layout(major, minor)
    if len(page) < lay.size:
        raise TelemetryError("bad_size", f"R3E {major}.{minor} page of {len(page)} bytes; need {lay.size}")
    paused, menus, replay = struct.unpack_from("<3i", page, lay.paused)
    (t,) = struct.unpack_from("<d", page, lay.time)
    v = struct.unpack_from("<3d", page, lay.local_velocity)
    ax, ay, az = struct.unpack_from("<3d", page, lay.local_acceleration)
    wx, wy, wz = struct.unpack_from("<3d", page, lay.local_angular_velocity)
    if not all(math.isfinite(x) for x in (t, *v, ax, ay, az, wx, wy, wz)):
        raise TelemetryError("nonfinite", "R3E: non-finite field")
    state = GameState.MENU if menus == 1 else GameState.PAUSED if paused == 1 or replay == 1 else GameState.DRIVING
    accel, rates = iso_from_xleft_yup_zback((ax, ay, az), (wx, wy, wz))
    return TelemetrySample(
        t=t,
        accel=accel,
        angular_velocity=rates,
        speed=math.sqrt(sum(x * x for x in v)),
        state=state,
    )


class R3ESharedMemorySource(SharedMemorySource):
    game = "RaceRoom Racing Experience"
    url = "r3e-shm://"
    mappings = {R3E_NAME: 4096}

    def __init__(self, url: str = "", views: Any = None, directory: str | None = None) -> None:
        super().__init__(url, views, directory)
        self._last: tuple[float, int, int, int] | None = None
        self.layout: str | None = None
        """The ``r3e.h`` version read (``"3.4-3.5"``, ...), None before a valid version."""

    @property
    def description(self) -> str:
        """The mapping, and once read, the version (``..., r3e.h 3.5 (3.4-3.5 layout)``)."""
        base = super().description
        return f"{base}, r3e.h {self.layout}" if self.layout else base

    def read(self, now: float) -> list[TelemetrySample]:
        page = self.view(R3E_NAME, 0, PAGE)
        major, minor = struct.unpack_from("<ii", page)
        try:
            lay = r3e_layout(major, minor)
        except TelemetryError:
            lay = _V2  # the decoder rejects it (bad_version), once per new frame
        (t,) = struct.unpack_from("<d", page, lay.time)
        key = (t, major, minor, int.from_bytes(page[lay.paused : lay.paused + 12], "little"))
        if key == self._last:
            return []
        self._last = key
        ok = self._ingest(decode_r3e, page, restart_gap=1.0)
        if ok is not None:
            name = f"{major}.{minor} ({lay.name} layout)"
            if name != self.layout:
                extra = "; newer than 3.5, read as 3.5" if major == 3 and minor > R3E_MINOR else ""
                log.info("%s: reading RaceRoom shared memory version %s%s", self.url, name, extra)
                self.layout = name
        return [ok] if ok else []


def encode_r3e_page(
    t: float,
    local_accel: tuple[float, float, float],
    local_w: tuple[float, float, float] = (0.0, 0.0, 0.0),
    local_vel: tuple[float, float, float] = (0.0, 0.0, -30.0),
    paused: int = 0,
    menus: int = 0,
    replay: int = 0,
    major: int = R3E_MAJOR,
    minor: int = R3E_MINOR,
) -> bytearray:
    """A ``$R3E`` page of ``r3e.h`` version ``major.minor`` in the game's local axes (tests,
    fakes); an unknown major is written with the 2.x offsets (for rejection tests)."""
    page = bytearray(4096)
    try:
        lay = r3e_layout(major, minor)
    except TelemetryError:
        lay = _V2
    struct.pack_into("<ii", page, 0, major, minor)
    struct.pack_into("<3i", page, lay.paused, paused, menus, replay)
    struct.pack_into("<i", page, lay.ticks, round(t * 400))
    struct.pack_into("<d", page, lay.time, t)
    struct.pack_into("<3d", page, lay.local_velocity, *local_vel)
    struct.pack_into("<3d", page, lay.local_acceleration, *local_accel)
    struct.pack_into("<3d", page, lay.local_angular_velocity, *local_w)
    return page
