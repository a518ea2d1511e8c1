"""What the engines share: the joint layout, loop closing by Gauss-Newton, assembly from home.

An engine model (:class:`EngineModel`) holds a URDF, the geometry it was made from, and its joint
indices (checked against the one joint table in :mod:`p3dof.model.description`). Subclasses provide
``close_loops(q)`` — move only the passive joints until the closures hold — and the frame queries;
``assemble``/``forward`` are written once here.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

from p3dof.engines.constraints import LoopConstraint, read_urdf_text
from p3dof.exceptions import AssemblyError, DescriptionError, InvalidInputError
from p3dof.model.description import BALL_JOINTS, KNEE_JOINTS, MOTOR_JOINTS, PASSIVE_JOINTS, generate_urdf
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.values import Pose, euler_zyx, rotation_zyx

E = TypeVar("E", bound="EngineModel")

__all__ = ["EngineModel", "gauss_newton", "joint_configuration", "pose_from_homogeneous"]


def joint_configuration(
    geometry: PlatformGeometry, motor_angles: ArrayLike, knee_angles: ArrayLike, plate_rotation: ArrayLike
) -> np.ndarray:
    """Full joint vector q (order :data:`p3dof.model.description.JOINT_NAMES`) from motor and knee angles
    and the plate orientation, with the ball angles computed analytically (no engine needed).

    The ball's zero frame is Rz(azimuth_1) Ry(theta_11 + theta_12 - home elevation); the ball
    angles (z, y, x) are the Z-Y-X Euler angles of the plate relative to it.
    """
    m = np.asarray(motor_angles, float)
    k = np.asarray(knee_angles, float)
    R0 = rotation_zyx(0.0, m[0] + k[0] - geometry.home_knee_angle, geometry.azimuths[0])
    c, b, a = euler_zyx(R0.T @ np.asarray(plate_rotation, float))
    q = np.empty(9)
    q[[0, 5, 7]] = m
    q[[1, 6, 8]] = k
    q[2:5] = (a, b, c)
    return q


def pose_from_homogeneous(T: np.ndarray, home_height: float) -> Pose:
    """Plate :class:`~p3dof.model.values.Pose` from a 4x4 world placement."""
    roll, pitch, yaw = euler_zyx(T[:3, :3])
    p = T[:3, 3]
    return Pose(float(p[0]), float(p[1]), float(p[2]), roll, pitch, yaw, float(p[2] - home_height))


def gauss_newton(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    q: np.ndarray,
    free: Sequence[int] | np.ndarray,
    tol: float,
    max_iterations: int,
    engine: str,
    motor_angles: np.ndarray,
    max_step: float = 0.5,
) -> np.ndarray:
    """Drive a closure residual to zero by moving the joints ``free`` (Gauss-Newton, least squares).

    Args:
        evaluate: ``q -> (residual (k,), Jacobian (k, nv))``.
        q: Start (a modified copy is returned).
        free: Indices of q (= of v, all joints are 1-DoF) that may move.
        tol: Target largest residual [m].
        max_iterations: Iteration cap.
        engine: Name for the error message.
        motor_angles: For the error's attributes [rad].
        max_step: Largest joint change per iteration [rad].

    Raises:
        AssemblyError: Not below ``tol`` [m] within ``max_iterations`` (or a non-finite step).
    """
    q = np.array(q, float)
    free = np.asarray(free)
    err = float("inf")
    for it in range(max_iterations + 1):
        r, J = evaluate(q)
        err = float(np.max(np.abs(r))) if len(r) else 0.0
        if err <= tol:
            return q
        if it == max_iterations or not math.isfinite(err):
            break
        dq = np.linalg.lstsq(J[:, free], -r, rcond=None)[0]
        q[free] += min(1.0, max_step / max(1e-12, float(np.max(np.abs(dq))))) * dq
    raise AssemblyError(
        f"{engine} assembly did not converge in {max_iterations} iterations (residual {err:.3e} m)",
        motor_angles,
        err,
        max_iterations,
    )


class EngineModel(abc.ABC):
    """Base of the engine models (Pinocchio, MuJoCo): joint layout, assembly and forward kinematics.

    Attributes:
        geometry: The geometry the URDF was made from (home height, knee angle).
        urdf_text: The URDF the model was built from.
        loops: Parsed loop closures.
        joint_names: Joint names in q order.
        motor_idx, knee_idx, ball_idx, passive_idx: Index arrays into q (and v).
    """

    engine = ""

    def __init__(self, urdf_text: str, geometry: PlatformGeometry, loops: list[LoopConstraint]) -> None:
        if not isinstance(geometry, PlatformGeometry):
            raise TypeError(f"geometry must be a PlatformGeometry, got {type(geometry).__name__}")
        self.geometry = geometry
        self.urdf_text = urdf_text
        self.loops = loops
        self.home_height = geometry.home_height
        # filled by _index_joints once the engine knows its joints
        self.joint_names: list[str] = []
        self.nq = 0
        self.motor_idx = self.knee_idx = self.ball_idx = self.passive_idx = np.zeros(0, dtype=int)

    @classmethod
    def from_geometry(cls: type[E], geometry: PlatformGeometry) -> E:
        """Model of the URDF generated for ``geometry``."""
        return cls(generate_urdf(geometry), geometry)  # type: ignore[call-arg]

    @classmethod
    def from_urdf(cls: type[E], text_or_path: str | Path, geometry: PlatformGeometry) -> E:
        """Model of a URDF given as text or a file path, made from ``geometry``.

        Raises:
            DescriptionError: The file cannot be read, or its loop closures are malformed.
        """
        return cls(read_urdf_text(text_or_path), geometry)  # type: ignore[call-arg]

    def _index_joints(self, names: list[str], nq: int) -> None:
        self.joint_names = list(names)
        for j in MOTOR_JOINTS + PASSIVE_JOINTS:
            if j not in self.joint_names:
                raise DescriptionError(f"joint {j!r} missing; joints: {', '.join(self.joint_names)}", j)
        self.nq = nq
        self.motor_idx = np.array([self.q_index(j) for j in MOTOR_JOINTS])
        self.knee_idx = np.array([self.q_index(j) for j in KNEE_JOINTS])
        self.ball_idx = np.array([self.q_index(j) for j in BALL_JOINTS])
        self.passive_idx = np.r_[self.knee_idx, self.ball_idx]

    @abc.abstractmethod
    def q_index(self, joint: str) -> int:
        """Index in q (and v: all joints are 1-DoF revolute) of a joint."""

    @abc.abstractmethod
    def close_loops(self, q: np.ndarray, *, tol: float = 1e-13, max_iterations: int = 20) -> np.ndarray:
        """q with the passive joints moved so the loop closures hold (motors kept), warm-started
        from q itself.

        Raises:
            AssemblyError: No convergence.
        """

    @abc.abstractmethod
    def plate_pose(self, q: np.ndarray) -> Pose:
        """Plate pose for joint vector q."""

    @abc.abstractmethod
    def ball_points(self, q: np.ndarray) -> np.ndarray:
        """C_n from the plate side, (3, 3) [m]."""

    @abc.abstractmethod
    def closure_residual(self, q: np.ndarray) -> np.ndarray:
        """p_successor - p_predecessor per loop, world axes [m]."""

    def configuration(
        self, motor_angles: ArrayLike, knee_angles: ArrayLike, ball_angles: ArrayLike = (0.0, 0.0, 0.0)
    ) -> np.ndarray:
        """Joint vector q from motor, knee and ball (z, y, x) angles [rad]."""
        q = np.zeros(self.nq)
        q[self.motor_idx] = motor_angles
        q[self.knee_idx] = knee_angles
        q[self.ball_idx] = ball_angles
        return q

    def home_configuration(self) -> np.ndarray:
        """q at home: motors 0, knees at the home knee angle, ball 0."""
        return self.configuration(np.zeros(3), np.full(3, self.geometry.home_knee_angle))

    def assemble(
        self, motor_angles: ArrayLike, q0: np.ndarray | None = None, *, tol: float = 1e-12, max_iterations: int = 50
    ) -> np.ndarray:
        """All joint coordinates that close the loops for given motor angles [rad].

        Warm-started from ``q0``; without one, the motors are moved from home in steps of at most
        0.15 rad (a homotopy) so that the iteration stays on the home assembly mode instead of
        jumping to another one. Independent of the paper's equations.

        Raises:
            InvalidInputError: Not three finite motor angles.
            AssemblyError: No convergence within ``max_iterations``.
        """
        m = np.asarray(motor_angles, float).reshape(-1)
        if m.shape != (3,) or not np.isfinite(m).all():
            raise InvalidInputError("motor_angles", motor_angles, "must be 3 finite angles [rad]")

        def step(mm: np.ndarray, q: np.ndarray) -> np.ndarray:
            return self._assemble_step(mm, q, tol, max_iterations)

        if q0 is not None:
            return step(m, np.asarray(q0, float))
        n = max(1, math.ceil(float(np.max(np.abs(m))) / 0.15))
        q = self.home_configuration()
        for k in range(1, n + 1):
            q = step(m * (k / n), q)
        return q

    def _assemble_step(self, motor_angles: np.ndarray, q: np.ndarray, tol: float, max_iterations: int) -> np.ndarray:
        """One assembly from a nearby q: set the motors, close the loops (engines may override)."""
        q = np.array(q, float)
        q[self.motor_idx] = motor_angles
        return self.close_loops(q, tol=tol, max_iterations=max_iterations)

    def forward(self, motor_angles: ArrayLike, q0: np.ndarray | None = None) -> tuple[Pose, np.ndarray]:
        """Plate pose and full q for given motor angles [rad] (via :meth:`assemble`)."""
        q = self.assemble(motor_angles, q0)
        return self.plate_pose(q), q
