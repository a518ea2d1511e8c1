"""``--pose-out udp://HOST:PORT``: the platform's achieved pose at the control rate, for VR motion
compensation (subtracting the seat's motion from the headset's) and for logging tools.

Each datagram is 40 bytes, little-endian: ``4s magic "P3PO"``, ``uint32 sequence``, ``float64 t``
(session time [s]), ``float32 x, y, z`` [m] (plate centre in the base frame: x forward, y left, z
up; z is the height above the motor axes, x and y the parasitic motion), ``float32 roll, pitch,
yaw`` [rad] (roll > 0 right side down, pitch > 0 nose down, yaw parasitic). ``?format=json`` sends
one JSON object per datagram instead (``{"seq", "t_s", "x_m", ..., "yaw_rad"}``).

The pose is the forward kinematics of the *actual* motor angles (what the motors report, or the
motor model). It is computed on a thread of its own from the newest tick (a slower consumer skips
ticks, the control loop never waits); no published VR motion-compensation input format was found
to match, so this one is documented in ``docs/controllers.md``.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
from typing import Any
from urllib.parse import parse_qs, urlparse

import numpy as np

from ..exceptions import InvalidInputError, P3dofError
from ..kinematics import Platform

__all__ = ["POSE_PACKET", "PoseOut", "decode_pose"]

POSE_PACKET = struct.Struct("<4sId6f")  # 40 bytes
MAGIC = b"P3PO"


def decode_pose(data: bytes) -> dict[str, float]:
    """A pose datagram (binary) -> dict (for receivers and tests)."""
    magic, seq, t, x, y, z, roll, pitch, yaw = POSE_PACKET.unpack(data)
    if magic != MAGIC:
        raise ValueError("not a p3dof pose packet")
    return {"seq": seq, "t_s": t, "x_m": x, "y_m": y, "z_m": z, "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": yaw}


class PoseOut:
    """Pipeline observer sending the achieved pose (see the module docstring).

    Args:
        url: ``udp://HOST:PORT`` (``?format=json`` for JSON).
        platform: The rig's kinematics.
    """

    def __init__(self, url: str, platform: Platform | None = None) -> None:
        from ..telemetry.base import host_port

        u = urlparse(url)
        if u.scheme != "udp":
            raise InvalidInputError("--pose-out", url, "must be udp://HOST:PORT")
        try:
            self.host, self.port = host_port(u.netloc, 0)
        except ValueError as e:
            raise InvalidInputError("--pose-out", url, str(e)) from None
        if not self.host or not self.port:
            raise InvalidInputError("--pose-out", url, "needs HOST:PORT, e.g. udp://127.0.0.1:4321")
        fmt = parse_qs(u.query).get("format", ["binary"])[-1]
        if fmt not in ("binary", "json"):
            raise InvalidInputError("--pose-out format", fmt, "binary or json")
        self.json = fmt == "json"
        self.platform = platform or Platform()
        try:
            info = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        except (OSError, UnicodeError) as e:
            raise InvalidInputError("--pose-out", url, f"cannot resolve {self.host}: {e}") from None
        self._sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self._addr = info[4]
        self._slot: tuple[float, np.ndarray] | None = None
        self._cv = threading.Condition()
        self._stop = False
        self.sent = 0
        self.skipped = 0
        self.errors = 0
        self._fk: Any = None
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
            p = fk.pose
            seq += 1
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
            try:
                self._sock.sendto(data, self._addr)
                self.sent += 1
            except OSError:
                self.errors += 1

    def close(self) -> None:
        """Send what is pending, then stop."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=5)
        self._sock.close()
