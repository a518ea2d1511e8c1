"""A configurable UDP input (``generic-udp://[HOST]:PORT?fields=...``): any script, SimHub's or
FlyPT's custom UDP output, or a game p3dof does not know, can feed the pipeline.

The datagram layout is given in the URL (see ``docs/telemetry.md``):

* ``fields`` (required): the values in order, from ``t`` [s], ``ax ay az`` [m/s^2, ISO car axes: x
  forward, y left, z up, gravity excluded], ``wx wy wz`` [rad/s], ``roll pitch yaw`` [rad, positive
  roll: right side down, positive pitch: nose down], ``speed`` [m/s], ``state`` (0 driving, 1 paused,
  2 in pit, 3 menu); ``_`` skips a value. Missing fields are 0; without ``t`` the arrival time is used.
* ``format``: ``text`` (default: numbers separated by ``sep``, default ``,``; also ``space``,
  ``tab``, ``semicolon``, or any one character) or ``binary`` (``types``: a Python ``struct``
  format for the whole datagram, e.g. ``<6f``, default little-endian float32 per field).
* ``scale``: one factor per field (``1,1,9.80665``) or ``name:factor`` pairs (``ax:9.80665,wx:0.01745``)
  applied after reading: g to m/s^2, degrees to radians, signs (a negative factor flips an axis).

Each datagram must have exactly the fields listed (a different count is ``bad_size``, text that is
not numbers ``malformed``); rejected datagrams are counted by reason like every source's.
"""

from __future__ import annotations

import functools
import struct
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlparse

from p3dof.exceptions import InvalidInputError
from p3dof.telemetry.base import Source, UdpListener, host_port
from p3dof.telemetry.sample import GameState, TelemetryError, TelemetrySample, require_finite

__all__ = ["FIELDS", "GenericLayout", "GenericUdpSource", "encode_generic", "parse_layout"]

FIELDS = ("t", "ax", "ay", "az", "wx", "wy", "wz", "roll", "pitch", "yaw", "speed", "state")
"""The values a generic datagram may carry (SI units, ISO 8855 car axes); ``_`` skips one."""

_SEPS = {"comma": ",", "space": " ", "tab": "\t", "semicolon": ";"}


@dataclass(frozen=True)
class GenericLayout:
    """A parsed ``generic-udp`` layout.

    Attributes:
        fields: Names in datagram order (``_`` = skipped).
        binary: Binary (``struct``) instead of text.
        sep: Text separator (None: any whitespace).
        types: ``struct`` format of a binary datagram.
        scale: One factor per field.
    """

    fields: tuple[str, ...]
    binary: bool = False
    sep: str | None = ","
    types: str = ""
    scale: tuple[float, ...] = ()

    @functools.cached_property
    def struct(self) -> struct.Struct:
        """The compiled ``types`` (once per layout, not per datagram)."""
        return struct.Struct(self.types)

    def decode(self, data: bytes, arrival: float) -> TelemetrySample:
        """One datagram -> sample (``arrival`` [s] is the time when the layout has no ``t``)."""
        n = len(self.fields)
        if self.binary:
            st = self.struct
            if len(data) != st.size:
                raise TelemetryError("bad_size", f"{len(data)} bytes; the layout {self.types!r} has {st.size}")
            raw = [float(v) for v in st.unpack(data)]
        else:
            try:
                text = data.decode("ascii").strip()
            except UnicodeDecodeError:
                raise TelemetryError("malformed", "not ASCII text") from None
            parts = text.split(self.sep) if self.sep is not None else text.split()
            if len(parts) != n:
                raise TelemetryError("bad_size", f"{len(parts)} values; the layout has {n}")
            try:
                raw = [float(p) for p in parts]
            except ValueError:
                raise TelemetryError("malformed", f"not numbers: {text[:60]!r}") from None
        require_finite("generic-udp", raw)
        v = {name: x * k for name, x, k in zip(self.fields, raw, self.scale) if name != "_"}
        state = int(v.get("state", 0))
        if float(state) != v.get("state", 0.0) or state not in GameState.__members__.values():
            raise TelemetryError("bad_state", f"state {v.get('state')!r}; 0 driving, 1 paused, 2 in pit, 3 menu")
        return TelemetrySample(
            t=v.get("t", arrival),
            accel=(v.get("ax", 0.0), v.get("ay", 0.0), v.get("az", 0.0)),
            angular_velocity=(v.get("wx", 0.0), v.get("wy", 0.0), v.get("wz", 0.0)),
            orientation=(v.get("roll", 0.0), v.get("pitch", 0.0), v.get("yaw", 0.0)),
            speed=v.get("speed", 0.0),
            state=GameState(state),
        )


def parse_layout(query: str) -> GenericLayout:
    """The layout of a ``generic-udp`` URL's query string.

    Raises:
        InvalidInputError: No ``fields``, an unknown field name, a repeated field, a bad ``format``,
            ``sep``, ``types`` or ``scale`` (the message says which and what is allowed).
    """
    q = {k: v[-1] for k, v in parse_qs(query, keep_blank_values=True).items()}
    allowed = {"fields", "format", "sep", "types", "scale"}
    for k in q:
        if k not in allowed:
            raise InvalidInputError(f"generic-udp {k}", q[k], f"unknown setting; valid: {', '.join(sorted(allowed))}")
    names = tuple(f.strip() for f in q.get("fields", "").split(",") if f.strip())
    if not names:
        raise InvalidInputError(
            "generic-udp fields", "", f"required: e.g. ?fields=t,ax,ay,az (names: {', '.join(FIELDS)}, _)"
        )
    for f in names:
        if f != "_" and f not in FIELDS:
            raise InvalidInputError("generic-udp fields", f, f"unknown field; valid: {', '.join(FIELDS)}, _ (skip)")
    real = [f for f in names if f != "_"]
    if len(set(real)) != len(real):
        raise InvalidInputError("generic-udp fields", ",".join(names), "a field is listed twice")
    fmt = q.get("format", "text")
    if fmt not in ("text", "binary"):
        raise InvalidInputError("generic-udp format", fmt, "must be text or binary")
    scale = _scale(q.get("scale", ""), names)
    if fmt == "binary":
        types = q.get("types") or "<" + "f" * len(names)
        try:
            st = struct.Struct(types)
        except struct.error as e:
            raise InvalidInputError("generic-udp types", types, f"not a struct format: {e}") from None
        if len(st.unpack(bytes(st.size))) != len(names):
            raise InvalidInputError("generic-udp types", types, f"must describe {len(names)} values (one per field)")
        if any(c in types for c in "spPx?"):
            raise InvalidInputError("generic-udp types", types, "numbers only (no strings, pointers, pads, bools)")
        return GenericLayout(names, True, None, types, scale)
    sep_in = q.get("sep", ",")
    sep: str | None = _SEPS.get(sep_in, sep_in)
    if sep == " ":
        sep = None  # any run of whitespace
    elif sep is not None and len(sep) != 1:
        raise InvalidInputError("generic-udp sep", sep_in, f"one character or {', '.join(_SEPS)}")
    return GenericLayout(names, False, sep, "", scale)


def _scale(text: str, names: tuple[str, ...]) -> tuple[float, ...]:
    out = [1.0] * len(names)
    if not text.strip():
        return tuple(out)
    items = [s.strip() for s in text.split(",")]

    def number(s: str) -> float:
        try:
            k = float(s)
        except ValueError:
            raise InvalidInputError("generic-udp scale", text, f"factors must be numbers, not {s!r}") from None
        if not (abs(k) < 1e9):
            raise InvalidInputError("generic-udp scale", text, "factors must be finite")
        return k

    if all(":" in s for s in items):
        for s in items:
            name, factor = s.split(":", 1)
            if name not in names or name == "_":
                raise InvalidInputError("generic-udp scale", s, f"{name!r} is not one of the fields")
            out[names.index(name)] = number(factor)
    elif len(items) == len(names):
        out = [number(s) for s in items]
    else:
        raise InvalidInputError("generic-udp scale", text, f"one factor per field ({len(names)}) or name:factor pairs")
    return tuple(out)


def encode_generic(layout: GenericLayout, s: TelemetrySample) -> bytes:
    """A datagram of ``s`` in ``layout`` (the fake sender; inverse of the decoding, scale divided out)."""
    vals = {
        "t": s.t,
        "ax": s.accel[0],
        "ay": s.accel[1],
        "az": s.accel[2],
        "wx": s.angular_velocity[0],
        "wy": s.angular_velocity[1],
        "wz": s.angular_velocity[2],
        "roll": s.orientation[0],
        "pitch": s.orientation[1],
        "yaw": s.orientation[2],
        "speed": s.speed,
        "state": float(int(s.state)),
    }
    raw = [0.0 if f == "_" else vals[f] / k for f, k in zip(layout.fields, layout.scale)]
    if layout.binary:
        st = layout.struct
        conv = [round(x) if c not in "efd" else x for x, c in zip(raw, _codes(layout.types))]
        return st.pack(*conv)
    sep = layout.sep if layout.sep is not None else " "
    return sep.join(repr(x) if f != "state" else str(int(x)) for x, f in zip(raw, layout.fields)).encode()


def _codes(types: str) -> list[str]:
    """The type code of each value of a struct format (``<3fh`` -> f, f, f, h)."""
    out: list[str] = []
    count = ""
    for c in types.lstrip("@=<>!"):
        if c.isdigit():
            count += c
            continue
        out += [c] * int(count or "1")
        count = ""
    return out


class GenericUdpSource(UdpListener):
    """UDP listener decoding each datagram with a :class:`GenericLayout` from the URL."""

    game = "generic UDP"
    default_port = 4444

    def __init__(self, host: str, port: int, url: str, layout: GenericLayout) -> None:
        super().__init__(host, port, url)
        self.layout = layout

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> Source:
        u = urlparse(url)
        host, port = host_port(u.netloc, cls.default_port)
        return cls(host, port, url, parse_layout(u.query))

    def decode(self, data: bytes) -> TelemetrySample:
        return self.layout.decode(data, time.monotonic() - self._t0)
