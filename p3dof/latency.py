"""Latency from a telemetry datagram's arrival to what was done with it, recorded as it happens.

One :class:`LatencyLog` per run: the pipeline (or the device link's writer thread, which writes the
setpoint frames) adds one figure per datagram that reached the output, and the run summary, the
live view and ``p3dof bench`` read its percentiles. The clock is :func:`time.time` (the kernel's
receive stamps are in it); a figure below zero (the wall clock stepped back, e.g. NTP) is counted
and left out, not reported as a latency.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import numpy as np

__all__ = ["LatencyLog"]


class LatencyLog:
    """Latencies [s], the newest ``keep`` of them for the percentiles, count and maximum of all.

    Safe to add from one thread while another reads the summary.

    Args:
        to: What the latency runs to, for people (``"frame written to the device"``).
        clock: How the arrival was stamped (``"kernel"`` or ``"read"``, see
            :attr:`p3dof.telemetry.base.Source.arrival_clock`).
        keep: Figures kept for the percentiles (a live run can last hours).
    """

    def __init__(self, to: str, clock: str = "", keep: int = 65536) -> None:
        self.to = to
        self.clock = clock
        self._recent: deque[float] = deque(maxlen=keep)
        self._lock = threading.Lock()
        self.count = 0
        self.max_s = 0.0
        self.clock_steps = 0

    def add_since(self, arrival: float | None) -> None:
        """One datagram's latency: from ``arrival`` [s, :func:`time.time`] to now (None: nothing)."""
        if arrival is not None:
            self.add(time.time() - arrival)

    def add(self, seconds: float) -> None:
        if not math.isfinite(seconds) or seconds < 0.0:
            self.clock_steps += 1
            return
        with self._lock:
            self._recent.append(seconds)
            self.count += 1
            self.max_s = max(self.max_s, seconds)

    def summary(self, clock: str | None = None) -> dict[str, object] | None:
        """``{"to", "clock", "n", "p50_ms", "p99_ms", "max_ms", "clock_steps"}`` (p50/p99 of the newest
        figures, max of all), or None before the first figure; ``clock`` says how the arrivals were
        stamped when the log was made before anyone knew (``--source auto`` learns it on detection)."""
        with self._lock:
            if not self.count:
                return None
            recent = np.fromiter(self._recent, float, len(self._recent))
            n, worst = self.count, self.max_s
        p50, p99 = np.percentile(recent, [50, 99])
        return {
            "to": self.to,
            "clock": self.clock if clock is None else clock,
            "n": n,
            "p50_ms": float(p50) * 1e3,
            "p99_ms": float(p99) * 1e3,
            "max_ms": worst * 1e3,
            "clock_steps": self.clock_steps,
        }
