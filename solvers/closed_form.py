"""``closed-form``: adapter to :meth:`p3dof.Platform.inverse` (the paper's recursive method)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from p3dof.description import KNEE_Q, MOTOR_Q
from p3dof.engines.base import joint_configuration
from p3dof.exceptions import AssemblyError
from p3dof.values import FKSolution, Target

from .base import Solver


class ClosedFormSolver(Solver):
    """Closed form with nearest-branch selection; ``step`` moves the motors towards the closed-form
    solution within the rate limits and closes the loops with the paper's Newton FK."""

    name = "closed-form"
    OPTIONS: ClassVar[dict[str, Any]] = {}

    def _setup(self) -> None:
        self._exact: np.ndarray | None = None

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
