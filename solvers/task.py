"""The heave/roll/pitch task: error and Jacobian, exactly as the conventions define the coordinates.

Error ``e = [z_P - h0 - heave*, roll - roll*, pitch - pitch*]`` with roll/pitch the Z-Y-X Euler angles
of the plate. Its Jacobian maps joint velocities v to d/dt e:

* row 0: the world z row of the plate-origin linear Jacobian;
* rows 1-2: the first two rows of ``E(roll, pitch, yaw)^-1 J_w``, where J_w is the world-frame angular
  Jacobian and ``omega = E [roll', pitch', yaw']`` with
  ``E = [[cy cp, -sy, 0], [sy cp, cy, 0], [-sp, 0, 1]]``.

This is not an SE(3) log error with per-axis costs, which would act along the plate's own tilted axes.
"""

from __future__ import annotations

import math

import numpy as np

from p3dof.engines.pinocchio import PinocchioModel
from p3dof.model.values import Target, euler_zyx


def euler_rate_matrix_inv(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """E^-1 such that [roll', pitch', yaw'] = E^-1 omega_world (Z-Y-X Euler)."""
    del roll
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    E = np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])
    return np.linalg.inv(E)


TASK_ERROR_CLIP = np.array([0.2, 1.0, 1.0])
"""Largest task error a differential step acts on: heave [m], roll, pitch [rad]. A target far out of
reach (even 1e308) then gives the same bounded, finite QP data as one just beyond the workspace
edge: the step still points at it and saturates at the limits."""


def task_error(R: np.ndarray, z: float, home_height: float, target: Target) -> np.ndarray:
    """Task error ``achieved - target`` (heave [m], roll, pitch [rad]), exact."""
    roll, pitch, _ = euler_zyx(R)
    return np.array([z - home_height - target.heave, roll - target.roll, pitch - target.pitch])


def clip_task_error(e: np.ndarray) -> np.ndarray:
    """The error a differential step acts on: clipped per component to :data:`TASK_ERROR_CLIP`."""
    return np.asarray(np.clip(e, -TASK_ERROR_CLIP, TASK_ERROR_CLIP))


def task_jacobian(R: np.ndarray, jac_lin_world: np.ndarray, jac_ang_world: np.ndarray) -> np.ndarray:
    """3 x nv task Jacobian from the plate's world-frame linear and angular Jacobians."""
    roll, pitch, yaw = euler_zyx(R)
    Einv = euler_rate_matrix_inv(roll, pitch, yaw)
    rates = Einv @ jac_ang_world
    return np.vstack([jac_lin_world[2], rates[0], rates[1]])


class PinocchioTask:
    """Task error and Jacobian evaluated with Pinocchio on a :class:`p3dof.engines.pinocchio.PinocchioModel`."""

    def __init__(self, pm: PinocchioModel) -> None:
        import pinocchio as pin

        self._pin = pin
        self.pm = pm
        self.fid = pm.frame_id("plate")
        self.home_height = pm.geometry.home_height

    def evaluate(self, q: np.ndarray, target: Target) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(task error, task Jacobian, closure residual, closure Jacobian) from one kinematics pass."""
        pin = self._pin
        pm = self.pm
        r, Jc = pm.closure_and_jacobian(q)  # runs FK + joint Jacobians
        M = pin.updateFramePlacement(pm.model, pm.data, self.fid)
        J6 = pin.getFrameJacobian(pm.model, pm.data, self.fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        R = M.rotation
        e = task_error(R, M.translation[2], self.home_height, target)
        Jt = task_jacobian(R, J6[:3], J6[3:])
        return e, Jt, r, Jc


def reduced_task_jacobian(
    pm: PinocchioModel, q: np.ndarray, motor_idx: np.ndarray, passive_idx: np.ndarray
) -> np.ndarray:
    """d(heave, roll, pitch)/d(motor angles), (3, 3), analytically from Pinocchio.

    The loop closures tie the passive joints to the motors: ``J_c,p v_p + J_c,m v_m = 0``, so
    ``v_p = -J_c,p^+ J_c,m v_m`` and the task Jacobian reduced to the motors is
    ``J_t,m - J_t,p J_c,p^+ J_c,m``.
    """
    _, Jt, _, Jc = PinocchioTask(pm).evaluate(q, Target())
    Jcp = Jc[:, passive_idx]
    dvp = -np.linalg.lstsq(Jcp, Jc[:, motor_idx], rcond=None)[0]
    return np.asarray(Jt[:, motor_idx] + Jt[:, passive_idx] @ dvp)
