"""The paper's equations (1)-(13), implemented literally as 4x4 homogeneous transforms.

These are slow and scalar on purpose: they are the reference that the fast closed form in
:mod:`p3dof.model.kinematics` is tested against.

Note on eq. (9): the paper prints ``T_C3^B3`` with ``theta_31`` and ``l_1``; by analogy with
eq. (3) and (6) (and because the rod B_3C_3 has length l_2 and turns by the knee angle),
``theta_32`` and ``l_2`` are meant. :func:`T_C3_B3` implements the corrected form;
``literal_typo=True`` reproduces the printed one, so the difference can be shown.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from p3dof.model.geometry import PlatformGeometry

S3 = math.sqrt(3.0)


def _h(rot: np.ndarray, p: ArrayLike) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot
    T[:3, 3] = p
    return T


def _ry(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def T_A1_O(g: PlatformGeometry) -> np.ndarray:
    """Eq. (1)."""
    return _h(np.eye(3), [g.R, 0.0, 0.0])


def T_B1_A1(g: PlatformGeometry, t11: float) -> np.ndarray:
    """Eq. (2)."""
    c, s = math.cos(t11), math.sin(t11)
    return _h(_ry(t11), [-g.l1 * c, 0.0, g.l1 * s])


def T_C1_B1(g: PlatformGeometry, t12: float) -> np.ndarray:
    """Eq. (3)."""
    c, s = math.cos(t12), math.sin(t12)
    return _h(_ry(t12), [-g.l2 * c, 0.0, g.l2 * s])


def T_A2_O(g: PlatformGeometry) -> np.ndarray:
    """Eq. (4): frame rotated 30 deg about z, at azimuth 120 deg."""
    rot = np.array([[S3 / 2, -0.5, 0.0], [0.5, S3 / 2, 0.0], [0.0, 0.0, 1.0]])
    return _h(rot, [-g.R / 2, S3 / 2 * g.R, 0.0])


def _rx_paper(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def T_B2_A2(g: PlatformGeometry, t21: float) -> np.ndarray:
    """Eq. (5)."""
    c, s = math.cos(t21), math.sin(t21)
    return _h(_rx_paper(t21), [0.0, -g.l1 * c, g.l1 * s])


def T_C2_B2(g: PlatformGeometry, t22: float) -> np.ndarray:
    """Eq. (6)."""
    c, s = math.cos(t22), math.sin(t22)
    return _h(_rx_paper(t22), [0.0, -g.l2 * c, g.l2 * s])


def T_A3_O(g: PlatformGeometry) -> np.ndarray:
    """Eq. (7): frame rotated 60 deg about z, at azimuth 240 deg."""
    rot = np.array([[0.5, -S3 / 2, 0.0], [S3 / 2, 0.5, 0.0], [0.0, 0.0, 1.0]])
    return _h(rot, [-g.R / 2, -S3 / 2 * g.R, 0.0])


def _ry_neg(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def T_B3_A3(g: PlatformGeometry, t31: float) -> np.ndarray:
    """Eq. (8)."""
    c, s = math.cos(t31), math.sin(t31)
    return _h(_ry_neg(t31), [g.l1 * c, 0.0, g.l1 * s])


def T_C3_B3(g: PlatformGeometry, t32: float, *, t31: float | None = None, literal_typo: bool = False) -> np.ndarray:
    """Eq. (9), corrected: theta_32 and l_2 (the paper prints theta_31 and l_1).

    With ``literal_typo=True`` the printed version is returned (needs ``t31``).
    """
    if literal_typo:
        if t31 is None:
            raise ValueError("literal_typo=True needs t31")
        c, s = math.cos(t31), math.sin(t31)
        return _h(_ry_neg(t31), [g.l1 * c, 0.0, g.l1 * s])
    c, s = math.cos(t32), math.sin(t32)
    return _h(_ry_neg(t32), [g.l2 * c, 0.0, g.l2 * s])


def leg_transform(g: PlatformGeometry, leg: int, t1: float, t2: float) -> np.ndarray:
    """Eq. (10): T_Cn^O for leg ``leg`` (1, 2 or 3) with motor angle t1 and knee angle t2."""
    if leg == 1:
        return np.asarray(T_A1_O(g) @ T_B1_A1(g, t1) @ T_C1_B1(g, t2))
    if leg == 2:
        return np.asarray(T_A2_O(g) @ T_B2_A2(g, t1) @ T_C2_B2(g, t2))
    if leg == 3:
        return np.asarray(T_A3_O(g) @ T_B3_A3(g, t1) @ T_C3_B3(g, t2))
    raise ValueError(f"leg must be 1, 2 or 3, got {leg!r}")


def knee_point(g: PlatformGeometry, leg: int, t1: float) -> np.ndarray:
    """B_n in O coordinates (translation of T_Bn^O)."""
    A = (T_A1_O, T_A2_O, T_A3_O)[leg - 1](g)
    B = (T_B1_A1, T_B2_A2, T_B3_A3)[leg - 1](g, t1)
    return np.asarray((A @ B)[:3, 3])


def ball_points(g: PlatformGeometry, motor_angles: Sequence[float], knee_angles: Sequence[float]) -> np.ndarray:
    """Eq. (11)-(12): C_n = (x_Cn, y_Cn, z_Cn) for n = 1..3, shape (3, 3) [m]."""
    return np.array([leg_transform(g, n + 1, motor_angles[n], knee_angles[n])[:3, 3] for n in range(3)])


def constraint_residuals(
    g: PlatformGeometry, motor_angles: Sequence[float], knee_angles: Sequence[float]
) -> np.ndarray:
    """Eq. (13): ``|C1C2| - sqrt(3) r``, ``|C1C3| - sqrt(3) r``, ``|C3C2| - sqrt(3) r`` [m]."""
    C = ball_points(g, motor_angles, knee_angles)
    side = S3 * g.r
    return np.array(
        [
            np.linalg.norm(C[0] - C[1]) - side,
            np.linalg.norm(C[0] - C[2]) - side,
            np.linalg.norm(C[2] - C[1]) - side,
        ]
    )
