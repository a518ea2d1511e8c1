"""rFactor 2 / Le Mans Ultimate through the rF2 Shared Memory Map Plugin (``rf2-shm://``).

Layout: TheIronWolfModding/rF2SharedMemoryMapPlugin, ``Include/rF2State.h`` (commit 102b667),
``#pragma pack(push, 4)`` (line 26; ``long`` is 4 bytes on Windows). Sizes and offsets below were
compiled from that header with ``offsetof`` (and are asserted in the tests):

* every mapping starts with ``rF2MappedBufferVersionBlock`` (line 858): ``uint32
  mVersionUpdateBegin`` (0), ``mVersionUpdateEnd`` (4); ``Include/MappedBuffer.h`` places the
  buffer right after it (line 307). The plugin increments Begin before writing and End after, so a
  copy with Begin != End is torn and read again;
* ``$rFactor2SMMP_Telemetry$``, ``struct rF2Telemetry`` (line 878): ``int32 mBytesUpdatedHint``
  (8), ``int32 mNumVehicles`` (12), ``rF2VehicleTelemetry mVehicles[128]`` from byte 16,
  **1888 bytes** each (line 219; line 327 asserts the size equal to ISI's ``TelemInfoV01``):
  ``int32 mID`` (0), ``double mDeltaTime`` (4), ``double mElapsedTime`` (12) [s], ``rF2Vec3 mPos``
  (160), ``mLocalVel`` (184), ``mLocalAccel`` (208) [m/s^2], ``mOri[3]`` (232), ``mLocalRot`` (304)
  [rad/s], ``mLocalRotAccel`` (328), ``int32 mGear`` (352), ``double mEngineRPM`` (356), ...,
  ``rF2Wheel mWheels[4]`` (848, 260 bytes each); ``rF2Vec3`` = three doubles;
* ``$rFactor2SMMP_Scoring$``, ``struct rF2Scoring`` (line 886): ``int32 mBytesUpdatedHint`` (8),
  ``rF2ScoringInfo mScoringInfo`` (12, 548 bytes, 64-bit plugin: ``int32 mNumVehicles`` at 116),
  ``rF2VehicleScoring mVehicles[128]`` from byte 560, 584 bytes each (line 422): ``int32 mID`` (0),
  ``bool mIsPlayer`` (196, line 446), ``int8 mControl`` (197).

Which vehicle: the player's, the way the plugin's own monitor finds it (``GetPlayerScoring`` in
``Monitor/rF2SMMonitor/rF2SMMonitor/MainForm.cs``): the scoring record with ``mIsPlayer`` set gives
the ``mID``, and the telemetry record with that ``mID`` is read, whatever its slot. ``rf2-shm://?id=N``
reads ``mID`` N instead. A vehicle that is not there is said, not skipped in silence: each new
telemetry page without it counts a ``vehicle_not_found`` rejection (the message lists the IDs
present), or ``no_player`` when no scoring record is the player's.

Axes: ISI's ``Include/InternalsPlugin.hpp`` (lines 160-173) states the local vehicle frame: +x out
of the left side, +y out of the roof, +z out of the back; rotations +x pitches up, +y yaws right,
+z rolls right. So ISO (forward, left, up) = (-z, x, y), and the rates (roll right, pitch down, yaw
left positive) = (z, -x, -y) (:func:`~p3dof.telemetry.sample.iso_from_xleft_yup_zback`). Pause: the
plugin stops updating (``mElapsedTime`` stops): no new samples, the pipeline's watchdog parks.
"""

from __future__ import annotations

import logging
import math
import struct
from typing import Any

from p3dof.exceptions import InvalidInputError
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, iso_from_xleft_yup_zback
from p3dof.telemetry.shm import SharedMemorySource, shm_settings

__all__ = [
    "RF2_SCORING",
    "RF2_TELEMETRY",
    "SCORING_VEHICLE_SIZE",
    "VEHICLE_SIZE",
    "RF2SharedMemorySource",
    "decode_rf2_vehicle",
    "encode_rf2_page",
    "encode_rf2_scoring",
]

log = logging.getLogger("p3dof.telemetry")

RF2_TELEMETRY = "$rFactor2SMMP_Telemetry$"
RF2_SCORING = "$rFactor2SMMP_Scoring$"
HEADER = struct.Struct("<IIii")  # version begin, end, mBytesUpdatedHint, mNumVehicles: 16 bytes
VEHICLE_SIZE = 1888
"""``sizeof(rF2VehicleTelemetry)`` (= ISI's ``TelemInfoV01``) [bytes]."""
MAX_VEHICLES = 128
TELEMETRY_SIZE = HEADER.size + MAX_VEHICLES * VEHICLE_SIZE  # 241680
SCORING_NUM_VEHICLES = 116  # 8 (version block) + 4 (hint) + 104 (mScoringInfo.mNumVehicles)
SCORING_VEHICLES = 560  # 8 + 552
SCORING_VEHICLE_SIZE = 584
"""``sizeof(rF2VehicleScoring)`` [bytes]."""
SCORING_SIZE = SCORING_VEHICLES + MAX_VEHICLES * SCORING_VEHICLE_SIZE  # 75312
_ID, _ET, _VEL, _ACCEL, _ROT, _GEAR, _RPM = 0, 12, 184, 208, 304, 352, 356
_IS_PLAYER, _CONTROL = 196, 197


def decode_rf2_vehicle(rec: bytes) -> TelemetrySample:
    """One ``rF2VehicleTelemetry`` record -> sample (time: ``mElapsedTime``)."""
    (et,) = struct.unpack_from("<d", rec, _ET)
    lvx, lvy, lvz = struct.unpack_from("<3d", rec, _VEL)
    ax, ay, az = struct.unpack_from("<3d", rec, _ACCEL)
    wx, wy, wz = struct.unpack_from("<3d", rec, _ROT)
    if not all(math.isfinite(v) for v in (et, lvx, lvy, lvz, ax, ay, az, wx, wy, wz)):
        raise TelemetryError("nonfinite", "rF2 telemetry: non-finite field")
    (gear,) = struct.unpack_from("<i", rec, _GEAR)
    (rpm,) = struct.unpack_from("<d", rec, _RPM)
    accel, rates = iso_from_xleft_yup_zback((ax, ay, az), (wx, wy, wz))
    return TelemetrySample(
        t=et,
        accel=accel,
        angular_velocity=rates,
        speed=math.sqrt(lvx * lvx + lvy * lvy + lvz * lvz),
        state=GameState.DRIVING,
        rpm=rpm if math.isfinite(rpm) and 0 <= rpm <= 30000 else None,
        gear=gear if -1 <= gear <= 12 else None,
    )


class RF2SharedMemorySource(SharedMemorySource):
    game = "rFactor 2 / Le Mans Ultimate (rF2 shared memory plugin)"
    url = "rf2-shm://"
    mappings = {RF2_TELEMETRY: TELEMETRY_SIZE, RF2_SCORING: SCORING_SIZE}

    def __init__(
        self, url: str = "", views: Any = None, directory: str | None = None, vehicle_id: int | None = None
    ) -> None:
        super().__init__(url, views, directory)
        self.vehicle_id = vehicle_id
        self.player_id: int | None = None
        """The player's ``mID`` from the scoring page (None until found)."""
        self._scoring_version: int | None = None
        self._last_version: int | None = None
        self._last_et: tuple[int, float] | None = None
        self.torn = 0

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> RF2SharedMemorySource:
        st = shm_settings(url, ("id",))
        vid = None
        if "id" in st:
            try:
                vid = int(st["id"])
            except ValueError:
                raise InvalidInputError("rf2-shm id", st["id"], "must be an integer (the vehicle's mID)") from None
        return cls(url, directory=st.get("dir") or None, vehicle_id=vid, **kw)

    @property
    def description(self) -> str:
        """The mappings and the vehicle read (``?id=N``, or the player's ``mID`` once found)."""
        base = super().description
        if self.vehicle_id is not None:
            return f"{base}, vehicle mID {self.vehicle_id}"
        return f"{base}, the player's vehicle" + (f" (mID {self.player_id})" if self.player_id is not None else "")

    def _consistent(self, name: str, count_at: int, start: int, size: int) -> tuple[int, bytes] | None:
        """(version, copy of the first ``start + n * size`` bytes) of mapping ``name`` with n read
        at ``count_at``, or None when the plugin kept writing through three tries."""
        for _ in range(3):
            head = self.view(name, 0, count_at + 4)
            begin, end = struct.unpack_from("<II", head)
            if begin != end:
                self.torn += 1
                continue
            (n,) = struct.unpack_from("<i", head, count_at)
            n = max(0, min(n, MAX_VEHICLES))
            page = self.view(name, 0, start + n * size)
            if struct.unpack_from("<II", page) == (begin, end):
                return begin, page
            self.torn += 1
        return None

    def _player(self) -> int | None:
        """The player's ``mID`` from the scoring page (the last consistent one; cached by version)."""
        if self._views is None or RF2_SCORING not in self._views:
            return None
        got = self._consistent(RF2_SCORING, SCORING_NUM_VEHICLES, SCORING_VEHICLES, SCORING_VEHICLE_SIZE)
        if got is None or got[0] == self._scoring_version:
            return self.player_id
        version, page = got
        self._scoring_version = version
        n = (len(page) - SCORING_VEHICLES) // SCORING_VEHICLE_SIZE
        player, slot = None, -1
        for i in range(n):
            off = SCORING_VEHICLES + i * SCORING_VEHICLE_SIZE
            if page[off + _IS_PLAYER] == 1:
                (player,) = struct.unpack_from("<i", page, off + _ID)
                slot = i
                break
        if player != self.player_id and player is not None:
            log.info("%s: the player's vehicle is mID %d (scoring slot %d)", self.url, player, slot)
        self.player_id = player
        return player

    def read(self, now: float) -> list[TelemetrySample]:
        got = self._consistent(RF2_TELEMETRY, 12, HEADER.size, VEHICLE_SIZE)
        if got is None:
            return []  # the plugin kept writing: try at the next poll
        version, page = got
        if version == self._last_version:
            return []  # the same page as last time
        self._last_version = version
        target = self.vehicle_id if self.vehicle_id is not None else self._player()
        n = (len(page) - HEADER.size) // VEHICLE_SIZE
        ids = [struct.unpack_from("<i", page, HEADER.size + i * VEHICLE_SIZE)[0] for i in range(n)]
        if target is None or target not in ids:
            self.stats.received += 1
            if target is None:
                self._reject("no_player", "no vehicle on the scoring page is the player's (mIsPlayer); use ?id=N")
            else:
                present = ", ".join(map(str, ids)) or "none"
                self._reject("vehicle_not_found", f"no vehicle with mID {target} in the telemetry (mIDs: {present})")
            return []
        off = HEADER.size + ids.index(target) * VEHICLE_SIZE
        rec = page[off : off + VEHICLE_SIZE]
        (et,) = struct.unpack_from("<d", rec, _ET)
        if (target, et) == self._last_et:
            return []  # nothing new (or paused)
        self._last_et = (target, et)
        ok = self._ingest(decode_rf2_vehicle, rec, restart_gap=1.0)
        return [ok] if ok else []


# ------------------------------------------------------------------------- encoders (tests, fakes)
def encode_rf2_page(vehicles: list[dict], version: int = 1) -> bytearray:
    """A telemetry mapping (``$rFactor2SMMP_Telemetry$``, 1888-byte records) with ``vehicles``
    (dicts: id, et, accel, rot, vel, rpm, gear; vectors in the game's local axes), slot by slot."""
    page = bytearray(TELEMETRY_SIZE)
    HEADER.pack_into(page, 0, version, version, 0, len(vehicles))
    for i, v in enumerate(vehicles):
        off = HEADER.size + i * VEHICLE_SIZE
        struct.pack_into("<i", page, off + _ID, v.get("id", i))
        struct.pack_into("<d", page, off + _ET, v.get("et", 0.0))
        struct.pack_into("<3d", page, off + _VEL, *v.get("vel", (0.0, 0.0, 0.0)))
        struct.pack_into("<3d", page, off + _ACCEL, *v.get("accel", (0.0, 0.0, 0.0)))
        struct.pack_into("<3d", page, off + _ROT, *v.get("rot", (0.0, 0.0, 0.0)))
        struct.pack_into("<i", page, off + _GEAR, v.get("gear", 3))
        struct.pack_into("<d", page, off + _RPM, v.get("rpm", 0.0))
    return page


def encode_rf2_scoring(vehicles: list[dict], version: int = 1) -> bytearray:
    """A scoring mapping (``$rFactor2SMMP_Scoring$``) with ``vehicles`` (dicts: id, player
    (bool), control (0 player, 1 AI, 2 remote; default 0 for the player, else 1)), slot by slot."""
    page = bytearray(SCORING_SIZE)
    struct.pack_into("<II", page, 0, version, version)
    struct.pack_into("<i", page, SCORING_NUM_VEHICLES, len(vehicles))
    for i, v in enumerate(vehicles):
        off = SCORING_VEHICLES + i * SCORING_VEHICLE_SIZE
        struct.pack_into("<i", page, off + _ID, v.get("id", i))
        player = bool(v.get("player", False))
        struct.pack_into("<?b", page, off + _IS_PLAYER, player, v.get("control", 0 if player else 1))
    return page
