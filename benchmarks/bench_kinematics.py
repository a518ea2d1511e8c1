"""Benchmark of the closed-form kinematics. Prints figures; asserts nothing.

Run: ``make bench`` or ``python benchmarks/bench_kinematics.py``.
"""

from __future__ import annotations

import math

import numpy as np
from _timing import median_time

import p3dof


def main() -> None:
    platform = p3dof.Platform()
    rng = np.random.default_rng(0)
    t = p3dof.Target(0.02, math.radians(5), math.radians(-4))
    prev = platform.inverse(t)
    platform.inverse(t, previous=prev)
    inv = median_time(lambda: platform.inverse(t, previous=prev), 5000)
    inv0 = median_time(lambda: platform.inverse(t), 5000)
    fk = median_time(lambda: platform.forward(prev.motor_angles, previous=prev), 2000)
    fk_cold = median_time(lambda: platform.forward(prev.motor_angles), 2000)
    print(f"closed-form inverse (previous given): median {inv * 1e6:8.1f} us/call")
    print(f"closed-form inverse (home branch):    median {inv0 * 1e6:8.1f} us/call")
    print(f"Newton forward (warm start):          median {fk * 1e6:8.1f} us/call")
    print(f"Newton forward (from home knee):      median {fk_cold * 1e6:8.1f} us/call")
    for n in (1_000, 100_000, 1_000_000):
        h = rng.uniform(-0.06, 0.06, n)
        r = rng.uniform(-0.3, 0.3, n)
        p = rng.uniform(-0.3, 0.3, n)
        dt = median_time(lambda h=h, r=r, p=p: platform.inverse_batch(h, r, p), 5 if n > 100_000 else 20)
        b = platform.inverse_batch(h, r, p)
        print(
            f"inverse_batch N={n:>9,}: {dt * 1e3:8.2f} ms  -> {n / dt / 1e6:6.2f} M poses/s "
            f"({b.reachable.mean() * 100:.1f}% reachable)"
        )


if __name__ == "__main__":
    main()
