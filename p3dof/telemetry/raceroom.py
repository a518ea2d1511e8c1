"""RaceRoom Racing Experience shared memory (``r3e-shm://``).

Layout (Sector3 Studios' ``r3e.h``, R3E_VERSION_MAJOR 2, ``#pragma pack(1)``, mapping ``$R3E``;
also in ``docs/telemetry.md``): ``int32 version_major`` (0), ``version_minor`` (4),
``all_drivers_offset`` (8), ``driver_data_size`` (12), ``game_paused`` (16), ``game_in_menus``
(20), ``game_in_replay`` (24), ``game_using_vr`` (28), ``game_unused1`` (32); then
``r3e_playerdata`` at 36: ``int32 game_simulation_ticks`` (36), ``double game_simulation_time``
(40) [s], ``r3e_vec3_f64 position`` (48), ``velocity`` (72), ``local_velocity`` (96),
``acceleration`` (120), ``local_acceleration`` (144) [m/s^2], ``orientation`` (168),
``rotation`` (192), ``angular_acceleration`` (216), ``angular_velocity`` (240),
``local_angular_velocity`` (264) [rad/s], ``local_g_force`` (288). A mapping of another major
version is rejected (``bad_version``), not misread.

Axes: the header documents none. RaceRoom's engine descends from SimBin's, built on ISI's, and p3dof
reads its local frame as rFactor 2's and Project CARS 2's (x left, y up, z back; see
:mod:`p3dof.telemetry.rfactor2`): ISO = (-z, x, y), rates (z, -x, -y). This is the one source whose
frame is inferred, not confirmed by a public reader: if braking lifts the nose, set the cueing
profile's ``invert_pitch`` (and ``invert_roll`` for turns) and report it.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from .sample import GameState, TelemetryError, TelemetrySample, iso_from_xleft_yup_zback
from .shm import SharedMemorySource

__all__ = ["R3E_NAME", "R3ESharedMemorySource", "decode_r3e", "encode_r3e_page"]

R3E_NAME = "$R3E"
R3E_MAJOR = 2
HEADER = struct.Struct("<9i")
PLAYER = 36
_TIME, _LOCAL_VEL, _LOCAL_ACCEL, _LOCAL_W = 40, 96, 144, 264
PAGE = 312  # through local_g_force


def decode_r3e(page: bytes) -> TelemetrySample:
    """The first 312 bytes of ``$R3E`` -> sample (time: ``game_simulation_time``)."""
    if len(page) < PAGE:
        raise TelemetryError("bad_size", f"R3E page of {len(page)} bytes; need {PAGE}")
    major, _minor, _ofs, _size, paused, menus, replay, _vr, _u = HEADER.unpack_from(page)
    if major != R3E_MAJOR:
        raise TelemetryError("bad_version", f"R3E shared memory version {major}; this p3dof reads version {R3E_MAJOR}")
    (t,) = struct.unpack_from("<d", page, _TIME)
    v = struct.unpack_from("<3d", page, _LOCAL_VEL)
    ax, ay, az = struct.unpack_from("<3d", page, _LOCAL_ACCEL)
    wx, wy, wz = struct.unpack_from("<3d", page, _LOCAL_W)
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
        self._last: tuple[float, int] | None = None

    def read(self, now: float) -> list[TelemetrySample]:
        page = self.view(R3E_NAME, 0, PAGE)
        (t,) = struct.unpack_from("<d", page, _TIME)
        key = (t, int.from_bytes(page[16:28], "little"))  # time and the paused/menu/replay flags
        if key == self._last:
            return []
        self._last = key
        ok = self._ingest(decode_r3e, page, restart_gap=1.0)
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
) -> bytearray:
    """A ``$R3E`` page in the game's local axes (tests)."""
    page = bytearray(4096)
    HEADER.pack_into(page, 0, major, 9, 0, 0, paused, menus, replay, 0, 0)
    struct.pack_into("<id", page, PLAYER, round(t * 400), t)
    struct.pack_into("<3d", page, _LOCAL_VEL, *local_vel)
    struct.pack_into("<3d", page, _LOCAL_ACCEL, *local_accel)
    struct.pack_into("<3d", page, _LOCAL_W, *local_w)
    return page
