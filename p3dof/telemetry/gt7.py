"""Gran Turismo 7 "Simulator Interface" over UDP (``gt7://[CONSOLE]``): PlayStation 4 / 5.

The console streams nothing until it is asked: a one-byte heartbeat ``A`` sent to its UDP port
33739 makes it send one packet per frame (60 Hz) back to the sender's port 33740, for a while;
p3dof repeats the heartbeat every :data:`HEARTBEAT_S` (Nenkai/PDTools,
``PDTools.SimulatorInterface/SimulatorInterfaceClient.cs`` lines 28-34 (ports, 10 s resend) and
112, commit 5bb714c). Without a console address (``gt7://``) the heartbeat is broadcast on the
local network.

Each packet is encrypted with Salsa20 (pycryptodome's ``Crypto.Cipher.Salsa20``; install
``p3dof[gt7]``): the key is the first 32 bytes of ``"Simulator Interface Packet GT7 ver 0.0"``, the
8-byte nonce is ``iv1 ^ 0xDEADBEAF`` then ``iv1`` (little-endian 32-bit words) where ``iv1`` is the
plain 32-bit word at byte 0x40 of the datagram (PDTools
``PDTools.Crypto/SimulationInterface/SimulatorInterfaceCryptorGT7.cs`` lines 19-38; GT7 1.42's
longer "B" (0x13C bytes) and "~" (0x158 bytes) packets use ``0xDEADBEEF`` and ``0x55FABB4F``,
``SimulatorInterfaceClient.cs`` lines 150-154; all three are read, their first 0x128 bytes are
the same).

Layout of the decrypted packet (little-endian; ``PDTools.SimulatorInterface/SimulatorPacket.cs``
``Read``, lines 338-381; also in ``docs/telemetry.md``):

=========  ==========================================================================
offset     field
=========  ==========================================================================
0x00       ``int32`` magic 0x47375330 (``"0S7G"``)
0x04       position x, y, z [m] (world)
0x10       velocity x, y, z [m/s] (world)
0x1C       rotation: a unit quaternion x, y, z, w (local -> world)
0x2C       angular velocity x, y, z [rad/s] (not used: its frame is not documented)
0x3C       engine rpm; 0x40 the IV word; 0x4C speed [m/s]
0x70       ``int32`` packet id (one per frame, 60 Hz: the sample time is id / 60)
0x8E       ``int16`` flags: bit 0 car on track, 1 paused, 2 loading or processing
           (``SimulatorFlags``, lines 542-563)
0x90       ``uint8`` gear (low 4 bits), suggested gear (high 4 bits)
=========  ==========================================================================

Axes: the world and the car frame have Y up (position y is height); which horizontal axis is
left is documented nowhere. p3dof takes both frames as right-handed with the car's X left, Y up,
Z forward (the convention of EA's rally and Codemasters' games): forward = q * (0, 0, 1),
left = q * (1, 0, 0). The acceleration is the derivative of the world velocity and the rates the
derivative of those vectors, projected on the car's axes (as for F1:
:class:`~p3dof.telemetry.f1.WorldVectorKinematics`), so gravity never enters. If a left turn
lowers the left side on your rig, the handedness is the other one: set ``invert_roll`` (and the
yaw sign) in the rig's ``[cueing.sources.gt7]`` profile and report it.
"""

from __future__ import annotations

import ipaddress
import math
import re
import socket
import struct
import time
from typing import Any
from urllib.parse import parse_qs, urlparse

from p3dof.telemetry.base import UdpListener, host_port, log
from p3dof.telemetry.f1 import WorldVectorKinematics
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, require_finite

__all__ = [
    "GT7_KEY",
    "GT7_MAGIC",
    "GT7_SIZES",
    "GT7Source",
    "decode_gt7",
    "decrypt_gt7",
    "encode_gt7",
    "encrypt_gt7",
]

GT7_KEY = b"Simulator Interface Packet GT7 ver 0.0"[:32]
GT7_MAGIC = 0x47375330
GT7_SIZES = {0x128: 0xDEADBEAF, 0x13C: 0xDEADBEEF, 0x158: 0x55FABB4F}
"""Datagram size [bytes] -> the word XORed into the nonce (heartbeat ``A``, ``B``, ``~``)."""
CONSOLE_PORT = 33739
LISTEN_PORT = 33740
HEARTBEAT_S = 2.0
"""Heartbeat interval [s] (PDTools resends every 10 s; the console keeps streaming longer)."""
IV_OFFSET = 0x40
FLAG_ON_TRACK, FLAG_PAUSED, FLAG_LOADING = 1, 2, 4
_OFS = {"velocity": 0x10, "rotation": 0x1C, "rpm": 0x3C, "speed": 0x4C, "packet": 0x70, "flags": 0x8E, "gear": 0x90}


def _salsa(nonce: bytes) -> Any:
    try:
        from Crypto.Cipher import Salsa20
    except ImportError:  # pragma: no cover - pycryptodome is a dependency of p3dof[gt7]
        raise TelemetryError(
            "unavailable", "Gran Turismo 7 packets are Salsa20-encrypted: pip install 'p3dof[gt7]' (pycryptodome)"
        ) from None
    return Salsa20.new(key=GT7_KEY, nonce=nonce)


def _nonce(iv1: int, xor: int) -> bytes:
    return struct.pack("<II", iv1 ^ xor, iv1)


def decrypt_gt7(data: bytes) -> bytes:
    """The plain packet of a GT7 datagram.

    Raises:
        TelemetryError: ``bad_size`` (not one of :data:`GT7_SIZES`), ``bad_magic`` (not a GT7
            packet after decryption: another game, or garbage).
    """
    xor = GT7_SIZES.get(len(data))
    if xor is None:
        raise TelemetryError("bad_size", f"GT7 packet of {len(data)} bytes; expected 296, 316 or 344")
    (iv1,) = struct.unpack_from("<I", data, IV_OFFSET)
    plain: bytes = _salsa(_nonce(iv1, xor)).decrypt(bytes(data))
    if struct.unpack_from("<I", plain)[0] != GT7_MAGIC:
        raise TelemetryError("bad_magic", "GT7: not a Simulator Interface packet (wrong magic after decryption)")
    return plain


def encrypt_gt7(plain: bytes, iv1: int) -> bytes:
    """Encrypt a plain packet as the console does (the fake console, tests): Salsa20 over all of it,
    the IV word ``iv1`` left in clear at 0x40."""
    xor = GT7_SIZES.get(len(plain))
    if xor is None:
        raise ValueError(f"GT7 packets are {sorted(GT7_SIZES)} bytes, not {len(plain)}")
    out = bytearray(_salsa(_nonce(iv1, xor)).encrypt(bytes(plain)))
    struct.pack_into("<I", out, IV_OFFSET, iv1)
    return bytes(out)


def _rotate(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """``v`` rotated by the unit quaternion ``q`` = (x, y, z, w): v + 2 w (u x v) + 2 u x (u x v)."""
    x, y, z, w = q
    cx, cy, cz = y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0]
    ddx, ddy, ddz = y * cz - z * cy, z * cx - x * cz, x * cy - y * cx
    return (v[0] + 2 * (w * cx + ddx), v[1] + 2 * (w * cy + ddy), v[2] + 2 * (w * cz + ddz))


def decode_gt7(plain: bytes, kin: WorldVectorKinematics) -> TelemetrySample:
    """A decrypted packet -> sample (``kin`` keeps the previous packet for the derivatives).

    Raises:
        TelemetryError: ``bad_size``, ``nonfinite``, ``malformed`` (a zero quaternion).
    """
    if len(plain) < 0x128:
        raise TelemetryError("bad_size", f"GT7 packet of {len(plain)} bytes; the layout has 296")
    vel = struct.unpack_from("<3f", plain, _OFS["velocity"])
    qx, qy, qz, qw = struct.unpack_from("<4f", plain, _OFS["rotation"])
    (rpm,) = struct.unpack_from("<f", plain, _OFS["rpm"])
    require_finite("GT7", (*vel, qx, qy, qz, qw, rpm))
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not n > 1e-3:
        raise TelemetryError("malformed", "GT7: zero rotation quaternion")
    q = (qx / n, qy / n, qz / n, qw / n)
    fwd = _rotate(q, (0.0, 0.0, 1.0))
    left = _rotate(q, (1.0, 0.0, 0.0))
    (packet,) = struct.unpack_from("<i", plain, _OFS["packet"])
    (flags,) = struct.unpack_from("<H", plain, _OFS["flags"])
    if flags & (FLAG_PAUSED | FLAG_LOADING):
        state = GameState.PAUSED
    elif not flags & FLAG_ON_TRACK:
        state = GameState.MENU
    else:
        state = GameState.DRIVING
    s = kin.sample(packet / 60.0, vel, fwd, (-left[0], -left[1], -left[2]), math.atan2(fwd[0], fwd[2]), state)
    gear = plain[_OFS["gear"]] & 0x0F
    return TelemetrySample(
        s.t,
        s.accel,
        s.angular_velocity,
        s.orientation,
        s.speed,
        s.state,
        rpm=rpm if 0 <= rpm <= 30000 else None,
        gear=gear if 1 <= gear <= 12 else None,
    )


_HOST_NAME = re.compile(r"(?=.{1,253}\Z)(?!-)[A-Za-z0-9-]{1,63}(?<!-)(\.(?!-)[A-Za-z0-9-]{1,63}(?<!-))*\.?")
"""A DNS host name (RFC 1123)."""


class GT7Source(UdpListener):
    """Gran Turismo 7: listens on UDP 33740 (``?listen=PORT``), sends the heartbeat to the console.

    ``gt7://CONSOLE`` (the PlayStation's address; ``:PORT`` for another console port) or ``gt7://``
    (broadcast the heartbeat); ``?listen=PORT`` and ``?bind=HOST`` change where p3dof listens.
    """

    game = "Gran Turismo 7"
    default_port = LISTEN_PORT
    max_datagram = 1024

    def __init__(self, host: str, port: int, url: str, consoles: list[tuple[str, int]] | None = None) -> None:
        super().__init__(host, port, url)
        self.consoles = consoles if consoles is not None else [("255.255.255.255", CONSOLE_PORT)]
        self._kin = WorldVectorKinematics()
        self._next_beat = -math.inf
        self.heartbeats = 0
        self._said: set[tuple[str, int]] = set()  # consoles whose failing heartbeat was said

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> GT7Source:
        from p3dof.exceptions import InvalidInputError

        u = urlparse(url)
        q = parse_qs(u.query)
        unknown = set(q) - {"listen", "bind"}
        if unknown:
            raise InvalidInputError(
                "source URL", url, f"unknown setting(s) {', '.join(sorted(unknown))}; known: ?listen=, ?bind="
            )
        console, cport = host_port(u.netloc, CONSOLE_PORT)
        try:
            listen = int(q["listen"][-1]) if "listen" in q else LISTEN_PORT
        except ValueError:
            raise InvalidInputError("source URL", url, "?listen= must be a port number") from None
        if not 1 <= listen <= 65535:  # 0 would be a port the console is never told
            raise InvalidInputError("source URL", url, f"?listen={listen} not in 1..65535")
        if console and all(c.isdigit() or c == "." for c in console):
            try:  # a dotted-number host must be an IPv4 address (999.1.1.1 is a typo, not a name)
                ipaddress.IPv4Address(console)
            except ValueError:
                raise InvalidInputError("source URL", url, f"{console} is not an IPv4 address") from None
        elif console and not _HOST_NAME.fullmatch(console):  # the console is an IPv4 host (PS4/PS5)
            raise InvalidInputError(
                "source URL",
                url,
                f"{console!r} is not the console's IPv4 address or host name (e.g. gt7://192.168.1.50)",
            )
        if cport == 0:
            raise InvalidInputError("source URL", url, "the console's port must be in 1..65535")
        consoles = [(console, cport)] if console else None
        return cls(q["bind"][-1] if "bind" in q else "", listen, url, consoles)

    @property
    def description(self) -> str:
        to = ", ".join(f"{h}:{p}" for h, p in self.consoles)
        return f"{self.game} on UDP {self.host}:{self.port} (heartbeat to {to})"

    def keepalive(self, now: float) -> None:
        """The heartbeat ``A`` to each console every :data:`HEARTBEAT_S` of wall time."""
        t = time.monotonic()
        if self.sock is None or t < self._next_beat:
            return
        self._next_beat = t + HEARTBEAT_S
        for host, port in self.consoles:
            try:
                if host.endswith(".255"):
                    self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
                self.sock.sendto(b"A", (host, port))
                self.heartbeats += 1
            except OSError as e:  # no route, no broadcast here, a name that does not resolve: try again
                if (host, port) not in self._said and not self.quiet:  # said once per console, then at debug level
                    log.warning("%s: cannot send the heartbeat to %s:%d: %s (retrying)", self.url, host, port, e)
                    self._said.add((host, port))
                else:
                    log.debug("%s: heartbeat to %s:%d: %s", self.url, host, port, e)

    def decode(self, data: bytes) -> TelemetrySample:
        return decode_gt7(decrypt_gt7(data), self._kin)


def encode_gt7(
    packet: int,
    velocity: tuple[float, float, float],
    rotation: tuple[float, float, float, float],
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    flags: int = FLAG_ON_TRACK,
    rpm: float = 4000.0,
    gear: int = 3,
    iv1: int = 0x1234ABCD,
    size: int = 0x128,
) -> bytes:
    """An encrypted GT7 packet (tests, the fake console) in the game's world frame."""
    p = bytearray(size)
    struct.pack_into("<I", p, 0, GT7_MAGIC)
    struct.pack_into("<3f", p, 0x04, *position)
    struct.pack_into("<3f", p, _OFS["velocity"], *velocity)
    struct.pack_into("<4f", p, _OFS["rotation"], *rotation)
    struct.pack_into("<f", p, _OFS["rpm"], rpm)
    struct.pack_into("<f", p, _OFS["speed"], math.sqrt(sum(v * v for v in velocity)))
    struct.pack_into("<i", p, _OFS["packet"], packet)
    struct.pack_into("<H", p, _OFS["flags"], flags)
    p[_OFS["gear"]] = (gear & 0x0F) | 0xF0
    return encrypt_gt7(bytes(p), iv1)
