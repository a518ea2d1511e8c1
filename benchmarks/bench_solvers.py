"""Solver comparison benchmark: step time, full-solve time and accuracy against the closed form.

Run ``python benchmarks/bench_solvers.py [--steps N]`` (``make bench``). Prints figures; asserts nothing.
Beside ``p3dof bench`` (the comparison users read) it reports the backend part of a step alone
(``Result.solve_time``); it is a developer script, not shipped in the wheel.

* step: a 100 Hz tick on a smooth trajectory of heave, roll and pitch inside the workspace; the wall
  time of ``Solver.step`` (backend work + safety layer + loop projection + result evaluation), and
  the backend part alone (``Result.solve_time``);
* solve: ``Solver.solve`` from home to random reachable targets;
* accuracy: the largest motor-angle difference to the closed form, and the largest closure residual.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import time
from dataclasses import dataclass

import numpy as np

import p3dof
import solvers


def trajectory(n: int, dt: float) -> list[p3dof.Target]:
    t = np.arange(n) * dt
    return [
        p3dof.Target(
            0.025 * math.sin(1.3 * x), math.radians(7) * math.sin(0.9 * x + 1), math.radians(6) * math.sin(0.7 * x)
        )
        for x in t
    ]


@dataclass(frozen=True)
class SolverFigures:
    """What one backend did on the benchmark (times on this machine, deviations vs the closed form)."""

    solver: str
    step_median_us: float
    step_p99_us: float
    step_backend_median_us: float
    solve_median_ms: float
    solve_iterations_median: float
    track_max_dev_deg: float
    solve_max_dev_deg: float
    max_closure_m: float


def run(steps: int = 2000, solves: int = 100) -> list[SolverFigures]:
    platform = p3dof.Platform()
    dt = 0.01
    traj = trajectory(steps, dt)
    rng = np.random.default_rng(0)
    goals: list[tuple[p3dof.Target, np.ndarray]] = []
    while len(goals) < solves:
        t = p3dof.Target(*rng.uniform([-0.05, -0.25, -0.25], [0.05, 0.25, 0.25]))
        with contextlib.suppress(p3dof.UnreachableError):
            goals.append((t, platform.inverse(t).motor_angles))
    rows: list[SolverFigures] = []
    for name in solvers.available():
        s = solvers.create(name, platform)
        wall, core, dev, clo = [], [], 0.0, 0.0
        for k, target in enumerate(traj):
            t0 = time.perf_counter()
            r = s.step(target, dt)
            wall.append(time.perf_counter() - t0)
            core.append(r.solve_time)
            if k > 50:  # after the start-up transient the tracking is exact
                dev = max(dev, float(np.max(np.abs(r.motor_angles - platform.inverse(target).motor_angles))))
            clo = max(clo, r.closure_residual)
        st, sdev, iters = [], 0.0, []
        for target, ref in goals:
            s.reset()
            t0 = time.perf_counter()
            r = s.solve(target)
            st.append(time.perf_counter() - t0)
            sdev = max(sdev, float(np.max(np.abs(r.motor_angles - ref))))
            iters.append(r.iterations)
        rows.append(
            SolverFigures(
                solver=name,
                step_median_us=float(np.median(wall) * 1e6),
                step_p99_us=float(np.percentile(wall, 99) * 1e6),
                step_backend_median_us=float(np.median(core) * 1e6),
                solve_median_ms=float(np.median(st) * 1e3),
                solve_iterations_median=float(np.median(iters)),
                track_max_dev_deg=math.degrees(dev),
                solve_max_dev_deg=math.degrees(sdev),
                max_closure_m=clo,
            )
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000, help="100 Hz steps per backend (default 2000)")
    ap.add_argument("--solves", type=int, default=100, help="full solves per backend (default 100)")
    a = ap.parse_args(argv)
    rows = run(a.steps, a.solves)
    print(
        f"{'solver':<14}{'step med [us]':>14}{'p99 [us]':>10}{'backend [us]':>14}{'solve [ms]':>12}"
        f"{'iters':>7}{'track dev [deg]':>17}{'solve dev [deg]':>17}{'closure [m]':>13}"
    )
    for r in rows:
        print(
            f"{r.solver:<14}{r.step_median_us:>14.1f}{r.step_p99_us:>10.1f}{r.step_backend_median_us:>14.1f}"
            f"{r.solve_median_ms:>12.3f}{r.solve_iterations_median:>7.0f}{r.track_max_dev_deg:>17.2e}"
            f"{r.solve_max_dev_deg:>17.2e}{r.max_closure_m:>13.1e}"
        )


if __name__ == "__main__":
    main()
