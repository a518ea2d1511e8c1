"""Forward kinematics: the plate pose of given motor angles, by Newton's method on the loop
equations (the paper's eq. (13): the three ball joints keep their mutual distances).

With the motor angles fixed, each crank end B_n is fixed and the rod end is
C_n = B_n + l2 (-cos(e) u_n + sin(e) e_z), e = theta_n1 + theta_n2; the unknowns are the three knee
angles theta_n2. :class:`NewtonFK` iterates in plain floats (the analytic 3x3 constraint Jacobian
solved by Cramer's rule, a backtracking line search); :meth:`NewtonFK.reference` is the same
iteration in numpy, kept as the reference the tests compare the plain-float path with.
:meth:`p3dof.model.kinematics.Platform.forward` checks the inputs and calls it. Frames and units as
in :mod:`p3dof.model.kinematics`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import AssemblyError
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.values import FKSolution, Pose, euler_zyx

__all__ = ["NewtonFK", "wrap_angle", "wrap_angles"]

_TWO_PI = 2.0 * math.pi

Point = tuple[float, float, float]
"""A point in the world frame [m], plain floats."""


def wrap_angles(a: ArrayLike) -> np.ndarray:
    """Angles [rad] wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), _TWO_PI)


def wrap_angle(a: float) -> float:
    """:func:`wrap_angles` for one float."""
    return math.pi - (math.pi - a) % _TWO_PI


def _solve3(J: list[list[float]], b: list[float]) -> list[float] | None:
    """x with J x = b for a 3x3 J in plain floats (Cramer's rule), None if J is singular."""
    (a, b_, c), (d, e, f), (g, h, i) = J
    c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g  # cofactors of the first row
    det = a * c0 + b_ * c1 + c * c2
    if not (det != 0.0 and math.isfinite(det)):
        return None
    x, y, z = b
    return [
        (x * c0 + y * (c * h - b_ * i) + z * (b_ * f - c * e)) / det,
        (x * c1 + y * (a * i - c * g) + z * (c * d - a * f)) / det,
        (x * c2 + y * (b_ * g - a * h) + z * (a * e - b_ * d)) / det,
    ]


class NewtonFK:
    """Newton forward kinematics of one (symmetric) geometry, its constants computed once.

    The methods take checked inputs (finite motor angles within the limits, the caller's job:
    :meth:`p3dof.model.kinematics.Platform.forward` does it).

    Args:
        geometry: The platform geometry.
    """

    def __init__(self, geometry: PlatformGeometry) -> None:
        g = geometry
        self.geometry = g
        a = np.asarray(g.azimuths)
        self._u = np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)  # radial unit (3,3)
        self._A = g.motor_points()
        self._uxy = [(float(self._u[n, 0]), float(self._u[n, 1])) for n in range(3)]
        self._A_list = [(float(p[0]), float(p[1]), float(p[2])) for p in self._A]
        self.home_height = g.home_height

    def leg_points(self, motor_angles: ArrayLike, knee_angles: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """B_n and C_n in the world frame for given joint angles, each (3, 3) [m]."""
        g = self.geometry
        m = np.asarray(motor_angles, float)
        k = np.asarray(knee_angles, float)
        u = self._u
        ez = np.array([0.0, 0.0, 1.0])
        B = self._A + g.l1 * (-np.cos(m)[:, None] * u + np.sin(m)[:, None] * ez)
        e = m + k
        C = B + g.l2 * (-np.cos(e)[:, None] * u + np.sin(e)[:, None] * ez)
        return B, C

    def pose_from_points(self, C: np.ndarray) -> Pose:
        """Plate pose from the three ball-joint centres C_n (3, 3) [m]."""
        p = C.mean(axis=0)
        e1 = C[0] - p
        e1 /= np.linalg.norm(e1)
        n = np.cross(C[1] - C[0], C[2] - C[0])
        n /= np.linalg.norm(n)
        e2 = np.cross(n, e1)
        Rm = np.column_stack([e1, e2, n])
        roll, pitch, yaw = euler_zyx(Rm)
        return Pose(float(p[0]), float(p[1]), float(p[2]), roll, pitch, yaw, float(p[2] - self.home_height))

    def solve(
        self, m: list[float], k0: list[float], tol: float = 1e-12, max_iterations: int = 50
    ) -> tuple[list[float], list[Point], Pose, float, int]:
        """The forward kinematics of motor angles ``m`` [rad] from knee angles ``k0`` [rad], on plain
        floats: wrapped knees, C_n, pose, residual [m], iterations.

        Raises:
            AssemblyError: Newton did not converge, the constraint Jacobian is singular, or the
                plate came out upside down.
        """
        k, C, err, it = self.knees(m, k0, tol, max_iterations)
        pose = self.pose_of_points(C)
        normal_z = math.cos(pose.roll) * math.cos(pose.pitch)  # pose.rotation[2, 2]
        if not normal_z > 0.0 or abs(pose.roll) > math.pi / 2:
            raise AssemblyError("assembly found with the plate upside down", np.array(m), err, it)
        return [wrap_angle(x) for x in k], C, pose, err, it

    def knees(
        self, m: list[float], k: list[float], tol: float, max_iterations: int
    ) -> tuple[list[float], list[Point], float, int]:
        """The Newton iteration of :meth:`solve` in plain floats: knees, C_n, residual [m], iterations.

        With the motor angles fixed, B_n is fixed and C_n = B_n + l2 (-cos(e) u_n + sin(e) e_z),
        e = theta_n1 + theta_n2; dC_n/dk_n = l2 (sin(e) u_n + cos(e) e_z)."""
        g = self.geometry
        side = g.side
        side2 = side * side
        twoside = 2.0 * side
        l1, l2 = g.l1, g.l2
        legs = []
        for (ax, ay, az), (ux, uy), mn in zip(self._A_list, self._uxy, m):
            r1 = l1 * math.cos(mn)  # B_n = A_n + l1 (-cos(m) u_n + sin(m) e_z)
            legs.append((ax - r1 * ux, ay - r1 * uy, az + l1 * math.sin(mn), ux, uy, mn))

        def residual(k: list[float]) -> tuple[list[float], list[Point], list[tuple[float, float]]]:
            C = []
            sc = []
            for (bx, by, bz, ux, uy, mn), kn in zip(legs, k):
                e = mn + kn
                ce, se = math.cos(e), math.sin(e)
                C.append((bx - l2 * ce * ux, by - l2 * ce * uy, bz + l2 * se))
                sc.append((se, ce))
            (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = C
            f = [
                ((x0 - x1) ** 2 + (y0 - y1) ** 2 + (z0 - z1) ** 2 - side2) / twoside,
                ((x0 - x2) ** 2 + (y0 - y2) ** 2 + (z0 - z2) ** 2 - side2) / twoside,
                ((x2 - x1) ** 2 + (y2 - y1) ** 2 + (z2 - z1) ** 2 - side2) / twoside,
            ]
            return f, C, sc

        f, C, sc = residual(k)
        it = 0
        while True:
            err = max(abs(f[0]), abs(f[1]), abs(f[2]))
            if err <= tol:
                break
            if it >= max_iterations or not err == err:
                raise AssemblyError(
                    f"forward kinematics did not converge in {max_iterations} iterations "
                    f"(residual {err:.3e} m) for motor angles {np.degrees(m).round(3).tolist()} deg",
                    np.array(m),
                    err,
                    it,
                )
            dC = [(l2 * se * lg[3], l2 * se * lg[4], l2 * ce) for (se, ce), lg in zip(sc, legs)]  # dC_n/dk_n
            J = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
            for row, (i, j) in enumerate(((0, 1), (0, 2), (2, 1))):
                ci, cj, di, dj = C[i], C[j], dC[i], dC[j]
                dx, dy, dz = (ci[0] - cj[0]) / side, (ci[1] - cj[1]) / side, (ci[2] - cj[2]) / side
                J[row][i] += dx * di[0] + dy * di[1] + dz * di[2]
                J[row][j] -= dx * dj[0] + dy * dj[1] + dz * dj[2]
            step = _solve3(J, [-f[0], -f[1], -f[2]])
            if step is None:
                raise AssemblyError("singular constraint Jacobian: no unique assembly", np.array(m), err, it)
            # Backtracking line search keeps Newton from wandering to another assembly.
            a = 1.0
            while True:
                kn = [k[0] + a * step[0], k[1] + a * step[1], k[2] + a * step[2]]
                fn, Cn, scn = residual(kn)
                if max(abs(fn[0]), abs(fn[1]), abs(fn[2])) < err or a < 1e-4:
                    break
                a *= 0.5
            k, f, C, sc = kn, fn, Cn, scn
            it += 1
        return k, C, err, it

    def pose_of_points(self, C: list[Point]) -> Pose:
        """:meth:`pose_from_points` in plain floats."""
        (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = C
        px, py, pz = (x0 + x1 + x2) / 3.0, (y0 + y1 + y2) / 3.0, (z0 + z1 + z2) / 3.0
        ex, ey, ez = x0 - px, y0 - py, z0 - pz
        s = math.sqrt(ex * ex + ey * ey + ez * ez)
        ex, ey, ez = ex / s, ey / s, ez / s
        ax, ay, az = x1 - x0, y1 - y0, z1 - z0
        bx, by, bz = x2 - x0, y2 - y0, z2 - z0
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        s = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / s, ny / s, nz / s
        e2z = nx * ey - ny * ex  # (n x e1)_z
        pitch = math.asin(max(-1.0, min(1.0, -ez)))
        roll = math.atan2(e2z, nz)
        yaw = math.atan2(ey, ex)
        return Pose(px, py, pz, roll, pitch, yaw, pz - self.home_height)

    def reference(
        self, motor_angles: np.ndarray, k0: np.ndarray, tol: float = 1e-12, max_iterations: int = 50
    ) -> FKSolution:
        """The numpy transcription of :meth:`solve` (the reference the tests compare the plain-float
        path with; same algorithm, same iterations), from checked motor angles (3,) and knee
        angles ``k0`` (3,) [rad].

        Raises:
            AssemblyError: As :meth:`solve`.
        """
        m = np.asarray(motor_angles, float)
        k = np.array(k0, float)
        g = self.geometry
        pairs = ((0, 1), (0, 2), (2, 1))
        side2 = g.side**2
        u = self._u
        ez = np.array([0.0, 0.0, 1.0])

        def residual(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            _, C = self.leg_points(m, k)
            f = np.array([np.dot(C[i] - C[j], C[i] - C[j]) - side2 for i, j in pairs])
            return f / (2.0 * g.side), C  # ~ metres near the solution

        f, C = residual(k)
        it = 0
        while True:
            err = float(np.max(np.abs(f)))
            if err <= tol:
                break
            if it >= max_iterations:
                raise AssemblyError(
                    f"forward kinematics did not converge in {max_iterations} iterations "
                    f"(residual {err:.3e} m) for motor angles {np.degrees(m).round(3).tolist()} deg",
                    m,
                    err,
                    it,
                )
            e = m + k
            dC = g.l2 * (np.sin(e)[:, None] * u + np.cos(e)[:, None] * ez)  # dC_n / dk_n
            J = np.zeros((3, 3))
            for row, (i, j) in enumerate(pairs):
                d = (C[i] - C[j]) / g.side
                J[row, i] += d @ dC[i]
                J[row, j] -= d @ dC[j]
            try:
                step = np.linalg.solve(J, -f)
            except np.linalg.LinAlgError:
                raise AssemblyError("singular constraint Jacobian: no unique assembly", m, err, it) from None
            # Backtracking line search keeps Newton from wandering to another assembly.
            a = 1.0
            while True:
                kn = k + a * step
                fn, Cn = residual(kn)
                if np.max(np.abs(fn)) < err or a < 1e-4:
                    break
                a *= 0.5
            k, f, C = kn, fn, Cn
            it += 1
        k = wrap_angles(k)
        pose = self.pose_from_points(C)
        normal_z = pose.rotation[2, 2]
        if normal_z <= 0.0 or abs(pose.roll) > math.pi / 2:
            raise AssemblyError("assembly found with the plate upside down", m, err, it)
        return FKSolution(m.copy(), k, pose, C, it, err)
