"""Telemetry sources, opened by URL, all yielding :class:`TelemetrySample`.

=====================  =====================================================================
``sample``             the bundled 50 s synthetic driving session (replay)
``file://PATH``        replay of a recording (CSV, optionally .gz; see ``docs/telemetry.md``)
``ac-udp://HOST:9996`` Assetto Corsa remote telemetry (UDP client: handshake, subscribe, dismiss)
``ac-shm://``          Assetto Corsa shared memory (Windows only)
``forza://[HOST]:PORT`` Forza Data Out listener (Sled / Dash / FH4-5), default port 5300
``outsim://[HOST]:PORT`` LFS / BeamNG OutSim listener, default port 4123
=====================  =====================================================================

A source is polled: ``poll(now)`` returns the samples that arrived (live) or are due at session
time ``now`` [s] (replay). Malformed packets and invalid samples are rejected and counted in
``stats.rejected`` by reason; nothing non-finite is returned.
"""

from __future__ import annotations

import contextlib
import csv
import gzip
import io
import logging
import socket
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

from . import decoders as dec
from .sample import CSV_COLUMNS, GameState, TelemetryError, TelemetrySample, validate

log = logging.getLogger("p3dof.telemetry")

SAMPLE_PATH = Path(__file__).resolve().parent.parent / "data" / "sample_lap.csv.gz"
SCHEMES = ("sample", "file://", "ac-udp://", "ac-shm://", "forza://", "outsim://")

__all__ = [
    "SAMPLE_PATH",
    "ACSharedMemorySource",
    "ACUdpSource",
    "ForzaSource",
    "OutSimSource",
    "ReplaySource",
    "Source",
    "SourceStats",
    "open_source",
    "read_recording",
    "write_recording",
]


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
    """Base class: validation and counting around a backend's raw samples."""

    url: str = ""
    replay: bool = False

    def __init__(self) -> None:
        self.stats = SourceStats()
        self._last_t: float | None = None

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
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
            log.warning("%s: rejected sample (%s) %s [%d so far]", self.url, reason, detail, n)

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


# --------------------------------------------------------------------------- replay
def _open_text(path: Path):
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8")
    return open(path, encoding="utf-8")


def read_recording(path: str | Path) -> tuple[list[TelemetrySample], Counter]:
    """Read a recording; rows that do not parse are skipped and counted by reason.

    Raises:
        TelemetryError: The file lacks a column (``missing_column``, named in the message).
    """
    path = Path(path)
    if not path.exists():
        raise TelemetryError("missing_file", f"no such recording: {path}")
    rejected: Counter = Counter()
    out = []
    with _open_text(path) as f:
        lines = (ln for ln in f if not ln.startswith("#"))
        reader = csv.DictReader(lines)
        cols = reader.fieldnames or []
        for c in CSV_COLUMNS:
            if c not in cols:
                raise TelemetryError(
                    "missing_column", f"{path}: column {c!r} missing; the header must have {', '.join(CSV_COLUMNS)}"
                )
        for row in reader:
            try:
                v = [float(row[c]) for c in CSV_COLUMNS]
                state = GameState(int(v[11]))
            except (TypeError, ValueError):
                rejected["malformed_row"] += 1
                continue
            out.append(TelemetrySample(v[0], tuple(v[1:4]), tuple(v[4:7]), tuple(v[7:10]), v[10], state))
    return out, rejected


def write_recording(path: str | Path, samples, comment: str = "") -> int:
    """Write samples as a recording CSV (``.gz`` compresses). Returns the number of rows."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gz":
        f = io.TextIOWrapper(gzip.GzipFile(path, "wb", mtime=0), encoding="utf-8", newline="")
    else:
        f = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 - closed by the with below
    n = 0
    with f:
        f.write("# p3dof telemetry recording v1. Car axes ISO 8855: x forward, y left, z up.\n")
        f.write("# accel: car acceleration without gravity; w: roll/pitch/yaw rates; roll>0 right side down,\n")
        f.write("# pitch>0 nose down. state: 0 driving, 1 paused, 2 in pit, 3 menu.\n")
        if comment:
            for line in comment.splitlines():
                f.write(f"# {line}\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for s in samples:
            w.writerow([f"{x:.6g}" for x in s.as_row()[:-1]] + [int(s.state)])
            n += 1
    return n


class ReplaySource(Source):
    """Replays a list of samples; ``poll(now)`` returns those with ``t - t0 <= now``."""

    replay = True

    def __init__(self, samples: list[TelemetrySample], url: str = "replay", pre_rejected: Counter | None = None):
        super().__init__()
        self.url = url
        self._samples = samples
        self._i = 0
        self._t0 = samples[0].t if samples else 0.0
        if pre_rejected:
            self.stats.rejected.update(pre_rejected)
            self.stats.received += sum(pre_rejected.values())

    @property
    def duration(self) -> float:
        return (self._samples[-1].t - self._t0) if self._samples else 0.0

    @property
    def exhausted(self) -> bool:
        return self._i >= len(self._samples)

    def poll(self, now: float) -> list[TelemetrySample]:
        out = []
        while self._i < len(self._samples) and self._samples[self._i].t - self._t0 <= now + 1e-9:
            s = self._accept(self._samples[self._i])
            self._i += 1
            if s is not None:
                out.append(s)
        return out


# ------------------------------------------------------------------------ UDP servers
class _UdpListener(Source):
    default_port = 0

    def __init__(self, host: str, port: int, url: str) -> None:
        super().__init__()
        self.host = host or "0.0.0.0"
        self.port = port or self.default_port
        self.url = url
        self.sock: socket.socket | None = None
        self._t0 = time.monotonic()

    def open(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((self.host, self.port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def decode(self, data: bytes) -> TelemetrySample:
        raise NotImplementedError

    def poll(self, now: float) -> list[TelemetrySample]:
        if self.sock is None:
            self.open()
        out = []
        while True:
            try:
                data = self.sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                break
            try:
                s = self.decode(data)
            except TelemetryError as e:
                self.stats.received += 1
                self._reject(e.reason, str(e))
                continue
            s = self._accept(s, restart_gap=1.0)
            if s is not None:
                out.append(s)
        return out


class ForzaSource(_UdpListener):
    default_port = 5300

    def decode(self, data: bytes) -> TelemetrySample:
        return dec.decode_forza(data)


class OutSimSource(_UdpListener):
    default_port = 4123

    def decode(self, data: bytes) -> TelemetrySample:
        return dec.decode_outsim(data)


# ----------------------------------------------------------------- Assetto Corsa UDP
class ACUdpSource(Source):
    """Assetto Corsa remote telemetry client.

    Sends HANDSHAKE, waits for the 408-byte response, sends SUBSCRIBE_UPDATE and then receives one
    RTCarInfo per physics step. If nothing arrives for ``timeout`` [s] it handshakes again (with
    backoff up to ``max_backoff``). ``close()`` sends DISMISS.
    """

    def __init__(
        self,
        host: str,
        port: int = dec.AC_PORT,
        timeout: float = 2.0,
        max_backoff: float = 5.0,
        signs: dec.AxisSigns | None = None,
        url: str = "",
    ) -> None:
        super().__init__()
        self.addr = (host, port or dec.AC_PORT)
        self.url = url or f"ac-udp://{host}:{port}"
        self.timeout = timeout
        self.max_backoff = max_backoff
        self.signs = signs if signs is not None else dec.AxisSigns()
        self.sock: socket.socket | None = None
        self.session: dict | None = None
        self.handshakes = 0
        self._last_rx = 0.0
        self._next_try = 0.0
        self._backoff = 0.5
        self._t0 = time.monotonic()

    def open(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self._t0 = time.monotonic()
        self._handshake(wait=min(self.timeout, 1.0))

    def _handshake(self, wait: float) -> bool:
        assert self.sock is not None
        self.handshakes += 1
        self.sock.sendto(dec.ac_client_packet(dec.AC_HANDSHAKE), self.addr)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                time.sleep(0.005)
                continue
            except ConnectionRefusedError:
                break
            if len(data) == dec.AC_HANDSHAKE_RESPONSE.size:
                try:
                    self.session = dec.decode_ac_handshake(data)
                except TelemetryError as e:
                    self._reject(e.reason, str(e))
                    continue
                self.sock.sendto(dec.ac_client_packet(dec.AC_SUBSCRIBE_UPDATE), self.addr)
                self._last_rx = time.monotonic()
                self._backoff = 0.5
                log.info("%s: connected to %s", self.url, self.session)
                return True
        return False

    def close(self) -> None:
        if self.sock is not None:
            with contextlib.suppress(OSError):
                self.sock.sendto(dec.ac_client_packet(dec.AC_DISMISS), self.addr)
            self.sock.close()
            self.sock = None

    def poll(self, now: float) -> list[TelemetrySample]:
        if self.sock is None:
            self.open()
        out = []
        mono = time.monotonic()
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break
            self._last_rx = time.monotonic()
            if len(data) == dec.AC_HANDSHAKE_RESPONSE.size:
                continue  # a late handshake answer
            try:
                s = dec.decode_ac_carinfo(data, self._last_rx - self._t0, self.signs)
            except TelemetryError as e:
                self.stats.received += 1
                self._reject(e.reason, str(e))
                continue
            s = self._accept(s)
            if s is not None:
                out.append(s)
        if mono - self._last_rx > self.timeout and mono >= self._next_try:
            log.warning("%s: no data for %.1f s, handshaking again", self.url, mono - self._last_rx)
            if not self._handshake(wait=0.0):
                self._next_try = mono + self._backoff
                self._backoff = min(self.max_backoff, self._backoff * 2)
        return out


class ACSharedMemorySource(Source):
    """Assetto Corsa shared memory (``Local\\acpmf_physics`` and ``Local\\acpmf_graphics``)."""

    url = "ac-shm://"

    def __init__(self) -> None:
        super().__init__()
        self._phys = self._graph = None
        self._last_packet = None
        self._t0 = time.monotonic()

    def open(self) -> None:
        if sys.platform != "win32":
            raise TelemetryError(
                "unsupported_platform",
                "ac-shm:// reads Windows named shared memory and works only on Windows next to the game; "
                "elsewhere use ac-udp://HOST:9996",
            )
        import mmap  # pragma: no cover - Windows only

        self._phys = mmap.mmap(-1, 2048, tagname="Local\\acpmf_physics")  # pragma: no cover
        self._graph = mmap.mmap(-1, 2048, tagname="Local\\acpmf_graphics")  # pragma: no cover

    def close(self) -> None:
        for m in (self._phys, self._graph):
            if m is not None:  # pragma: no cover
                m.close()
        self._phys = self._graph = None

    def poll(self, now: float) -> list[TelemetrySample]:  # pragma: no cover - Windows only
        if self._phys is None:
            self.open()
        page = bytes(self._phys[: dec.AC_PHYSICS.size])
        packet = int.from_bytes(page[:4], "little", signed=True)
        if packet == self._last_packet:
            return []
        self._last_packet = packet
        status = int.from_bytes(bytes(self._graph[4:8]), "little", signed=True)
        try:
            s = dec.decode_ac_physics(page, time.monotonic() - self._t0, status)
        except TelemetryError as e:
            self._reject(e.reason, str(e))
            return []
        s = self._accept(s)
        return [s] if s else []


def _host_port(netloc: str, default: int) -> tuple[str, int]:
    host, _, port = netloc.rpartition(":") if ":" in netloc else (netloc, "", "")
    try:
        return host, int(port) if port else default
    except ValueError:
        raise ValueError(f"bad port in {netloc!r}") from None


def open_source(url: str, **kw) -> Source:
    """Create a source from its URL (see the module docstring). The source is not opened yet.

    Raises:
        ValueError: Unknown scheme (the message lists the supported ones).
        TelemetryError: A recording that is missing or lacks a column.
    """
    if url == "sample":
        samples, rej = read_recording(SAMPLE_PATH)
        return ReplaySource(samples, "sample", rej)
    p = urlparse(url)
    if p.scheme == "file":
        path = (p.netloc + p.path) if p.netloc else p.path
        samples, rej = read_recording(path)
        if not samples:
            raise TelemetryError("empty_recording", f"{path}: no valid rows")
        return ReplaySource(samples, url, rej)
    if p.scheme == "ac-udp":
        host, port = _host_port(p.netloc, dec.AC_PORT)
        if not host:
            raise ValueError("ac-udp:// needs the game's host, e.g. ac-udp://127.0.0.1:9996")
        return ACUdpSource(host, port, url=url, **kw)
    if p.scheme == "ac-shm":
        return ACSharedMemorySource()
    if p.scheme == "forza":
        host, port = _host_port(p.netloc, ForzaSource.default_port)
        return ForzaSource(host, port, url)
    if p.scheme == "outsim":
        host, port = _host_port(p.netloc, OutSimSource.default_port)
        return OutSimSource(host, port, url)
    raise ValueError(f"unknown telemetry source {url!r}; supported: {', '.join(SCHEMES)}")
