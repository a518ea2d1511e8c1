"""Device emulator: an :class:`p3dof.driver.emulated.EmulatedDevice` served on a pseudo-terminal or a
TCP port, with fault injection.

Transports (:class:`Transport`): a pseudo-terminal (connect to the printed /dev/pts path) or TCP
(connect to ``socket://127.0.0.1:PORT``); ``p3dof emulate`` runs it. Fault injection on the bytes
it receives and sends (drop, corrupt, delay) and forced disconnects, for tests (:class:`Faults`).
"""

from __future__ import annotations

import contextlib
import os
import random
import select
import socket
import threading
import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from p3dof.driver import protocol as P
from p3dof.driver.emulated import EmulatedDevice

__all__ = ["Emulator", "Faults", "Transport"]


class Transport(str, Enum):
    """Where an :class:`Emulator` serves its device."""

    PTY = "pty"
    """A pseudo-terminal: connect to :attr:`Emulator.path` (``/dev/pts/N``)."""
    TCP = "tcp"
    """A TCP port: connect to :attr:`Emulator.url` (``socket://HOST:PORT``)."""


@dataclass
class Faults:
    """Fault injection on the link: probabilities per byte, both directions.

    Attributes:
        drop: A byte received from the host is dropped.
        corrupt: A byte received from the host gets one bit flipped.
        tx_drop: A byte sent to the host is dropped.
        tx_corrupt: A byte sent to the host gets one bit flipped.
        delay: Seconds added before each received chunk is processed.
        disconnect_after: Close the connection after this many valid frames (TCP), 0 = never.
        seed: Random seed (reproducible faults).

    Raises:
        ValueError: A probability outside [0, 1], a negative delay or count.
    """

    drop: float = 0.0
    corrupt: float = 0.0
    tx_drop: float = 0.0
    tx_corrupt: float = 0.0
    delay: float = 0.0
    disconnect_after: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "tx_drop", "tx_corrupt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"fault rate {name}={v!r} must be a probability in [0, 1]")
        if not (isinstance(self.delay, (int, float)) and 0.0 <= self.delay <= 10.0):
            raise ValueError(f"delay={self.delay!r} must be in [0, 10] s")
        if not (isinstance(self.disconnect_after, int) and self.disconnect_after >= 0):
            raise ValueError(f"disconnect_after={self.disconnect_after!r} must be a count >= 0")


class Emulator:
    """Runs an :class:`EmulatedDevice` behind a pty or a TCP port, with fault injection.

    Args:
        mode: :class:`Transport` (or its value, ``"pty"`` or ``"tcp"``).
        port: TCP port (0 picks a free one).
        faults: :class:`Faults`.
        log: CSV log of accepted setpoints and positions.
        protocol_version: What HELLO_REPLY reports (a wrong one tests the host's refusal).
        config: The configuration it runs with before the host sends one (e.g. from a rig file).
        device: An :class:`EmulatedDevice` to run (e.g. one with switches); default a plain one.
    """

    def __init__(
        self,
        mode: Transport | str = Transport.TCP,
        port: int = 0,
        faults: Faults | None = None,
        log: str | Path | None = None,
        protocol_version: int = P.PROTOCOL_VERSION,
        host: str = "127.0.0.1",
        config: P.Config | None = None,
        device: EmulatedDevice | None = None,
    ) -> None:
        try:
            self.mode = Transport(mode)
        except ValueError:
            raise ValueError("mode must be 'pty' or 'tcp'") from None
        self.faults = faults or Faults()
        self.device = device if device is not None else EmulatedDevice(protocol_version, log, config)
        self._rng = random.Random(self.faults.seed)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.disconnects = 0
        self.bytes_dropped = 0
        self.bytes_corrupted = 0
        if self.mode is Transport.PTY:
            import tty

            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            tty.setraw(self._master)
            self.path = os.ttyname(self._slave)
            self.url = self.path
        else:
            self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._srv.bind((host, port))
            self._srv.listen(1)
            self._srv.settimeout(0.1)
            self.port = self._srv.getsockname()[1]
            self.url = f"socket://{host}:{self.port}"

    def __enter__(self) -> Emulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        for fn in (self._sim_loop, self._pty_loop if self.mode is Transport.PTY else self._tcp_loop):
            t = threading.Thread(target=fn, daemon=True, name=f"emulator-{fn.__name__}")
            t.start()
            self._threads.append(t)

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)
        if self.mode is Transport.PTY:
            for fd in (self._master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)
        else:
            self._srv.close()
        self.device.close()

    def _sim_loop(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(0.001)
            now = time.monotonic()
            self.device.tick(now - last)
            last = now

    def _inject(self, data: bytes) -> bytes:
        f = self.faults
        if f.delay:
            time.sleep(f.delay)
        return self._damage(data, f.drop, f.corrupt)

    def _damage(self, data: bytes, drop: float, corrupt: float) -> bytes:
        if not (drop or corrupt):
            return data
        out = bytearray()
        for b in data:
            if drop and self._rng.random() < drop:
                self.bytes_dropped += 1
                continue
            if corrupt and self._rng.random() < corrupt:
                b ^= 1 << self._rng.randrange(8)
                self.bytes_corrupted += 1
            out.append(b)
        return bytes(out)

    def _reply(self, data: bytes) -> bytes:
        """What reaches the host of the device's reply (device -> host faults)."""
        if not data:
            return data
        return self._damage(self.device.receive(data), self.faults.tx_drop, self.faults.tx_corrupt)

    def _pty_loop(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                break
            reply = self._reply(self._inject(data))
            if reply:
                os.write(self._master, reply)

    def _tcp_loop(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            conn.settimeout(0.05)
            self.device.new_connection()
            frames_at_connect = self.device.frames_ok
            with conn:
                while not self._stop.is_set():
                    try:
                        data = conn.recv(4096)
                    except TimeoutError:
                        continue
                    except OSError:
                        break
                    if not data:
                        break
                    reply = self._reply(self._inject(data))
                    if reply:
                        try:
                            conn.sendall(reply)
                        except OSError:
                            break
                    n = self.faults.disconnect_after
                    if n and self.device.frames_ok - frames_at_connect >= n:
                        self.disconnects += 1
                        self.faults.disconnect_after = 0  # once
                        break
