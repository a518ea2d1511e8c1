"""Cueing cost per tick on the bundled session: the classical washout vs the MPC (solve time median
and p99, fallbacks), and each one's perceived-motion score. Run: python benchmarks/bench_cueing.py"""

import time

import numpy as np

from p3dof.cueing import assess_report, load_profile
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import open_source


def main() -> None:
    for name, prof in (("classical", None), ("mpc", "mpc")):
        pipe = Pipeline(open_source("sample"), profile=load_profile(prof), rate=100)
        t0 = time.perf_counter()
        rep = pipe.run_offline(progress=False)
        wall = time.perf_counter() - t0
        q = assess_report(rep, pipe.platform)
        lat = f"tick p50 {rep.summary.latency_ms_p50:.3f} ms, p99 {rep.summary.latency_ms_p99:.3f} ms"
        line = f"{name:<10} score {q.score:+.3f}  {lat}  ({len(rep.t)} ticks in {wall:.1f} s)"
        t = pipe.cueing.timing()  # the MPC's solves (nothing for the washout)
        if t:
            share = t["solve_ms_p99"] / (1e3 / pipe.rate)
            line += (
                f"\n{'':<10} MPC solve p50 {t['solve_ms_p50']:.2f} ms, p99 {t['solve_ms_p99']:.2f} ms "
                f"({share:.0%} of the {1e3 / pipe.rate:.0f} ms tick), {t['fallbacks']:.0f} fallbacks"
            )
        print(line)
    print("(numpy", np.__version__ + ")")


if __name__ == "__main__":
    main()
