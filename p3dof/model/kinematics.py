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
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError, UnreachableError
from p3dof.model.forward import NewtonFK
from p3dof.model.forward import wrap_angle as _wrap_scalar
from p3dof.model.forward import wrap_angles as _wrap
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.values import BatchIKSolution, FKSolution, IKSolution, Pose, Target
from p3dof.model.values import finite_vector as _finite_vec

__all__ = ["LIMIT_TOLERANCE", "Platform"]

Previous = IKSolution | FKSolution | ArrayLike | None
"""What ``previous`` may be: a solution, motor angles (3,) [rad], or None."""

LIMIT_TOLERANCE = 1e-9
"""Motor angles within this much beyond the limit [rad] count as at the limit (rounding)."""


class Platform:
    """Kinematics of one 3-DOF 2-link platform.

    Args:
        geometry: Platform geometry; defaults to the paper's Table I.
    """

    def __init__(self, geometry: PlatformGeometry | None = None) -> None:
        self.geometry = geometry if geometry is not None else TABLE_I
        g = self.geometry
        a = np.asarray(g.azimuths)
        self._u = np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)  # radial unit (3,3)
        self._v = np.stack([-np.sin(a), np.cos(a), np.zeros(3)], axis=1)  # leg-plane normal
        self._c = g.plate_points()  # C_n in P
        self._A = g.motor_points()
        self.home_height = g.home_height
        self._home_knee = np.full(3, g.home_knee_angle)
        self._uxy = [(float(self._u[n, 0]), float(self._u[n, 1])) for n in range(3)]
        self._vxy = [(float(self._v[n, 0]), float(self._v[n, 1])) for n in range(3)]
        self._cxy = [(float(self._c[n, 0]), float(self._c[n, 1])) for n in range(3)]
        self._cu = list(zip(self._cxy, self._uxy))
        # Columns (3, 1) for the legs-major batch closed form.
        self._cx, self._cy = self._c[:, :1].copy(), self._c[:, 1:2].copy()
        self._ux, self._uy = self._u[:, :1].copy(), self._u[:, 1:2].copy()
        self._fk = NewtonFK(g)
        self._scalar_consts = (float(g.R), float(g.l1), float(g.l1) ** 2, float(g.l2) ** 2, 2.0 * float(g.l1))

    def __repr__(self) -> str:
        g = self.geometry
        return f"Platform(R={g.R}, r={g.r}, l1={g.l1}, l2={g.l2})"

    # ------------------------------------------------------------------ closed form core
    def _plate_batch(self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike) -> tuple[np.ndarray, ...]:
        """Step 1 of the closed form, vectorised: parasitic x, y, yaw (N,) and the C_n components,
        legs-major (3, N) (broadcasting along the long axis is several times faster than along a
        length-3 one)."""
        try:
            heave, roll, pitch = np.broadcast_arrays(
                *(np.atleast_1d(np.asarray(v, dtype=float)) for v in (heave, roll, pitch))
            )
        except ValueError as e:  # lengths that do not broadcast, or values that are not numbers
            raise InvalidInputError("heave, roll, pitch", "...", f"cannot be read as N poses ({e})") from None
        if heave.ndim != 1:
            raise InvalidInputError("heave, roll, pitch", heave.shape, "must be scalars or 1-D arrays of poses")
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        cx, cy, ux, uy = self._cx, self._cy, self._ux, self._uy  # (3, 1)
        # q_n = Ry(pitch) Rx(roll) c_n, each (3 legs, N)
        srsp, srcp = sr * sp, sr * cp
        qx = cx * cp + cy * srsp
        qy = cy * cr
        qz = cy * srcp - cx * sp
        alpha = (ux * qx + uy * qy).sum(axis=0)  # radial parts
        beta = (ux * qy - uy * qx).sum(axis=0)  # tangential parts
        yaw = np.arctan2(-beta, alpha)
        cyw, syw = np.cos(yaw), np.sin(yaw)
        Qx = cyw * qx - syw * qy
        Qy = syw * qx + cyw * qy
        t = ux * Qy - uy * Qx  # v_n . Q_n with v_n = (-uy, ux)
        x = (2.0 / 3.0) * (uy * t).sum(axis=0)
        y = -(2.0 / 3.0) * (ux * t).sum(axis=0)
        z = heave + self.home_height
        return x, y, z, yaw, x + Qx, y + Qy, z + qz

    def _legs_batch(self, Cx: np.ndarray, Cy: np.ndarray, Cz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step 2, vectorised over legs-major (3, N) C_n components: reach ratio, home-branch motor
        angles (unwrapped) and the inward distances from A_n, each (3, N)."""
        g = self.geometry
        din = g.R - (self._ux * Cx + self._uy * Cy)
        D = np.hypot(din, Cz)
        ratio = (D * D + g.l1**2 - g.l2**2) / (2.0 * g.l1 * D)
        t1 = np.arctan2(Cz, din) - np.arccos(np.clip(ratio, -1.0, 1.0))
        return ratio, t1, din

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

    def _previous(self, previous: Previous) -> tuple[np.ndarray | None, np.ndarray | None]:
        if previous is None:
            return None, None
        if isinstance(previous, (IKSolution, FKSolution)):
            return np.asarray(previous.motor_angles, float), np.asarray(previous.knee_angles, float)
        return _finite_vec("previous", previous), None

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

    def _solve_scalar(self, heave: float, roll: float, pitch: float) -> tuple[Any, ...]:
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
        prev_t1: np.ndarray | None,
        prev_t2: np.ndarray | None,
        requested: Target,
        saturated: bool = False,
    ) -> IKSolution:
        x, y, z, yaw, C, ratio, legs = self._solve_scalar(target.heave, target.roll, target.pitch)
        for n in range(3):
            if not abs(ratio[n]) <= 1.0:
                raise UnreachableError(n + 1, "rod", float(abs(ratio[n])), 1.0, target)
        wrap = _wrap_scalar
        p1 = None if prev_t1 is None else prev_t1.tolist()
        p2 = None if prev_t2 is None else prev_t2.tolist()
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

    def _reachable(self, target: Target, prev_t1: np.ndarray | None, prev_t2: np.ndarray | None) -> bool:
        try:
            self._inverse_exact(target, prev_t1, prev_t2, target)
        except UnreachableError:
            return False
        return True

    def _saturate(
        self,
        target: Target,
        prev_t1: np.ndarray | None,
        prev_t2: np.ndarray | None,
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
        if not self._reachable(home, prev_t1, prev_t2):
            # Home itself is unreachable only for a geometry that should have failed validation.
            raise UnreachableError(0, "rod", float("nan"), 1.0, home)
        lo, hi = 0.0, 1.0
        # First unreachable point along the ray (the reachable set need not be star-shaped).
        for i in range(1, coarse + 1):
            s = i / coarse
            if not self._reachable(target.scaled(s), prev_t1, prev_t2):
                hi = s
                break
            lo = s
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if self._reachable(target.scaled(mid), prev_t1, prev_t2):
                lo = mid
            else:
                hi = mid
        return self._inverse_exact(target.scaled(lo), prev_t1, prev_t2, requested, saturated=True)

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
        """Vectorised reachability only (home branch, motor limits), (N,) bool.

        A lean form of :meth:`inverse_batch` for searches (the soft workspace limit): the same
        closed form, without knee angles, poses or reasons.
        """
        with np.errstate(invalid="ignore", over="ignore"):
            _, _, _, _, Cx, Cy, Cz = self._plate_batch(heave, roll, pitch)
            ratio, t1, _ = self._legs_batch(Cx, Cy, Cz)
            ok = (np.abs(ratio) <= 1.0) & (np.abs(_wrap(t1)) <= self.geometry.motor_limit + LIMIT_TOLERANCE)
        return np.asarray(ok[0] & ok[1] & ok[2])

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

    # --------------------------------------------------------------------- batch inverse
    def inverse_batch(
        self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike, *, knees: bool = True
    ) -> BatchIKSolution:
        """Vectorised closed-form IK over N poses (home branch), no exception per pose.

        Args:
            heave: (N,) [m]; roll, pitch: (N,) [rad] (scalars broadcast).
            knees: Also compute the knee angles (about 30 % of the time); False leaves
                ``knee_angles`` None, for sweeps that need motor angles and reachability only.

        Returns:
            A :class:`BatchIKSolution`; non-finite inputs are marked unreachable with reason
            ``"nonfinite"``.
        """
        g = self.geometry
        lim = g.motor_limit
        with np.errstate(invalid="ignore", over="ignore"):
            # Only the home branch is returned, so only it is computed.
            x, y, z, yaw, Cx, Cy, Cz = self._plate_batch(heave, roll, pitch)
            ratio, a1, din = self._legs_batch(Cx, Cy, Cz)
            t2 = _wrap(np.arctan2(Cz - g.l1 * np.sin(a1), din - g.l1 * np.cos(a1)) - a1) if knees else None
            t1 = _wrap(a1)
            rod_bad = ~(np.abs(ratio) <= 1.0)
            lim_bad = ~rod_bad & ~(np.abs(t1) <= lim + LIMIT_TOLERANCE)
        N = t1.shape[1]
        rod_any = rod_bad[0] | rod_bad[1] | rod_bad[2]
        lim_any = lim_bad[0] | lim_bad[1] | lim_bad[2]
        nonfinite = ~(np.isfinite(x) & np.isfinite(z))  # a non-finite input reaches x (angles) or z (heave)
        notok = rod_any | lim_any | nonfinite
        reason = np.full(N, "", dtype="<U11")
        leg = np.zeros(N, dtype=int)
        np.clip(t1, -lim, lim, out=t1)
        if notok.any():
            # Report the first failing leg; rod failures take precedence over limit failures.
            for bad, anyb, name in ((lim_bad, lim_any, "motor_limit"), (rod_bad, rod_any, "rod")):
                reason[anyb] = name
                np.copyto(leg, np.where(bad[0], 1, np.where(bad[1], 2, 3)), where=anyb)
            reason[nonfinite] = "nonfinite"
            leg[nonfinite] = 0
            for arr in (t1, t2, x, y, z, yaw):
                if arr is not None:
                    np.copyto(arr, np.nan, where=notok)
        return BatchIKSolution(
            motor_angles=np.ascontiguousarray(t1.T),
            knee_angles=None if t2 is None else np.ascontiguousarray(t2.T),
            x=x,
            y=y,
            z=z,
            yaw=yaw,
            reachable=~notok,
            reason=reason,
            leg=leg,
        )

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
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(plate_rotation, float).tolist()
        e0 = self.geometry.home_knee_angle
        tr = r00 + r11 + r22
        out = []
        # M_n = I + sin(d) K + (1 - cos(d)) K^2 (Rodrigues) with K = [v]x, v = (vx, vy, 0):
        # tr(K R) = vy (r20 - r02) + vx (r12 - r21), tr(K^2 R) = v'Rv - |v|^2 tr(R)
        for n in range(3):
            vx, vy = self._vxy[n]
            d = e0 - (m[n] + k[n])
            tk = vy * (r20 - r02) + vx * (r12 - r21)
            tk2 = vx * vx * r00 + vx * vy * (r01 + r10) + vy * vy * r11 - (vx * vx + vy * vy) * tr
            c = (tr + math.sin(d) * tk + (1.0 - math.cos(d)) * tk2 - 1.0) / 2.0
            out.append(math.acos(min(1.0, max(-1.0, c))))
        return np.array(out)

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
