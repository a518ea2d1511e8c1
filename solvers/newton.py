"""``newton``: damped Gauss-Newton / Levenberg-Marquardt with Pinocchio on [task; closure].

Unknowns: all 9 joint coordinates. Residual: the 3 task errors and the 6 closure residuals, a square
system. Each iteration solves ``(J^T J + lambda I) dq = -J^T f`` with lambda adapted
Levenberg-Marquardt style; the motor components are clamped to their bounds (limits, and the rate
limit in ``step``), then the loops are closed again. Warm-started from the previous solution.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from p3dof.model.description import MOTOR_Q
from p3dof.model.values import Target

from .base import Solver
from .task import PinocchioTask, clip_task_error


class NewtonSolver(Solver):
    name = "newton"
    OPTIONS = {"damping": 1e-8, "closure_weight": 1.0}

    @classmethod
    def _check_backend_options(cls, options: dict[str, Any]) -> None:
        cls._require_number(options, "damping")
        cls._require_number(options, "closure_weight", strict=True)

    def _setup(self) -> None:
        self.task = PinocchioTask(self._referee)
        self.nv = self._referee.model.nv

    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        q = self._q
        e, Jt, r, Jc = self.task.evaluate(q, target)
        e = clip_task_error(e)  # a target far out of reach gives bounded, finite QP data
        w = float(self.options["closure_weight"])
        J = np.vstack([Jt, w * Jc])
        f = np.r_[e, w * r]
        lam = float(self.options["damping"]) * (1.0 + float(f @ f))
        dq = np.linalg.solve(J.T @ J + lam * np.eye(self.nv), -J.T @ f)
        dm = dq[MOTOR_Q]
        clipped = np.clip(dm, lo, hi)
        if not np.allclose(clipped, dm):
            # Re-solve with the clamped motors fixed: the passive joints take the best remaining step.
            dq = dq.copy()
            dq[MOTOR_Q] = clipped
            free = np.setdiff1d(np.arange(self.nv), MOTOR_Q)
            rhs = -(f + J[:, MOTOR_Q] @ clipped)
            Jf = J[:, free]
            dq[free] = np.linalg.solve(Jf.T @ Jf + lam * np.eye(len(free)), Jf.T @ rhs)
        return q + dq, 1
