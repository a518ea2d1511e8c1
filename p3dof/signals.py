"""Small signal helpers shared by the perception report and the dynamics (SI units)."""

from __future__ import annotations

import numpy as np

__all__ = ["SMOOTH_S", "smooth"]

SMOOTH_S = 0.05
"""Window [s] of the centred moving average over the actual motor angles before they are
differentiated: a stepper's microstep staircase would otherwise read as rate spikes the mechanics
never pass on (50 ms: a first null at 20 Hz, flat below ~5 Hz)."""


def smooth(x: np.ndarray, window_s: float, dt: float) -> np.ndarray:
    """Centred moving average of ``x`` (N, ...) over ``window_s`` (edges: the available samples).
    A non-finite sample makes only the windows that contain it NaN."""
    x = np.asarray(x, float)
    w = max(1, round(window_s / dt))
    if w <= 1 or len(x) < 2:
        return x
    h = w // 2
    bad = ~np.isfinite(x)
    zero = np.zeros((1, *x.shape[1:]))
    c = np.cumsum(np.concatenate([zero, np.where(bad, 0.0, x)]), axis=0)
    cb = np.cumsum(np.concatenate([zero, bad.astype(float)]), axis=0)
    i = np.arange(len(x))
    lo, hi = np.maximum(0, i - h), np.minimum(len(x), i + h + 1)
    out: np.ndarray = (c[hi] - c[lo]) / (hi - lo).reshape(-1, *([1] * (x.ndim - 1)))
    return np.where(cb[hi] - cb[lo] > 0, np.nan, out)
