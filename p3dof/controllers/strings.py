"""FlyPT Mover / SimTools-style output strings to a serial port or UDP (``serial-string://``,
``udp-string://``): the format language many hobby motion controllers read.

A format is literal text with placeholders, e.g. ``<A{m1:0-1023}><B{m2:0-1023}><C{m3:0-1023}>\\n``:

* ``{mN:LO-HI}`` — motor N (1-3): its angle mapped linearly from [-limit, +limit] (the run's motor
  position limit) onto the integers LO..HI (LO > HI inverts the motor), as decimal text;
* ``{mN:LO-HI:FMT}`` — the same value as ``dW`` (decimal, zero-padded to W digits), ``xW`` (upper-case
  hex, W digits), or raw bytes ``b8`` (one byte), ``u16le``, ``u16be`` (two bytes), the bit widths
  binary boards read;
* escapes ``\\n``, ``\\r``, ``\\t``, ``\\\\``, ``\\xNN`` (one byte) and ``{{`` ``}}`` for braces.

URLs: ``serial-string:///dev/ttyUSB0?format=...&baud=115200`` (any pyserial port; the path is the
device, or ``port=`` gives a pyserial URL such as ``loop://``) and
``udp-string://HOST:PORT?format=...`` (one datagram per command). The format goes URL-encoded in the
URL, or with ``format=@FILE`` from a file.

The host-side safety layer stays: the pipeline clamps every command to the limits and the rate
before it gets here, the sink clamps to the position limit again (a NaN holds the last command), and
on close — after the pipeline's rate-limited park — it sends the final (park) command once more.
"""

from __future__ import annotations

import contextlib
import re
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlparse

import numpy as np

from p3dof.exceptions import DeviceError, InvalidInputError
from p3dof.model.limits import MotorLimits
from p3dof.runtime.sinks import Sink

__all__ = ["OutputFormat", "SerialStringSink", "UdpStringSink", "parse_format"]

_PLACEHOLDER = re.compile(r"\{m([1-9]):(-?\d+)-(-?\d+)(?::([a-z0-9]+))?\}")
_ESCAPES = {"n": b"\n", "r": b"\r", "t": b"\t", "\\": b"\\"}


@dataclass(frozen=True)
class _Field:
    motor: int  # 0-based
    lo: int
    hi: int
    fmt: str  # "d", "dW", "xW", "b8", "u16le", "u16be"

    def render(self, angle: float, limit: float) -> bytes:
        u = min(1.0, max(0.0, (angle + limit) / (2.0 * limit)))
        v = round(self.lo + u * (self.hi - self.lo))
        v = min(max(self.lo, self.hi), max(min(self.lo, self.hi), v))
        f = self.fmt
        if f == "d":
            return str(v).encode()
        if f[0] == "d":
            return str(v).zfill(int(f[1:])).encode()
        if f[0] == "x":
            return format(v, "X").zfill(int(f[1:])).encode()
        if f == "b8":
            return bytes([v])
        return int(v).to_bytes(2, "little" if f == "u16le" else "big")


@dataclass(frozen=True)
class OutputFormat:
    """A parsed output format: literal byte strings and fields, in order."""

    parts: tuple[bytes | _Field, ...]
    text: str

    def render(self, angles: np.ndarray, limit: float) -> bytes:
        """The bytes for motor ``angles`` [rad] with the position ``limit`` [rad]."""
        return b"".join(p if isinstance(p, bytes) else p.render(float(angles[p.motor]), limit) for p in self.parts)

    @property
    def motors(self) -> set[int]:
        return {p.motor + 1 for p in self.parts if isinstance(p, _Field)}


def parse_format(text: str) -> OutputFormat:
    """Parse an output format (see the module docstring).

    Raises:
        InvalidInputError: A placeholder that is not ``{mN:LO-HI[:FMT]}`` with N 1..3, a range that does
            not fit its format (b8: 0..255, u16: 0..65535, negative values only as decimal text),
            an unknown escape, or no placeholder at all.
    """
    parts: list[bytes | _Field] = []
    lit = bytearray()
    i = 0
    while i < len(text):
        c = text[i]
        if c == "{" and text.startswith("{{", i):
            lit += b"{"
            i += 2
        elif c == "}" and text.startswith("}}", i):
            lit += b"}"
            i += 2
        elif c == "{":
            m = _PLACEHOLDER.match(text, i)
            if m is None:
                end = text.find("}", i)
                bad = text[i : end + 1 if end >= 0 else len(text)]
                raise InvalidInputError("format", bad, "placeholders are {mN:LO-HI} or {mN:LO-HI:FMT}, N 1..3")
            motor, lo, hi, fmt = int(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4) or "d"
            if motor > 3:
                raise InvalidInputError("format", m.group(0), "motors are m1, m2, m3")
            _check_range(m.group(0), lo, hi, fmt)
            if lit:
                parts.append(bytes(lit))
                lit = bytearray()
            parts.append(_Field(motor - 1, lo, hi, fmt))
            i = m.end()
        elif c == "}":
            raise InvalidInputError("format", text, "a lone '}' (write }} for a brace)")
        elif c == "\\":
            nxt = text[i + 1 : i + 2]
            if nxt in _ESCAPES:
                lit += _ESCAPES[nxt]
                i += 2
            elif nxt == "x" and re.fullmatch(r"[0-9a-fA-F]{2}", text[i + 2 : i + 4]):
                lit.append(int(text[i + 2 : i + 4], 16))
                i += 4
            else:
                raise InvalidInputError("format", text[i : i + 4], "escapes are \\n \\r \\t \\\\ \\xNN")
        else:
            lit += c.encode("utf-8")
            i += 1
    if lit:
        parts.append(bytes(lit))
    if not any(isinstance(p, _Field) for p in parts):
        raise InvalidInputError("format", text, "no motor placeholder such as {m1:0-1023}")
    return OutputFormat(tuple(parts), text)


def _check_range(ph: str, lo: int, hi: int, fmt: str) -> None:
    if lo == hi:
        raise InvalidInputError("format", ph, "LO and HI must differ")
    small, big = min(lo, hi), max(lo, hi)
    if fmt == "d":
        return
    m = re.fullmatch(r"([dx])([1-9]\d?)", fmt)
    if m:
        if small < 0:
            raise InvalidInputError("format", ph, "zero-padded and hex values must not be negative")
        digits = len(str(big)) if m.group(1) == "d" else len(format(big, "X"))
        if digits > int(m.group(2)):
            raise InvalidInputError("format", ph, f"{big} does not fit {m.group(2)} digits")
        return
    limits = {"b8": 255, "u16le": 65535, "u16be": 65535}
    if fmt not in limits:
        raise InvalidInputError("format", ph, "FMT is dW, xW, b8, u16le or u16be")
    if small < 0 or big > limits[fmt]:
        raise InvalidInputError("format", ph, f"{fmt} holds 0..{limits[fmt]}")


def _format_from_query(q: dict[str, str], url: str) -> OutputFormat:
    text = q.get("format")
    if not text:
        raise InvalidInputError("url", url, "needs ?format=... e.g. format=<A{m1:0-1023}><B{m2:0-1023}><C{m3:0-1023}>")
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text().rstrip("\n")
        except OSError as e:
            raise InvalidInputError("format", text, f"cannot read it: {e.strerror or e}") from None
    return parse_format(text)


class _StringSink(Sink):
    """Common part: the format, the host-side clamp and the final frame on close."""

    def __init__(self, url: str, fmt: OutputFormat) -> None:
        super().__init__()
        self.url = url
        self.format = fmt
        self.sent = 0
        self.bytes_sent = 0
        self.write_errors = 0
        self._last: np.ndarray | None = None

    def _limit(self) -> float:
        return (self.limits or MotorLimits()).position

    def frame(self, angles: np.ndarray) -> bytes:
        """The bytes for ``angles`` [rad] after the host-side clamp (NaN: the last command, or 0)."""
        lim = self._limit()
        a = np.asarray(angles, float).reshape(-1)
        prev = self._last if self._last is not None else np.zeros(3)
        a = np.where(np.isfinite(a), a, prev[: len(a)])
        a = np.clip(a, -lim, lim)
        self._last = a
        return self.format.render(a, lim)

    def write(self, t: float, commanded: np.ndarray, dt: float) -> np.ndarray | None:
        if not self.estopped:  # after an e-stop nothing more is sent (the board holds)
            self._send(self.frame(commanded))
        return None

    def close(self) -> None:
        if self._last is not None and not self.estopped:
            with contextlib.suppress(DeviceError, OSError):
                self._send(self.format.render(self._last, self._limit()))  # the park frame once more
        self._close()

    def _send(self, data: bytes) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        pass

    def stats(self) -> dict[str, Any]:
        return {"frames_sent": self.sent, "bytes_sent": self.bytes_sent, "write_errors": self.write_errors}


class SerialStringSink(_StringSink):
    """Output strings to a serial port (pyserial: a device path or a pyserial URL)."""

    name = "serial-string"

    def __init__(self, url: str, rig: Any = None, **kw: Any) -> None:
        u = urlparse(url)
        q = {k: v[-1] for k, v in parse_qs(u.query, keep_blank_values=True).items()}
        super().__init__(url, _format_from_query(q, url))
        self.port = q.get("port") or unquote(u.path or u.netloc)
        if not self.port:
            raise InvalidInputError("url", url, "needs the serial port: serial-string:///dev/ttyUSB0?format=...")
        try:
            self.baud = int(q.get("baud", "115200"))
        except ValueError:
            raise InvalidInputError("baud", q.get("baud"), "must be an integer") from None
        if not 300 <= self.baud <= 4_000_000:
            raise InvalidInputError("baud", self.baud, "must be in 300..4000000")
        self._ser: Any = None

    def open(self, limits: MotorLimits) -> None:
        import serial

        super().open(limits)
        try:
            self._ser = serial.serial_for_url(self.port, baudrate=self.baud, timeout=0, write_timeout=0.05)
        except (serial.SerialException, ValueError, OSError) as e:
            raise DeviceError(f"{self.url}: cannot open {self.port}: {e}") from None
        self.name = f"serial-string {self.port}"

    def _send(self, data: bytes) -> None:
        import serial

        if self._ser is None:
            raise DeviceError(f"{self.url}: not open")
        try:
            self._ser.write(data)
            self.sent += 1
            self.bytes_sent += len(data)
        except (serial.SerialException, OSError) as e:  # a full buffer or a glitch: counted, the run goes on
            self.write_errors += 1
            if self.write_errors in (1, 10, 100, 1000):
                import logging

                logging.getLogger("p3dof.controllers").warning(
                    "%s: write failed (%s) [%d]", self.url, e, self.write_errors
                )

    def _close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.flush()
                self._ser.close()
            except Exception:  # closing a vanished port
                pass
            self._ser = None


class UdpStringSink(_StringSink):
    """Output strings as UDP datagrams to ``HOST:PORT``."""

    name = "udp-string"

    def __init__(self, url: str, rig: Any = None, **kw: Any) -> None:
        from p3dof.telemetry.base import host_port

        u = urlparse(url)
        q = {k: v[-1] for k, v in parse_qs(u.query, keep_blank_values=True).items()}
        super().__init__(url, _format_from_query(q, url))
        try:
            self.host, self.port = host_port(u.netloc, 0)
        except ValueError as e:
            raise InvalidInputError("url", url, str(e)) from None
        if not self.host or not self.port:
            raise InvalidInputError("url", url, "needs HOST:PORT: udp-string://192.168.1.50:4123?format=...")
        self._sock: socket.socket | None = None
        self._addr: Any = None

    def open(self, limits: MotorLimits) -> None:
        super().open(limits)
        try:
            info = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        except (OSError, UnicodeError) as e:
            raise DeviceError(f"{self.url}: cannot resolve {self.host}: {e}") from None
        self._sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self._addr = info[4]
        self.name = f"udp-string {self.host}:{self.port}"

    def _send(self, data: bytes) -> None:
        if self._sock is None:
            raise DeviceError(f"{self.url}: not open")
        try:
            self._sock.sendto(data, self._addr)
            self.sent += 1
            self.bytes_sent += len(data)
        except OSError:  # nobody listening (ICMP) or a full buffer: counted
            self.write_errors += 1

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
