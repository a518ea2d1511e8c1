"""A fake Assetto Corsa remote-telemetry server on UDP, for tests and for trying ``p3dof run``
without the game: it answers the handshake, streams RTCarInfo at ``rate`` Hz after SUBSCRIBE_UPDATE
(replaying the bundled session by default) and stops on DISMISS.

Fault injection: ``garbage_every`` sends a short garbage datagram every N packets; ``nan_every``
puts a NaN into an acceleration field; ``pause_after`` stops streaming (the game "goes away") after
that many packets until the next handshake.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from typing import TypeVar

from p3dof.telemetry import assetto_corsa as dec
from p3dof.telemetry.replay import SAMPLE_PATH, read_recording
from p3dof.telemetry.sample import G, TelemetrySample


class FakeUdpGame:
    """What every fake game shares: a UDP socket (``self.sock``) and a thread running ``self._work``
    until :meth:`stop`; usable as a context manager."""

    sock: socket.socket

    def __init__(self, name: str) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)

    def _work(self) -> None:
        raise NotImplementedError

    def __enter__(self: _F) -> _F:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        self._release()

    def _release(self) -> None:
        """Free what the fake holds once its thread ended (the socket; a subclass: its files)."""
        self.sock.close()

    def _pace(self, next_t: float, rate: float) -> float:
        """Wait until the next packet is due at ``rate`` [Hz] after ``next_t`` (monotonic), or no
        longer than to now when late; returns the new due time."""
        next_t += 1.0 / rate
        delay = next_t - time.monotonic()
        if delay > 0:
            self._stop.wait(delay)
            return next_t
        return time.monotonic()


_F = TypeVar("_F", bound=FakeUdpGame)


class FakeACServer(FakeUdpGame):
    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        rate: float = 100.0,
        samples: list[TelemetrySample] | None = None,
        garbage_every: int = 0,
        nan_every: int = 0,
        pause_after: int = 0,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.settimeout(0.01)
        self.address = self.sock.getsockname()
        self.rate = rate
        self.samples = samples if samples is not None else read_recording(SAMPLE_PATH)[0]
        self.garbage_every = garbage_every
        self.nan_every = nan_every
        self.pause_after = pause_after
        self.ops: list[int] = []
        self.sent = 0
        self._client = None
        self._streaming = False
        super().__init__("fake-ac")

    @property
    def url(self) -> str:
        return f"ac-udp://{self.address[0]}:{self.address[1]}"

    def _packet(self, i: int) -> bytes:
        s = self.samples[i % len(self.samples)]
        ax, ay, az = s.accel
        acc = (az / G, ay / G, ax / G)  # AC order: vertical, horizontal, frontal
        if self.nan_every and i % self.nan_every == self.nan_every - 1:
            acc = (float("nan"), acc[1], acc[2])
        return dec.encode_ac_carinfo(s.speed, acc)

    def _work(self) -> None:
        next_t = time.monotonic()
        i = 0
        since_handshake = 0
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(64)
                if len(data) == dec.AC_CLIENT.size:
                    _ident, _ver, op = dec.AC_CLIENT.unpack(data)
                    self.ops.append(op)
                    if op == dec.AC_HANDSHAKE:
                        self._client = addr
                        self.sock.sendto(dec.encode_ac_handshake(), addr)
                        since_handshake = 0
                    elif op == dec.AC_SUBSCRIBE_UPDATE:
                        self._streaming = True
                        next_t = time.monotonic()
                    elif op == dec.AC_DISMISS:
                        self._streaming = False
            except TimeoutError:
                pass
            except OSError:
                break
            now = time.monotonic()
            while self._streaming and self._client and now >= next_t:
                if self.pause_after and since_handshake >= self.pause_after:
                    break
                self.sock.sendto(self._packet(i), self._client)
                i += 1
                since_handshake += 1
                self.sent += 1
                if self.garbage_every and i % self.garbage_every == 0:
                    self.sock.sendto(struct.pack("<i", 123), self._client)
                next_t += 1.0 / self.rate
