"""EA SPORTS WRC UDP telemetry (``eawrc://[HOST]:PORT``, default port 20777).

EA SPORTS WRC describes its UDP output in JSON files it writes into
``Documents/My Games/WRC/telemetry/`` at start: ``readme/channels.json`` lists every channel
(``id``, ``type``: ``boolean``, ``uint8`` ... ``float64``, ``fourcc``; ``units``, ``description``),
``readme/udp/wrc.json`` is the bundled packet structure ``wrc`` (a ``header`` with its channel
list, then ``packets``, each an ``id`` such as ``session_update`` and its channels in the order
they are sent, packed little-endian with no padding), and ``config.json`` says which structure's
packets go to which address and port (the ``wrc`` structure's ``session_update`` to port 20777
when enabled). Custom structures go into ``udp/NAME.json``.

p3dof reads the layout the way the game defines it: ``?telemetry=DIR`` (the game's telemetry
folder, or a copy) builds it from ``DIR/readme/channels.json`` and the structure
``DIR/readme/udp/wrc.json`` (``?structure=NAME``: ``DIR/udp/NAME.json`` first); without it, p3dof
uses its built-in copy of the ``wrc`` structure's ``session_update`` (:data:`WRC_CHANNELS`, 59
channels, 237 bytes, no header channels). The game's own files were not in the public sources
searchable here; the built-in table agrees with independent public readers that either load the
game's files at run time or transcribe them (the channel order, ``vehicle_gear_index`` at byte 37,
``vehicle_speed`` at 41, ``vehicle_velocity_z`` at 69 and ``vehicle_acceleration_x`` at 73), and
the channel descriptions they quote: world axes "X positive left, Y positive up, Z positive
forward" for position, velocity, acceleration and the left / forward / up unit vectors. See
``docs/telemetry.md`` for what is verified against what.

Motion: as for F1 and DiRT (:class:`~p3dof.telemetry.f1.WorldVectorKinematics`), the car's
acceleration and rates are derivatives of the world velocity and of the forward and left unit
vectors, projected on the car's own axes: dot products only, and nothing depends on whether the
game's ``vehicle_acceleration`` includes gravity (its description does not say). Time: the channel
``game_total_time`` [s] (else ``stage_current_time``).
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

from p3dof.telemetry.base import UdpListener, host_port
from p3dof.telemetry.f1 import WorldVectorKinematics
from p3dof.telemetry.sample import TelemetryError, TelemetrySample

__all__ = [
    "WRC_CHANNELS",
    "EAWrcSource",
    "WrcLayout",
    "encode_eawrc",
    "layout_from_game_files",
    "write_game_files",
]

TYPES = {
    "boolean": "?",
    "bool": "?",
    "uint8": "B",
    "int8": "b",
    "uint16": "H",
    "int16": "h",
    "uint32": "I",
    "int32": "i",
    "uint64": "Q",
    "int64": "q",
    "float32": "f",
    "float64": "d",
    "fourcc": "4s",
}
"""channels.json types -> struct codes."""

_VEC = ("x", "y", "z")
_WHEELS = ("bl", "br", "fl", "fr")
WRC_CHANNELS: tuple[tuple[str, str], ...] = (
    ("packet_uid", "uint64"),
    ("game_total_time", "float32"),
    ("game_delta_time", "float32"),
    ("game_frame_count", "uint64"),
    ("shiftlights_fraction", "float32"),
    ("shiftlights_rpm_start", "float32"),
    ("shiftlights_rpm_end", "float32"),
    ("shiftlights_rpm_valid", "boolean"),
    ("vehicle_gear_index", "uint8"),
    ("vehicle_gear_index_neutral", "uint8"),
    ("vehicle_gear_index_reverse", "uint8"),
    ("vehicle_gear_maximum", "uint8"),
    ("vehicle_speed", "float32"),
    ("vehicle_transmission_speed", "float32"),
    *((f"vehicle_{q}_{a}", "float32") for q in ("position", "velocity", "acceleration") for a in _VEC),
    *((f"vehicle_{q}_direction_{a}", "float32") for q in ("left", "forward", "up") for a in _VEC),
    *((f"vehicle_{q}_{w}", "float32") for q in ("hub_position", "hub_velocity", "cp_forward_speed") for w in _WHEELS),
    *((f"vehicle_brake_temperature_{w}", "float32") for w in _WHEELS),
    ("vehicle_engine_rpm_max", "float32"),
    ("vehicle_engine_rpm_idle", "float32"),
    ("vehicle_engine_rpm_current", "float32"),
    ("vehicle_throttle", "float32"),
    ("vehicle_brake", "float32"),
    ("vehicle_clutch", "float32"),
    ("vehicle_steering", "float32"),
    ("vehicle_handbrake", "float32"),
    ("stage_current_time", "float32"),
    ("stage_current_distance", "float64"),
    ("stage_length", "float64"),
)
"""The ``wrc`` structure's ``session_update`` channels in the order sent, with their types."""

REQUIRED = tuple(f"vehicle_{q}_{a}" for q in ("velocity", "forward_direction", "left_direction") for a in _VEC)
"""Channels a structure must send for motion (and a time: ``game_total_time`` or ``stage_current_time``)."""


class WrcLayout:
    """A packet layout: channel names and types in order (packed little-endian)."""

    def __init__(self, channels: list[tuple[str, str]] | tuple[tuple[str, str], ...], where: str = "built-in") -> None:
        from p3dof.exceptions import InvalidInputError

        bad = [f"{c} ({t})" for c, t in channels if t not in TYPES]
        if bad:
            raise InvalidInputError("EA WRC structure", where, f"unknown channel type(s): {', '.join(bad)}")
        self.names = [c for c, _ in channels]
        missing = [c for c in REQUIRED if c not in self.names]
        if "game_total_time" not in self.names and "stage_current_time" not in self.names:
            missing.append("game_total_time")
        if missing:
            raise InvalidInputError(
                "EA WRC structure",
                where,
                f"lacks the motion channel(s) {', '.join(missing)}; add them to its session_update",
            )
        self.codes = [TYPES[t] for _, t in channels]
        self.struct = struct.Struct("<" + "".join(self.codes))
        self.where = where
        self.time = "game_total_time" if "game_total_time" in self.names else "stage_current_time"

    @property
    def size(self) -> int:
        return self.struct.size

    def unpack(self, data: bytes) -> dict[str, Any]:
        return dict(zip(self.names, self.struct.unpack(data)))

    def pack(self, values: dict[str, Any]) -> bytes:
        """A packet of ``values`` by channel name (absent channels: zero)."""
        return self.struct.pack(*(values.get(n, b"\0" * 4 if c == "4s" else 0) for n, c in zip(self.names, self.codes)))


DEFAULT_LAYOUT = WrcLayout(WRC_CHANNELS)


def _read_json(path: Path) -> Any:
    from p3dof.exceptions import InvalidInputError

    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InvalidInputError("EA WRC file", str(path), f"cannot read it: {e.strerror or e}") from None
    for enc in ("utf-8-sig", "utf-16"):  # the game writes some of its readme files in UTF-16
        try:
            return json.loads(raw.decode(enc))
        except (UnicodeDecodeError, json.JSONDecodeError):
            continue
    raise InvalidInputError("EA WRC file", str(path), "not a JSON file")


def layout_from_game_files(
    telemetry_dir: str | Path, structure: str = "wrc", packet: str = "session_update"
) -> WrcLayout:
    """The layout of ``packet`` in ``structure`` as the game's own files in ``telemetry_dir``
    describe it (``readme/channels.json`` for the types; ``udp/STRUCTURE.json``, else
    ``readme/udp/STRUCTURE.json``: the header channels, then the packet's).

    Raises:
        InvalidInputError: A file missing or malformed, a channel not in channels.json, a packet
            the structure does not have, a structure without the motion channels.
    """
    from p3dof.exceptions import InvalidInputError

    d = Path(telemetry_dir)
    chan_path = d / "readme" / "channels.json"
    doc = _read_json(chan_path)
    try:
        types = {c["id"]: c["type"] for c in doc["channels"]}
    except (KeyError, TypeError):
        raise InvalidInputError("EA WRC file", str(chan_path), "has no 'channels' list of {id, type}") from None
    path = d / "udp" / f"{structure}.json"
    if not path.exists():
        path = d / "readme" / "udp" / f"{structure}.json"
    sdoc = _read_json(path)
    try:
        header = list(sdoc.get("header", {}).get("channels", []))
        packets = {p["id"]: list(p["channels"]) for p in sdoc["packets"]}
    except (KeyError, TypeError, AttributeError):
        raise InvalidInputError("EA WRC file", str(path), "is not a packet structure (header, packets)") from None
    if packet not in packets:
        raise InvalidInputError("EA WRC structure", str(path), f"has no packet {packet!r}; it has {', '.join(packets)}")
    names = header + packets[packet]
    unknown = [n for n in names if n not in types]
    if unknown:
        raise InvalidInputError("EA WRC structure", str(path), f"channel(s) not in channels.json: {', '.join(unknown)}")
    return WrcLayout([(n, types[n]) for n in names], str(path))


def write_game_files(
    telemetry_dir: str | Path,
    channels: list[tuple[str, str]] | tuple[tuple[str, str], ...] = WRC_CHANNELS,
    structure: str = "wrc",
    header: tuple[str, ...] = (),
) -> Path:
    """Write ``readme/channels.json`` and ``readme/udp/STRUCTURE.json`` in the game's format (tests,
    trying ``?telemetry=`` without the game); the structure file's path."""
    d = Path(telemetry_dir)
    (d / "readme" / "udp").mkdir(parents=True, exist_ok=True)
    doc = {
        "versions": {"schema": 1, "data": 3},
        "channels": [{"id": c, "type": t, "units": "", "description": ""} for c, t in channels],
    }
    (d / "readme" / "channels.json").write_text(json.dumps(doc, indent=2))
    body = [c for c, _ in channels if c not in header]
    sdoc = {
        "versions": {"schema": 1, "data": 3},
        "id": structure,
        "header": {"channels": list(header)},
        "packets": [{"id": "session_update", "channels": body}],
    }
    path = d / "readme" / "udp" / f"{structure}.json"
    path.write_text(json.dumps(sdoc, indent=2))
    return path


def decode_eawrc(data: bytes, layout: WrcLayout, kin: WorldVectorKinematics) -> TelemetrySample:
    """One datagram of ``layout`` -> sample.

    Raises:
        TelemetryError: ``bad_size`` (not the layout's size: another structure or game),
            ``nonfinite``, ``malformed`` (a zero direction vector).
    """
    if len(data) != layout.size:
        raise TelemetryError(
            "bad_size", f"EA WRC packet of {len(data)} bytes; the structure {layout.where} has {layout.size}"
        )
    v = layout.unpack(data)
    vel = (v["vehicle_velocity_x"], v["vehicle_velocity_y"], v["vehicle_velocity_z"])
    fwd = (v["vehicle_forward_direction_x"], v["vehicle_forward_direction_y"], v["vehicle_forward_direction_z"])
    left = (v["vehicle_left_direction_x"], v["vehicle_left_direction_y"], v["vehicle_left_direction_z"])
    from p3dof.telemetry.sample import GameState

    # the world: X left, Y up, Z forward (right-handed): a heading to the left is atan2(x, z)
    s = kin.sample(
        float(v[layout.time]), vel, fwd, (-left[0], -left[1], -left[2]), math.atan2(fwd[0], fwd[2]), GameState.DRIVING
    )
    rpm = v.get("vehicle_engine_rpm_current")
    gear = v.get("vehicle_gear_index")
    if gear is not None:
        if gear == v.get("vehicle_gear_index_reverse", -99):
            gear = -1
        elif gear == v.get("vehicle_gear_index_neutral", -99):
            gear = 0
        gear = gear if -1 <= gear <= 12 else None
    return TelemetrySample(
        s.t,
        s.accel,
        s.angular_velocity,
        s.orientation,
        s.speed,
        s.state,
        rpm=rpm if rpm is not None and math.isfinite(rpm) and 0 <= rpm <= 30000 else None,
        gear=gear,
    )


class EAWrcSource(UdpListener):
    """EA SPORTS WRC listener: ``eawrc://[HOST]:20777``, ``?telemetry=DIR`` and ``?structure=NAME``
    to read the layout from the game's own files (see the module docstring)."""

    game = "EA SPORTS WRC"
    default_port = 20777

    def __init__(self, host: str, port: int, url: str, layout: WrcLayout = DEFAULT_LAYOUT) -> None:
        super().__init__(host, port, url)
        self.layout = layout
        self._kin = WorldVectorKinematics()

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> EAWrcSource:
        from p3dof.exceptions import InvalidInputError

        u = urlparse(url)
        q = parse_qs(u.query)
        unknown = set(q) - {"telemetry", "structure"}
        if unknown:
            raise InvalidInputError(
                "source URL", url, f"unknown setting(s) {', '.join(sorted(unknown))}; known: ?telemetry=, ?structure="
            )
        host, port = host_port(u.netloc, cls.default_port)
        layout = DEFAULT_LAYOUT
        if "telemetry" in q:
            layout = layout_from_game_files(q["telemetry"][-1], q.get("structure", ["wrc"])[-1])
        elif "structure" in q:
            raise InvalidInputError("source URL", url, "?structure= needs ?telemetry=DIR (the game's telemetry folder)")
        return cls(host, port, url, layout)

    @property
    def description(self) -> str:
        return f"{self.game} on UDP {self.host}:{self.port} ({self.layout.size}-byte packets of {self.layout.where})"

    def decode(self, data: bytes) -> TelemetrySample:
        return decode_eawrc(data, self.layout, self._kin)


def encode_eawrc(
    t: float,
    velocity: tuple[float, float, float],
    forward: tuple[float, float, float],
    left: tuple[float, float, float],
    layout: WrcLayout = DEFAULT_LAYOUT,
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rpm: float = 5000.0,
    gear: int = 3,
    frame: int = 0,
) -> bytes:
    """A packet of ``layout`` in the game's world (X left, Y up, Z forward; tests and the fake)."""
    up = (
        forward[1] * left[2] - forward[2] * left[1],
        forward[2] * left[0] - forward[0] * left[2],
        forward[0] * left[1] - forward[1] * left[0],
    )
    vals: dict[str, Any] = {
        "packet_4cc": b"sesu",
        "packet_uid": frame,
        "game_total_time": t,
        "game_delta_time": 1 / 60,
        "game_frame_count": frame,
        "vehicle_gear_index": gear,
        "vehicle_gear_index_neutral": 0,
        "vehicle_gear_index_reverse": 10,
        "vehicle_gear_maximum": 6,
        "vehicle_speed": math.sqrt(sum(c * c for c in velocity)),
        "vehicle_engine_rpm_current": rpm,
        "vehicle_engine_rpm_max": 8000.0,
        "stage_current_time": t,
    }
    for name, vec in (
        ("vehicle_position", position),
        ("vehicle_velocity", velocity),
        ("vehicle_forward_direction", forward),
        ("vehicle_left_direction", left),
        ("vehicle_up_direction", up),
    ):
        for a, c in zip(_VEC, vec):
            vals[f"{name}_{a}"] = c
    return layout.pack(vals)
