"""Benchmark of the URDF engines: one Pinocchio FK + closure Jacobian, MuJoCo kinematics, assembly.

Prints figures; asserts nothing. Run: ``python benchmarks/bench_models.py``.
"""

from __future__ import annotations

import time

import numpy as np

import p3dof
from p3dof.model import MujocoModel, PinocchioModel


def _median(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main() -> None:
    import mujoco
    import pinocchio as pin

    pm, mm = PinocchioModel(), MujocoModel()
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

    print(f"Pinocchio FK + joint Jacobians + 2 closure Jacobians (raw calls): {_median(raw, 20000) * 1e6:7.2f} us")
    print(
        f"PinocchioModel.closure_and_jacobian (with numpy copies):         {_median(lambda: pm.closure_and_jacobian(q), 5000) * 1e6:7.2f} us"
    )

    def mjk():
        mm.data.qpos[:] = q
        mujoco.mj_kinematics(mm.model, mm.data)

    print(f"MuJoCo mj_kinematics:                                            {_median(mjk, 20000) * 1e6:7.2f} us")
    print(
        f"PinocchioModel.assemble (from home, homotopy):                  {_median(lambda: pm.assemble(sol.motor_angles), 200) * 1e3:7.2f} ms"
    )
    print(
        f"PinocchioModel.assemble (warm start):                            {_median(lambda: pm.assemble(sol.motor_angles, q), 2000) * 1e6:7.2f} us"
    )
    print(
        f"MujocoModel.assemble (from home, homotopy):                      {_median(lambda: mm.assemble(sol.motor_angles), 50) * 1e3:7.2f} ms"
    )


if __name__ == "__main__":
    main()
