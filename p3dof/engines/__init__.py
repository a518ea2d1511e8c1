"""Kinematic engines: the same mechanism seen through the paper's equations, Pinocchio and MuJoCo.

* ``paper`` — :meth:`p3dof.Platform.forward` (Newton on eq. 13);
* ``pinocchio`` — :class:`~p3dof.engines.pinocchio.PinocchioModel` (URDF + point-anchor closures);
* ``mujoco`` — :class:`~p3dof.engines.mujoco.MujocoModel` (URDF + connect equalities).

:func:`forward` runs forward kinematics with any of them by name (``p3dof fk --engine``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from p3dof.engines.base import EngineModel, gauss_newton, joint_configuration, pose_from_homogeneous
from p3dof.engines.constraints import LoopConstraint, parse_constraints, read_urdf_text
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.model.values import Pose
from p3dof.registry import Registry

if TYPE_CHECKING:  # pragma: no cover
    from p3dof.engines.mujoco import MujocoModel
    from p3dof.engines.pinocchio import PinocchioModel

__all__ = [
    "ENGINES",
    "EngineFK",
    "EngineModel",
    "LoopConstraint",
    "MujocoModel",
    "PinocchioModel",
    "forward",
    "gauss_newton",
    "joint_configuration",
    "parse_constraints",
    "pose_from_homogeneous",
    "read_urdf_text",
]

ENGINES: Registry[type[EngineModel]] = Registry("engine")
ENGINES.add("paper", "p3dof.model.kinematics:Platform", help="Newton on the paper's eq. (13)")
ENGINES.add("pinocchio", "p3dof.engines.pinocchio:PinocchioModel", ("pinocchio",), "URDF + point-anchor closures")
ENGINES.add("mujoco", "p3dof.engines.mujoco:MujocoModel", ("mujoco",), "URDF + connect equalities")


def __getattr__(name: str) -> object:
    # the engine classes import their (heavy) libraries only when used
    if name == "PinocchioModel":
        from p3dof.engines.pinocchio import PinocchioModel

        return PinocchioModel
    if name == "MujocoModel":
        from p3dof.engines.mujoco import MujocoModel

        return MujocoModel
    raise AttributeError(name)


@dataclass(frozen=True)
class EngineFK:
    """Forward kinematics by one engine.

    Attributes:
        engine: Engine name.
        motor_angles: (3,) [rad].
        knee_angles: (3,) [rad].
        pose: Plate pose.
        ball_points: C_n (3, 3) [m].
        closure_residual: Largest loop-closure (or eq. 13) residual [m].
        iterations: Newton iterations (``paper`` only; 0 otherwise).
    """

    engine: str
    motor_angles: np.ndarray
    knee_angles: np.ndarray
    pose: Pose
    ball_points: np.ndarray
    closure_residual: float
    iterations: int = 0


def forward(engine: str, motor_angles: ArrayLike, geometry: PlatformGeometry = TABLE_I) -> EngineFK:
    """Forward kinematics with the engine named ``engine`` (see :data:`ENGINES`).

    The motor limits and input checks are the same for every engine (the paper's FK checks them).

    Raises:
        UnknownNameError: No such engine.
        UnavailableError: Its library is not installed.
        UnreachableError: A motor beyond its limit.
        AssemblyError: No assembly found.
    """
    cls = ENGINES.get(engine)
    platform = Platform(geometry)
    sol = platform.forward(motor_angles)
    if engine == "paper":
        return EngineFK(
            engine, sol.motor_angles, sol.knee_angles, sol.pose, sol.ball_points, sol.residual, sol.iterations
        )
    m = cls.from_geometry(geometry)
    q = m.assemble(sol.motor_angles)
    return EngineFK(
        engine,
        sol.motor_angles,
        q[m.knee_idx],
        m.plate_pose(q),
        m.ball_points(q),
        float(np.max(np.abs(m.closure_residual(q)))),
    )
