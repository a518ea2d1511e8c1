"""Track a moving target with every IK backend at 100 Hz and compare with the closed form.

Run: python examples/compare_solvers.py
"""

import math

import numpy as np

import p3dof
import solvers


def main() -> None:
    platform = p3dof.Platform()
    dt = 0.01
    for name in solvers.available():
        s = solvers.create(name, platform, max_rate=math.radians(120))
        worst = 0.0
        for k in range(200):
            t = k * dt
            target = p3dof.Target(
                0.02 * math.sin(2 * t), math.radians(6) * math.sin(3 * t), math.radians(5) * math.cos(2 * t)
            )
            r = s.step(target, dt)
            if k > 20:
                worst = max(worst, float(np.max(np.abs(r.motor_angles - platform.inverse(target).motor_angles))))
        print(
            f"{name:<13} last step {r.solve_time * 1e6:7.1f} us, worst tracking deviation {math.degrees(worst):.4f} deg, "
            f"closure {r.closure_residual:.1e} m"
        )


if __name__ == "__main__":
    main()
