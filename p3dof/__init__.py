"""p3dof: kinematics, IK solvers and motor control for 3-DOF 2-link motion platforms.

SI units throughout the API (m, rad, s). See ``docs/conventions.md`` for frames and signs.
"""

from p3dof.exceptions import (
    AssemblyError,
    DescriptionError,
    DeviceError,
    DeviceLostError,
    DeviceRefusedError,
    DeviceTimeout,
    GeometryError,
    InvalidInputError,
    InvalidOptionError,
    P3dofError,
    PassiveJointError,
    ProtocolError,
    ProtocolMismatchError,
    QPError,
    SolverError,
    TelemetryError,
    UnknownSolverError,
    UnreachableError,
)
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.model.limits import MotorLimits
from p3dof.model.rig import Rig, RigError
from p3dof.model.values import BatchIKSolution, FKSolution, IKSolution, Pose, Target, euler_zyx, rotation_zyx

__version__ = "0.1.0"

__all__ = [
    "TABLE_I",
    "AssemblyError",
    "BatchIKSolution",
    "DescriptionError",
    "DeviceError",
    "DeviceLostError",
    "DeviceRefusedError",
    "DeviceTimeout",
    "FKSolution",
    "GeometryError",
    "IKSolution",
    "InvalidInputError",
    "InvalidOptionError",
    "MotorLimits",
    "P3dofError",
    "PassiveJointError",
    "Platform",
    "PlatformGeometry",
    "Pose",
    "ProtocolError",
    "ProtocolMismatchError",
    "QPError",
    "Rig",
    "RigError",
    "SolverError",
    "Target",
    "TelemetryError",
    "UnknownSolverError",
    "UnreachableError",
    "__version__",
    "euler_zyx",
    "rotation_zyx",
]
