"""``--source auto``: listen for every known game at once and take the first that sends.

:class:`AutoSource` binds each known game's default UDP port (:data:`UDP_GAMES`; games that
share a port, F1 / DiRT / EA WRC on 20777, share one socket and every datagram is offered to each
of them) and, on Windows or with ``?dir=DIR``, polls the shared-memory sources
(:data:`SHM_GAMES`; their mappings are retried every second, so the game may start later). The
first game whose decoder accepts :data:`LOCK_AFTER` samples is chosen: the other sockets are
closed and the other sources dropped until the run ends; the chosen source then runs as if it
had been given by its URL (:attr:`AutoSource.chosen_url`), and ``on_detect`` callbacks learn of
it (the CLI says which game and port it picked, and applies the rig's
``[cueing.sources.SCHEME]`` profile of that game).

Settings: ``auto://?dir=DIR`` (shared-memory files, as ``p3dof fake-game ... --dir``),
``?gt7=CONSOLE[:PORT]`` (repeatable: where the Gran Turismo 7 heartbeat goes; default the local
broadcast address and 127.0.0.1), ``?host=ADDR`` (the address to bind, default 0.0.0.0).
Not included: ``ac-udp`` (a client that must know the game's address; on Windows ``acc-shm``
covers the shared memory Assetto Corsa and ACC both publish), ``generic-udp`` (no default
layout). A port another program holds is skipped with a warning.
"""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import parse_qs, urlparse

from p3dof.telemetry.base import Source, SourceStats, UdpListener, host_port, log, receive_stamped, udp_socket
from p3dof.telemetry.sample import TelemetryError, TelemetrySample

__all__ = ["LOCK_AFTER", "SHM_GAMES", "UDP_GAMES", "AutoSource"]

UDP_GAMES: tuple[tuple[str, int], ...] = (
    ("f1", 20777),
    ("codemasters", 20777),
    ("eawrc", 20777),
    ("forza", 5300),
    ("pcars2", 5606),
    ("outsim", 4123),
    ("xplane", 49000),
    ("dcs", 7788),
    ("gt7", 33740),
)
"""(scheme, default port) of every UDP game ``auto`` listens for, in the order datagrams are offered."""

SHM_GAMES: tuple[str, ...] = ("iracing", "acc-shm", "rf2-shm", "r3e-shm", "scs-shm")
"""Shared-memory schemes ``auto`` polls (Windows, or ``?dir=``)."""

LOCK_AFTER = 3
"""Valid samples a game must send before ``auto`` settles on it."""
RETRY_S = 1.0


class AutoSource(Source):
    """The first game that sends valid telemetry (see the module docstring)."""

    url = "auto"

    def __init__(
        self,
        url: str = "auto",
        directory: str | None = None,
        consoles: list[str] | None = None,
        host: str = "0.0.0.0",
        udp_games: tuple[tuple[str, int], ...] = UDP_GAMES,
        shm_games: tuple[str, ...] | None = None,
    ) -> None:
        super().__init__()
        self.url = url
        self.directory = directory
        self.host = host
        self.consoles = consoles or ["255.255.255.255", "127.0.0.1"]
        self.udp_games = udp_games
        if shm_games is None:
            shm_games = SHM_GAMES if (directory is not None or sys.platform == "win32") else ()
        self.shm_games = shm_games
        self.on_detect: list[Callable[[AutoSource], None]] = []
        self.chosen: Source | None = None
        self.chosen_url: str | None = None
        self.chosen_port: int | None = None
        self.skipped: dict[int, str] = {}
        self._sockets: dict[int, socket.socket] = {}
        self._udp: dict[int, list[tuple[str, UdpListener]]] = {}
        self._shm: dict[str, Source] = {}
        self._shm_retry: dict[str, float | None] = {}
        self._hits: dict[str, int] = {}
        self._own = SourceStats()

    # --------------------------------------------------------------------- construction
    @classmethod
    def from_url(cls, url: str, **kw: Any) -> AutoSource:
        """``auto`` or ``auto://?dir=DIR&gt7=CONSOLE&host=ADDR``.

        Raises:
            InvalidInputError: An unknown setting.
        """
        from p3dof.exceptions import InvalidInputError

        q = parse_qs(urlparse(url).query) if "://" in url else {}
        unknown = set(q) - {"dir", "gt7", "host"}
        if unknown:
            raise InvalidInputError(
                "source URL", url, f"unknown setting(s) {', '.join(sorted(unknown))}; known: ?dir=, ?gt7=, ?host="
            )
        return cls(
            url,
            directory=q["dir"][-1] if "dir" in q else None,
            consoles=q.get("gt7"),
            host=q.get("host", ["0.0.0.0"])[-1],
            **kw,
        )

    # ------------------------------------------------------------------------ properties
    @property
    def stats(self) -> SourceStats:
        """The chosen game's counters (before: datagrams seen, none accepted)."""
        return self.chosen.stats if self.chosen is not None else self._own

    @stats.setter
    def stats(self, value: SourceStats) -> None:
        self._own = value

    @property
    def game(self) -> str | None:
        """The chosen game's name (None while still listening)."""
        if self.chosen is None:
            return None
        return str(getattr(self.chosen, "which", None) or getattr(self.chosen, "game", self.chosen_url))

    @property
    def where(self) -> str:
        """Where the chosen game was found, for people: "UDP port 5300" or "shared memory"."""
        if self.chosen is None:
            return ""
        return f"UDP port {self.chosen_port}" if self.chosen_port is not None else "shared memory"

    @property
    def description(self) -> str:
        if self.chosen is not None:
            return f"{self.chosen.description} (found by auto)"
        ports = ", ".join(str(p) for p in sorted(self._sockets)) or ", ".join(
            str(p) for p in sorted({p for _, p in self.udp_games})
        )
        shm = " and shared memory" if self.shm_games else ""
        return f"any game: UDP ports {ports}{shm}"

    # --------------------------------------------------------------------------- life
    def open(self) -> None:
        """Bind every game's port (a port in use is skipped with a warning).

        Raises:
            TelemetryError: ``unavailable`` when no port could be bound and no shared memory is polled.
        """
        from p3dof.telemetry import SOURCES

        if self._sockets or self.chosen is not None:
            return
        for scheme, port in self.udp_games:
            if port in self.skipped:
                continue
            if port not in self._sockets:
                try:
                    self._sockets[port] = udp_socket(self.host, port, bind=True, what=f"auto ({scheme})")
                except TelemetryError as e:
                    self.skipped[port] = str(e)
                    log.warning("auto: %s; skipping port %d", e, port)
                    continue
            if scheme == "gt7":
                from p3dof.telemetry.gt7 import CONSOLE_PORT, GT7Source

                consoles = [host_port(c, CONSOLE_PORT) for c in self.consoles]
                cand: UdpListener = GT7Source(self.host, port, f"gt7://?listen={port}", consoles)
            else:
                src = SOURCES.get(scheme).from_url(f"{scheme}://{self.host}:{port}")
                assert isinstance(src, UdpListener)
                cand = src
            cand.sock = self._sockets[port]
            cand.adopt_stamps()
            cand.quiet = True
            self._udp.setdefault(port, []).append((scheme, cand))
        for scheme in self.shm_games:
            url = f"{scheme}://" + (f"?dir={self.directory}" if self.directory is not None else "")
            self._shm[scheme] = SOURCES.get(scheme).from_url(url)
            self._shm[scheme].quiet = True
            self._shm_retry[scheme] = -1.0
        if not self._sockets and not self._shm:
            raise TelemetryError(
                "unavailable", "auto: no game port could be bound: " + "; ".join(self.skipped.values())
            )

    def close(self) -> None:
        if self.chosen is not None:
            self.chosen.close()
        for s in self._sockets.values():
            s.close()
        self._sockets = {}
        self._udp = {}
        for scheme, src in self._shm.items():
            if src is not self.chosen and self._shm_retry.get(scheme) is None:
                src.close()
        self._shm = {}

    # --------------------------------------------------------------------------- poll
    def poll(self, now: float) -> list[TelemetrySample]:
        if self.chosen is not None:
            got = self.chosen.poll(now)
            self.arrival, self.arrival_clock = self.chosen.arrival, self.chosen.arrival_clock
            return got
        if not self._sockets and not self._shm:
            self.open()
        found: dict[str, list[TelemetrySample]] = {}
        for port, sock in list(self._sockets.items()):
            cands = self._udp.get(port, [])
            for _, cand in cands:
                cand.keepalive(now)
            stamped = bool(cands) and cands[0][1].arrival_clock == "kernel"
            for data, arrived in receive_stamped(sock, 4096, "auto", stamped):
                self._own.received += 1
                for scheme, cand in cands:
                    s = cand.feed(data)
                    if s is not None:
                        found.setdefault(scheme, []).append(s)
                        cand.arrival = arrived
        t = time.monotonic()
        for scheme, src in self._shm.items():
            retry = self._shm_retry.get(scheme)
            if retry is not None:  # not open yet
                if t < retry:
                    continue
                try:
                    src.open()
                except TelemetryError:
                    self._shm_retry[scheme] = t + RETRY_S
                    continue
                self._shm_retry[scheme] = None
            try:
                got = src.poll(now)
            except (TelemetryError, OSError, ValueError) as e:  # a mapping that went away: not this run's end
                log.debug("auto: %s: %s", scheme, e)
                continue
            if got:
                found.setdefault(scheme, []).extend(got)
        for scheme, samples in found.items():
            self._hits[scheme] = self._hits.get(scheme, 0) + len(samples)
            if self._hits[scheme] >= LOCK_AFTER:
                self._choose(scheme)
                if self.chosen is not None:
                    self.arrival, self.arrival_clock = self.chosen.arrival, self.chosen.arrival_clock
                return samples
        return []

    def _choose(self, scheme: str) -> None:
        """Settle on ``scheme``: close every other socket and mapping."""
        chosen: Source | None = None
        for port, cands in self._udp.items():
            for name, cand in cands:
                if name == scheme:
                    chosen, self.chosen_port = cand, port
        if chosen is None:
            chosen = self._shm[scheme]
        for port, sock in self._sockets.items():
            if port != self.chosen_port:
                sock.close()
        self._sockets = {}
        for name, src in self._shm.items():
            if src is not chosen and self._shm_retry.get(name) is None:
                src.close()
        self._shm = {}
        self._udp = {}
        chosen.quiet = False
        self.chosen = chosen
        self.chosen_url = chosen.url
        log.info("auto: %s on %s (%s)", self.game, self.where, self.chosen_url)
        for cb in self.on_detect:
            cb(self)
