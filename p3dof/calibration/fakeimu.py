"""A simulated IMU on a simulated rig: what ``p3dof fake-imu`` sends to ``p3dof device calibrate --imu``.

The calibration holds the device's only link, so the fake IMU cannot ask the device where the
cranks are. Instead the emulator answers on a side channel: ``p3dof emulate --status-udp PORT``
runs a :class:`StatusTap`, which replies to each datagram ``p3dof-steps?`` with the shafts'
microstep counters, ``p3dof-steps v1 A,B,C`` (what ``device status`` would report, before the
host's conversion). The fake IMU (:class:`FakeImu`) asks it at its rate, converts the steps to the
crank angles the rig file believes (:meth:`p3dof.model.actuators.Actuators.from_steps`, exactly as
:attr:`p3dof.driver.Device.positions` does), adds the *true* crank errors it was given (the build
errors the calibration should find), computes the plate pose of the as-built rig there
(:class:`p3dof.model.legs.LegPlatform`, the calibration's own model, :func:`p3dof.calibration.simulate`)
and sends the attitude with Gaussian noise as :func:`p3dof.calibration.imu.format_imu_line` lines.
"""

from __future__ import annotations

import math
import random
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from p3dof.calibration.imu import ImuReading, format_imu_line, parse_udp_url
from p3dof.calibration.measurements import CalibrationError
from p3dof.model.legs import LegGeometry, LegPlatform
from p3dof.model.rig import Rig

__all__ = ["FakeImu", "StatusTap", "attitude_at", "query_steps"]

REQUEST = b"p3dof-steps?"
REPLY = "p3dof-steps v1 "


class StatusTap:
    """Answers ``p3dof-steps?`` datagrams on UDP ``host:port`` with ``get_steps()`` (a read-only side
    channel of an emulated device; anything else is ignored)."""

    def __init__(self, get_steps: Callable[[], Sequence[int]], host: str = "127.0.0.1", port: int = 0) -> None:
        self.get_steps = get_steps
        self.requests = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as e:
            self._sock.close()
            raise CalibrationError(f"udp://{host}:{port}: cannot listen: {e.strerror or e}") from None
        self._sock.settimeout(0.1)
        self.host = host
        self.port = int(self._sock.getsockname()[1])
        self.url = f"udp://{host}:{self.port}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="status-tap")
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self._sock.recvfrom(256)
            except (TimeoutError, OSError):
                continue
            if data.strip() != REQUEST:
                continue
            self.requests += 1
            steps = ",".join(str(int(s)) for s in self.get_steps())
            try:
                self._sock.sendto((REPLY + steps).encode(), addr)
            except OSError:
                continue

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._sock.close()


def query_steps(sock: socket.socket, addr: tuple[str, int], timeout: float = 0.2) -> tuple[int, int, int] | None:
    """Ask a :class:`StatusTap` for the steps; None without an answer within ``timeout`` [s]."""
    sock.settimeout(timeout)
    try:
        sock.sendto(REQUEST, addr)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            data = sock.recv(256).decode(errors="replace")
            if data.startswith(REPLY):
                parts = data[len(REPLY) :].strip().split(",")
                if len(parts) == 3:
                    return int(parts[0]), int(parts[1]), int(parts[2])
    except (OSError, ValueError):
        return None
    return None


def attitude_at(rig: Rig, steps: Sequence[int], errors: np.ndarray, built: LegGeometry | None = None) -> ImuReading:
    """The plate pose of the built rig when the device reports ``steps``: the believed crank angles
    (the rig file's actuators) plus the true crank ``errors`` [rad]; ``built`` defaults to the rig
    file's geometry.

    Raises:
        CalibrationError: The built rig cannot assemble there.
    """
    believed = rig.actuators.from_steps(tuple(int(s) for s in steps))
    legs = built if built is not None else (rig.legs if rig.legs is not None else LegGeometry.from_design(rig.geometry))
    fk = LegPlatform(legs).forward_batch(np.atleast_2d(believed + np.asarray(errors, float)))
    if not fk.ok.all():
        raise CalibrationError(f"the built rig cannot assemble at cranks {np.degrees(believed).round(3).tolist()} deg")
    return ImuReading(float(fk.roll[0]), float(fk.pitch[0]), float(fk.heave[0]))


@dataclass
class FakeImu:
    """Sends the simulated attitude of a rig with known crank errors, ``rate`` times a second.

    Args:
        rig: The rig file the device runs with (its actuators turn steps into believed angles).
        errors: True minus believed crank angles [rad], (3,).
        status_url: ``udp://HOST:PORT`` of the emulator's :class:`StatusTap`.
        to: ``udp://HOST:PORT`` to send the lines to.
        noise: Standard deviation of the roll and pitch noise [rad].
        noise_heave: Of the heave noise [m].
        heave: Send heave too.
        garbage: Probability that a line is replaced by a malformed one (to test the counters).
        rate: Lines per second.
        seed: Noise seed.
        warn: Called once when the status side channel has not answered for 2 s.
    """

    rig: Rig
    errors: np.ndarray
    status_url: str
    to: str
    noise: float = 0.0
    noise_heave: float = 0.0
    heave: bool = True
    garbage: float = 0.0
    rate: float = 20.0
    seed: int = 0
    warn: Callable[[str], None] | None = None
    sent: int = 0
    garbled: int = 0
    no_status: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and 0 < self.rate <= 1000):
            raise CalibrationError(f"rate {self.rate!r}: give 0 < rate <= 1000 lines/s")
        self._status = parse_udp_url(self.status_url, listen=False)
        self._to = parse_udp_url(self.to, listen=False)

    def stop(self) -> None:
        self._stop.set()

    def run(self, duration: float | None = None) -> None:
        """Send until :meth:`stop` (or ``duration`` [s])."""
        rng = np.random.default_rng(self.seed)
        pick = random.Random(self.seed)
        t0 = time.monotonic()
        q = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            k = 0
            last_ok = t0
            warned = False
            while not self._stop.is_set() and (duration is None or time.monotonic() - t0 < duration):
                k += 1
                steps = query_steps(q, self._status, timeout=min(0.5, 2.0 / self.rate))
                if steps is None:
                    self.no_status += 1
                    if not warned and self.warn is not None and time.monotonic() - last_ok > 2.0:
                        self.warn(f"no answer from {self.status_url} (is `p3dof emulate --status-udp` running?)")
                        warned = True
                else:
                    last_ok = time.monotonic()
                    try:
                        a = attitude_at(self.rig, steps, self.errors)
                    except CalibrationError:
                        self.no_status += 1
                        a = None
                    if a is not None:
                        if self.garbage > 0 and pick.random() < self.garbage:
                            line = pick.choice(
                                ["roll=nan pitch=1", "nan,0.5", "p3dof-imu v1 roll=abc pitch=0", "\x00\xff"]
                            )
                            self.garbled += 1
                        else:
                            line = format_imu_line(
                                a.roll + rng.normal(0.0, self.noise),
                                a.pitch + rng.normal(0.0, self.noise),
                                (a.heave or 0.0) + rng.normal(0.0, self.noise_heave) if self.heave else None,
                                time.monotonic() - t0,
                            )
                        try:
                            out.sendto(line.encode(errors="surrogateescape"), self._to)
                            self.sent += 1
                        except OSError:
                            pass
                next_t = t0 + k / self.rate
                self._stop.wait(max(0.0, next_t - time.monotonic()))
        finally:
            q.close()
            out.close()
