"""``closed-form``: adapter to :meth:`p3dof.Platform.inverse` (the paper's recursive method)."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np

from p3dof.description import KNEE_Q, MOTOR_Q
from p3dof.engines.base import joint_configuration
from p3dof.exceptions import AssemblyError, InvalidInputError, P3dofError
from p3dof.values import FKSolution, Target

from .base import ActiveLimit, LimitKind, Result, Solver, coerce_target


class ClosedFormSolver(Solver):
    """Closed form with nearest-branch selection; ``step`` moves the motors towards the closed-form
    solution within the rate limits and closes the loops with the paper's Newton FK.

    Fast path: when the exact solution is within this step's bounds (the common case in a
    real-time loop), the result is built from the closed form itself — every check kept: the
    limits and the rate, the passive joints (knees and rod ends), and the loop closure, checked
    independently as the distance between each leg's C_n (from the motor and knee angles) and the
    plate's C_n — instead of the generic safety layer's engine evaluation. Otherwise, and with an
    acceleration limit, the generic path runs."""

    name = "closed-form"
    OPTIONS: ClassVar[dict[str, Any]] = {}

    def _setup(self) -> None:
        self._exact: np.ndarray | None = None

    def step(self, target: object, dt: float) -> Result:
        if self.limits.accel is not None or self.passive == "raise":
            return super().step(target, dt)
        t = coerce_target(target)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        t0 = time.perf_counter()
        m0 = self._q[MOTOR_Q]
        try:
            sol = self.platform.inverse(t, previous=self._previous(), saturate=True)
        except P3dofError:
            return super().step(target, dt)
        m = sol.motor_angles
        s = self.limits.rate * dt
        lim = self.limits.position
        if not (np.all(np.abs(m - m0) <= s) and np.all(np.abs(m) <= lim)):
            return super().step(target, dt)  # rate-limited: the generic path (Newton FK of the clamp)
        k = sol.knee_angles
        mis = self.platform.rod_end_misalignment(m, k, sol.pose.rotation)
        lo_k, hi_k = self.knee_range
        if not (np.all((k >= lo_k) & (k <= hi_k)) and np.all(mis <= self.max_misalignment)):
            return super().step(target, dt)  # the generic path shortens or holds (or warns)
        _, C_legs = self.platform.leg_points(m, k)
        closure = float(np.max(np.abs(C_legs - sol.ball_points)))
        if not closure < 1e-9:
            return super().step(target, dt)
        q = joint_configuration(self.platform.geometry, m, k, sol.pose.rotation)
        elapsed = time.perf_counter() - t0
        self._v = (m - m0) / dt
        self._q = q
        self._exact = q
        pose = sol.pose
        err = np.array([pose.heave - t.heave, pose.roll - t.roll, pose.pitch - t.pitch])
        limited = []
        for n in range(3):
            if abs(m[n]) >= lim:
                limited.append(ActiveLimit(n + 1, LimitKind.POSITION))
            if abs(m[n] - m0[n]) >= s * (1.0 - 1e-9):
                limited.append(ActiveLimit(n + 1, LimitKind.RATE))
        converged = bool(np.max(np.abs(err)) <= self.tol) and math.hypot(*err) <= self.tol
        warnings = ("target out of reach: saturated at the motor limits",) if sol.saturated else ()
        return Result(
            motor_angles=m.copy(),
            q=q.copy(),
            joint_names=self.joint_names,
            converged=converged,
            iterations=1,
            task_error=err,
            closure_residual=closure,
            limited=tuple(limited),
            solve_time=elapsed,
            pose=pose,
            warnings=warnings,
        )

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
