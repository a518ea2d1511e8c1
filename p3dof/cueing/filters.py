"""Filter primitives of the cueing: continuous-time transfer functions run in discrete time, and a
rate limiter.

Filters are continuous-time transfer functions discretised with the bilinear (Tustin) transform for
whatever step they are called with (coefficients are recomputed when ``dt`` changes), so the same
profile behaves the same at 100 Hz or 1 kHz.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["RateLimiter", "TransferFunction"]


class TransferFunction:
    """A continuous SISO transfer function b(s)/a(s) run in discrete time (Tustin, any dt).

    Args:
        b, a: Polynomial coefficients in s, highest power first (len(b) <= len(a)).
    """

    def __init__(self, b: ArrayLike, a: ArrayLike) -> None:
        self.b = np.atleast_1d(np.asarray(b, float))
        self.a = np.atleast_1d(np.asarray(a, float))
        self.n = len(self.a) - 1
        self.b = np.r_[np.zeros(self.n + 1 - len(self.b)), self.b]
        self._dt: float | None = None
        self._bd: list[float] = []
        self._ad: list[float] = []
        self.reset()

    def reset(self) -> None:
        self._x = [0.0] * self.n  # past inputs, newest first
        self._y = [0.0] * self.n  # past outputs

    def _discretise(self, dt: float) -> None:
        # substitute s = (2/dt)(1 - z^-1)/(1 + z^-1); multiply through by (1 + z^-1)^n
        n, k = self.n, 2.0 / dt
        num = np.zeros(n + 1)
        den = np.zeros(n + 1)
        for i in range(n + 1):  # coefficient of s^(n-i)
            p = n - i
            poly = np.array([1.0])
            for _ in range(p):
                poly = np.convolve(poly, [k, -k])
            for _ in range(n - p):
                poly = np.convolve(poly, [1.0, 1.0])
            num += self.b[i] * poly
            den += self.a[i] * poly
        self._bd = [float(v) for v in num / den[0]]
        self._ad = [float(v) for v in den / den[0]]
        self._dt = dt

    def __call__(self, u: float, dt: float) -> float:
        if self._dt is None or abs(dt - self._dt) > 1e-9 * max(dt, 1e-12):
            self._discretise(dt)
        b, a, xs, ys = self._bd, self._ad, self._x, self._y
        y = b[0] * u
        for i in range(self.n):
            y += b[i + 1] * xs[i] - a[i + 1] * ys[i]
        if self.n:
            xs.insert(0, u)
            xs.pop()
            ys.insert(0, y)
            ys.pop()
        return y


class RateLimiter:
    """Limits how fast a signal may change [units/s]."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.y = 0.0

    def reset(self, y: float = 0.0) -> None:
        self.y = y

    def __call__(self, u: float, dt: float) -> float:
        step = self.rate * dt
        self.y += min(step, max(-step, u - self.y))
        return self.y
