"""Euro Truck Simulator 2 / American Truck Simulator through the SCS telemetry SDK and the
shared-memory plugin RenCloud/scs-sdk-plugin (``scs-shm://``; Windows, or ``?dir=DIR`` anywhere).

The plugin (``scs-telemetry.dll`` in the game's ``bin/win_x64/plugins``) copies the SDK's
channels into the named mapping ``Local\\SCSTelemetry`` (32 KiB), laid out by ``scsTelemetryMap_t``
in ``scs-telemetry/inc/scs-telemetry-common.hpp`` (RenCloud/scs-sdk-plugin, commit 2be7683,
``PLUGIN_REVID 10``, lines 10 and 25-26). The offsets read here follow the header's fixed zones
and were checked by compiling that header with g++ and printing ``offsetof``:

=======  ============================================  ==========================  ======
offset   field (header line)                           type                        unit
=======  ============================================  ==========================  ======
0        ``sdkActive`` (151)                           bool
4        ``paused`` (154)                              bool
8        ``time`` (158): the SDK's paused simulation   uint64                      us
         time, which stops while the game is paused
40       ``telemetry_plugin_revision`` (174)           uint32 (10 read here)
52       ``scs_values.game`` (180): 1 ETS2, 2 ATS      uint32
504      ``truck_i.gear`` (233): <0 reverse            int32
948      ``truck_f.speed`` (272), 952 ``engineRpm``    float                       m/s
1868     ``truck_fv.lv_acceleration{X,Y,Z}`` (391):    3 float                     m/s
         the local linear velocity
1880     ``truck_fv.av_acceleration{X,Y,Z}`` (394):    3 float                     rot/s
         the local angular velocity
1892     ``truck_fv.acceleration{X,Y,Z}`` (397):       3 float                     m/s^2
         the local linear acceleration
2224     ``truck_dp.rotation{X,Y,Z}`` (439-441):       3 double                    turns
         heading, pitch, roll of the world placement
=======  ============================================  ==========================  ======

Axes and units, from the SDK headers bundled in the same repository
(``scs_sdk_1_12/include/scssdk_value.h`` line 86: "In local space the X points to right, Y up
and Z backwards"; ``common/scssdk_telemetry_truck_common_channels.h`` lines 46-62: angular
velocity "in rotations per second", acceleration in m/s^2; ``scssdk_value.h`` lines 111-140: the
euler angles in turns, heading counter-clockwise from above, pitch up positive). The frame is
right-handed, so ISO = (-z, -x, y) for vectors and rates alike, the rates times 2 pi; pitch
(nose down positive) is -pitch, yaw is the heading; the SDK states the roll only as
"counterclockwise when looking in direction of the roll axis", read as right side down positive
(the cueing does not use the attitude). A new sample whenever ``time`` changes or the game
pauses / resumes; nothing while ``sdkActive`` is 0 (game not started, or the plugin stopping).
"""

from __future__ import annotations

import math
import struct
from typing import Any

from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, require_finite
from p3dof.telemetry.shm import SharedMemorySource

__all__ = ["SCS_GAMES", "SCS_NAME", "SCS_REVISION", "SCSSharedMemorySource", "decode_scs", "encode_scs_page"]

SCS_NAME = "Local\\SCSTelemetry"
SCS_SIZE = 32 * 1024
SCS_REVISION = 10
SCS_GAMES = {1: "Euro Truck Simulator 2", 2: "American Truck Simulator"}
_ACTIVE, _PAUSED, _TIME, _REVISION, _GAME = 0, 4, 8, 40, 52
_GEAR, _SPEED, _RPM = 504, 948, 952
_LIN_VEL, _ANG_VEL, _LIN_ACC = 1868, 1880, 1892
_ROTATION = 2224
PAGE = _ROTATION + 24  # through truck_dp.rotationZ
TAU = 2.0 * math.pi


def decode_scs(page: bytes) -> TelemetrySample:
    """The first :data:`PAGE` bytes of ``Local\\SCSTelemetry`` -> sample (time: the SDK's
    simulation time).

    Raises:
        TelemetryError: ``bad_size``, ``bad_version`` (another plugin revision), ``not_active``
            (the SDK is not running), ``nonfinite``.
    """
    if len(page) < PAGE:
        raise TelemetryError("bad_size", f"SCS telemetry page of {len(page)} bytes; need {PAGE}")
    rev, game = struct.unpack_from("<I", page, _REVISION)[0], struct.unpack_from("<I", page, _GAME)[0]
    if rev != SCS_REVISION:
        raise TelemetryError(
            "bad_version", f"scs-sdk-plugin revision {rev}; this p3dof reads revision {SCS_REVISION} (the 1.12 layout)"
        )
    if not page[_ACTIVE]:
        raise TelemetryError("not_active", "the SCS SDK is not active (game not in a drive)")
    (t_us,) = struct.unpack_from("<Q", page, _TIME)
    (speed,) = struct.unpack_from("<f", page, _SPEED)
    (rpm,) = struct.unpack_from("<f", page, _RPM)
    w = struct.unpack_from("<3f", page, _ANG_VEL)
    a = struct.unpack_from("<3f", page, _LIN_ACC)
    heading, pitch, roll = struct.unpack_from("<3d", page, _ROTATION)
    require_finite("SCS", (speed, rpm, *w, *a, heading, pitch, roll))
    (gear,) = struct.unpack_from("<i", page, _GEAR)
    _ = game  # named in the source's description
    return TelemetrySample(
        t=t_us / 1e6,
        accel=(-a[2], -a[0], a[1]),
        angular_velocity=(-w[2] * TAU, -w[0] * TAU, w[1] * TAU),
        orientation=(roll * TAU, -pitch * TAU, heading * TAU),
        speed=abs(speed),
        state=GameState.PAUSED if page[_PAUSED] else GameState.DRIVING,
        rpm=rpm if 0 <= rpm <= 30000 else None,
        gear=-1 if gear < 0 else gear if gear <= 12 else None,
    )


class SCSSharedMemorySource(SharedMemorySource):
    """ETS2 / ATS via scs-sdk-plugin's ``Local\\SCSTelemetry`` (see the module docstring)."""

    game = "Euro Truck Simulator 2 / American Truck Simulator"
    url = "scs-shm://"
    mappings = {SCS_NAME: SCS_SIZE}

    def __init__(self, url: str = "", views: Any = None, directory: str | None = None) -> None:
        super().__init__(url, views, directory)
        self._last: tuple[int, int] | None = None
        self.which: str | None = None

    @property
    def description(self) -> str:
        return f"{self.which or self.game} (shared memory {SCS_NAME}, scs-sdk-plugin)"

    def read(self, now: float) -> list[TelemetrySample]:
        page = self.view(SCS_NAME, 0, PAGE)
        if not page[_ACTIVE]:
            return []
        key = (struct.unpack_from("<Q", page, _TIME)[0], page[_PAUSED])
        if key == self._last:
            return []
        self._last = key
        self.which = SCS_GAMES.get(struct.unpack_from("<I", page, _GAME)[0], self.which)
        if self.which:
            self.game = self.which  # the run summary names the game the plugin says it is
        ok = self._ingest(decode_scs, page, restart_gap=1.0)
        return [ok] if ok else []


def encode_scs_page(
    t: float,
    local_accel: tuple[float, float, float],
    local_w_rps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    speed: float = 20.0,
    rotation_turns: tuple[float, float, float] = (0.0, 0.0, 0.0),
    paused: bool = False,
    game: int = 1,
    active: bool = True,
    gear: int = 5,
    rpm: float = 1400.0,
    revision: int = SCS_REVISION,
) -> bytearray:
    """A ``Local\\SCSTelemetry`` page in the SDK's local axes (X right, Y up, Z back; rates in
    rotations per second; tests and the fake game)."""
    page = bytearray(SCS_SIZE)
    page[_ACTIVE], page[_PAUSED] = int(active), int(paused)
    struct.pack_into("<QQQ", page, _TIME, round(t * 1e6), round(t * 1e6), round(t * 1e6))
    struct.pack_into("<6I", page, _REVISION, revision, 1, 49, game, 1, 18)
    struct.pack_into("<ii", page, _GEAR, gear, gear)
    struct.pack_into("<ff", page, _SPEED, speed, rpm)
    struct.pack_into("<3f", page, _LIN_VEL, 0.0, 0.0, -speed)
    struct.pack_into("<3f", page, _ANG_VEL, *local_w_rps)
    struct.pack_into("<3f", page, _LIN_ACC, *local_accel)
    struct.pack_into("<3d", page, _ROTATION, *rotation_turns)
    return page
