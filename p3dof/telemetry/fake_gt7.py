"""``p3dof fake-game gt7``: a fake PlayStation running Gran Turismo 7's Simulator Interface.

It listens for the heartbeat on UDP 33739 (``A``: the 296-byte packets) and then streams the
bundled session (or given samples) at 60 Hz to the address the heartbeat came from, each packet
Salsa20-encrypted as the console does (:func:`p3dof.telemetry.gt7.encode_gt7`); it stops
streaming :data:`SILENCE_S` after the last heartbeat, as the console does when nobody asks.

The car is integrated from the samples' accelerations and rates (:class:`p3dof.telemetry.fake._WorldCar`)
and written in the frame the decoder assumes (world X west, Y up, Z north; car X left, Y up,
Z forward; the rotation as a quaternion from scipy), so the decoder's projection recovers them.
"""

from __future__ import annotations

import socket
import time

from p3dof.telemetry.fake import _WorldCar
from p3dof.telemetry.fake_ac import FakeUdpGame
from p3dof.telemetry.gt7 import CONSOLE_PORT, FLAG_LOADING, FLAG_ON_TRACK, FLAG_PAUSED, encode_gt7
from p3dof.telemetry.replay import SAMPLE_PATH, read_recording
from p3dof.telemetry.sample import GameState, TelemetrySample

__all__ = ["RATE", "SILENCE_S", "FakeGT7Console"]

RATE = 60.0
"""Packets per second (the game's frame rate)."""
SILENCE_S = 15.0
"""The fake stops streaming this long [s] after the last heartbeat."""


class _GT7Car(_WorldCar):
    FLAGS = {
        GameState.DRIVING: FLAG_ON_TRACK,
        GameState.IN_PIT: FLAG_ON_TRACK,
        GameState.PAUSED: FLAG_ON_TRACK | FLAG_PAUSED,
        GameState.MENU: FLAG_LOADING,
    }

    def __init__(self) -> None:
        from scipy.spatial.transform import Rotation  # imported here: not on the first packet's clock

        super().__init__()
        self.Rotation = Rotation

    def packet(self, s: TelemetrySample, n: int) -> bytes:
        np = self.np
        self.step(s)

        def gt(v: object) -> tuple[float, float, float]:  # (east, north, up) -> GT7 (X west, Y up, Z north)
            a = np.asarray(v, float)
            return (float(-a[0]), float(a[2]), float(a[1]))

        f, left, up = self.R[:, 0], self.R[:, 1], self.R[:, 2]
        m = np.column_stack([gt(left), gt(up), gt(f)])  # car X left, Y up, Z forward -> world
        x, y, z, w = (float(c) for c in self.Rotation.from_matrix(m).as_quat())
        return encode_gt7(n, gt(self.v), (x, y, z, w), gt(self.p), flags=self.FLAGS[s.state], iv1=(0x5EED0000 + n))


class FakeGT7Console(FakeUdpGame):
    """A fake console on ``host:port`` (default 127.0.0.1:33739) answering heartbeats.

    Packets go out at the game's 60 Hz, one per frame: packet id ``n`` carries the session at
    ``n / 60`` s (the last sample at or before it).

    Args:
        samples: What to stream (default: the bundled session, looping, time increasing).
        garbage_every: Send a malformed datagram every N packets (fault injection).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = CONSOLE_PORT,
        samples: list[TelemetrySample] | None = None,
        garbage_every: int = 0,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.settimeout(0.005)
        self.address = self.sock.getsockname()
        self.rate = RATE
        self.samples = samples if samples is not None else read_recording(SAMPLE_PATH)[0]
        self.garbage_every = garbage_every
        self.heartbeats = 0
        self.sent = 0
        self._client: tuple[str, int] | None = None
        self._last_beat = -1e9
        self._car = _GT7Car()
        super().__init__("fake-gt7")

    @property
    def url(self) -> str:
        """The ``--source`` URL that receives this console."""
        return f"gt7://{self.address[0]}:{self.address[1]}"

    def _work(self) -> None:
        car = self._car
        t0 = self.samples[0].t
        per_lap = max(1, round((self.samples[-1].t - t0) * self.rate) + 1)  # packets per pass
        next_t = time.monotonic()
        i = 0
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(64)
                if data[:1] == b"A":
                    self._client, self._last_beat = addr, time.monotonic()
                    self.heartbeats += 1
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                if self._stop.is_set():
                    break
            now = time.monotonic()
            if self._client is None or now - self._last_beat > SILENCE_S:
                next_t = now
                continue
            while now >= next_t and not self._stop.is_set():
                s = self.samples[self._index(t0 + (i % per_lap) / self.rate)]
                s = TelemetrySample(t0 + i / self.rate, s.accel, s.angular_velocity, s.orientation, s.speed, s.state)
                try:
                    self.sock.sendto(car.packet(s, i), self._client)
                    if self.garbage_every and (i + 1) % self.garbage_every == 0:
                        self.sock.sendto(b"\x00garbage\xff", self._client)
                except OSError:
                    pass  # the listener went away: keep going, like the console
                i += 1
                self.sent += 1
                next_t += 1.0 / self.rate

    def _index(self, t: float) -> int:
        """The last sample at or before session time ``t``."""
        lo, hi = 0, len(self.samples) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if self.samples[mid].t <= t:
                lo = mid
            else:
                hi = mid - 1
        return lo
