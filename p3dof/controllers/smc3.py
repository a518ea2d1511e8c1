"""SMC3 boards (``smc3://PORT``): the SMC3 Arduino firmware's serial frames, for DC-motor rigs.

Frame format (the SMC3 firmware's command parser, ``SMC3.ino``: a command is 5 bytes, ``[``, a
command letter, two data bytes, ``]``; for the targets ``A``, ``B``, ``C`` the data is the 10-bit
target ``high * 256 + low`` (0..1023) of motor 1, 2, 3; the firmware reads at 500000 baud and clips
targets to its own input limits). ``[ena]`` enables all motors (sent when the run opens).

p3dof's crank angle maps linearly from [-limit, +limit] onto each motor's pot range in the rig
file (``[smc3.motorN]`` ``pot_at_min`` / ``pot_at_max``, default 100 / 923, the firmware's default
clip); the host-side safety layer is the string sinks' (:mod:`p3dof.controllers.strings`): limits
and rate before the sink, clamp again here, a NaN holds, the park frame is sent again on close.

URL: ``smc3:///dev/ttyUSB0``, ``smc3://COM3`` or ``smc3://?port=loop://`` (any pyserial URL), with an
optional ``?baud=`` overriding the rig file's ``[smc3] baud``.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import parse_qs, quote, unquote, urlparse

from p3dof.controllers.strings import SerialStringSink
from p3dof.exceptions import InvalidInputError
from p3dof.model.limits import MotorLimits

__all__ = ["ENABLE", "Smc3Sink", "smc3_format"]

ENABLE = b"[ena]"


def smc3_format(pots: tuple[tuple[int, int], ...]) -> str:
    """The output-string format of the three SMC3 target frames for the pot ranges."""
    return "".join(f"[{c}{{m{n}:{lo}-{hi}:u16be}}]" for n, (c, (lo, hi)) in enumerate(zip("ABC", pots), start=1))


class Smc3Sink(SerialStringSink):
    """The three SMC3 target frames per control tick over serial."""

    name = "smc3"

    def __init__(self, url: str, rig: Any = None, **kw: Any) -> None:
        from p3dof.model.rigschema import Smc3

        settings = rig.smc3 if rig is not None else Smc3()
        u = urlparse(url)
        q = {k: v[-1] for k, v in parse_qs(u.query, keep_blank_values=True).items()}
        unknown = set(q) - {"port", "baud"}
        if unknown:
            raise InvalidInputError(
                "url", url, f"unknown setting(s) {', '.join(sorted(unknown))}; smc3 takes ?port=, ?baud="
            )
        port = q.get("port") or unquote(u.netloc + u.path)
        if not port:
            raise InvalidInputError("url", url, "needs the serial port: smc3:///dev/ttyUSB0 or smc3://COM3")
        baud = q.get("baud", str(settings.baud))
        fmt = smc3_format(settings.pots)
        super().__init__(f"serial-string://?port={quote(port)}&baud={quote(baud)}&format={quote(fmt)}", rig)
        self.url = url

    def open(self, limits: MotorLimits) -> None:
        super().open(limits)
        self.name = f"smc3 {self.port}"
        self._send(ENABLE)  # the firmware starts with the motors disabled
