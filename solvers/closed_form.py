"""``closed-form``: adapter to :meth:`p3dof.Platform.inverse` (the paper's recursive method)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from p3dof.engines.base import joint_configuration
from p3dof.exceptions import AssemblyError, InvalidInputError, P3dofError, UnreachableError
from p3dof.model.description import KNEE_Q, MOTOR_Q
from p3dof.model.kinematics import LIMIT_TOLERANCE
from p3dof.model.values import FKSolution, Pose, Target

from .base import PassivePolicy, Solver, coerce_target
from .results import ActiveLimit, LimitKind, Result

_MQ = tuple(int(i) for i in MOTOR_Q)  # plain ints: indexing lists in the fast path
_KQ = tuple(int(i) for i in KNEE_Q)
_BALL_Q = (2, 3, 4)  # ball z, y, x (as joint_configuration writes them)
_Q_FROM = tuple(([*_MQ, *_KQ, *_BALL_Q]).index(i) for i in range(9))
"""q[i] = (m1, m2, m3, k1, k2, k3, ball z, ball y, ball x)[_Q_FROM[i]]."""


def _rotation(roll: float, pitch: float, yaw: float) -> list[list[float]]:
    """Rz(yaw) Ry(pitch) Rx(roll) in plain floats (:func:`p3dof.model.values.rotation_zyx`)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


class ClosedFormSolver(Solver):
    """Closed form with nearest-branch selection; ``step`` moves the motors towards the closed-form
    solution within the rate limits and closes the loops with the paper's Newton FK.

    Fast path: when the exact solution is within this step's bounds (the common case in a
    real-time loop), the result is built from the closed form itself, in plain floats (the fused
    closed form of :class:`p3dof.Platform`, no solution objects) — every check kept: the
    limits and the rate, the passive joints (knees and rod ends), and the loop closure, checked
    independently as the distance between each leg's C_n (from the motor and knee angles) and the
    plate's C_n — instead of the generic safety layer's engine evaluation. Rate-limited steps
    (jumping targets) take a second fast path: the same clamp, then the pose of the clamped angles
    by the plain-float Newton FK warm-started from the current knees, with the same checks (issue
    27: a jumping step used to cost ~8x a smooth one). Where a check fails (a step to shorten or
    hold), and with an acceleration limit, the generic path runs."""

    name = "closed-form"
    OPTIONS: ClassVar[dict[str, Any]] = {}

    def _setup(self) -> None:
        self._exact: np.ndarray | None = None
        g = self.platform.geometry
        self._A = [tuple(a) for a in g.motor_points().tolist()]
        self._u = [(math.cos(az), math.sin(az)) for az in g.azimuths]
        self._cxy = [(float(c[0]), float(c[1])) for c in g.plate_points()]  # C_n in P (z = 0)
        self._az0 = (math.cos(g.azimuths[0]), math.sin(g.azimuths[0]))

    def step(self, target: object, dt: float) -> Result:
        if self.limits.accel is not None or self.passive is PassivePolicy.RAISE:
            return super().step(target, dt)
        t = coerce_target(target)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        try:
            return self._fast_step(t, dt, target)
        except P3dofError:
            raise
        except Exception:  # anything unexpected on the fast path: the generic step decides (and wraps errors)
            return super().step(target, dt)

    def _fast_step(self, t: Target, dt: float, target: object) -> Result:
        """The closed form's own step in plain floats (the state is committed only at its end); the
        generic one wherever a check fails."""
        t0 = time.perf_counter()
        ql = self._q.tolist()
        m0l = [ql[i] for i in _MQ]
        plat = self.platform
        saturated = False
        try:  # the exact solution, branch nearest the current state (Platform.inverse without objects)
            ml, kl, C, x, y, z, yaw = plat._ik_floats(t.heave, t.roll, t.pitch, m0l, [ql[i] for i in _KQ], t)
            pose = Pose(x, y, z, t.roll, t.pitch, yaw, t.heave)
        except UnreachableError:  # out of reach: the saturated solution (rare: far targets)
            try:
                sol = plat.inverse(t, previous=self._previous(), saturate=True)
            except P3dofError:
                return super().step(target, dt)
            ml, kl, C, pose, saturated = (
                sol.motor_angles.tolist(),
                sol.knee_angles.tolist(),
                sol.ball_points.tolist(),
                sol.pose,
                sol.saturated,
            )
        s = self.limits.rate * dt
        lim = self.limits.position
        a0, a1, a2 = ml
        b0, b1, b2 = m0l
        if not (
            abs(a0 - b0) <= s
            and abs(a1 - b1) <= s
            and abs(a2 - b2) <= s
            and abs(a0) <= lim
            and abs(a1) <= lim
            and abs(a2) <= lim
        ):
            clamped = self._clamped_step(t, dt, ml, m0l, t0)
            return clamped if clamped is not None else super().step(target, dt)
        lo_k, hi_k = self.knee_range
        R = _rotation(pose.roll, pose.pitch, pose.yaw)
        k0, k1, k2 = kl
        r0, r1, r2 = plat._misalignment_floats(ml, kl, R)
        mx = self.max_misalignment
        if not (
            lo_k <= k0 <= hi_k and lo_k <= k1 <= hi_k and lo_k <= k2 <= hi_k and r0 <= mx and r1 <= mx and r2 <= mx
        ):
            return super().step(target, dt)  # the generic path shortens or holds (or warns)
        closure = self._closure(ml, kl, C)
        if not closure < 1e-9:
            return super().step(target, dt)
        q = self._joints(ml, kl, R)
        held = [abs(x - y) >= s * (1.0 - 1e-9) for x, y in zip(ml, m0l)]
        return self._commit(t, dt, ml, m0l, q, pose, closure, t0, held, saturated)

    def _commit(
        self,
        t: Target,
        dt: float,
        ml: list[float],
        m0: list[float],
        q: np.ndarray,
        pose: Pose,
        closure: float,
        t0: float,
        rate_held: list[bool],
        saturated: bool | None,
    ) -> Result:
        """The end of both fast paths: the state committed and the result, with the active limits
        (``rate_held``: which motors the rate limit held) and the out-of-reach warning (``saturated``:
        the closed form said so; None: inferred from a missed target at a position limit)."""
        elapsed = time.perf_counter() - t0
        self._v = np.array([(a - b) / dt for a, b in zip(ml, m0)])
        self._q = q
        self._exact = q
        e = (pose.heave - t.heave, pose.roll - t.roll, pose.pitch - t.pitch)
        limited = []
        for n in range(3):
            if abs(ml[n]) >= self.limits.position:
                limited.append(ActiveLimit(n + 1, LimitKind.POSITION))
            if rate_held[n]:
                limited.append(ActiveLimit(n + 1, LimitKind.RATE))
        converged = max(abs(x) for x in e) <= self.tol and math.hypot(*e) <= self.tol
        if saturated is None:
            saturated = not converged and any(a.kind == LimitKind.POSITION for a in limited)
        warnings = ("target out of reach: saturated at the motor limits",) if saturated else ()
        return Result(
            motor_angles=np.array(ml),
            q=q.copy(),
            joint_names=self.joint_names,
            converged=converged,
            iterations=1,
            task_error=np.array(e),
            closure_residual=closure,
            limited=tuple(limited),
            solve_time=elapsed,
            pose=pose,
            warnings=warnings,
        )

    def _joints(self, m: list[float], k: list[float], R: list[list[float]]) -> np.ndarray:
        """:func:`p3dof.engines.base.joint_configuration` in plain floats: q from the motor and knee
        angles and the plate's rotation (rows), the ball angles the Z-Y-X Euler angles of the plate
        relative to the ball's zero frame R0 = Rz(azimuth_1) Ry(theta_11 + theta_12 - home elevation)."""
        cz, sz = self._az0
        e = m[0] + k[0] - self.platform.geometry.home_knee_angle
        ce, se = math.cos(e), math.sin(e)
        # columns of R0: (cz ce, sz ce, -se), (-sz, cz, 0), (cz se, sz se, ce); M = R0^T R
        a0, a1, a2 = cz * ce, sz * ce, -se
        c0, c1, c2 = cz * se, sz * se, ce
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        m00 = a0 * r00 + a1 * r10 + a2 * r20
        m10 = -sz * r00 + cz * r10
        m20 = c0 * r00 + c1 * r10 + c2 * r20
        m21 = c0 * r01 + c1 * r11 + c2 * r21
        m22 = c0 * r02 + c1 * r12 + c2 * r22
        ball_y = math.asin(max(-1.0, min(1.0, -m20)))
        ball_x = math.atan2(m21, m22)
        ball_z = math.atan2(m10, m00)
        v = (*m, *k, ball_z, ball_y, ball_x)
        return np.array([v[i] for i in _Q_FROM])

    def _clamped_step(self, t: Target, dt: float, m_ik: list[float], m0: list[float], t0: float) -> Result | None:
        """The rate-limited step (jumping targets) without the generic layer's engine work, or None
        where the generic path must decide (a shortened or held step, a passive joint out of range,
        no assembly): the same clamp (:meth:`p3dof.model.limits.MotorLimits.clamp`), the pose of the
        clamped angles by the plain-float Newton FK (:class:`p3dof.model.forward.NewtonFK`)
        warm-started from the current knees (one or two corrections), the passive-joint checks, and
        the loop closure checked independently (each leg's C_n against the plate's p + R c_n). The
        result equals the generic step's (``tests/solvers/test_fast_paths.py``)."""
        # the one clamp (MotorLimits.clamp), on plain floats: without an acceleration limit (this path
        # runs only then) the velocity does not enter it
        ml, rate_held = self.limits.clamp_floats(m_ik, m0, dt)
        plat = self.platform
        if not all(abs(x) <= plat.geometry.motor_limit + LIMIT_TOLERANCE for x in ml):
            return None  # limits wider than the geometry's: the generic path decides
        try:
            kl, _, pose, _, _ = plat._fk.solve(ml, self._q[KNEE_Q].tolist())
        except P3dofError:
            return None
        R = _rotation(pose.roll, pose.pitch, pose.yaw)
        lo_k, hi_k = self.knee_range
        mis = plat._misalignment_floats(ml, kl, R)
        if not all(lo_k <= x <= hi_k for x in kl) or not all(x <= self.max_misalignment for x in mis):
            return None
        px, py, pz = pose.x, pose.y, pose.z
        plate = [  # the plate's C_n = p + R c_n (world)
            (px + R[0][0] * cx + R[0][1] * cy, py + R[1][0] * cx + R[1][1] * cy, pz + R[2][0] * cx + R[2][1] * cy)
            for cx, cy in self._cxy
        ]
        closure = self._closure(ml, kl, plate)
        if not closure < 1e-9:
            return None
        q = self._joints(ml, kl, R)
        if not np.isfinite(q).all():
            return None
        return self._commit(t, dt, ml, m0, q, pose, closure, t0, rate_held, None)

    def _closure(self, m: list[float], k: list[float], C: Sequence[Sequence[float]]) -> float:
        """Largest distance component [m] between each leg's C_n from its motor and knee angles
        (A_n + l1 (-cos m u_n + sin m e_z) + l2 (-cos(m + k) u_n + sin(m + k) e_z)) and the plate's
        C_n: the loop closure, checked independently of the closed form that produced both."""
        g = self.platform.geometry
        l1, l2 = g.l1, g.l2
        cos, sin = math.cos, math.sin
        worst = 0.0
        for (ax, ay, _), (ux, uy), mn, kn, c in zip(self._A, self._u, m, k, C):
            e = mn + kn
            radial = -l1 * cos(mn) - l2 * cos(e)
            dx = abs(ax + radial * ux - c[0])
            dy = abs(ay + radial * uy - c[1])
            dz = abs(l1 * sin(mn) + l2 * sin(e) - c[2])
            worst = max(worst, dx, dy, dz)
        return worst

    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        sol = self.platform.inverse(target, previous=self._previous(), saturate=True)
        q = self._q.copy()
        q[MOTOR_Q] = sol.motor_angles
        if np.all((sol.motor_angles - self._q[MOTOR_Q] >= lo) & (sol.motor_angles - self._q[MOTOR_Q] <= hi)):
            q[KNEE_Q] = sol.knee_angles
            self._exact = joint_configuration(
                self.platform.geometry, sol.motor_angles, sol.knee_angles, sol.pose.rotation
            )
        else:
            self._exact = None
        return q, 1

    def _previous(self) -> FKSolution:
        """The current state as a warm start / branch reference for the closed form."""
        return FKSolution(self._q[MOTOR_Q], self._q[KNEE_Q], None, None, 0, 0.0)  # type: ignore[arg-type]

    def _project(self, q: np.ndarray) -> np.ndarray:
        exact = self._exact
        if exact is not None and np.array_equal(exact[MOTOR_Q], q[MOTOR_Q]):
            return exact
        try:
            fk = self.platform.forward(q[MOTOR_Q], previous=self._previous())
        except AssemblyError:
            fk = self.platform.forward(q[MOTOR_Q])
        return joint_configuration(self.platform.geometry, fk.motor_angles, fk.knee_angles, fk.pose.rotation)
