"""The telemetry source interface: polling, validation and counting around a backend's samples.

A source is polled: ``poll(now)`` returns the samples that arrived (live) or are due at session
time ``now`` [s] (replay). Malformed packets and invalid samples are rejected and counted in
``stats.rejected`` by reason; nothing non-finite is returned.
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from p3dof.telemetry.sample import TelemetryError, TelemetrySample, validate

log = logging.getLogger("p3dof.telemetry")

__all__ = [
    "Source",
    "SourceStats",
    "UdpListener",
    "enable_arrival_stamps",
    "host_port",
    "receive_all",
    "receive_stamped",
    "udp_socket",
]

_SO_TIMESTAMPNS = 35
"""Linux's ``SO_TIMESTAMPNS`` (``SO_TIMESTAMPNS_OLD`` of asm-generic/socket.h; Python's socket module
does not name it): the kernel stamps each datagram with its arrival time (a ``struct timespec`` in
CLOCK_REALTIME, the clock of :func:`time.time`), read from ``recvmsg``'s ancillary data."""
_GENERIC_SOCKET_ABI = ("x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv7l", "armv6l", "riscv64", "ppc64le")
"""Machines whose socket option numbers are asm-generic's (alpha, mips, parisc and sparc differ)."""


@dataclass
class SourceStats:
    received: int = 0
    accepted: int = 0
    rejected: Counter = field(default_factory=Counter)
    restarts: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def as_dict(self) -> dict:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "rejected": dict(self.rejected),
            "restarts": self.restarts,
        }


class Source:
    """Base class: validation and counting around a backend's raw samples.

    Subclasses implement :meth:`poll` and :meth:`from_url` (the registry in :mod:`p3dof.telemetry`
    creates sources by URL scheme).
    """

    url: str = ""
    replay: bool = False
    arrival: float | None = None
    """When the datagram behind the newest accepted sample arrived [s, :func:`time.time`'s clock]:
    the kernel's receive stamp where the system gives one (Linux), else the time it was read; None
    for a source that is not fed by datagrams (replays, shared memory). The pipeline carries it to the
    sink, which measures the latency from a datagram to the frame written for it."""
    arrival_clock: str = ""
    """How :attr:`arrival` is taken: ``"kernel"`` (the kernel's receive stamp) or ``"read"`` (when
    p3dof read the datagram: it misses the time the datagram waited in the socket buffer)."""
    quiet: bool = False
    """Log rejections at debug level only (``--source auto`` offers every game's datagrams to
    every candidate on a shared port: their rejections are expected)."""

    @property
    def description(self) -> str:
        """What the source waits for, for people ("Forza on 0.0.0.0:5300")."""
        return self.url

    @property
    def duration(self) -> float:
        """Length of a replay [s] (0 for a live source)."""
        return 0.0

    @property
    def exhausted(self) -> bool:
        """A replay has yielded its last sample (never for a live source)."""
        return False

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> Source:
        """Create the source for ``url`` (not opened yet)."""
        raise NotImplementedError

    def __init__(self) -> None:
        self.stats = SourceStats()
        self._last_t: float | None = None

    def __enter__(self) -> Source:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def poll(self, now: float) -> list[TelemetrySample]:
        raise NotImplementedError

    def _reject(self, reason: str, detail: str = "") -> None:
        self.stats.rejected[reason] += 1
        n = self.stats.rejected[reason]
        if n <= 3 or n % 1000 == 0:
            log.log(
                logging.DEBUG if self.quiet else logging.WARNING,
                "%s: rejected sample (%s) %s [%d so far]",
                self.url,
                reason,
                detail,
                n,
            )

    def _ingest(
        self, decode: Callable[..., TelemetrySample], *args: Any, restart_gap: float | None = None
    ) -> TelemetrySample | None:
        """Decode one packet and validate it: the sample, or None (a counted rejection). Whatever
        the decoder raises is a rejection (``decode_error`` if it is not a TelemetryError)."""
        try:
            s = decode(*args)
        except TelemetryError as e:
            self.stats.received += 1
            self._reject(e.reason, str(e))
            return None
        except Exception as e:  # a bad packet is a counted rejection, never the end of a run
            self.stats.received += 1
            self._reject("decode_error", f"{type(e).__name__}: {e}")
            return None
        return self._accept(s, restart_gap)

    def _accept(self, s: TelemetrySample, restart_gap: float | None = None) -> TelemetrySample | None:
        self.stats.received += 1
        if restart_gap is not None and self._last_t is not None and self._last_t - s.t > restart_gap:
            log.info("%s: source clock jumped back %.3f s: new session", self.url, self._last_t - s.t)
            self.stats.restarts += 1
            self._last_t = None
        try:
            validate(s, self._last_t)
        except TelemetryError as e:
            self._reject(e.reason, str(e))
            return None
        self._last_t = s.t
        self.stats.accepted += 1
        return s


class UdpListener(Source):
    """A source that binds a UDP port and decodes each datagram (``decode`` per game)."""

    game = "a game"

    default_port = 0

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__()
        self.host = host or "0.0.0.0"
        self.port = port or self.default_port
        self.url = url
        self.sock: socket.socket | None = None
        self._t0 = time.monotonic()
        self._stamped = False

    def adopt_stamps(self) -> None:
        """Stamp the datagrams of :attr:`sock` (a socket opened by someone else: ``--source auto``)."""
        if self.sock is not None:
            self._stamped = enable_arrival_stamps(self.sock)
            self.arrival_clock = "kernel" if self._stamped else "read"

    def open(self) -> None:
        """Bind the UDP port.

        Raises:
            TelemetryError: ``unavailable``: the address cannot be bound (in use, not local, bad host).
        """
        self.sock = udp_socket(self.host, self.port, bind=True, what=self.description)
        self.port = self.sock.getsockname()[1]
        self.adopt_stamps()

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> Source:
        from urllib.parse import urlparse

        host, port = host_port(urlparse(url).netloc, cls.default_port)
        return cls(host, port, url)

    @property
    def description(self) -> str:
        return f"{self.game} on UDP {self.host}:{self.port}"

    def decode(self, data: bytes) -> TelemetrySample:
        raise NotImplementedError

    max_datagram = 2048
    """Receive buffer per datagram [bytes]."""

    def handles(self, data: bytes) -> bool:
        """A datagram that is not a sample (a game's state or session packet): consume it and say
        True; the default consumes none."""
        return False

    def keepalive(self, now: float) -> None:
        """Called once per poll before reading, on the open socket: what a game needs to keep
        sending (GT7's heartbeat); the default sends nothing."""

    def feed(self, data: bytes) -> TelemetrySample | None:
        """One datagram: the validated sample, or None (consumed by :meth:`handles`, or a counted
        rejection). ``--source auto`` feeds every candidate game the datagrams of its port."""
        if self.handles(data):
            return None
        return self._ingest(self.decode, data, restart_gap=1.0)

    def poll(self, now: float) -> list[TelemetrySample]:
        if self.sock is None:
            self.open()
        assert self.sock is not None
        self.keepalive(now)
        out = []
        for data, arrived in receive_stamped(self.sock, self.max_datagram, self.url, self._stamped):
            ok = self.feed(data)
            if ok is not None:
                out.append(ok)
                self.arrival = arrived
        return out


def enable_arrival_stamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram of ``sock`` with its arrival time (Linux); False where
    the system cannot (then :func:`receive_stamped` takes the time a datagram is read)."""
    import platform
    import sys

    if sys.platform != "linux" or platform.machine().lower() not in _GENERIC_SOCKET_ABI:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def receive_stamped(sock: socket.socket, size: int, what: str = "", stamped: bool = False) -> list[tuple[bytes, float]]:
    """The datagrams waiting on a non-blocking socket (each at most ``size`` bytes), each with its
    arrival time [s, :func:`time.time`'s clock]: the kernel's stamp when ``stamped``
    (:func:`enable_arrival_stamps`) and one came with it, else the time it was read."""
    out = []
    space = socket.CMSG_SPACE(16) if stamped else 0
    while True:
        try:
            if stamped:
                data, ancillary, _, _ = sock.recvmsg(size, space)
                arrived = None
                for level, kind, raw in ancillary:
                    if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 16:
                        sec, nsec = struct.unpack("@qq", raw[:16])
                        arrived = sec + nsec * 1e-9
                out.append((data, time.time() if arrived is None else arrived))
            else:
                out.append((sock.recv(size), time.time()))
        except (BlockingIOError, InterruptedError):
            break
        except OSError as e:  # e.g. an ICMP error reported on the socket: not the end of a run
            log.debug("%s: recv: %s", what, e)
            break
    return out


def receive_all(sock: socket.socket, size: int, what: str = "") -> list[bytes]:
    """The datagrams waiting on a non-blocking socket (each at most ``size`` bytes)."""
    return [data for data, _ in receive_stamped(sock, size, what)]


def host_port(netloc: str, default: int) -> tuple[str, int]:
    """(host, port) of a URL's ``HOST:PORT`` part (``[::1]:5300`` for IPv6); ``default`` when the
    port is omitted.

    Raises:
        ValueError: A port that is not a number in 0..65535, or a malformed IPv6 host.
    """
    if netloc.startswith("["):
        host, sep, rest = netloc[1:].partition("]")
        if not sep or (rest and not rest.startswith(":")):
            raise ValueError(f"bad IPv6 address in {netloc!r}; write [ADDR]:PORT")
        port = rest[1:]
    elif netloc.count(":") > 1:
        raise ValueError(f"IPv6 addresses need brackets: [{netloc}]")
    else:
        host, _, port = netloc.partition(":")
    try:
        p = int(port) if port else default
    except ValueError:
        raise ValueError(f"bad port {port!r} in {netloc!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"port {p} in {netloc!r} not in 0..65535")
    return host, p


def udp_socket(host: str, port: int, *, bind: bool, what: str) -> socket.socket:
    """A non-blocking UDP socket for ``host`` (IPv4 or IPv6), bound to (host, port) if ``bind``.

    No ``SO_REUSEADDR``/``SO_REUSEPORT``: one listener per port. With them a second program on the
    same game port (SimHub, another motion tool) binds without error and the kernel hands it the
    packets, and p3dof would wait for telemetry that never comes. On Windows ``SO_EXCLUSIVEADDRUSE``
    keeps others from taking the port after us.

    Raises:
        TelemetryError: ``port_in_use`` (another program has the port: the message says so) or
            ``unavailable``, saying what could not be opened and why.
    """
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_DGRAM, flags=socket.AI_PASSIVE if bind else 0)
        family, _, _, _, addr = infos[0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as e:
        raise TelemetryError("unavailable", f"{what}: cannot resolve host {host!r}: {e}") from None
    try:
        if bind:
            exclusive = getattr(socket, "SO_EXCLUSIVEADDRUSE", None)
            if exclusive is not None:  # pragma: no cover - Windows only
                sock.setsockopt(socket.SOL_SOCKET, exclusive, 1)
            sock.bind(addr)
        sock.setblocking(False)
    except OSError as e:
        sock.close()
        if e.errno in (errno.EADDRINUSE, getattr(errno, "WSAEADDRINUSE", -1), errno.EACCES) and port:
            raise TelemetryError(
                "port_in_use",
                f"{what}: UDP port {port} is taken: another program (SimHub? another motion tool, or a second "
                "p3dof?) is listening on it. Close it, or have the game send to a second port "
                "(most games allow several UDP targets) and give that port here",
            ) from None
        raise TelemetryError("unavailable", f"{what}: cannot listen on UDP port {port}: {e.strerror or e}") from None
    return sock
