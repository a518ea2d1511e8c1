"""``p3dof fake-game NAME``: stream the bundled session in a game's own UDP format, so anyone can try
``p3dof run --source ...`` without the game.

Each fake is the inverse of the source's decoder, written from the same published layout (the
tests decode what the fakes send): Forza Data Out (Sled), OutSim (LFS/BeamNG), F1 23/24/25 motion
packets and EA SPORTS WRC's ``wrc`` structure (the car integrated from the session's accelerations
and rates into world velocity and direction vectors, which the decoder differentiates back), and
the generic layout. Assetto Corsa
answers a handshake first and has its own server (:class:`p3dof.telemetry.fake_ac.FakeACServer`).
"""

from __future__ import annotations

import functools
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

from p3dof.exceptions import InvalidInputError
from p3dof.telemetry.base import log
from p3dof.telemetry.fake_ac import FakeUdpGame
from p3dof.telemetry.generic import encode_generic, parse_layout
from p3dof.telemetry.replay import SAMPLE_PATH, read_recording
from p3dof.telemetry.sample import G, GameState, TelemetrySample

__all__ = ["FAKE_GAMES", "FakeGame", "FakeUdpSender"]


def _forza(s: TelemetrySample) -> bytes:
    from p3dof.telemetry.forza import encode_forza

    ax, ay, az = s.accel
    wx, wy, wz = s.angular_velocity
    roll, pitch, yaw = s.orientation
    # ISO (x fwd, y left, z up) -> Forza (X right, Y up, Z forward; left-handed): the decoder's inverse
    return encode_forza(
        ts_ms=round(s.t * 1000),
        accel_xyz=(-ay, az, ax),
        velocity_xyz=(0.0, 0.0, s.speed),
        angvel_xyz=(wy, -wz, -wx),
        ypr=(yaw, pitch, roll),
        race_on=s.state == GameState.DRIVING,
    )


def _outsim(s: TelemetrySample) -> bytes:
    from p3dof.telemetry.outsim import encode_outsim

    h = s.orientation[2]
    fwd = (-math.sin(h), math.cos(h))  # car forward and left in (east, north), as the decoder has them
    left = (-math.cos(h), -math.sin(h))

    def world(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return (v[0] * fwd[0] + v[1] * left[0], v[0] * fwd[1] + v[1] * left[1], v[2])

    return encode_outsim(
        time_ms=round(s.t * 1000),
        angvel=world(s.angular_velocity),
        hpr=(h, -s.orientation[1], s.orientation[0]),
        accel=world(s.accel),
        vel=(s.speed * fwd[0], s.speed * fwd[1], 0.0),
    )


class _WorldCar:
    """Integrates a vehicle from ISO samples (acceleration and rates in car axes) into its world
    motion: ``R`` (columns forward, left, up) and velocity ``v`` / position ``p`` in a right-handed
    (east, north, up) world; the games' fakes turn that into their own frames."""

    def __init__(self) -> None:
        import numpy as np

        self.np = np
        self.R = np.eye(3)[:, [1, 0, 2]] * np.array([1.0, -1.0, 1.0])  # f = north, l = west, u = up
        self.v = np.zeros(3)
        self.p = np.zeros(3)
        self.t: float | None = None
        self._clock: float | None = None

    def step(self, s: TelemetrySample) -> None:
        np = self.np
        if self.t is not None and 0 < s.t - self.t < 0.5:
            dt = s.t - self.t
            w = np.asarray(s.angular_velocity, float) * dt
            th = float(np.linalg.norm(w))
            if th > 0:
                k = w / th
                K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                self.R = self.R @ (np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K)
            self.v = self.v + self.R @ np.asarray(s.accel, float) * dt
            self.p = self.p + self.v * dt
        self.t = s.t

    def sim_clock(self, s: TelemetrySample) -> float:
        """The simulator's clock: the sample time while driving, stopped while paused (the flight
        sims' decoders read a stopped clock as a pause)."""
        if s.state == GameState.DRIVING or self._clock is None:
            self._clock = s.t
        return self._clock

    def ego(self, x: object) -> tuple[float, float, float]:
        """A physical (east, north, up) vector in the EGO games' world (X east, Y up, Z north)."""
        a = self.np.asarray(x, float)
        return (float(a[0]), float(a[2]), float(a[1]))

    def aviation(self) -> tuple[float, float, float, tuple[float, float, float]]:
        """(heading, pitch, bank) [rad] and the velocity (north, east, down) [m/s]."""
        np = self.np
        to_ned = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        Rb = to_ned @ self.R @ np.diag([1.0, -1.0, -1.0])  # aviation body (fwd, right, down) -> NED
        theta = -math.asin(max(-1.0, min(1.0, float(Rb[2, 0]))))
        psi = math.atan2(float(Rb[1, 0]), float(Rb[0, 0])) % (2 * math.pi)
        phi = math.atan2(float(Rb[2, 1]), float(Rb[2, 2]))
        v = to_ned @ self.v
        return psi, theta, phi, (float(v[0]), float(v[1]), float(v[2]))


class _F1Car(_WorldCar):
    """F1 motion packets: velocity and forward/right vectors in a Y-up world (X east, Y up, Z north)."""

    def __init__(self, fmt: int = 2024) -> None:
        super().__init__()
        self.fmt = fmt

    def __call__(self, s: TelemetrySample) -> bytes:
        from p3dof.telemetry.f1 import encode_f1_motion

        self.step(s)
        f, left = self.R[:, 0], self.R[:, 1]
        return encode_f1_motion(
            self.fmt,
            s.t,
            self.ego(self.p),
            self.ego(self.v),
            self.ego(f),
            self.ego(-left),
            (s.accel[1] / G, s.accel[0] / G, s.accel[2] / G),
            (s.orientation[2], s.orientation[1], s.orientation[0]),
        )


class _CodemastersCar(_WorldCar):
    """DiRT extradata=3 packets: the same world vectors as F1, as 66 floats."""

    def __call__(self, s: TelemetrySample) -> bytes:
        from p3dof.telemetry.codemasters import encode_codemasters

        self.step(s)
        f, left = self.R[:, 0], self.R[:, 1]
        pits = 2.0 if s.state == GameState.IN_PIT else 0.0
        return encode_codemasters(s.t, self.ego(self.v), self.ego(-left), self.ego(f), self.ego(self.p), pits)


class _EAWrcCar(_WorldCar):
    """EA WRC ``wrc`` session_update packets: world vectors in X left (west), Y up, Z forward (north)."""

    def __init__(self) -> None:
        super().__init__()
        self.n = 0

    def __call__(self, s: TelemetrySample) -> bytes:
        from p3dof.telemetry.eawrc import encode_eawrc

        self.step(s)

        def w(v: object) -> tuple[float, float, float]:  # (east, north, up) -> (west, up, north)
            a = self.np.asarray(v, float)
            return (float(-a[0]), float(a[2]), float(a[1]))

        self.n += 1
        return encode_eawrc(s.t, w(self.v), w(self.R[:, 0]), w(self.R[:, 1]), position=w(self.p), frame=self.n)


class _XPlane(_WorldCar):
    """X-Plane DATA rows of the integrated vehicle: by default the usual motion set 3, 4
    (g-loads), 16, 17 and 1 (times); ``rows`` picks others, e.g. ``(1, 3, 16, 17, 21)``; row 16 in
    X-Plane 11's layout (Q, P, R rad/s), or X-Plane 12's (P, Q, R deg/s) with ``xp12``."""

    USUAL = (1, 3, 4, 16, 17)

    def __init__(self, rows: tuple[int, ...] = USUAL, xp12: bool = False) -> None:
        super().__init__()
        self.rows = rows
        self.xp12 = xp12

    def __call__(self, s: TelemetrySample) -> bytes:
        from p3dof.telemetry.xplane import KT, encode_xplane, gloads_of

        self.step(s)
        psi, theta, phi, (vn, ve, vd) = self.aviation()
        wx, wy, wz = s.angular_velocity
        t = self.sim_clock(s)
        normal, axial, side = gloads_of(s.accel, theta, phi)
        every = {
            1: (0.0, t, t),
            3: (0.0, 0.0, s.speed / KT),
            4: (s.speed / 340.0, 0.0, -vd * 196.85, 0.0, normal, axial, side),
            16: tuple(map(math.degrees, (wx, -wy, -wz))) if self.xp12 else (-wy, wx, -wz),  # P, Q, R / Q, P, R
            17: (math.degrees(theta), math.degrees(phi), math.degrees(psi), math.degrees(psi)),
            21: (float(self.p[0]), float(self.p[2]), float(-self.p[1]), ve, -vd, -vn),
        }
        return encode_xplane({r: every[r] for r in self.rows})


class _Dcs(_WorldCar):
    """The exporter script's datagrams for the integrated vehicle (positions as latitude/longitude)."""

    LAT0, LON0, ALT0 = 41.9, 41.8, 1500.0

    def __call__(self, s: TelemetrySample) -> bytes:
        from p3dof.telemetry.dcs import EARTH_RADIUS, encode_dcs

        self.step(s)
        if s.state == GameState.MENU:
            return b"p3dof-dcs 1 menu"
        psi, theta, phi, _v = self.aviation()
        lat = self.LAT0 + math.degrees(float(self.p[1]) / EARTH_RADIUS)
        lon = self.LON0 + math.degrees(float(self.p[0]) / (EARTH_RADIUS * math.cos(math.radians(lat))))
        t = self.sim_clock(s)
        return encode_dcs(t, lat, lon, self.ALT0 + float(self.p[2]), psi, theta, phi, s.speed)


class _PCars2:
    """pCARS2 telemetry packets (the patch-5 559-byte layout unless ``size`` says 538), and a
    game-state packet every 20 packets and on each change."""

    STATE = {GameState.DRIVING: 2, GameState.PAUSED: 3, GameState.MENU: 1, GameState.IN_PIT: 2}

    def __init__(self, size: int = 559) -> None:
        self.n = 0
        self.size = size
        self.last: GameState | None = None

    def __call__(self, s: TelemetrySample) -> list[bytes]:
        from p3dof.telemetry.pcars2 import encode_pcars2_state, encode_pcars2_telemetry, iso_to_pcars2

        acc, w, ori = iso_to_pcars2(s)
        out = []
        if self.n % 20 == 0 or s.state != self.last:
            out.append(encode_pcars2_state(self.STATE[s.state], self.n))
        self.last = s.state
        out.append(encode_pcars2_telemetry(acc, w, ori, s.speed, self.n, size=self.size))
        self.n += 1
        return out


@dataclass(frozen=True)
class FakeGame:
    """One fake: the source URL scheme it feeds, its default port and ``encoder``, which makes a
    fresh encoder (sample -> datagram(s)) for each sender (the world-frame games keep state)."""

    name: str
    scheme: str
    port: int
    encoder: Callable[[], Callable[[TelemetrySample], bytes | list[bytes]]]
    what: str


DEFAULT_GENERIC = "fields=t,ax,ay,az,wx,wy,wz,roll,pitch,yaw,speed,state"
_DEFAULT_LAYOUT = parse_layout(DEFAULT_GENERIC)  # parsed once

FAKE_GAMES: dict[str, FakeGame] = {
    "forza": FakeGame("forza", "forza", 5300, lambda: _forza, "Forza Data Out (Sled, 232 B)"),
    "outsim": FakeGame("outsim", "outsim", 4123, lambda: _outsim, "LFS / BeamNG OutSim (64 B)"),
    "f1": FakeGame("f1", "f1", 20777, _F1Car, "EA F1 24 motion packets (1349 B)"),
    "pcars2": FakeGame(
        "pcars2", "pcars2", 5606, _PCars2, "Project CARS 2 / AMS2 telemetry (patch 5, 559 B) + game state"
    ),
    "codemasters": FakeGame("codemasters", "codemasters", 20777, _CodemastersCar, "DiRT extradata=3 (264 B)"),
    "eawrc": FakeGame("eawrc", "eawrc", 20777, _EAWrcCar, "EA SPORTS WRC 'wrc' session_update (237 B)"),
    "xplane": FakeGame("xplane", "xplane", 49000, _XPlane, "X-Plane DATA rows 1, 3, 4, 16, 17 (the usual motion set)"),
    "dcs": FakeGame("dcs", "dcs", 7788, _Dcs, "DCS World p3dof_export.lua datagrams"),
    "generic-udp": FakeGame(
        "generic-udp",
        "generic-udp",
        4444,
        lambda: functools.partial(encode_generic, _DEFAULT_LAYOUT),
        "generic UDP text",
    ),
}
"""The UDP fakes by name (``ac`` is :class:`~p3dof.telemetry.fake_ac.FakeACServer`)."""


class FakeUdpSender(FakeUdpGame):
    """Sends the bundled session (or ``samples``) in ``game``'s format to ``host:port`` at ``rate``
    Hz on a thread, looping; ``garbage_every`` sends a malformed datagram every N packets.

    Args:
        game: A :data:`FAKE_GAMES` name.
        layout: For ``generic-udp``: the URL query of the layout to send (default every field).
    """

    def __init__(
        self,
        game: str,
        host: str = "127.0.0.1",
        port: int | None = None,
        rate: float = 100.0,
        samples: list[TelemetrySample] | None = None,
        garbage_every: int = 0,
        layout: str | None = None,
    ) -> None:
        if game not in FAKE_GAMES:
            raise InvalidInputError("game", game, f"no fake for it; fakes: ac, {', '.join(FAKE_GAMES)}")
        if not (math.isfinite(rate) and 1 <= rate <= 2000):
            raise InvalidInputError("rate", rate, "must be in [1, 2000] Hz")
        self.game = FAKE_GAMES[game]
        self.layout = layout
        if game == "generic-udp" and layout is not None:
            self._encode: Callable[[TelemetrySample], bytes | list[bytes]] = functools.partial(
                encode_generic, parse_layout(layout)
            )
        else:
            self._encode = self.game.encoder()  # one per sender: the world-frame games keep state
        self.host = host
        self.port = self.game.port if port is None else port
        if not (isinstance(self.port, int) and 1 <= self.port <= 65535):
            raise InvalidInputError("port", self.port, "must be in 1..65535 (the port the game's receiver listens on)")
        try:  # where to: resolved once, the socket of that family (an IPv6 host needs an IPv6 socket)
            family, _, _, _, addr = socket.getaddrinfo(host, self.port, type=socket.SOCK_DGRAM)[0]
            self._addr: tuple[str, int] | tuple[str, int, int, int] = addr  # type: ignore[assignment]
        except (OSError, UnicodeError) as e:
            raise InvalidInputError("host", host, f"cannot resolve it: {e}") from None
        self.rate = rate
        self.samples = samples if samples is not None else read_recording(SAMPLE_PATH)[0]
        self.garbage_every = garbage_every
        self.sent = 0
        self.send_errors = 0
        """Packets the system refused to send (no route, unreachable; the first is logged)."""
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        super().__init__(f"fake-{game}")

    @property
    def url(self) -> str:
        """The ``--source`` URL that listens for this sender."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        base = f"{self.game.scheme}://{host}:{self.port}"
        if self.game.name == "generic-udp":
            base += "?" + (self.layout or DEFAULT_GENERIC)
        return base

    def _work(self) -> None:
        next_t = time.monotonic()
        i = 0
        t0 = self.samples[0].t
        span = self.samples[-1].t - t0 + 1.0 / self.rate
        while not self._stop.is_set():
            s = self.samples[i % len(self.samples)]
            lap = i // len(self.samples)
            s = TelemetrySample(s.t + lap * span, s.accel, s.angular_velocity, s.orientation, s.speed, s.state)
            try:
                packets = self._encode(s)
                for packet in packets if isinstance(packets, list) else [packets]:
                    self.sock.sendto(packet, self._addr)
                if self.garbage_every and (i + 1) % self.garbage_every == 0:
                    self.sock.sendto(b"\x00garbage\xff", self._addr)
                self.sent += 1
            except ConnectionRefusedError:
                self.sent += 1  # nobody listening yet (ICMP port unreachable): it left; keep sending, like a game
            except OSError as e:  # no route, network unreachable: not sent, counted, said once
                if not self.send_errors:
                    log.warning(
                        "fake %s: cannot send to %s:%d: %s", self.game.name, self.host, self.port, e.strerror or e
                    )
                self.send_errors += 1
            i += 1
            next_t = self._pace(next_t, self.rate)
