"""Closed-form inverse kinematics (one pose and batches); forward kinematics via :mod:`p3dof.model.forward`.

Conventions (``docs/conventions.md``): world frame O at motor-axis height, x forward (towards
motor 1), y left, z up. Plate frame P at the centre of the C_n triangle, x towards C_1.
Orientation R = Rz(yaw) Ry(pitch) Rx(roll). Heave = z_P - home height. SI units throughout.

Closed form (the paper's "recursive method", solved exactly instead of numerically):

1. Each ball joint C_n must stay in the vertical plane of its leg (through O and A_n). Writing
   C_n = p + Rz(yaw) q_n with q_n = Ry(pitch) Rx(roll) c_n, the three plane conditions are
   ``v_n . p + beta_n cos(yaw) + alpha_n sin(yaw) = 0`` (v_n the in-plane normal, alpha_n/beta_n the
   radial/tangential parts of q_n). The v_n sum to zero, so summing the three gives
   ``tan(yaw) = -sum(beta) / sum(alpha)``; then x, y follow linearly. These are the parasitic
   motions.
2. Each leg is then a planar two-link problem from A_n to C_n with two branches; the branch nearest
   the previous solution is chosen (home branch, knee angle in (0, pi), by default).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import UnreachableError
from p3dof.model.batch import LIMIT_TOLERANCE, BatchClosedForm
from p3dof.model.forward import NewtonFK, Point
from p3dof.model.forward import wrap_angle as _wrap_scalar
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.values import BatchIKSolution, FKSolution, IKSolution, Pose, Target
from p3dof.model.values import finite_vector as _finite_vec

__all__ = ["LIMIT_TOLERANCE", "Platform"]

_TWO_PI = 2.0 * math.pi

Previous = IKSolution | FKSolution | ArrayLike | None
"""What ``previous`` may be: a solution, motor angles (3,) [rad], or None."""


class Platform:
    """Kinematics of one 3-DOF 2-link platform.

    Args:
        geometry: Platform geometry; defaults to the paper's Table I.
    """

    def __init__(self, geometry: PlatformGeometry | None = None) -> None:
        self.geometry = geometry if geometry is not None else TABLE_I
        g = self.geometry
        a = np.asarray(g.azimuths)
        u = np.stack([np.cos(a), np.sin(a)], axis=1)  # radial unit (x, y)
        c = g.plate_points()  # C_n in P
        self.home_height = g.home_height
        self._home_knee = np.full(3, g.home_knee_angle)
        self._uxy = [(float(u[n, 0]), float(u[n, 1])) for n in range(3)]
        self._vxy = [(-float(np.sin(a[n])), float(np.cos(a[n]))) for n in range(3)]  # leg-plane normal
        self._cxy = [(float(c[n, 0]), float(c[n, 1])) for n in range(3)]
        self._cu = list(zip(self._cxy, self._uxy))
        self._legc = tuple((cx, cy, ux, uy) for (cx, cy), (ux, uy) in self._cu)  # per leg, for the fused path
        self._batch = BatchClosedForm(g)
        self._fk = NewtonFK(g)
        self._scalar_consts = (float(g.R), float(g.l1), float(g.l1) ** 2, float(g.l2) ** 2, 2.0 * float(g.l1))

    def __repr__(self) -> str:
        g = self.geometry
        return f"Platform(R={g.R}, r={g.r}, l1={g.l1}, l2={g.l2})"

    # --------------------------------------------------------------------------- inverse
    def inverse(
        self, target: Target | tuple[float, float, float], previous: Previous = None, *, saturate: bool = False
    ) -> IKSolution:
        """Closed-form inverse kinematics (the paper's recursive method).

        Args:
            target: Heave [m], roll [rad], pitch [rad].
            previous: The previous solution (:class:`IKSolution` or :class:`FKSolution`) or the
                previous motor angles (3,) [rad]. Per leg, the branch nearest to it is chosen.
                ``None`` selects the home branch.
            saturate: If True, an unreachable target is replaced by the farthest reachable
                pose on the straight path from home to it (flagged ``saturated``) instead of
                raising. Meant for real-time loops.

        Raises:
            UnreachableError: The target is out of reach (rod) or needs a motor beyond its
                limit, and ``saturate`` is False.
            InvalidInputError: A field of ``target`` or ``previous`` is not finite.
        """
        if not isinstance(target, Target):
            target = Target(*target)
        prev_t1, prev_t2 = self._previous(previous)
        try:
            return self._inverse_exact(target, prev_t1, prev_t2, target)
        except UnreachableError:
            if not saturate:
                raise
        return self._saturate(target, prev_t1, prev_t2)

    def _previous(self, previous: Previous) -> tuple[list[float] | None, list[float] | None]:
        """``previous`` as plain-float motor and knee angles (None where not given)."""
        if previous is None:
            return None, None
        if isinstance(previous, (IKSolution, FKSolution)):
            return np.asarray(previous.motor_angles, float).tolist(), np.asarray(previous.knee_angles, float).tolist()
        return _finite_vec("previous", previous).tolist(), None

    def _plate_scalar(
        self, heave: float, roll: float, pitch: float
    ) -> tuple[float, float, float, float, list[tuple[float, float, float]]]:
        """Step 1 of the closed form for one pose in plain floats: parasitic x, y, plate height z,
        yaw and the ball points relative to the plate centre, Q_n (world axes), one tuple per leg."""
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        q = []
        sa = sb = 0.0
        for (cx, cy), (ux, uy) in self._cu:
            qx = cx * cp + cy * sr * sp
            qy = cy * cr
            sa += ux * qx + uy * qy
            sb += -uy * qx + ux * qy
            q.append((qx, qy, -cx * sp + cy * sr * cp))
        yaw = math.atan2(-sb, sa)
        cyw, syw = math.cos(yaw), math.sin(yaw)
        Q = []
        x = y = 0.0
        for (qx, qy, qz), (ux, uy) in zip(q, self._uxy):
            Qx, Qy = cyw * qx - syw * qy, syw * qx + cyw * qy
            t = -uy * Qx + ux * Qy
            x += -uy * t
            y += ux * t
            Q.append((Qx, Qy, qz))
        x *= -2.0 / 3.0
        y *= -2.0 / 3.0
        z = heave + self.home_height
        return x, y, z, yaw, Q

    def _solve_scalar(
        self, heave: float, roll: float, pitch: float
    ) -> tuple[float, float, float, float, list[Point], list[float], list[tuple[float, float, float, float]]]:
        """The closed form for one pose in plain floats, both branches (the operations of
        :meth:`_plate_batch` and :meth:`_legs_batch`; without numpy a single pose is several times
        faster).

        Returns x, y, z, yaw, C (3 tuples), ratio (3), and per leg the two branches
        ``(t1_home, t1_alt, t2_home, t2_alt)`` (3 tuples)."""
        R, l1, l1sq, l2sq, twol1 = self._scalar_consts
        x, y, z, yaw, Q = self._plate_scalar(heave, roll, pitch)
        C = []
        ratio = []
        legs = []
        wrap = _wrap_scalar
        for (Qx, Qy, qz), (ux, uy) in zip(Q, self._uxy):
            Cx, Cy, Cz = x + Qx, y + Qy, z + qz
            C.append((Cx, Cy, Cz))
            din = R - (ux * Cx + uy * Cy)
            D = math.hypot(din, Cz)
            rt = (D * D + l1sq - l2sq) / twol1 / D
            ratio.append(rt)
            gamma = math.atan2(Cz, din)
            ac = math.acos(max(-1.0, min(1.0, rt)))
            a1, a2 = gamma - ac, gamma + ac
            e1 = math.atan2(Cz - l1 * math.sin(a1), din - l1 * math.cos(a1))
            e2 = math.atan2(Cz - l1 * math.sin(a2), din - l1 * math.cos(a2))
            legs.append((wrap(a1), wrap(a2), wrap(e1 - a1), wrap(e2 - a2)))
        return x, y, z, yaw, C, ratio, legs

    def _inverse_exact(
        self,
        target: Target,
        p1: list[float] | None,
        p2: list[float] | None,
        requested: Target,
        saturated: bool = False,
    ) -> IKSolution:
        """The closed form of ``target`` with the branch nearest ``p1``/``p2`` (previous motor and
        knee angles, or None), as a solution object.

        Raises:
            UnreachableError: The target is out of reach (rod) or needs a motor beyond its limit.
        """
        m, k, C, x, y, z, yaw = self._ik_floats(target.heave, target.roll, target.pitch, p1, p2, target)
        pose = Pose(x, y, z, target.roll, target.pitch, yaw, target.heave)
        pi = math.pi
        k0, k1, k2 = k
        branches = (
            "home" if 0.0 < k0 < pi else "alt",
            "home" if 0.0 < k1 < pi else "alt",
            "home" if 0.0 < k2 < pi else "alt",
        )
        return IKSolution(np.array(m), np.array(k), pose, np.array(C), branches, target, requested, saturated)

    def _ik_floats(
        self,
        heave: float,
        roll: float,
        pitch: float,
        p1: list[float] | None,
        p2: list[float] | None,
        target: Target | None = None,
    ) -> tuple[list[float], list[float], list[Point], float, float, float, float]:
        """The closed form in plain floats, fused (the operations of :meth:`_solve_scalar` and the
        branch choice of :meth:`_inverse_reference`, in the same order, so bit for bit the same):
        motor angles, knee angles, C_n, x, y, z, yaw. The alternative branch of a leg is computed
        only when there is a previous solution it could be nearer to.

        Raises:
            UnreachableError: As :meth:`_inverse_exact` (``target`` is named in it).
        """
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        (c0x, c0y, u0x, u0y), (c1x, c1y, u1x, u1y), (c2x, c2y, u2x, u2y) = self._legc
        # step 1 (:meth:`_plate_scalar`)
        q0x, q0y, q0z = c0x * cp + c0y * sr * sp, c0y * cr, -c0x * sp + c0y * sr * cp
        q1x, q1y, q1z = c1x * cp + c1y * sr * sp, c1y * cr, -c1x * sp + c1y * sr * cp
        q2x, q2y, q2z = c2x * cp + c2y * sr * sp, c2y * cr, -c2x * sp + c2y * sr * cp
        sa = u0x * q0x + u0y * q0y + (u1x * q1x + u1y * q1y) + (u2x * q2x + u2y * q2y)
        sb = -u0y * q0x + u0x * q0y + (-u1y * q1x + u1x * q1y) + (-u2y * q2x + u2x * q2y)
        yaw = math.atan2(-sb, sa)
        cyw, syw = math.cos(yaw), math.sin(yaw)
        Q0x, Q0y = cyw * q0x - syw * q0y, syw * q0x + cyw * q0y
        Q1x, Q1y = cyw * q1x - syw * q1y, syw * q1x + cyw * q1y
        Q2x, Q2y = cyw * q2x - syw * q2y, syw * q2x + cyw * q2y
        t0, t1, t2 = -u0y * Q0x + u0x * Q0y, -u1y * Q1x + u1x * Q1y, -u2y * Q2x + u2x * Q2y
        x = (-u0y * t0 + -u1y * t1 + -u2y * t2) * (-2.0 / 3.0)
        y = (u0x * t0 + u1x * t1 + u2x * t2) * (-2.0 / 3.0)
        z = heave + self.home_height
        # step 2 (:meth:`_solve_scalar`): the reach of each rod first (it takes precedence)
        R, l1, l1sq, l2sq, twol1 = self._scalar_consts
        C = [(x + Q0x, y + Q0y, z + q0z), (x + Q1x, y + Q1y, z + q1z), (x + Q2x, y + Q2y, z + q2z)]
        din = [
            R - (u0x * C[0][0] + u0y * C[0][1]),
            R - (u1x * C[1][0] + u1y * C[1][1]),
            R - (u2x * C[2][0] + u2y * C[2][1]),
        ]
        D = [math.hypot(din[0], C[0][2]), math.hypot(din[1], C[1][2]), math.hypot(din[2], C[2][2])]
        rt = [(d * d + l1sq - l2sq) / twol1 / d for d in D]
        for n in range(3):
            if not abs(rt[n]) <= 1.0:
                raise UnreachableError(n + 1, "rod", float(abs(rt[n])), 1.0, target)
        lim = self.geometry.motor_limit
        atan2, sin, cos, pi, tau = math.atan2, math.sin, math.cos, math.pi, _TWO_PI
        m = [0.0, 0.0, 0.0]
        k = [0.0, 0.0, 0.0]
        for n in range(3):  # pi - (pi - a) % tau is wrap_angle(a), inlined
            Cz, dn = C[n][2], din[n]
            gamma = atan2(Cz, dn)
            ac = math.acos(rt[n])
            a1 = gamma - ac
            t1n = pi - (pi - a1) % tau
            k1n = pi - (pi - (atan2(Cz - l1 * sin(a1), dn - l1 * cos(a1)) - a1)) % tau
            if p1 is not None:
                dm1 = pi - (pi - (t1n - p1[n])) % tau
                d1 = dm1**2
                if p2 is not None:
                    d1 += (pi - (pi - (k1n - p2[n])) % tau) ** 2
                # The other branch's motor angle is 2 ac round the circle from this one, so it is at
                # least sep - |dm1| from the previous one: when that is clearly farther than d1, the
                # home branch is kept without computing the other (the common case in a loop).
                sep = min(2.0 * ac, tau - 2.0 * ac)
                lb = sep - abs(dm1)
                if not (lb > 0.0 and lb * lb > d1 * (1.0 + 1e-6) + 1e-12):
                    a2 = gamma + ac
                    t2n = pi - (pi - a2) % tau
                    k2n = pi - (pi - (atan2(Cz - l1 * sin(a2), dn - l1 * cos(a2)) - a2)) % tau
                    d2 = (pi - (pi - (t2n - p1[n])) % tau) ** 2
                    if p2 is not None:
                        d2 += (pi - (pi - (k2n - p2[n])) % tau) ** 2
                    if d2 < d1:  # ties keep the home branch
                        t1n, k1n = t2n, k2n
            if abs(t1n) > lim + LIMIT_TOLERANCE:
                raise UnreachableError(n + 1, "motor_limit", float(t1n), lim, target)
            m[n] = -lim if t1n < -lim else (lim if t1n > lim else t1n)  # rounding within LIMIT_TOLERANCE
            k[n] = k1n
        return m, k, C, x, y, z, yaw

    def _inverse_reference(
        self,
        target: Target,
        p1: list[float] | None,
        p2: list[float] | None,
        requested: Target,
        saturated: bool = False,
    ) -> IKSolution:
        """:meth:`_inverse_exact` through :meth:`_solve_scalar` (both branches of every leg, then
        the choice): the reference the tests compare the fused plain-float path with, bit for bit."""
        x, y, z, yaw, C, ratio, legs = self._solve_scalar(target.heave, target.roll, target.pitch)
        for n in range(3):
            if not abs(ratio[n]) <= 1.0:
                raise UnreachableError(n + 1, "rod", float(abs(ratio[n])), 1.0, target)
        wrap = _wrap_scalar
        lim = self.geometry.motor_limit
        m = [0.0, 0.0, 0.0]
        k = [0.0, 0.0, 0.0]
        for n, (a1, a2, k1, k2) in enumerate(legs):
            alt = False
            if p1 is not None:
                d1 = wrap(a1 - p1[n]) ** 2
                d2 = wrap(a2 - p1[n]) ** 2
                if p2 is not None:
                    d1 += wrap(k1 - p2[n]) ** 2
                    d2 += wrap(k2 - p2[n]) ** 2
                alt = d2 < d1  # ties keep the home branch
            mn, k[n] = (a2, k2) if alt else (a1, k1)
            if abs(mn) > lim + LIMIT_TOLERANCE:
                raise UnreachableError(n + 1, "motor_limit", float(mn), lim, target)
            m[n] = -lim if mn < -lim else (lim if mn > lim else mn)  # rounding within LIMIT_TOLERANCE
        pose = Pose(x=x, y=y, z=z, roll=target.roll, pitch=target.pitch, yaw=yaw, heave=target.heave)
        b = ["home" if 0.0 < kk < math.pi else "alt" for kk in k]
        branches = (b[0], b[1], b[2])
        return IKSolution(np.array(m), np.array(k), pose, np.array(C), branches, target, requested, saturated)

    def _reachable(self, target: Target, p1: list[float] | None, p2: list[float] | None, s: float = 1.0) -> bool:
        """Whether ``target.scaled(s)`` is reachable on the branch nearest ``p1``/``p2``."""
        try:
            self._ik_floats(target.heave * s, target.roll * s, target.pitch * s, p1, p2)
        except UnreachableError:
            return False
        return True

    def _saturate(
        self,
        target: Target,
        p1: list[float] | None,
        p2: list[float] | None,
        coarse: int = 32,
        tol: float = 1e-10,
    ) -> IKSolution:
        home = Target()
        # The edge along the ray from home does not depend on how far beyond it the target lies:
        # bring a huge target (1e300 is finite) back to a length the bisection resolves.
        requested = target
        m = max(abs(target.heave), abs(target.roll) / 5.0, abs(target.pitch) / 5.0)  # [m]; cannot overflow
        if m > 10.0:  # 100 x (0.1 m or 0.5 rad)
            target = Target(*(v * (10.0 / m) for v in (target.heave, target.roll, target.pitch)))
        if not self._reachable(home, p1, p2):
            # Home itself is unreachable only for a geometry that should have failed validation.
            raise UnreachableError(0, "rod", float("nan"), 1.0, home)
        lo, hi = 0.0, 1.0
        # First unreachable point along the ray (the reachable set need not be star-shaped).
        for i in range(1, coarse + 1):
            s = i / coarse
            if not self._reachable(target, p1, p2, s):
                hi = s
                break
            lo = s
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if self._reachable(target, p1, p2, mid):
                lo = mid
            else:
                hi = mid
        return self._inverse_exact(target.scaled(lo), p1, p2, requested, saturated=True)

    def motor_jacobian(self, target: Target | tuple[float, float, float], eps: float = 1e-6) -> np.ndarray:
        """d(motor angles)/d(heave, roll, pitch) at ``target``, (3, 3) [rad/m, rad/rad, rad/rad].

        Central differences of the closed form (home branch); column j is the motor-velocity
        direction a unit rate of task coordinate j needs, so ``J @ [h', r', p']`` gives motor speeds.

        Raises:
            UnreachableError: The target (or a point within ``eps`` of it) is out of reach.
        """
        if not isinstance(target, Target):
            target = Target(*target)
        a = target.as_array()
        J = np.empty((3, 3))
        for j in range(3):
            d = np.zeros(3)
            d[j] = eps
            plus = self._inverse_exact(Target(*(a + d)), None, None, target).motor_angles
            minus = self._inverse_exact(Target(*(a - d)), None, None, target).motor_angles
            J[:, j] = (plus - minus) / (2 * eps)
        return J

    def reachable(self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike) -> np.ndarray:
        """Vectorised reachability only (home branch, motor limits), (N,) bool
        (:meth:`p3dof.model.batch.BatchClosedForm.reachable`).

        A lean form of :meth:`inverse_batch` for searches (the soft workspace limit): the same
        closed form, without knee angles, poses or reasons.
        """
        return self._batch.reachable(heave, roll, pitch)

    def reachable_one(self, heave: float, roll: float, pitch: float) -> bool:
        """:meth:`reachable` for one pose, in plain floats (several times faster than a numpy batch
        below ~30 poses: searches that stop at the first unreachable pose use it)."""
        if not (math.isfinite(heave) and math.isfinite(roll) and math.isfinite(pitch)):
            return False
        R, _, l1sq, l2sq, twol1 = self._scalar_consts
        x, y, z, _yaw, Q = self._plate_scalar(heave, roll, pitch)
        lim = self.geometry.motor_limit + LIMIT_TOLERANCE
        for (Qx, Qy, qz), (ux, uy) in zip(Q, self._uxy):
            Cz = z + qz
            din = R - (ux * (x + Qx) + uy * (y + Qy))
            D = math.hypot(din, Cz)
            rt = (D * D + l1sq - l2sq) / twol1 / D
            if not abs(rt) <= 1.0:
                return False
            if not abs(_wrap_scalar(math.atan2(Cz, din) - math.acos(rt))) <= lim:
                return False
        return True

    def inverse_batch(
        self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike, *, knees: bool = True
    ) -> BatchIKSolution:
        """Vectorised closed-form IK over N poses (home branch), no exception per pose
        (:mod:`p3dof.model.batch`).

        Args:
            heave: (N,) [m]; roll, pitch: (N,) [rad] (scalars broadcast).
            knees: Also compute the knee angles (about 30 % of the time); False leaves
                ``knee_angles`` None, for sweeps that need motor angles and reachability only.

        Returns:
            A :class:`BatchIKSolution`; non-finite inputs are marked unreachable with reason
            ``"nonfinite"``.
        """
        return self._batch.inverse(heave, roll, pitch, knees=knees)

    # --------------------------------------------------------------------------- forward
    def leg_points(self, motor_angles: ArrayLike, knee_angles: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """B_n and C_n in the world frame for given joint angles, each (3, 3) [m]."""
        return self._fk.leg_points(motor_angles, knee_angles)

    def pose_from_points(self, C: np.ndarray) -> Pose:
        """Plate pose from the three ball-joint centres C_n (3, 3) [m]."""
        return self._fk.pose_from_points(C)

    def rod_end_misalignment(
        self, motor_angles: ArrayLike, knee_angles: ArrayLike, plate_rotation: ArrayLike
    ) -> np.ndarray:
        """Rotation of each rod end (ball joint C_n) away from its home orientation [rad], (3,).

        Rod n's frame is Rz(azimuth) Ry(theta_n1 + theta_n2); the rod-end bearing sees the plate
        relative to it. Compared with home, that relative rotation differs by
        D_n = Rz(az) Ry(e0 - e_n) Rz(-az) R_plate, a rotation by (e0 - e_n) about the leg-plane
        normal followed by the plate's; its angle is the misalignment.
        """
        m = np.asarray(motor_angles, float).tolist()
        k = np.asarray(knee_angles, float).tolist()
        return np.array(self._misalignment_floats(m, k, np.asarray(plate_rotation, float).tolist()))

    def _misalignment_floats(self, m: list[float], k: list[float], R: list[list[float]]) -> list[float]:
        """:meth:`rod_end_misalignment` on plain floats (R: the rotation's rows)."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        e0 = self.geometry.home_knee_angle
        tr = r00 + r11 + r22
        out = []
        # M_n = I + sin(d) K + (1 - cos(d)) K^2 (Rodrigues) with K = [v]x, v = (vx, vy, 0):
        # tr(K R) = vy (r20 - r02) + vx (r12 - r21), tr(K^2 R) = v'Rv - |v|^2 tr(R)
        sin, cos, acos = math.sin, math.cos, math.acos
        for (vx, vy), mn, kn in zip(self._vxy, m, k):
            d = e0 - (mn + kn)
            tk = vy * (r20 - r02) + vx * (r12 - r21)
            tk2 = vx * vx * r00 + vx * vy * (r01 + r10) + vy * vy * r11 - (vx * vx + vy * vy) * tr
            c = (tr + sin(d) * tk + (1.0 - cos(d)) * tk2 - 1.0) / 2.0
            out.append(acos(min(1.0, max(-1.0, c))))
        return out

    def forward(
        self,
        motor_angles: ArrayLike,
        previous: Previous = None,
        *,
        tol: float = 1e-12,
        max_iterations: int = 50,
        check_limits: bool = True,
    ) -> FKSolution:
        """Forward kinematics by Newton's method on the eq. (13) constraints (:mod:`p3dof.model.forward`).

        The unknowns are the three knee angles; the motor angles are given. Plain floats: the
        analytic 3x3 constraint Jacobian solved by Cramer's rule, a backtracking line search.
        Warm-started from the last state (a real-time loop passes its previous solution), it needs
        one or two corrections per tick, and costs about a tenth of the numpy form
        (:meth:`_forward_reference`; issue 27: the pose of rate-clamped angles).

        Args:
            motor_angles: theta_n1 (3,) [rad].
            previous: A previous :class:`FKSolution`/:class:`IKSolution` (or knee angles (3,))
                to warm-start from; default the home knee angle.
            tol: Convergence tolerance on the largest residual [m].
            max_iterations: Newton iteration cap.
            check_limits: Reject motor angles beyond the motor limit.

        Raises:
            UnreachableError: A motor angle is beyond the limit (``check_limits``).
            AssemblyError: No assembly found (Newton did not converge, the constraint Jacobian
                is singular, or the plate came out upside down).
            InvalidInputError: Non-finite motor angles.
        """
        m, k0 = self._forward_inputs(motor_angles, previous, check_limits)
        k, C, pose, err, it = self._fk.solve(m.tolist(), k0.tolist(), tol, max_iterations)
        return FKSolution(m, np.array(k), pose, np.array(C), it, err)

    def _forward_reference(
        self,
        motor_angles: ArrayLike,
        previous: Previous = None,
        *,
        tol: float = 1e-12,
        max_iterations: int = 50,
        check_limits: bool = True,
    ) -> FKSolution:
        """:meth:`forward` by the numpy transcription of the same iteration
        (:meth:`p3dof.model.forward.NewtonFK.reference`, the tests' reference); same arguments,
        checks and errors."""
        m, k0 = self._forward_inputs(motor_angles, previous, check_limits)
        return self._fk.reference(m, k0, tol, max_iterations)

    def _forward_inputs(
        self, motor_angles: ArrayLike, previous: Previous, check_limits: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """The checked motor angles and the starting knee angles of :meth:`forward`, each (3,) (copies)."""
        m = np.array(_finite_vec("motor_angles", motor_angles))
        if check_limits:
            lim = self.geometry.motor_limit
            for n, mn in enumerate(m.tolist()):
                if abs(mn) > lim + LIMIT_TOLERANCE:
                    raise UnreachableError(n + 1, "motor_limit", float(mn), lim)
        if previous is None:
            k0 = self._home_knee.copy()
        elif isinstance(previous, (IKSolution, FKSolution)):
            k0 = np.array(previous.knee_angles, float)
        else:
            k0 = np.array(_finite_vec("previous", previous))
        return m, k0
