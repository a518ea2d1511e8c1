"""Benchmark of the URDF engines: one Pinocchio FK + closure Jacobian, MuJoCo kinematics, assembly.

Prints figures; asserts nothing. Run: ``python benchmarks/bench_models.py``.
"""

from __future__ import annotations

from _timing import median_time

import p3dof
from p3dof.engines.mujoco import MujocoModel
from p3dof.engines.pinocchio import PinocchioModel


def main() -> None:
    import mujoco
    import pinocchio as pin

    pm, mm = PinocchioModel.from_geometry(p3dof.TABLE_I), MujocoModel.from_geometry(p3dof.TABLE_I)
    sol = p3dof.Platform().inverse(p3dof.Target(0.02, 0.08, -0.06))
    q = pm.assemble(sol.motor_angles)
    model, data = pm.model, pm.data
    cms, cds = pm._cms, pm._cds

    def raw():
        pin.forwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        for cm, cd in zip(cms, cds):
            cm.calc(model, data, cd)
            cm.jacobian(model, data, cd)

    def mjk():
        mm.data.qpos[:] = q
        mujoco.mj_kinematics(mm.model, mm.data)

    rows = [
        ("Pinocchio FK + joint Jacobians + 2 closure Jacobians (raw)", median_time(raw, 20000), "us"),
        (
            "PinocchioModel.closure_and_jacobian (numpy copies)",
            median_time(lambda: pm.closure_and_jacobian(q), 5000),
            "us",
        ),
        ("MuJoCo mj_kinematics", median_time(mjk, 20000), "us"),
        (
            "PinocchioModel.assemble (from home, homotopy)",
            median_time(lambda: pm.assemble(sol.motor_angles), 200),
            "ms",
        ),
        ("PinocchioModel.assemble (warm start)", median_time(lambda: pm.assemble(sol.motor_angles, q), 2000), "us"),
        ("MujocoModel.assemble (from home, homotopy)", median_time(lambda: mm.assemble(sol.motor_angles), 50), "ms"),
    ]
    for label, t, unit in rows:
        print(f"{label:<62s} {t * (1e6 if unit == 'us' else 1e3):8.2f} {unit}  (median)")


if __name__ == "__main__":
    main()
