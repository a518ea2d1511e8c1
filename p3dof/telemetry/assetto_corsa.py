"""Assetto Corsa: remote telemetry over UDP (``ac-udp://``) and shared memory (``ac-shm://``).

Layouts: ``docs/telemetry.md`` (from ``shared/reference/telemetry-and-hardware.md``): the UDP
handshake (``<iii``), its 408-byte response and the 328-byte ``RTCarInfo``; the shared-memory physics
page ``SPageFilePhysics`` and the graphics page status. All little-endian; sizes are asserted with
``struct.calcsize`` in the tests.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import time
from typing import Any

from p3dof.telemetry.base import Source, host_port, log, udp_socket
from p3dof.telemetry.sample import DEFAULT_SIGNS, AxisSigns, G, GameState, TelemetryError, TelemetrySample
from p3dof.telemetry.shm import SharedMemorySource

__all__ = [
    "AC_PORT",
    "ACCSharedMemorySource",
    "ACSharedMemorySource",
    "ACUdpSource",
    "decode_ac_carinfo",
    "decode_ac_handshake",
    "decode_ac_physics",
    "encode_ac_carinfo",
    "encode_ac_handshake",
]

# ------------------------------------------------------------------ Assetto Corsa UDP
AC_PORT = 9996
AC_HANDSHAKE, AC_SUBSCRIBE_UPDATE, AC_SUBSCRIBE_SPOT, AC_DISMISS = 0, 1, 2, 3
AC_CLIENT = struct.Struct("<iii")  # identifier, version, operationId
AC_HANDSHAKE_RESPONSE = struct.Struct("<100s100sii100s100s")  # 408 bytes
# RTCarInfo, 328 bytes
AC_CARINFO = struct.Struct("<c3xi3f6?2x3f4i5fif" + "56f" + "2f3f")


def ac_client_packet(operation: int, identifier: int = 1, version: int = 1) -> bytes:
    return AC_CLIENT.pack(identifier, version, operation)


def _utf16(b: bytes) -> str:
    s = b.decode("utf-16-le", errors="replace")
    return s.split("%")[0].split("\x00")[0]


def decode_ac_handshake(data: bytes) -> dict:
    """Handshake response (408 bytes) -> car, driver, identifier, version, track, config."""
    if len(data) != AC_HANDSHAKE_RESPONSE.size:
        raise TelemetryError("bad_size", f"AC handshake response is {len(data)} bytes, expected 408")
    car, driver, ident, ver, track, cfg = AC_HANDSHAKE_RESPONSE.unpack(data)
    return {
        "car": _utf16(car),
        "driver": _utf16(driver),
        "identifier": ident,
        "version": ver,
        "track": _utf16(track),
        "config": _utf16(cfg),
    }


def decode_ac_carinfo(data: bytes, t: float, signs: AxisSigns = DEFAULT_SIGNS) -> TelemetrySample:
    """RTCarInfo (328 bytes) -> sample. ``t`` is the receive time [s] (the packet has lap times
    only). AC's UDP stream has no angular velocity or orientation: those are zero."""
    if len(data) != AC_CARINFO.size:
        raise TelemetryError("bad_size", f"RTCarInfo is {len(data)} bytes, expected {AC_CARINFO.size}")
    v = AC_CARINFO.unpack(data)
    if v[0] != b"a":
        raise TelemetryError("bad_identifier", f"RTCarInfo identifier {v[0]!r}, expected b'a'")
    if v[1] != AC_CARINFO.size:
        raise TelemetryError("bad_size", f"RTCarInfo size field {v[1]}, expected {AC_CARINFO.size}")
    speed_ms = v[4]
    in_pit = v[9]
    acc_vert, acc_horiz, acc_front = v[11], v[12], v[13]
    return TelemetrySample(
        t=t,
        accel=(signs.longitudinal * acc_front * G, signs.lateral * acc_horiz * G, signs.vertical * acc_vert * G),
        speed=speed_ms,
        state=GameState.IN_PIT if in_pit else GameState.DRIVING,
    )


def encode_ac_carinfo(
    speed_ms: float = 0.0,
    acc_g: tuple[float, float, float] = (0.0, 0.0, 0.0),
    in_pit: bool = False,
    identifier: bytes = b"a",
    size: int | None = None,
) -> bytes:
    """Build an RTCarInfo packet (for tests and the fake server). ``acc_g`` = (vertical,
    horizontal, frontal) in g, in AC's field order."""
    vals: list[object] = [
        identifier,
        AC_CARINFO.size if size is None else size,
        speed_ms * 3.6,
        speed_ms * 2.23694,
        speed_ms,
    ]
    vals += [False, False, False, False, bool(in_pit), False]
    vals += list(acc_g)
    vals += [0, 0, 0, 0]
    vals += [0.0] * 5 + [2, 0.3] + [0.0] * 56 + [0.0, 0.0] + [0.0] * 3
    return AC_CARINFO.pack(*vals)


def encode_ac_handshake(
    car: str = "p3dof car", driver: str = "p3dof", track: str = "test track", config: str = ""
) -> bytes:
    """Build the 408-byte handshake response (tests, the fake server)."""

    def f(s: str) -> bytes:
        return s.encode("utf-16-le").ljust(100, b"\x00")[:100]

    return AC_HANDSHAKE_RESPONSE.pack(f(car), f(driver), 4242, 1, f(track), f(config))


# ------------------------------------------------------------ Assetto Corsa shared memory
AC_PHYSICS = struct.Struct("<i3f2i2f3f3f" + "36f" + "2f3ff5f2if" + "40x" + "3f" + "260x" + "3f")
AC_PHYSICS_FIELDS = {
    "packetId": 0,
    "speedKmh": 28,
    "velocity": 32,
    "accG": 44,
    "heading": 208,
    "pitch": 212,
    "roll": 216,
    "localAngularVel": 296,
    "localVelocity": 568,
}
AC_GRAPHICS = struct.Struct("<ii")  # packetId, status
AC_STATUS = {
    0: GameState.MENU,
    1: GameState.PAUSED,
    2: GameState.DRIVING,
    3: GameState.PAUSED,
}  # OFF, REPLAY, LIVE, PAUSE


def decode_ac_physics(page: bytes, t: float, status: int = 2, signs: AxisSigns = DEFAULT_SIGNS) -> TelemetrySample:
    """Physics page (first 580 bytes) -> sample. ``status`` comes from the graphics page (AC_LIVE = 2).

    ``accG`` is in g, ordered (x, y, z) in AC's car frame x right, y up, z forward, a left-handed
    frame; ``localAngularVel`` [rad/s] is in the same frame, its rotations following that frame's
    own (left-hand) rule, so + about y is a turn to the right. Evidence (Kunos' documents state no
    axes): a recording of 123 841 ACC samples (ardiz89/ACCoach,
    ``docs/ricerca-ingegnere-2026-11-15/5-canali-e-cecita.md``, section C3) finds
    ``localAngularVel[1]`` of the same sign as ``accG[0]`` in 99.9 % of the cornering samples, with
    slope 0.996 against 9.81 ``accG[0]`` / speed: both are + in a right turn. ISO (forward, left,
    up) is the mirror image: vectors (z, -x, y), axial vectors (rates) with the mirror's flip: roll
    rate -z, pitch rate +x, yaw rate -y. So lateral and yaw agree (a left turn: both + in ISO).

    ``signs`` flips axes of the frame, a setting for games or versions that disagree: vectors get
    one sign per axis, the rates those of a rotation vector under the same flips (roll: lateral x
    vertical, pitch: longitudinal x vertical, yaw: longitudinal x lateral), so a flipped lateral
    axis flips the yaw rate with it. AC's pitch/roll angles map to the platform signs (nose down,
    right side down positive).
    """
    if len(page) < AC_PHYSICS.size:
        raise TelemetryError("bad_size", f"AC physics page is {len(page)} bytes, need >= {AC_PHYSICS.size}")
    off = AC_PHYSICS_FIELDS
    gx, gy, gz = struct.unpack_from("<3f", page, off["accG"])
    wx, wy, wz = struct.unpack_from("<3f", page, off["localAngularVel"])
    heading, pitch, roll = struct.unpack_from("<3f", page, off["heading"])
    (speed_kmh,) = struct.unpack_from("<f", page, off["speedKmh"])
    gear, rpm = struct.unpack_from("<ii", page, 16)  # AC: 0 reverse, 1 neutral, 2 first ...
    susp = struct.unpack_from("<4f", page, 184)  # suspensionTravel [m], FL FR RL RR
    s = signs
    return TelemetrySample(
        t=t,
        accel=(s.longitudinal * gz * G, -s.lateral * gx * G, s.vertical * gy * G),
        angular_velocity=(
            -s.lateral * s.vertical * wz,
            s.longitudinal * s.vertical * wx,
            -s.longitudinal * s.lateral * wy,
        ),
        orientation=(roll, -pitch, heading),
        speed=speed_kmh / 3.6,
        state=AC_STATUS.get(int(status), GameState.MENU),
        rpm=float(rpm) if 0 <= rpm <= 30000 else None,
        gear=gear - 1 if 0 <= gear <= 13 else None,
        suspension=susp if all(math.isfinite(x) and abs(x) < 1.0 for x in susp) else None,
    )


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
        port: int = AC_PORT,
        timeout: float = 2.0,
        max_backoff: float = 5.0,
        signs: AxisSigns | None = None,
        url: str = "",
    ) -> None:
        super().__init__()
        self.addr = (host, port or AC_PORT)
        self.url = url or f"ac-udp://{host}:{port}"
        self.timeout = timeout
        self.max_backoff = max_backoff
        self.signs = signs if signs is not None else AxisSigns()
        self.sock: socket.socket | None = None
        self.session: dict | None = None
        self.handshakes = 0
        self._last_rx = 0.0
        self._next_try = 0.0
        self._backoff = 0.5
        self._t0 = time.monotonic()

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> ACUdpSource:
        from urllib.parse import urlparse

        host, port = host_port(urlparse(url).netloc, AC_PORT)
        if not host:
            raise ValueError("ac-udp:// needs the game's host, e.g. ac-udp://127.0.0.1:9996")
        return cls(host, port, url=url, **kw)

    @property
    def description(self) -> str:
        return f"Assetto Corsa on {self.addr[0]}:{self.addr[1]} (UDP remote telemetry)"

    def open(self) -> None:
        self.sock = udp_socket(self.addr[0], self.addr[1], bind=False, what=self.description)
        self._t0 = time.monotonic()
        self._last_rx = self._t0  # "no data for N s" counts from now, not from boot
        self._handshake(wait=min(self.timeout, 1.0))

    def _handshake(self, wait: float) -> bool:
        assert self.sock is not None
        self.handshakes += 1
        try:
            self.sock.sendto(ac_client_packet(AC_HANDSHAKE), self.addr)
        except OSError as e:  # no route, bad address: try again later (counted in handshakes)
            log.info("%s: handshake not sent: %s", self.url, e)
            return False
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                time.sleep(0.005)
                continue
            except OSError:  # connection refused (no game there yet) and the like
                break
            if len(data) == AC_HANDSHAKE_RESPONSE.size:
                try:
                    self.session = decode_ac_handshake(data)
                except TelemetryError as e:
                    self._reject(e.reason, str(e))
                    continue
                with contextlib.suppress(OSError):
                    self.sock.sendto(ac_client_packet(AC_SUBSCRIBE_UPDATE), self.addr)
                self._last_rx = time.monotonic()
                self._backoff = 0.5
                log.info("%s: connected to %s", self.url, self.session)
                return True
        return False

    def close(self) -> None:
        if self.sock is not None:
            with contextlib.suppress(OSError):
                self.sock.sendto(ac_client_packet(AC_DISMISS), self.addr)
            self.sock.close()
            self.sock = None

    def poll(self, now: float) -> list[TelemetrySample]:
        if self.sock is None:
            self.open()
        out = []
        mono = time.monotonic()
        assert self.sock is not None
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable while the game is not running
                break
            self._last_rx = time.monotonic()
            if len(data) == AC_HANDSHAKE_RESPONSE.size:
                continue  # a late handshake answer
            ok = self._ingest(decode_ac_carinfo, data, self._last_rx - self._t0, self.signs)
            if ok is not None:
                out.append(ok)
        if mono - self._last_rx > self.timeout and mono >= self._next_try:
            # before the first connection the pipeline's "waiting for ..." notice speaks for it
            (log.warning if self.session is not None else log.debug)(
                "%s: no data for %.1f s, handshaking again", self.url, mono - self._last_rx
            )
            if not self._handshake(wait=0.0):
                self._next_try = mono + self._backoff
                self._backoff = min(self.max_backoff, self._backoff * 2)
        return out


class ACSharedMemorySource(SharedMemorySource):
    """Assetto Corsa shared memory (``Local\\acpmf_physics`` and ``Local\\acpmf_graphics``): a new
    sample whenever the physics page's ``packetId`` changes; the graphics page's status (off,
    replay, live, pause) sets the state."""

    game = "Assetto Corsa"
    url = "ac-shm://"
    mappings = {"Local\\acpmf_physics": 2048, "Local\\acpmf_graphics": 2048}
    elsewhere = "ac-udp://HOST:9996"

    def __init__(self, url: str = "", views: Any = None, directory: str | None = None) -> None:
        super().__init__(url, views, directory)
        self._last_packet: int | None = None

    def read(self, now: float) -> list[TelemetrySample]:
        page = self.view("Local\\acpmf_physics", 0, AC_PHYSICS.size)
        packet = int.from_bytes(page[:4], "little", signed=True)
        if packet == self._last_packet:
            return []
        self._last_packet = packet
        status = int.from_bytes(self.view("Local\\acpmf_graphics", 4, 4), "little", signed=True)
        ok = self._ingest(decode_ac_physics, page, self.clock(), status)
        return [ok] if ok else []


class ACCSharedMemorySource(ACSharedMemorySource):
    """Assetto Corsa Competizione: the same two pages and names as Assetto Corsa. ACC's
    ``SPageFilePhysics`` keeps AC's layout for every field read here (``accG`` at 44, heading /
    pitch / roll at 208, ``localAngularVel`` at 296; Kunos' "ACC Shared Memory Documentation"
    lists the AC fields it no longer fills as "not used" in place), and its graphics ``status``
    (ACC_OFF, ACC_REPLAY, ACC_LIVE, ACC_PAUSE) is AC's. ACC has no UDP motion output."""

    game = "Assetto Corsa Competizione"
    url = "acc-shm://"
    elsewhere = ""
