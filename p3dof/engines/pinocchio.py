"""Pinocchio model of the platform: the URDF tree plus one point-anchor constraint per loop.

Pinocchio 4: ``pin.PointAnchorConstraintModel(model, jointA, placementA, jointB, placementB)`` per
loop, stacked in a ``StdVec_ConstraintModel``; residual ``constraint_position_error``, Jacobian
through ``getConstraintsJacobian``. Items of ``StdVec_ConstraintData`` are type-erased copies, so
per-loop residuals are read from typed ``PointAnchorConstraintData`` kept beside them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from p3dof.engines.base import EngineModel, gauss_newton, pose_from_homogeneous
from p3dof.engines.constraints import parse_constraints
from p3dof.exceptions import DescriptionError
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.values import Pose

__all__ = ["PinocchioModel"]


class PinocchioModel(EngineModel):
    """Pinocchio model of the platform with its loop closures.

    Build it with :meth:`~p3dof.engines.base.EngineModel.from_geometry` or
    :meth:`~p3dof.engines.base.EngineModel.from_urdf`.

    Args:
        urdf_text: URDF (with ``<constraint>`` elements) as text.
        geometry: The geometry the URDF was made from.

    Attributes:
        model, data: ``pinocchio.Model`` / ``pinocchio.Data``.
        constraint_models, constraint_datas: ``pin.StdVec_ConstraintModel`` of
            ``PointAnchorConstraintModel`` (one per loop) and their data.
    """

    engine = "pinocchio"

    def __init__(self, urdf_text: str, geometry: PlatformGeometry) -> None:
        import pinocchio as pin

        super().__init__(urdf_text, geometry, parse_constraints(urdf_text))
        self._pin = pin
        self.model: Any = pin.buildModelFromXML(self.urdf_text)
        self.data: Any = self.model.createData()
        self.constraint_models = pin.StdVec_ConstraintModel()
        self.constraint_datas = pin.StdVec_ConstraintData()
        self._cms: list[Any] = []  # typed copies for per-constraint residuals
        self._cds: list[Any] = []
        for lp in self.loops:
            fa = self.model.frames[self.frame_id(lp.predecessor)]
            fb = self.model.frames[self.frame_id(lp.successor)]
            pa = fa.placement * pin.SE3(np.eye(3), np.asarray(lp.predecessor_xyz))
            pb = fb.placement * pin.SE3(np.eye(3), np.asarray(lp.successor_xyz))
            cm = pin.PointAnchorConstraintModel(self.model, fa.parentJoint, pa, fb.parentJoint, pb)
            cm.name = lp.name
            self._cms.append(cm)
            self._cds.append(cm.createData())
            self.constraint_models.append(cm)
            self.constraint_datas.append(cm.createData())
        self._index_joints([self.model.names[i] for i in range(1, self.model.njoints)], self.model.nq)
        self.plate_frame = self.frame_id("plate")

    # ------------------------------------------------------------------------ helpers
    def frame_id(self, name: str) -> int:
        """Frame index of ``name``; the error lists the frames that exist."""
        if not self.model.existFrame(name):
            names = [f.name for f in self.model.frames]
            raise DescriptionError(f"frame {name!r} not in the model; frames: {', '.join(names)}", name)
        return int(self.model.getFrameId(name))

    def q_index(self, joint: str) -> int:
        return int(self.model.joints[self.model.getJointId(joint)].idx_q)

    def _update(self, q: np.ndarray, jacobians: bool = True) -> None:
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
        for cm, cd in zip(self._cms, self._cds):
            cm.calc(self.model, self.data, cd)

    # ------------------------------------------------------------------ closures
    def closure_residual(self, q: np.ndarray, *, world: bool = True) -> np.ndarray:
        """Stacked closure residuals (3 per loop) [m].

        ``world=True`` gives p_successor - p_predecessor in world axes (as MuJoCo's connect);
        ``world=False`` gives Pinocchio's native residual, expressed in the predecessor frame.
        """
        self._update(np.asarray(q, float), jacobians=False)
        out = []
        for cd in self._cds:
            e = np.array(cd.constraint_position_error)
            out.append(cd.oMc1.rotation @ e if world else e)
        return np.concatenate(out)

    def closure_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian of the native (predecessor-frame) closure residual, shape (3 * loops, nv)."""
        return self.closure_and_jacobian(q)[1]

    def closure_jacobian_stacked(self, q: np.ndarray) -> np.ndarray:
        """The same Jacobian through ``pin.getConstraintsJacobian`` on the StdVec containers."""
        self._update(np.asarray(q, float))
        for cm, cd in zip(self.constraint_models, self.constraint_datas):
            cm.calc(self.model, self.data, cd)
        return np.array(
            self._pin.getConstraintsJacobian(self.model, self.data, self.constraint_models, self.constraint_datas)
        )

    def closure_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Native residual and its Jacobian from one kinematics pass."""
        self._update(np.asarray(q, float))
        r = np.concatenate([np.array(cd.constraint_position_error) for cd in self._cds])
        J = np.vstack([cm.jacobian(self.model, self.data, cd) for cm, cd in zip(self._cms, self._cds)])
        return r, J

    def close_loops(self, q: np.ndarray, *, tol: float = 1e-13, max_iterations: int = 20) -> np.ndarray:
        q = np.asarray(q, float)
        return gauss_newton(
            self.closure_and_jacobian, q, self.passive_idx, tol, max_iterations, "Pinocchio", q[self.motor_idx]
        )

    # ---------------------------------------------------------------- frames / pose
    def frame_placement(self, q: np.ndarray, frame: str) -> np.ndarray:
        """4x4 world placement of a frame."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        fid = self.frame_id(frame)
        return np.array(pin.updateFramePlacement(self.model, self.data, fid).homogeneous)

    def plate_pose(self, q: np.ndarray) -> Pose:
        return pose_from_homogeneous(self.frame_placement(q, "plate"), self.home_height)

    def evaluate(self, q: np.ndarray) -> tuple[Pose, np.ndarray]:
        """Plate pose and world-frame closure residual [m] from one kinematics pass."""
        pin = self._pin
        q = np.asarray(q, float)
        pin.forwardKinematics(self.model, self.data, q)
        out = []
        for cm, cd in zip(self._cms, self._cds):
            cm.calc(self.model, self.data, cd)
            out.append(cd.oMc1.rotation @ np.array(cd.constraint_position_error))
        T = pin.updateFramePlacement(self.model, self.data, self.plate_frame).homogeneous
        return pose_from_homogeneous(T, self.home_height), np.concatenate(out)

    def ball_points(self, q: np.ndarray) -> np.ndarray:
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return np.array(
            [
                pin.updateFramePlacement(self.model, self.data, self.frame_id(f"plate_c{n}")).translation
                for n in (1, 2, 3)
            ]
        )
