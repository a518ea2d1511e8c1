"""The terminal status of ``p3dof run`` without ``--view``: one live line on a terminal (rewritten in
place a few times a second), a log line every few seconds when stderr is not a terminal.

Shown: packets per second from the source, the state (driving / waiting / paused / e-stop), the
limited cue (heave [mm], roll, pitch [deg]), the commanded motor angles [deg], the worst margin to
the motor position limit [deg] and the tick latency p50/p99 [ms] since the last line.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from p3dof.runtime.pipeline import Pipeline

__all__ = ["TerminalStatus"]


class TerminalStatus:
    """Pipeline observer printing the status line.

    Args:
        stream: Where to write (default stderr).
        interval: Seconds between lines on a terminal; ``log_interval`` when not a terminal.
    """

    def __init__(self, stream: TextIO | None = None, interval: float = 0.25, log_interval: float = 5.0) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval if self.tty else log_interval
        self._next = time.monotonic() + self.interval
        self._lat: list[float] = []
        self._accepted0 = 0
        self._t0 = time.monotonic()
        self.lines = 0
        self._width = 0

    def __call__(self, pipe: Pipeline, row: tuple[float, ...]) -> None:
        self._lat.append(row[-1])
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.interval
        self.write(self.line(pipe, row, now))

    def line(self, pipe: Pipeline, row: tuple[float, ...], now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        st = pipe.source.stats
        dt = max(1e-6, now - self._t0)
        rate = (st.accepted - self._accepted0) / dt
        self._accepted0, self._t0 = st.accepted, now
        ctl = pipe.controls
        if ctl is not None and ctl.estop:
            state = "E-STOP"
        elif ctl is not None and (ctl.paused or ctl.parked):
            state = "paused"
        elif row[22] > 0.5:
            state = "driving"
        else:
            s = pipe.latest
            state = f"waiting ({s.state.name.lower()})" if s is not None else "waiting"
        cmd = row[4:7]
        margin = math.degrees(pipe.limits.position - max(abs(x) for x in cmd))
        lat = sorted(self._lat) or [0.0]
        self._lat = []
        p50 = lat[len(lat) // 2] * 1e3
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] * 1e3
        return (
            f"t {row[0]:7.1f} s | {rate:5.0f} pkt/s | {state:<9} | cue heave {row[10] * 1e3:+6.1f} mm "
            f"roll {math.degrees(row[11]):+5.1f} pitch {math.degrees(row[12]):+5.1f} deg | motors "
            + " ".join(f"{math.degrees(x):+5.1f}" for x in cmd)
            + f" deg | margin {margin:4.1f} deg | tick p50 {p50:.2f} p99 {p99:.2f} ms"
        )

    def write(self, text: str) -> None:
        self.lines += 1
        try:
            if self.tty:
                pad = max(0, self._width - len(text))
                self.stream.write("\r" + text + " " * pad)
                self._width = len(text)
            else:
                self.stream.write("p3dof: " + text + "\n")
            self.stream.flush()
        except (OSError, ValueError):  # a closed terminal must not stop the run
            pass

    def close(self) -> None:
        """End the live line (a newline on a terminal)."""
        if self.tty and self.lines:
            try:
                self.stream.write("\n")
                self.stream.flush()
            except (OSError, ValueError):
                pass
