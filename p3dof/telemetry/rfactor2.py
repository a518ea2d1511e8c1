"""rFactor 2 / Le Mans Ultimate through the rF2 Shared Memory Map Plugin (``rf2-shm://``).

Layout (TheIronWolf's ``rFactor2SharedMemoryMapPlugin``, ``rF2State.h``, ``#pragma pack(4)``; the
per-vehicle struct is ISI's ``TelemInfoV01``; offsets as public readers verified them live on
LMU, e.g. ``mGear`` at 352 and ``mLocalVel.z`` at 200, and in ``docs/telemetry.md``). Mapping
``$rFactor2SMMP_Telemetry$``:

* header: ``uint32 mVersionUpdateBegin`` (0), ``uint32 mVersionUpdateEnd`` (4), ``int32
  mBytesUpdatedHint`` (8), ``int32 mNumVehicles`` (12); the plugin increments Begin before writing
  and End after, so a copy with Begin != End is torn and read again;
* ``rF2VehicleTelemetry mVehicles[128]`` from byte 16, 2880 bytes each: ``int32 mID`` (0),
  ``double mDeltaTime`` (4), ``double mElapsedTime`` (12) [s], ``int32 mLapNumber`` (20), ...,
  ``rF2Vec3 mPos`` (160), ``mLocalVel`` (184), ``mLocalAccel`` (208) [m/s^2], ``mOri[3]`` (232),
  ``mLocalRot`` (304) [rad/s], ``mLocalRotAccel`` (328), ``int32 mGear`` (352), ``double
  mEngineRPM`` (356); ``rF2Vec3`` = three doubles.

Which vehicle: ``rf2-shm://?id=N`` picks ``mID`` N; by default the first vehicle whose engine runs
(``mEngineRPM`` > 100), as the plugin fills only the cars this PC simulates.

Axes: ISI's local vehicle frame is x left, y up, z back (two public tools read "lateral, + left" as
``mLocalAccel.x``, "longitudinal, + forward" as ``-mLocalAccel.z`` and "yaw rate, + right" as
``mLocalRot.y``), the frame Project CARS 2 uses too: ISO (forward, left, up) = (-z, x, y) and for
the rates (axial vectors, the frame is left-handed) (z, -x, -y). Pause: the plugin stops updating
(``mElapsedTime`` stops): no new samples, the pipeline's watchdog parks.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from ..exceptions import InvalidInputError
from .sample import GameState, TelemetryError, TelemetrySample, iso_from_xleft_yup_zback
from .shm import SharedMemorySource, shm_settings

__all__ = ["RF2_TELEMETRY", "VEHICLE_SIZE", "RF2SharedMemorySource", "decode_rf2_vehicle", "encode_rf2_page"]

RF2_TELEMETRY = "$rFactor2SMMP_Telemetry$"
HEADER = struct.Struct("<IIii")  # 16 bytes
VEHICLE_SIZE = 2880
MAX_VEHICLES = 128
_ID, _ET, _ACCEL, _ROT, _GEAR, _RPM = 0, 12, 208, 304, 352, 356


def decode_rf2_vehicle(rec: bytes) -> TelemetrySample:
    """One ``rF2VehicleTelemetry`` record -> sample (time: ``mElapsedTime``)."""
    (et,) = struct.unpack_from("<d", rec, _ET)
    lvx, lvy, lvz = struct.unpack_from("<3d", rec, 184)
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
    mappings = {RF2_TELEMETRY: HEADER.size + MAX_VEHICLES * VEHICLE_SIZE}

    def __init__(
        self, url: str = "", views: Any = None, directory: str | None = None, vehicle_id: int | None = None
    ) -> None:
        super().__init__(url, views, directory)
        self.vehicle_id = vehicle_id
        self._last_et: float | None = None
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

    def _pick(self, page: bytes, n: int) -> bytes | None:
        for i in range(n):
            off = HEADER.size + i * VEHICLE_SIZE
            rec = page[off : off + VEHICLE_SIZE]
            (vid,) = struct.unpack_from("<i", rec, _ID)
            (rpm,) = struct.unpack_from("<d", rec, _RPM)
            if (self.vehicle_id is not None and vid == self.vehicle_id) or (self.vehicle_id is None and rpm > 100):
                return rec
        return None

    def read(self, now: float) -> list[TelemetrySample]:
        for _ in range(3):
            head = self.view(RF2_TELEMETRY, 0, HEADER.size)
            begin, end, _hint, n = HEADER.unpack(head)
            if begin != end:
                self.torn += 1
                continue
            n = max(0, min(n, MAX_VEHICLES))
            page = self.view(RF2_TELEMETRY, 0, HEADER.size + n * VEHICLE_SIZE)
            if HEADER.unpack_from(page)[:2] == (begin, end):
                break
            self.torn += 1
        else:
            return []  # the plugin kept writing: try at the next poll
        rec = self._pick(page, n)
        if rec is None:
            return []
        (et,) = struct.unpack_from("<d", rec, _ET)
        if et == self._last_et:
            return []  # nothing new (or paused)
        self._last_et = et
        ok = self._ingest(decode_rf2_vehicle, rec, restart_gap=1.0)
        return [ok] if ok else []


def encode_rf2_page(
    vehicles: list[dict], version: int = 1
) -> bytearray:  # tests, fakes: dicts with id, et, accel, rot, rpm, vel (the game's local axes)
    """A telemetry mapping with ``vehicles`` (each a dict: id, et, accel, rot, vel, rpm)."""
    page = bytearray(HEADER.size + MAX_VEHICLES * VEHICLE_SIZE)
    HEADER.pack_into(page, 0, version, version, 0, len(vehicles))
    for i, v in enumerate(vehicles):
        off = HEADER.size + i * VEHICLE_SIZE
        struct.pack_into("<i", page, off + _ID, v.get("id", i))
        struct.pack_into("<d", page, off + _ET, v.get("et", 0.0))
        struct.pack_into("<3d", page, off + 184, *v.get("vel", (0.0, 0.0, 0.0)))
        struct.pack_into("<3d", page, off + _ACCEL, *v.get("accel", (0.0, 0.0, 0.0)))
        struct.pack_into("<3d", page, off + _ROT, *v.get("rot", (0.0, 0.0, 0.0)))
        struct.pack_into("<i", page, off + _GEAR, v.get("gear", 3))
        struct.pack_into("<d", page, off + _RPM, v.get("rpm", 0.0))
    return page
