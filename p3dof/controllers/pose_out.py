"""``--pose-out``: the platform's achieved pose at the control rate, for VR motion compensation
(subtracting the seat's motion from the headset's) and for logging tools.

Two forms (:func:`p3dof.controllers.create_pose_out` picks by the URL's scheme):

* ``oxrmc://flypt`` / ``oxrmc://srs`` (:mod:`p3dof.controllers.oxrmc`): the memory-mapped file
  OpenXR-MotionCompensation's virtual trackers read, at the rig file's ``[vr]`` centre of rotation,
  in their units and signs (``docs/vr.md``).
* ``udp://HOST:PORT``: p3dof's own datagram, documented here and in ``docs/controllers.md``.

Each datagram of the UDP form is 40 bytes, little-endian: ``4s magic "P3PO"``, ``uint32 sequence``,
``float64 t`` (session time [s]), ``float32 x, y, z`` [m] (plate centre in the base frame: x
forward, y left, z up; z is the height above the motor axes, x and y the parasitic motion),
``float32 roll, pitch, yaw`` [rad] (roll > 0 right side down, pitch > 0 nose down, yaw parasitic).
``?format=json`` sends one JSON object per datagram instead (``{"seq", "t_s", "x_m", ...,
"yaw_rad"}``).

The pose is the forward kinematics of the *actual* motor angles (what the motors report, or the
motor model). :class:`PoseThread` computes it on a thread of its own from the newest tick (a
slower consumer skips ticks, counted; the control loop never waits for the ~0.3 ms of Newton
iterations) and hands it to the form's ``emit``.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
from typing import Any
from urllib.parse import parse_qs, urlparse

import numpy as np

from p3dof.exceptions import InvalidInputError, P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import FKSolution

__all__ = ["POSE_PACKET", "PoseOut", "PoseThread", "decode_pose"]

POSE_PACKET = struct.Struct("<4sId6f")  # 40 bytes
MAGIC = b"P3PO"


def decode_pose(data: bytes) -> dict[str, float]:
    """A pose datagram (binary) -> dict (for receivers and tests)."""
    magic, seq, t, x, y, z, roll, pitch, yaw = POSE_PACKET.unpack(data)
    if magic != MAGIC:
        raise ValueError("not a p3dof pose packet")
    return {"seq": seq, "t_s": t, "x_m": x, "y_m": y, "z_m": z, "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": yaw}


class PoseThread:
    """Pipeline observer computing the achieved pose off the control thread (module docstring).

    A subclass sets ``url`` and implements :meth:`emit` (one pose out; may raise ``OSError``,
    counted in ``errors``) and :meth:`release` (free what it holds, after the last pose).

    Attributes:
        sent: Poses emitted; skipped: ticks superseded before their pose was computed; errors:
            poses that failed (no assembly, or the output refused them).
        last: ``(t, FKSolution)`` of the last pose emitted, or None.
    """

    url = ""

    def __init__(self, platform: Platform | None = None) -> None:
        self.platform = platform or Platform()
        self._slot: tuple[float, np.ndarray] | None = None
        self._cv = threading.Condition()
        self._stop = False
        self.sent = 0
        self.skipped = 0
        self.errors = 0
        self.last: tuple[float, FKSolution] | None = None
        self._fk: FKSolution | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="p3dof-pose-out", daemon=True)
        self._thread.start()

    def __call__(self, pipe: Any, row: tuple[float, ...]) -> None:
        with self._cv:
            if self._slot is not None:
                self.skipped += 1
            self._slot = (row[0], np.array(row[7:10]))  # t, actual motor angles
            self._cv.notify()

    def _run(self) -> None:
        seq = 0
        while True:
            with self._cv:
                while self._slot is None and not self._stop:
                    self._cv.wait(0.5)
                if self._stop and self._slot is None:
                    return
                slot, self._slot = self._slot, None
            assert slot is not None
            t, m = slot
            try:
                try:
                    fk = self.platform.forward(m, previous=self._fk)
                except P3dofError:
                    fk = self.platform.forward(m)
                self._fk = fk
            except P3dofError:
                self.errors += 1
                continue
            seq += 1
            try:
                self.emit(seq, t, fk)
                self.sent += 1
                self.last = (t, fk)
            except OSError:
                self.errors += 1

    def emit(self, seq: int, t: float, fk: FKSolution) -> None:
        raise NotImplementedError

    def release(self) -> None:
        """Free the output (after the last pose)."""

    def status(self) -> dict[str, Any]:
        """Counters and the last pose (the live view's status; JSON-ready, SI units)."""
        st: dict[str, Any] = {"url": self.url, "sent": self.sent, "skipped": self.skipped, "errors": self.errors}
        if self.last is not None:
            t, fk = self.last
            p = fk.pose
            st["t_s"] = t
            st["pose"] = {
                "x_m": p.x,
                "y_m": p.y,
                "z_m": p.z,
                "roll_rad": p.roll,
                "pitch_rad": p.pitch,
                "yaw_rad": p.yaw,
            }
        return st

    def describe(self) -> str:
        """One line for the run's end: where the poses went and the counters."""
        return f"pose out {self.url}: {self.sent} poses, {self.skipped} ticks skipped, {self.errors} errors"

    def close(self) -> None:
        """Emit what is pending, then stop and release the output."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.release()


class PoseOut(PoseThread):
    """``udp://HOST:PORT``: the achieved pose as p3dof's own datagram (see the module docstring).

    Args:
        url: ``udp://HOST:PORT`` (``?format=json`` for JSON).
        platform: The rig's kinematics.
    """

    def __init__(self, url: str, platform: Platform | None = None) -> None:
        from p3dof.telemetry.base import host_port

        super().__init__(platform)
        u = urlparse(url)
        if u.scheme != "udp":
            raise InvalidInputError("pose_out", url, "must be udp://HOST:PORT")
        try:
            self.host, self.port = host_port(u.netloc, 0)
        except ValueError as e:
            raise InvalidInputError("pose_out", url, str(e)) from None
        if not self.host or not self.port:
            raise InvalidInputError("pose_out", url, "needs HOST:PORT, e.g. udp://127.0.0.1:4321")
        fmt = parse_qs(u.query).get("format", ["binary"])[-1]
        if fmt not in ("binary", "json"):
            raise InvalidInputError("pose_out", url, f"format={fmt!r}: must be binary or json")
        self.url = url
        self.json = fmt == "json"
        try:
            info = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        except (OSError, UnicodeError) as e:
            raise InvalidInputError("pose_out", url, f"cannot resolve {self.host}: {e}") from None
        self._sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self._addr = info[4]
        self.start()

    def emit(self, seq: int, t: float, fk: FKSolution) -> None:
        p = fk.pose
        if self.json:
            data = json.dumps(
                {
                    "seq": seq,
                    "t_s": t,
                    "x_m": p.x,
                    "y_m": p.y,
                    "z_m": p.z,
                    "roll_rad": p.roll,
                    "pitch_rad": p.pitch,
                    "yaw_rad": p.yaw,
                }
            ).encode()
        else:
            data = POSE_PACKET.pack(MAGIC, seq & 0xFFFFFFFF, t, p.x, p.y, p.z, p.roll, p.pitch, p.yaw)
        self._sock.sendto(data, self._addr)

    def release(self) -> None:
        self._sock.close()
