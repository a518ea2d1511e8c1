"""Inverse and forward kinematics of the paper's platform, with branch tracking along a path.

Run: python examples/ik_and_fk.py
"""

import math

import numpy as np

import p3dof


def main() -> None:
    platform = p3dof.Platform()  # Table I geometry, motors +/-45 deg
    target = p3dof.Target(heave=0.02, roll=math.radians(5), pitch=math.radians(-4))
    sol = platform.inverse(target)
    print("motor angles [deg]:", np.round(np.degrees(sol.motor_angles), 4))
    print(
        f"parasitic motion: x {sol.pose.x * 1e3:+.3f} mm, y {sol.pose.y * 1e3:+.3f} mm, yaw {math.degrees(sol.pose.yaw):+.4f} deg"
    )

    fk = platform.forward(sol.motor_angles)
    print(f"FK back: heave {fk.pose.heave * 1e3:.6f} mm in {fk.iterations} Newton iterations")

    # follow a path, each solution seeded with the previous one (the paper's recursive method)
    prev = None
    for h in np.linspace(0.0, 0.06, 7):
        prev = platform.inverse(p3dof.Target(heave=h), previous=prev)
        print(
            f"heave {h * 1e3:5.1f} mm -> motors {np.degrees(prev.motor_angles[0]):6.2f} deg, branch {prev.branches[0]}"
        )

    try:
        platform.inverse(p3dof.Target(heave=-0.09))
    except p3dof.UnreachableError as e:
        print("unreachable:", e)
    print("saturated:", platform.inverse(p3dof.Target(heave=-0.09), saturate=True).target)


if __name__ == "__main__":
    main()
