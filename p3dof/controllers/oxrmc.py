"""``--pose-out oxrmc://flypt`` / ``oxrmc://srs``: the achieved pose in the memory-mapped file that
OpenXR-MotionCompensation (OXRMC) reads for its FlyPT Mover and SimRacingStudio virtual trackers.

Everything here is derived from OXRMC's own source (``BuzzteeBear/OpenXR-MotionCompensation`` at
commit 1416c2ea, ``XR_APILAYER_NOVENDOR_motion_compensation/``), cited by file and line:

* **Names** (``tracker.h:246``, ``tracker.h:258``): ``Local\\motionRigPose`` (``FlyPtTracker``,
  ``[tracker] type = flypt``) and ``Local\\SimRacingStudioMotionRigPose`` (``SrsTracker``, ``type =
  srs``), opened by name with ``OpenFileMapping`` + ``MapViewOfFile`` (``utility.cpp:131-141``).
* **Layout** (``tracker.h:228-236``): ``struct SixDof { double sway, surge, heave, yaw, roll, pitch; }``
  at offset 0, 48 bytes, native (little-endian) doubles, read by ``SixDofTracker::ReadSource``
  (``tracker.cpp:1556-1577``) with one ``memcpy(buffer, m_View, 48)`` (``utility.cpp:213``) and
  cast to ``float``.
* **Translation** (``SixDofTracker::ExtractTranslationVector``, ``tracker.cpp:1596-1603``): the
  OpenXR vector ``(sway / 1000, heave / 1000, surge / -1000)`` [m], rotated by the rig's
  orientation: millimetres, in the *rotated* (seat) frame, OpenXR axes x right, y up, z back. So
  sway > 0 is right, heave > 0 up, surge > 0 forward, each along the seat's own axes.
* **Rotation**: ``XMQuaternionRotationRollPitchYaw(pitch_arg, yaw_arg, roll_arg)`` in degrees *
  pi/180, which is Ry(yaw_arg) Rx(pitch_arg) Rz(roll_arg) about OpenXR's x right, y up, z back
  (DirectXMath ``Inc/DirectXMathMisc.inl:611-635``: roll first, then pitch, then yaw).
  ``FlyPtTracker::ExtractRotationQuaternion`` (``tracker.cpp:1605-1611``) passes ``(pitch, yaw,
  -roll)``, ``SrsTracker`` (``tracker.cpp:1613-1619``) ``(-pitch, yaw, roll)``.

In p3dof's axes (x forward, y left, z up; R = Rz(yaw) Ry(pitch) Rx(roll), roll > 0 right side down,
pitch > 0 nose down, yaw > 0 nose left), OpenXR's Rx is a rotation about p3dof's -y, Rz about -x
and Ry about +z, so OXRMC's orientation is Rz(yaw) Ry(-pitch) Rx(roll) for flypt and Rz(yaw)
Ry(pitch) Rx(-roll) for srs — the same Z-Y-X order as p3dof's. The fields are therefore:

========  ==============================  ===============================
field     flypt                           srs
========  ==============================  ===============================
sway      mm, > 0 seat moved right        same
surge     mm, > 0 seat moved forward      same
heave     mm, > 0 seat moved up           same
yaw       deg, > 0 nose left              same
roll      deg, > 0 right side down        deg, > 0 **left** side down
pitch     deg, > 0 nose **up**            deg, > 0 nose down
========  ==============================  ===============================

(translations along the seat's own axes; see :func:`oxrmc_fields`). OXRMC applies the pose to its
reference pose, the calibrated centre of rotation (``VirtualTracker::GetPose``,
``tracker.cpp:1290``): the pose must be the motion *of that point*. p3dof writes the motion of the
rig file's ``[vr]`` point (default the plate centre), relative to the home pose, from the forward
kinematics of the actual motor angles, parasitic x, y and yaw included.

**Torn reads.** OXRMC reads the plain struct with one ``memcpy`` and no lock
(``utility.cpp:188-213``); nothing a writer does can make a 48-byte copy atomic. p3dof packs the
record first and stores it with one slice assignment (CPython ``Modules/mmapmodule.c``,
``mmap_ass_subscript``: one ``memcpy`` for a step-1 slice), never field by field (``struct.pack_into``
would store each field, the integers byte by byte). The doubles are 8-byte aligned in the
page-aligned view, both copies move 8 or 16 bytes at a time at this size, and aligned 8-byte
accesses are atomic on x86-64 (Intel SDM vol. 3A §9.1.1), so in practice a reader overlapping a
write (a window of nanoseconds per tick) can mix whole fields of two consecutive ticks, not the
bytes of two values. For readers that take
part (``p3dof vr-monitor``, :func:`read_record`), the 64-byte mapping carries a sequence lock after
OXRMC's 48 bytes, which OXRMC never reads (``sizeof(SixDof)`` only): bytes 48-55 the session time
[s] (float64), 56-63 a uint64 counter, odd while a write is under way. The writer makes it odd,
stores bytes 0-55, makes it even; the reader reads the counter, the 56 bytes, the counter again,
and retries unless both are the same even value, so it never returns a half-old record.
"""

from __future__ import annotations

import math
import mmap
import os
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

import numpy as np

from p3dof.controllers.pose_out import PoseThread
from p3dof.exceptions import InvalidInputError, OutputError
from p3dof.model.kinematics import Platform
from p3dof.model.values import FKSolution, Pose, Target, euler_zyx
from p3dof.telemetry.shm import mapping_file

__all__ = [
    "FIELDS",
    "MAPPING_SIZE",
    "SIXDOF",
    "TRACKERS",
    "CentreOfRotation",
    "MappingReader",
    "MappingWriter",
    "OxrmcPoseOut",
    "ParasiticReport",
    "PoseRecord",
    "Tracker",
    "oxrmc_fields",
    "oxrmc_rig_pose",
    "parasitic_motion",
    "read_record",
]

SIXDOF = struct.Struct("<6d")
"""OXRMC's ``SixDof`` (``tracker.h:228-236``): sway, surge, heave [mm], yaw, roll, pitch [deg]."""
RECORD = struct.Struct("<7d")
"""What p3dof stores in one slice: the six fields and the session time [s] (bytes 0-55)."""
SEQ = struct.Struct("<Q")
SEQ_OFFSET = 56
MAPPING_SIZE = 64
"""Bytes of the mapping p3dof creates: the 48 OXRMC reads, the time and the sequence counter."""
FIELDS = ("sway_mm", "surge_mm", "heave_mm", "yaw_deg", "roll_deg", "pitch_deg")
"""The six doubles in mapping order, with their units."""

# p3dof (x forward, y left, z up) -> OpenXR (x right, y up, z back): v_xr = _M @ v_p3dof
_M = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class Tracker:
    """One OXRMC virtual tracker's file and signs.

    Attributes:
        name: OXRMC's ``[tracker] type``.
        mapping: The Windows mapping name.
        roll_sign, pitch_sign: Field = sign * p3dof's angle (yaw: +1; the translations are the
            same for both trackers, see :func:`oxrmc_fields`).
        software: Whose file it is.
    """

    name: str
    mapping: str
    roll_sign: float
    pitch_sign: float
    software: str


TRACKERS = {
    "flypt": Tracker("flypt", "Local\\motionRigPose", 1.0, -1.0, "FlyPT Mover"),  # tracker.h:246, .cpp:1605
    "srs": Tracker("srs", "Local\\SimRacingStudioMotionRigPose", -1.0, 1.0, "SimRacingStudio"),  # .h:258, .cpp:1613
}


def oxrmc_fields(rotation: np.ndarray, displacement: np.ndarray, tracker: Tracker) -> tuple[float, ...]:
    """The six doubles for a rig motion, in mapping order (:data:`FIELDS`).

    Args:
        rotation: The seat's rotation from its home orientation (3, 3), p3dof axes.
        displacement: How far the centre of rotation moved from its home position [m] (3,), p3dof
            base axes.
        tracker: Which convention.

    The translation is expressed in the rotated frame (OXRMC rotates it by the orientation,
    ``tracker.cpp:1599-1602``): local = R^T d.
    """
    R = np.asarray(rotation, float)
    local = R.T @ np.asarray(displacement, float)
    roll, pitch, yaw = euler_zyx(R)
    return (
        -1000.0 * float(local[1]),  # sway: right = -y
        1000.0 * float(local[0]),  # surge: forward = x
        1000.0 * float(local[2]),  # heave: up = z
        math.degrees(yaw),
        tracker.roll_sign * math.degrees(roll),
        tracker.pitch_sign * math.degrees(pitch),
    )


def _quaternion_rpy(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """DirectXMath's ``XMQuaternionRotationRollPitchYaw`` (``DirectXMathMisc.inl:611-635``), (x, y, z, w)."""
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return np.array(
        [
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            sr * cp * cy - cr * sp * sy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def _matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (x, y, z, w): what ``XMVector3Rotate`` applies."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def oxrmc_rig_pose(fields: Sequence[float], tracker: Tracker) -> tuple[np.ndarray, np.ndarray]:
    """What OXRMC makes of six doubles, back in p3dof's axes: ``(rotation (3, 3), displacement [m] (3,))``.

    A port of the reader, independent of :func:`oxrmc_fields`: the doubles cast to float
    (``tracker.cpp:1572-1577``), ``SixDofTracker::DataToPose`` (``tracker.cpp:1583-1603``) with the
    tracker's ``ExtractRotationQuaternion`` (``tracker.cpp:1605-1619``), then OpenXR -> p3dof axes.

    Raises:
        InvalidInputError: Not six values, or one not finite once cast to float.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        f32 = np.asarray(fields, float).astype(np.float32)
    if f32.shape != (6,) or not np.isfinite(f32).all():
        raise InvalidInputError("fields", [float(v) for v in f32.ravel()], "six values, finite as float (OXRMC casts)")
    sway, surge, heave, yaw, roll, pitch = (float(v) for v in f32)
    a = math.pi / 180.0
    flypt = tracker.name == "flypt"
    q = _quaternion_rpy(pitch * a, yaw * a, -roll * a) if flypt else _quaternion_rpy(-pitch * a, yaw * a, roll * a)
    r_xr = _matrix(q)
    pos_xr = r_xr @ np.array([sway / 1000.0, heave / 1000.0, surge / -1000.0])
    return _M.T @ r_xr @ _M, _M.T @ pos_xr


class CentreOfRotation:
    """The seat's motion at a point fixed to the plate, relative to the home pose.

    Args:
        platform: The rig's kinematics.
        cor: The point in the plate frame [m] (x forward, y left, z up from the plate centre).
    """

    def __init__(self, platform: Platform, cor: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        from p3dof.model.values import finite_vector

        self.cor = finite_vector("[vr] centre of rotation", cor)
        home = platform.forward(platform.inverse(Target()).motor_angles).pose
        self._R0 = home.rotation
        self.home = home.position + self._R0 @ self.cor
        """The point at home, in the base frame [m]."""

    def motion(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """``(rotation from home (3, 3), displacement of the point [m] (3,))`` for a plate pose."""
        R = pose.rotation
        return self._R0.T @ R, self._R0.T @ (pose.position + R @ self.cor - self.home)


@dataclass(frozen=True)
class ParasiticReport:
    """What a 3-DOF pose writer gets wrong at the centre of rotation (:func:`parasitic_motion`).

    Attributes:
        ticks: Ticks measured.
        x_mm, y_mm, yaw_deg: Largest parasitic motion of the plate centre [mm, deg].
        parasitic_mm: Largest / RMS distance at the CoR between the achieved pose and the same
            heave, roll, pitch without the parasitic x, y, yaw [mm].
        commanded_mm, commanded_deg: Largest / RMS position [mm] and rotation [deg] error at the
            CoR of the commanded pose (the target the IK was given) against the achieved one.
    """

    ticks: int
    x_mm: float
    y_mm: float
    yaw_deg: float
    parasitic_mm: tuple[float, float]
    commanded_mm: tuple[float, float]
    commanded_deg: tuple[float, float]

    def lines(self) -> list[str]:
        return [
            f"parasitic motion of the plate centre: x up to {self.x_mm:.2f} mm, y up to {self.y_mm:.2f} mm, yaw up to"
            f" {self.yaw_deg:.3f} deg",
            f"at the centre of rotation, the parasitic motion alone: max {self.parasitic_mm[0]:.2f} mm, RMS"
            f" {self.parasitic_mm[1]:.2f} mm",
            f"the commanded pose against the achieved one there: max {self.commanded_mm[0]:.2f} mm and"
            f" {self.commanded_deg[0]:.2f} deg, RMS {self.commanded_mm[1]:.2f} mm and {self.commanded_deg[1]:.2f} deg",
        ]

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def parasitic_motion(
    actual: np.ndarray,
    target: np.ndarray,
    platform: Platform,
    cor: Sequence[float] = (0.0, 0.0, 0.0),
    active: np.ndarray | None = None,
) -> ParasiticReport:
    """Why the achieved pose: the error at ``cor`` of writing the commanded one instead.

    Args:
        actual: (N, 3) actual motor angles [rad] (a run's ``actual``).
        target: (N, 3) the commanded heave [m], roll, pitch [rad] (a run's ``target``).
        platform: The rig's kinematics.
        cor: The centre of rotation in the plate frame [m].
        active: (N,) ticks to count (default all).
    """
    centre = CentreOfRotation(platform, cor)
    h0 = platform.home_height
    keep = np.ones(len(actual), bool) if active is None else np.asarray(active, bool)
    par, cmd_d, cmd_a, xs, ys, yaws = [], [], [], [], [], []
    fk: FKSolution | None = None
    for m, tg, k in zip(np.asarray(actual, float), np.asarray(target, float), keep):
        fk = platform.forward(m, previous=fk)
        if not k:
            continue
        p = fk.pose
        R, d = centre.motion(p)
        _, d_np = centre.motion(Pose(0.0, 0.0, p.z, p.roll, p.pitch, 0.0, p.heave))
        Rc, dc = centre.motion(Pose(0.0, 0.0, h0 + tg[0], tg[1], tg[2], 0.0, tg[0]))
        par.append(float(np.linalg.norm(d - d_np)))
        cmd_d.append(float(np.linalg.norm(d - dc)))
        cmd_a.append(math.acos(max(-1.0, min(1.0, (np.trace(R.T @ Rc) - 1.0) / 2.0))))
        xs.append(abs(p.x))
        ys.append(abs(p.y))
        yaws.append(abs(p.yaw))
    if not par:
        raise InvalidInputError("parasitic_motion", "no ticks", "needs at least one (active) tick")

    def mx_rms(v: list[float], scale: float) -> tuple[float, float]:
        a = np.asarray(v) * scale
        return float(a.max()), float(np.sqrt(np.mean(a * a)))

    return ParasiticReport(
        len(par),
        max(xs) * 1e3,
        max(ys) * 1e3,
        math.degrees(max(yaws)),
        mx_rms(par, 1e3),
        mx_rms(cmd_d, 1e3),
        mx_rms(cmd_a, math.degrees(1.0)),
    )


@dataclass(frozen=True)
class PoseRecord:
    """What a reader of the mapping got.

    Attributes:
        fields: The six doubles (:data:`FIELDS`) as stored.
        t: The session time [s] of the record, or None (a plain 48-byte mapping: no p3dof trailer).
        updates: Records written so far (the sequence counter / 2), or None.
        retries: Reads the sequence lock threw away (a write was under way).
        consistent: False if no whole record could be read (the writer stopped mid-write).
    """

    fields: tuple[float, ...]
    t: float | None
    updates: int | None
    retries: int
    consistent: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {
            **dict(zip(FIELDS, self.fields)),
            "t_s": self.t,
            "updates": self.updates,
            "retries": self.retries,
            "consistent": self.consistent,
        }


def read_record(buf: Any, max_retries: int = 10000) -> PoseRecord:
    """Read a mapping (an ``mmap`` or any buffer) under the sequence lock (module docstring).

    A buffer of 48..63 bytes (another writer's plain struct) is read as OXRMC reads it.

    Raises:
        InvalidInputError: The buffer is shorter than OXRMC's 48 bytes.
    """
    n = len(buf)
    if n < SIXDOF.size:
        raise InvalidInputError("mapping", f"{n} bytes", f"shorter than OXRMC's {SIXDOF.size}-byte SixDof")
    if n < MAPPING_SIZE:
        return PoseRecord(SIXDOF.unpack(bytes(buf[: SIXDOF.size])), None, None, 0)
    retries = 0
    data = b""
    s1 = 1
    while retries <= max_retries:
        s1 = SEQ.unpack(bytes(buf[SEQ_OFFSET:MAPPING_SIZE]))[0]
        if not s1 & 1:
            data = bytes(buf[: RECORD.size])
            s2 = SEQ.unpack(bytes(buf[SEQ_OFFSET:MAPPING_SIZE]))[0]
            if s1 == s2:
                *f, t = RECORD.unpack(data)
                return PoseRecord(tuple(f), t, s1 // 2, retries)
        retries += 1
        if retries % 64 == 0:
            time.sleep(0)  # let a writer in the same process finish
    *f, t = RECORD.unpack(data or bytes(buf[: RECORD.size]))
    return PoseRecord(tuple(f), t, s1 // 2, retries, consistent=False)


class MappingWriter:
    """The mapping a tracker reads: the Windows named mapping, or a file under ``directory``.

    Args:
        tracker: Whose mapping.
        directory: Write ``DIR/<name>`` (:func:`p3dof.telemetry.shm.mapping_file`) instead of the
            named mapping; any OS.

    The record starts neutral (zeros). A file is created at 64 bytes or grown to them, never
    truncated (a reader mapping it would fault); its sequence counter continues from the file's.

    Raises:
        InvalidInputError: A named mapping off Windows.
        OutputError: The file cannot be created or mapped.
    """

    _mm: mmap.mmap
    where: str

    def __init__(self, tracker: Tracker, directory: str | Path | None = None) -> None:
        self.tracker = tracker
        self._fd: int | None = None
        if directory is None:
            if sys.platform != "win32":
                raise InvalidInputError(
                    "pose_out",
                    f"oxrmc://{tracker.name}",
                    "Windows named shared memory exists only on Windows (next to the headset); elsewhere add"
                    " ?dir=DIR for a file-backed mapping",
                )
            try:  # pragma: no cover - Windows only
                self._mm = mmap.mmap(-1, MAPPING_SIZE, tagname=tracker.mapping)
            except OSError as e:  # pragma: no cover - Windows only
                raise OutputError(f"cannot create the shared memory {tracker.mapping}: {e}") from None
            self.where = tracker.mapping  # pragma: no cover - Windows only
        else:
            path = mapping_file(directory, tracker.mapping)
            self.where = str(path)
            try:
                Path(directory).mkdir(parents=True, exist_ok=True)
                fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_BINARY", 0), 0o644)
            except OSError as e:
                raise OutputError(f"cannot create {path}: {e.strerror or e}; choose another ?dir=") from None
            try:
                if os.fstat(fd).st_size < MAPPING_SIZE:
                    os.ftruncate(fd, MAPPING_SIZE)
                self._mm = mmap.mmap(fd, MAPPING_SIZE)
            except (OSError, ValueError) as e:
                os.close(fd)
                raise OutputError(f"cannot map {path}: {e}") from None
            self._fd = fd
        old = SEQ.unpack(self._mm[SEQ_OFFSET:MAPPING_SIZE])[0]
        self._seq = old + (old & 1)  # continue from the file's counter, even
        self.updates = 0
        self.write((0.0,) * 6, 0.0)

    def write(self, fields: Sequence[float], t: float) -> None:
        """Store one record under the sequence lock (module docstring)."""
        record = RECORD.pack(*fields, t)  # packed first: the view gets one memcpy, not seven stores
        mm = self._mm
        self._seq += 1
        mm[SEQ_OFFSET:MAPPING_SIZE] = SEQ.pack(self._seq)  # odd: a write is under way
        mm[0 : RECORD.size] = record
        self._seq += 1
        mm[SEQ_OFFSET:MAPPING_SIZE] = SEQ.pack(self._seq)  # even: whole
        self.updates += 1

    def read(self) -> PoseRecord:
        return read_record(self._mm)

    def close(self) -> None:
        """Unmap (the file stays with the last record; a named mapping goes when its last reader lets go)."""
        if self._mm.closed:
            return
        if self._fd is not None:
            self._mm.flush()
        self._mm.close()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class MappingReader:
    """A reader of a tracker's mapping, as OXRMC opens it (``p3dof vr-monitor``).

    Args:
        tracker: Whose mapping.
        directory: Read ``DIR/<name>`` instead of the Windows named mapping.

    Raises:
        InvalidInputError: No such file, or shorter than OXRMC's 48 bytes; a named mapping off Windows.
    """

    _mm: mmap.mmap
    where: str

    def __init__(self, tracker: Tracker, directory: str | Path | None = None) -> None:
        self.tracker = tracker
        self._file: Any = None
        if directory is None:
            if sys.platform != "win32":
                raise InvalidInputError(
                    "vr-monitor",
                    tracker.mapping,
                    "Windows named shared memory exists only on Windows; give the ?dir= DIR",
                )
            self.where = tracker.mapping  # pragma: no cover - Windows only
            try:  # pragma: no cover - Windows only (creates it empty if nobody writes it yet)
                self._mm = mmap.mmap(-1, MAPPING_SIZE, tagname=tracker.mapping, access=mmap.ACCESS_READ)
            except OSError as e:  # pragma: no cover - Windows only
                raise InvalidInputError("vr-monitor", tracker.mapping, f"cannot map it: {e}") from None
            return
        path = mapping_file(directory, tracker.mapping)
        self.where = str(path)
        try:
            self._file = open(path, "rb")  # noqa: SIM115 - kept open with the mapping, closed in close()
        except OSError as e:
            raise InvalidInputError(
                "vr-monitor",
                str(path),
                f"{e.strerror or e}; is a pose output to oxrmc://{tracker.name}?dir=... writing there?",
            ) from None
        try:
            size = os.fstat(self._file.fileno()).st_size
            if size < SIXDOF.size:
                raise InvalidInputError("vr-monitor", str(path), f"{size} bytes, shorter than OXRMC's {SIXDOF.size}")
            self._mm = mmap.mmap(self._file.fileno(), min(size, MAPPING_SIZE), access=mmap.ACCESS_READ)
        except (OSError, ValueError) as e:
            self._file.close()
            if isinstance(e, InvalidInputError):
                raise
            raise InvalidInputError("vr-monitor", str(path), f"cannot map it: {e}") from None

    def read(self) -> PoseRecord:
        return read_record(self._mm)

    def close(self) -> None:
        self._mm.close()
        if self._file is not None:
            self._file.close()


def parse_url(url: str) -> tuple[Tracker, str | None]:
    """``oxrmc://flypt|srs[?dir=DIR]`` -> (tracker, directory or None).

    Raises:
        InvalidInputError: Another tracker, an unknown setting or an empty ``dir``.
    """
    u = urlparse(url)
    if u.scheme != "oxrmc" or u.netloc not in TRACKERS or u.path not in ("", "/"):
        raise InvalidInputError("pose_out", url, "must be oxrmc://flypt or oxrmc://srs (?dir=DIR off Windows)")
    q = parse_qs(u.query, keep_blank_values=True)
    unknown = set(q) - {"dir"}
    if unknown:
        raise InvalidInputError("pose_out", url, f"unknown setting(s) {', '.join(sorted(unknown))}; known: ?dir=")
    directory = q["dir"][-1] if "dir" in q else None
    if directory is not None and not directory.strip():
        raise InvalidInputError("pose_out", url, "?dir= needs a folder")
    return TRACKERS[u.netloc], directory


class OxrmcPoseOut(PoseThread):
    """``--pose-out oxrmc://flypt|srs[?dir=DIR]``: the achieved pose at the centre of rotation into
    the tracker's mapping, every tick (see the module docstring).

    Args:
        url: ``oxrmc://flypt`` or ``oxrmc://srs``, ``?dir=DIR`` for a file-backed mapping.
        platform: The rig's kinematics.
        cor: The centre of rotation in the plate frame [m] (the rig file's ``[vr]``).

    Attributes:
        fields: The six doubles written last (:data:`FIELDS`).
    """

    def __init__(self, url: str, platform: Platform | None = None, cor: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__(platform)
        self.tracker, directory = parse_url(url)
        self.url = url
        self.centre = CentreOfRotation(self.platform, cor)
        self.fields: tuple[float, ...] = (0.0,) * 6
        self.writer = MappingWriter(self.tracker, directory)
        self.start()

    def emit(self, seq: int, t: float, fk: FKSolution) -> None:
        fields = oxrmc_fields(*self.centre.motion(fk.pose), self.tracker)
        self.writer.write(fields, t)
        self.fields = fields

    def release(self) -> None:
        self.writer.close()

    def status(self) -> dict[str, Any]:
        st = super().status()
        st.update(tracker=self.tracker.name, mapping=self.writer.where, fields=dict(zip(FIELDS, self.fields)))
        return st

    def describe(self) -> str:
        f = ", ".join(f"{k} {v:+.2f}" for k, v in zip(FIELDS, self.fields))
        return (
            f"pose out {self.url} -> {self.writer.where}: {self.sent} poses written, {self.skipped} ticks skipped,"
            f" {self.errors} errors; last {f}"
        )
