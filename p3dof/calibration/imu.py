"""Plate attitude from an IMU stream: the line format ``p3dof device calibrate --imu udp://:PORT``
reads, and a receiver that averages it over a window and counts what it rejects.

**The line format** (one reading per UDP datagram, or several separated by newlines; ASCII/UTF-8;
the project's signs: roll > 0 lowers the right side, pitch > 0 lowers the nose, heave > 0 raises
the plate centre, ``docs/calibration.md``):

- plain: ``roll_deg,pitch_deg[,heave_mm]`` (commas, semicolons or blanks between the numbers), e.g.
  ``1.25,-0.40`` or ``1.25 -0.40 3.1`` — what a microcontroller prints with one ``printf``;
- tagged: ``p3dof-imu v1 [t=SECONDS] roll=DEG pitch=DEG [heave=MM]`` (keys in any order), e.g.
  ``p3dof-imu v1 t=12.350 roll=1.250 pitch=-0.400`` — what ``p3dof fake-imu`` sends, and what a phone
  sensor app with a configurable message template (or a bridge script) can send.

A line whose numbers are not finite (``nan``, ``inf``), beyond +-60 deg or +-3000 mm (the limits of
the measurements file, :mod:`p3dof.calibration.measurements`), of another version, or unparseable
is rejected and counted by reason (:attr:`ImuReceiver.rejected`); an empty line or a ``#`` comment
is ignored.
"""

from __future__ import annotations

import math
import re
import socket
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from urllib.parse import urlsplit

import numpy as np

from p3dof.calibration.measurements import MAX_HEAVE_MM, MAX_TILT_DEG, CalibrationError

__all__ = ["ImuReading", "ImuReceiver", "format_imu_line", "parse_imu_line", "parse_udp_url"]

TAG = "p3dof-imu"
VERSION = "v1"
MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class ImuReading:
    """One attitude reading (SI): roll, pitch [rad], heave [m] or None."""

    roll: float
    pitch: float
    heave: float | None = None


def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise CalibrationError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise CalibrationError(f"{what}: {text!r} is not a finite number")
    return v


def parse_imu_line(line: str) -> ImuReading | None:
    """One line of the format above; None for an empty line or a comment.

    Raises:
        CalibrationError: (one line) not a reading: what is wrong with it.
    """
    s = line.strip()
    if not s or s.startswith("#"):
        return None
    words = s.split()
    if words[0] == TAG:
        if len(words) < 2 or words[1] != VERSION:
            raise CalibrationError(f"{TAG}: version {words[1] if len(words) > 1 else '(none)'!r}, this reads {VERSION}")
        kv: dict[str, str] = {}
        for w in words[2:]:
            key, eq, text = w.partition("=")
            if not eq or key in kv:
                raise CalibrationError(f"{TAG}: {w!r} is not key=value (or the key repeats)")
            kv[key] = text
        unknown = sorted(set(kv) - {"t", "roll", "pitch", "heave"})
        if unknown:
            raise CalibrationError(f"{TAG}: unknown key {unknown[0]!r}")
        if "roll" not in kv or "pitch" not in kv:
            raise CalibrationError(f"{TAG}: needs roll= and pitch=")
        if "t" in kv:
            _number(kv["t"], "t")
        vals = [_number(kv["roll"], "roll"), _number(kv["pitch"], "pitch")]
        if "heave" in kv:
            vals.append(_number(kv["heave"], "heave"))
    else:
        parts = [p for p in re.split(r"[,;\s]+", s) if p]
        if len(parts) not in (2, 3):
            raise CalibrationError(f"{len(parts)} values: a reading is roll_deg,pitch_deg[,heave_mm]")
        vals = [_number(p, n) for p, n in zip(parts, ("roll_deg", "pitch_deg", "heave_mm"))]
    for v, axis in zip(vals[:2], ("roll", "pitch")):
        if abs(v) > MAX_TILT_DEG:
            raise CalibrationError(f"{axis} {v:g} deg is beyond +/-{MAX_TILT_DEG:g} deg")
    if len(vals) == 3 and abs(vals[2]) > MAX_HEAVE_MM:
        raise CalibrationError(f"heave {vals[2]:g} mm is beyond +/-{MAX_HEAVE_MM:g} mm")
    return ImuReading(math.radians(vals[0]), math.radians(vals[1]), vals[2] * 1e-3 if len(vals) == 3 else None)


def format_imu_line(roll: float, pitch: float, heave: float | None = None, t: float | None = None) -> str:
    """The tagged line for a reading (roll, pitch [rad], heave [m]), as ``p3dof fake-imu`` sends it."""
    out = [TAG, VERSION]
    if t is not None:
        out.append(f"t={t:.3f}")
    out += [f"roll={math.degrees(roll):.4f}", f"pitch={math.degrees(pitch):.4f}"]
    if heave is not None:
        out.append(f"heave={heave * 1e3:.3f}")
    return " ".join(out)


def parse_udp_url(url: str, *, listen: bool) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port). To listen, the host may be empty (all interfaces:
    ``udp://:5005``) and the port 0 (a free one); to send, both are needed.

    Raises:
        CalibrationError: Not such a URL.
    """
    try:
        u = urlsplit(url)
        port = u.port
    except ValueError:
        raise CalibrationError(f"{url!r}: not a udp://HOST:PORT URL") from None
    if u.scheme != "udp" or port is None or u.path not in ("", "/") or u.query:
        raise CalibrationError(f"{url!r}: not a udp://HOST:PORT URL (e.g. udp://:5005 to listen)")
    host = u.hostname or ""
    if not listen and (not host or port == 0):
        raise CalibrationError(f"{url!r}: sending needs a host and a port, e.g. udp://127.0.0.1:5005")
    return (host if host else ("0.0.0.0" if listen else host)), port


class ImuReceiver:
    """Listens on a UDP port for attitude lines (background thread) and averages them.

    Attributes:
        accepted: Readings accepted.
        rejected: Rejected lines by reason (``not_a_number``, ``beyond_range``, ``format``,
            ``version``, ``not_text``, ``no_heave``).
        port: The bound port (useful with 0).
    """

    def __init__(self, url: str, *, need_heave: bool = False, keep_s: float = 60.0) -> None:
        host, port = parse_udp_url(url, listen=True)
        self.need_heave = need_heave
        self.keep_s = keep_s
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.last_error = ""
        self._buf: deque[tuple[float, ImuReading]] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as e:
            self._sock.close()
            raise CalibrationError(f"{url}: cannot listen: {e.strerror or e}") from None
        self._sock.settimeout(0.1)
        self.port = int(self._sock.getsockname()[1])
        self._thread = threading.Thread(target=self._loop, daemon=True, name="imu-receiver")
        self._thread.start()

    def _reject(self, why: str, msg: str) -> None:
        with self._lock:
            self.rejected[why] += 1
            self.last_error = msg

    def feed(self, data: bytes, now: float | None = None) -> None:
        """Take one datagram (one or more lines)."""
        now = time.monotonic() if now is None else now
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            self._reject("not_text", "a datagram that is not UTF-8 text")
            return
        for line in text.splitlines():
            try:
                r = parse_imu_line(line)
            except CalibrationError as e:
                msg = str(e)
                why = (
                    "not_a_number"
                    if "number" in msg
                    else "beyond_range"
                    if "beyond" in msg
                    else "version"
                    if "version" in msg
                    else "format"
                )
                self._reject(why, msg)
                continue
            if r is None:
                continue
            if self.need_heave and r.heave is None:
                self._reject("no_heave", "a reading without heave (--heave needs roll,pitch,heave)")
                continue
            with self._lock:
                self.accepted += 1
                self._buf.append((now, r))
                while self._buf and self._buf[0][0] < now - self.keep_s:
                    self._buf.popleft()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            self.feed(data)

    def readings(self, since: float, until: float | None = None) -> list[ImuReading]:
        """The readings received at monotonic times in [since, until]."""
        with self._lock:
            return [r for t, r in self._buf if t >= since and (until is None or t <= until)]

    def average(self, since: float, until: float | None = None) -> tuple[ImuReading, int] | None:
        """The mean reading over [since, until] and how many; None when there is none."""
        rs = self.readings(since, until)
        if not rs:
            return None
        hv = [r.heave for r in rs if r.heave is not None]
        heave = float(np.mean(hv)) if len(hv) == len(rs) else None
        return ImuReading(float(np.mean([r.roll for r in rs])), float(np.mean([r.pitch for r in rs])), heave), len(rs)

    @property
    def rejected_total(self) -> int:
        with self._lock:
            return sum(self.rejected.values())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._sock.close()
