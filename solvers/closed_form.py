"""``closed-form``: adapter to :meth:`p3dof.Platform.inverse` (the paper's recursive method)."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np

from p3dof.engines.base import joint_configuration
from p3dof.exceptions import AssemblyError, InvalidInputError, P3dofError
from p3dof.model.description import KNEE_Q, MOTOR_Q
from p3dof.model.kinematics import LIMIT_TOLERANCE
from p3dof.model.values import FKSolution, Target

from .base import ActiveLimit, LimitKind, Result, Solver, coerce_target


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
    real-time loop), the result is built from the closed form itself — every check kept: the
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

    def step(self, target: object, dt: float) -> Result:
        if self.limits.accel is not None or self.passive == "raise":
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
        """The closed form's own step (the state is committed only at its end); the generic one
        wherever a check fails."""
        t0 = time.perf_counter()
        m0 = self._q[MOTOR_Q]
        try:
            sol = self.platform.inverse(t, previous=self._previous(), saturate=True)
        except P3dofError:
            return super().step(target, dt)
        ml = sol.motor_angles.tolist()
        m0l = m0.tolist()
        s = self.limits.rate * dt
        lim = self.limits.position
        if not all(abs(a - b) <= s and abs(a) <= lim for a, b in zip(ml, m0l)):
            clamped = self._clamped_step(t, dt, sol.motor_angles, m0, t0)
            return clamped if clamped is not None else super().step(target, dt)
        kl = sol.knee_angles.tolist()
        lo_k, hi_k = self.knee_range
        R = sol.pose.rotation
        mis = self.platform.rod_end_misalignment(ml, kl, R).tolist()
        if not all(lo_k <= x <= hi_k for x in kl) or not all(x <= self.max_misalignment for x in mis):
            return super().step(target, dt)  # the generic path shortens or holds (or warns)
        closure = self._closure(ml, kl, sol.ball_points.tolist())
        if not closure < 1e-9:
            return super().step(target, dt)
        m = sol.motor_angles
        q = joint_configuration(self.platform.geometry, m, sol.knee_angles, R)
        elapsed = time.perf_counter() - t0
        self._v = (m - m0) / dt
        self._q = q
        self._exact = q
        pose = sol.pose
        e = (pose.heave - t.heave, pose.roll - t.roll, pose.pitch - t.pitch)
        limited = []
        for n in range(3):
            if abs(ml[n]) >= lim:
                limited.append(ActiveLimit(n + 1, LimitKind.POSITION))
            if abs(ml[n] - m0l[n]) >= s * (1.0 - 1e-9):
                limited.append(ActiveLimit(n + 1, LimitKind.RATE))
        converged = max(abs(x) for x in e) <= self.tol and math.hypot(*e) <= self.tol
        warnings = ("target out of reach: saturated at the motor limits",) if sol.saturated else ()
        return Result(
            motor_angles=m.copy(),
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

    def _clamped_step(self, t: Target, dt: float, m_ik: np.ndarray, m0: np.ndarray, t0: float) -> Result | None:
        """The rate-limited step (jumping targets) without the generic layer's engine work, or None
        where the generic path must decide (a shortened or held step, a passive joint out of range,
        no assembly): the same clamp (:meth:`p3dof.model.limits.MotorLimits.clamp`), the pose of the
        clamped angles by :meth:`p3dof.Platform.forward` warm-started from the current knees (one or
        two Newton corrections), the passive-joint checks, and the loop closure checked
        independently (each leg's C_n against the plate's p + R c_n). The result equals the generic
        step's (``tests/solvers/test_fast_paths.py``)."""
        c = self.limits.clamp(m_ik, m0, dt, self._v)
        m = c.angles
        ml = m.tolist()
        plat = self.platform
        if not all(abs(x) <= plat.geometry.motor_limit + LIMIT_TOLERANCE for x in ml):
            return None  # limits wider than the geometry's: the generic path decides
        try:
            kl, _, pose, _, _ = plat._fk.solve(ml, self._q[KNEE_Q].tolist())
        except P3dofError:
            return None
        R = _rotation(pose.roll, pose.pitch, pose.yaw)
        lo_k, hi_k = self.knee_range
        mis = plat.rod_end_misalignment(ml, kl, R).tolist()
        if not all(lo_k <= x <= hi_k for x in kl) or not all(x <= self.max_misalignment for x in mis):
            return None
        px, py, pz = pose.x, pose.y, pose.z
        plate = [  # the plate's C_n = p + R c_n (world)
            [px + R[0][0] * cx + R[0][1] * cy, py + R[1][0] * cx + R[1][1] * cy, pz + R[2][0] * cx + R[2][1] * cy]
            for cx, cy in self._cxy
        ]
        closure = self._closure(ml, kl, plate)
        if not closure < 1e-9:
            return None
        q = joint_configuration(plat.geometry, m, kl, np.array(R))
        if not np.isfinite(q).all():
            return None
        elapsed = time.perf_counter() - t0
        self._v = (m - m0) / dt
        self._q = q
        self._exact = q
        e = (pose.heave - t.heave, pose.roll - t.roll, pose.pitch - t.pitch)
        limited = []
        for n in range(3):
            if abs(ml[n]) >= self.limits.position:
                limited.append(ActiveLimit(n + 1, LimitKind.POSITION))
            if c.rate[n]:
                limited.append(ActiveLimit(n + 1, LimitKind.RATE))
        converged = max(abs(x) for x in e) <= self.tol and math.hypot(*e) <= self.tol
        warnings: tuple[str, ...] = ()
        if not converged and any(a.kind == LimitKind.POSITION for a in limited):
            warnings = ("target out of reach: saturated at the motor limits",)
        return Result(
            motor_angles=m.copy(),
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

    def _closure(self, m: list[float], k: list[float], C: list[list[float]]) -> float:
        """Largest distance component [m] between each leg's C_n from its motor and knee angles
        (A_n + l1 (-cos m u_n + sin m e_z) + l2 (-cos(m + k) u_n + sin(m + k) e_z)) and the plate's
        C_n: the loop closure, checked independently of the closed form that produced both."""
        g = self.platform.geometry
        l1, l2 = g.l1, g.l2
        worst = 0.0
        for n in range(3):
            (ax, ay, _), (ux, uy) = self._A[n], self._u[n]
            e = m[n] + k[n]
            radial = -l1 * math.cos(m[n]) - l2 * math.cos(e)
            up = l1 * math.sin(m[n]) + l2 * math.sin(e)
            c = C[n]
            worst = max(worst, abs(ax + radial * ux - c[0]), abs(ay + radial * uy - c[1]), abs(up - c[2]))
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
