"""Value types of the API: the commanded target, the full plate pose, and kinematics results.

SI units (m, rad). Orientation R = Rz(yaw) Ry(pitch) Rx(roll) (Z-Y-X Euler, as the paper);
positive roll lowers the right side, positive pitch lowers the nose (``docs/conventions.md``).
Every module that passes poses around imports them from here (or from ``p3dof``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from decimal import Decimal

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError

__all__ = [
    "STANDARD_GRAVITY",
    "BatchIKSolution",
    "FKSolution",
    "IKSolution",
    "Pose",
    "Target",
    "euler_zyx",
    "finite",
    "finite_vector",
    "rotation_zyx",
]

STANDARD_GRAVITY = 9.80665
"""Standard acceleration of gravity g [m/s^2]: the conventional value adopted by the 3rd General
Conference on Weights and Measures (CGPM, 1901; exact by definition). Telemetry in g, tilt
coordination, the perception model's specific force and the sizing's payload weight all use it."""


def mm_to_m(mm: float) -> float:
    """mm -> m, correctly rounded from the decimal value (281.33 mm -> 0.28133 m exactly as written;
    1e-05 mm -> 1e-08 m: the number is scaled, never its text)."""
    return float(Decimal(repr(float(mm))).scaleb(-3))


def m_to_mm(m: float) -> float:
    """m -> mm, correctly rounded from the decimal value."""
    return float(Decimal(repr(float(m))).scaleb(3))


def as_finite_number(value: object) -> float | None:
    """``value`` as a float if it is a real, finite number, else None: the one reading of a number
    from a rig file or a profile (a bool is not a number; an integer too large for a float is not
    finite, never an ``OverflowError``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        v = float(value)
    except OverflowError:
        return None
    return v if math.isfinite(v) else None


def finite(name: str, value: object) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidInputError(name, value, "must be a real number") from None
    if not math.isfinite(v):
        raise InvalidInputError(name, value, "must be finite")
    return v


def finite_vector(name: str, value: object, n: int = 3) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError(name, value, f"must be {n} real numbers") from None
    if a.shape != (n,):
        raise InvalidInputError(name, value, f"must have {n} elements, got {a.size}")
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InvalidInputError(f"{name}[{i}]", a[i], "must be finite")
    return a


def rotation_zyx(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll); broadcasts, returns shape (..., 3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty((*np.broadcast(cr, cp, cy).shape, 3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a rotation matrix, inverse of :func:`rotation_zyx`."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


@dataclass(frozen=True)
class Target:
    """The three controlled coordinates of the plate.

    Attributes:
        heave: Plate-centre height above its home height [m].
        roll: Rotation about x; positive lowers the right side [rad].
        pitch: Rotation about y; positive lowers the nose [rad].

    Raises:
        InvalidInputError: (a ValueError) naming the field if a value is not finite.
    """

    heave: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0

    def __post_init__(self) -> None:
        for name in ("heave", "roll", "pitch"):
            object.__setattr__(self, name, finite(name, getattr(self, name)))

    def scaled(self, s: float) -> Target:
        return Target(self.heave * s, self.roll * s, self.pitch * s)

    def as_array(self) -> np.ndarray:
        return np.array([self.heave, self.roll, self.pitch])

    def __str__(self) -> str:
        return (
            f"(heave {self.heave * 1e3:+.2f} mm, roll {math.degrees(self.roll):+.3f} deg, "
            f"pitch {math.degrees(self.pitch):+.3f} deg)"
        )


@dataclass(frozen=True)
class Pose:
    """Full 6-DOF plate pose in the world frame (P relative to O).

    Attributes:
        x, y, z: Plate-centre position [m]; x and y are parasitic motion.
        roll, pitch, yaw: Z-Y-X Euler angles [rad]; yaw is parasitic motion.
        heave: z minus the home height [m].
    """

    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    heave: float

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    @property
    def rotation(self) -> np.ndarray:
        return rotation_zyx(self.roll, self.pitch, self.yaw)

    def homogeneous(self) -> np.ndarray:
        """4x4 transform T_P^O."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    @property
    def target(self) -> Target:
        return Target(self.heave, self.roll, self.pitch)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("x", "y", "z", "heave", "roll", "pitch", "yaw")}


@dataclass(frozen=True)
class IKSolution:
    """Result of :meth:`Platform.inverse`.

    Attributes:
        motor_angles: theta_n1, shape (3,) [rad].
        knee_angles: theta_n2, shape (3,) [rad].
        pose: Full plate pose including parasitic x, y, yaw.
        ball_points: C_n in the world frame, shape (3, 3) [m].
        branches: Per leg, ``"home"`` (knee angle in (0, pi)) or ``"alt"``.
        target: The target that was reached.
        requested: The target that was asked for (differs from ``target`` if saturated).
        saturated: True if the requested target was unreachable and ``saturate=True`` moved it.
    """

    motor_angles: np.ndarray
    knee_angles: np.ndarray
    pose: Pose
    ball_points: np.ndarray
    branches: tuple[str, str, str]
    target: Target
    requested: Target
    saturated: bool = False


@dataclass(frozen=True)
class FKSolution:
    """Result of :meth:`Platform.forward`.

    Attributes:
        motor_angles: theta_n1, shape (3,) [rad].
        knee_angles: theta_n2 that close the loops, shape (3,) [rad].
        pose: Plate pose.
        ball_points: C_n, shape (3, 3) [m].
        iterations: Newton iterations used.
        residual: Largest eq. (13) residual at the solution [m].
    """

    motor_angles: np.ndarray
    knee_angles: np.ndarray
    pose: Pose
    ball_points: np.ndarray
    iterations: int
    residual: float


@dataclass(frozen=True)
class BatchIKSolution:
    """Result of :meth:`Platform.inverse_batch` (home branch for every pose).

    Arrays have N rows; entries of unreachable poses are NaN.

    Attributes:
        motor_angles: (N, 3) [rad].
        knee_angles: (N, 3) [rad]; None if ``inverse_batch(..., knees=False)`` skipped them.
        x, y, z, yaw: (N,) parasitic motion and height [m, rad].
        reachable: (N,) bool.
        reason: (N,) str: ``""`` if reachable, else ``"rod"``, ``"motor_limit"`` or ``"nonfinite"``.
        leg: (N,) int: first failing leg (1..3), 0 if reachable.
    """

    motor_angles: np.ndarray
    knee_angles: np.ndarray | None
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    reachable: np.ndarray
    reason: np.ndarray
    leg: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    def __len__(self) -> int:
        return int(self.motor_angles.shape[0])
