"""Cost of the closed-loop dynamics and of the sizing / design tools. Run:
python benchmarks/bench_dynamics.py"""

import math
import time

import numpy as np
from _timing import median_time

from p3dof.exceptions import GeometryError
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.runtime.pipeline import Pipeline
from p3dof.sizing.design import Bounds, evaluate_candidate
from p3dof.sizing.dynamics import PlatformDynamics
from p3dof.sizing.torque import assess_torque
from p3dof.telemetry import open_source


def main() -> None:
    dyn = PlatformDynamics()
    th, w, a = np.array([0.1, -0.05, 0.2]), np.array([0.5, 0.2, -0.3]), np.array([3.0, 1.0, -2.0])
    dyn.torques(th, w, a)
    t1 = median_time(lambda: dyn.torques(th, w, a), 300)
    t2 = median_time(lambda: dyn.holding_torques(th), 300)
    print(f"inverse dynamics (assembly warm-started + RNEA + closure projection): {t1 * 1e3:.3f} ms per state")
    print(f"holding torques: {t2 * 1e3:.3f} ms per pose")
    rep = Pipeline(open_source("sample")).run_offline(progress=False)
    t0 = time.perf_counter()
    assess_torque(rep.t, rep.actual, active=rep.active, dynamics=dyn)
    wall = time.perf_counter() - t0
    print(
        f"torque report of the bundled session ({len(rep.t)} ticks): {wall:.2f} s ({wall / len(rep.t) * 1e3:.3f} ms/tick;"
        f" one hour at 100 Hz: ~{wall / len(rep.t) * 360000 / 60:.1f} min)"
    )
    b = Bounds.around(TABLE_I)
    lo, hi = b.lo_hi()
    rng = np.random.default_rng(0)
    geos = []
    while len(geos) < 100:
        x = lo + rng.random(5) * (hi - lo)
        try:
            geos.append(PlatformGeometry(R=x[0], r=x[1], l1=x[2], l2=x[3], motor_limit=x[4]))
        except GeometryError:
            continue
    t0 = time.perf_counter()
    for g in geos:
        evaluate_candidate(g, task_tilt=math.radians(6))
    per = (time.perf_counter() - t0) / len(geos)
    print(f"design: {per * 1e3:.1f} ms per candidate ({1 / per:.0f} candidates/s; 2000 in {2000 * per:.0f} s)")


if __name__ == "__main__":
    main()
