"""MuJoCo model of the platform: the URDF through ``MjSpec``, sites at the closure points and
site-to-site connect equalities.

``MjSpec.from_string(urdf)`` reads the ``<mujoco><compiler fusestatic="false" .../></mujoco>`` block
the generator puts inside ``<robot>`` (otherwise MuJoCo fuses the fixed dummy links away). The URDF
``velocity`` attribute is not imported by MuJoCo: rate limits are passed to mink explicitly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from p3dof.engines.base import EngineModel, gauss_newton, pose_from_homogeneous
from p3dof.engines.constraints import parse_constraints
from p3dof.exceptions import DescriptionError
from p3dof.model.description import MOTOR_JOINTS, strip_mesh_visuals
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.values import Pose

__all__ = ["MujocoModel", "equality_residual"]


def equality_residual(model: Any, data: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's equality-constraint residual ``efc_pos`` and Jacobian ``efc_J`` rows at q (dense
    Jacobian required: ``model.opt.jacobian = mjJAC_DENSE``)."""
    import mujoco as mj

    data.qpos[:] = q
    mj.mj_kinematics(model, data)
    mj.mj_comPos(model, data)
    mj.mj_makeConstraint(model, data)
    rows = data.efc_type[: data.nefc] == mj.mjtConstraint.mjCNSTR_EQUALITY
    r = data.efc_pos[: data.nefc][rows]
    J = data.efc_J[: data.nefc * model.nv].reshape(data.nefc, model.nv)[rows]
    return r, J


class MujocoModel(EngineModel):
    """MuJoCo model of the platform. Build it with :meth:`~p3dof.engines.base.EngineModel.from_geometry`
    or :meth:`~p3dof.engines.base.EngineModel.from_urdf`.

    Args:
        urdf_text: URDF (with ``<constraint>`` elements) as text.
        geometry: The geometry the URDF was made from.

    Attributes:
        spec: The ``mujoco.MjSpec``.
        model, data: ``mujoco.MjModel`` / ``mujoco.MjData``.
    """

    engine = "mujoco"

    def __init__(self, urdf_text: str, geometry: PlatformGeometry) -> None:
        import mujoco

        super().__init__(urdf_text, geometry, parse_constraints(urdf_text))
        self._mj = mujoco
        # the generated parts' meshes are for viewing; MuJoCo would look for the files
        spec = mujoco.MjSpec.from_string(strip_mesh_visuals(self.urdf_text))
        for lp in self.loops:
            for side, link, xyz in (
                ("a", lp.predecessor, lp.predecessor_xyz),
                ("b", lp.successor, lp.successor_xyz),
            ):
                body = spec.body(link)
                if body is None:
                    raise DescriptionError(f"MuJoCo dropped link {link!r} (is fusestatic disabled?)", link)
                body.add_site(name=f"{lp.name}_{side}", pos=list(xyz), size=[0.005, 0.005, 0.005])
            spec.add_equality(
                type=mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                name1=f"{lp.name}_a",
                name2=f"{lp.name}_b",
                name=lp.name,
            )
        self.spec: Any = spec
        self.model: Any = spec.compile()
        self.data: Any = mujoco.MjData(self.model)
        self._index_joints([self.model.joint(i).name for i in range(self.model.njnt)], self.model.nq)
        self._site_pairs = [
            (self.model.site(f"{lp.name}_a").id, self.model.site(f"{lp.name}_b").id) for lp in self.loops
        ]
        self._closure: tuple[Any, Any] | None = None

    def q_index(self, joint: str) -> int:
        return int(self.model.jnt_qposadr[self.model.joint(joint).id])

    def _kinematics(self, q: np.ndarray) -> None:
        self.data.qpos[:] = q
        self._mj.mj_kinematics(self.model, self.data)

    def closure_residual(self, q: np.ndarray) -> np.ndarray:
        """p_successor - p_predecessor per loop, world axes [m] (sign as Pinocchio's world form)."""
        self._kinematics(np.asarray(q, float))
        return np.concatenate([self.data.site_xpos[b] - self.data.site_xpos[a] for a, b in self._site_pairs])

    def plate_pose(self, q: np.ndarray) -> Pose:
        self._kinematics(np.asarray(q, float))
        b = self.model.body("plate").id
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[b].reshape(3, 3)
        T[:3, 3] = self.data.xpos[b]
        return pose_from_homogeneous(T, self.home_height)

    def ball_points(self, q: np.ndarray) -> np.ndarray:
        self._kinematics(np.asarray(q, float))
        return np.array([self.data.xpos[self.model.body(f"plate_c{n}").id] for n in (1, 2, 3)])

    def _closure_model(self) -> tuple[Any, Any]:
        """A copy with contacts off and a dense Jacobian, for the closure residual (made once)."""
        if self._closure is None:
            mj = self._mj
            spec = self.spec.copy()
            spec.option.disableflags |= mj.mjtDisableBit.mjDSBL_CONTACT
            spec.option.jacobian = mj.mjtJacobian.mjJAC_DENSE
            m = spec.compile()
            self._closure = (m, mj.MjData(m))
        return self._closure

    def close_loops(self, q: np.ndarray, *, tol: float = 1e-13, max_iterations: int = 20) -> np.ndarray:
        """Close the loops with MuJoCo's own ``efc_pos``/``efc_J``, passive joints only."""
        model, data = self._closure_model()
        q = np.asarray(q, float)
        return gauss_newton(
            lambda x: equality_residual(model, data, x),
            q,
            self.passive_idx,
            tol,
            max_iterations,
            "MuJoCo",
            q[self.motor_idx],
        )

    def _assemble_step(self, motor_angles: np.ndarray, q: np.ndarray, tol: float, max_iterations: int) -> np.ndarray:
        """Assemble with the motors held by joint equalities: ``mj_makeConstraint`` then gives
        MuJoCo's equality residuals (connects and joint equalities) and their Jacobian, and
        Gauss-Newton over all joints drives them to zero. Nothing of p3dof's IK or of Pinocchio is
        used, so the result is an independent reference. (A dynamic relaxation with ``mj_step``
        also closes the loops, but its soft constraints stall around 1e-3 m with a 95 kg seat on
        massless gimbal links, far from the 1e-9 m needed for a reference.)"""
        mj = self._mj
        spec = self.spec.copy()
        spec.option.disableflags |= mj.mjtDisableBit.mjDSBL_CONTACT
        spec.option.jacobian = mj.mjtJacobian.mjJAC_DENSE
        for n, jname in enumerate(MOTOR_JOINTS):
            spec.add_equality(type=mj.mjtEq.mjEQ_JOINT, name1=jname, data=[motor_angles[n]] + [0.0] * 11)
        model = spec.compile()
        data = mj.MjData(model)
        return gauss_newton(
            lambda x: equality_residual(model, data, x),
            np.array(q, float),
            np.arange(model.nv),
            tol,
            max_iterations,
            "MuJoCo",
            motor_angles,
        )
