"""What a solver step returns: :class:`Result`, the limits that acted on it (:class:`ActiveLimit`,
:class:`LimitKind`), the passive joints out of range (:class:`PassiveViolation`) and how the step
fell back (:class:`Fallback`). :mod:`solvers.base` builds them; ``solvers`` re-exports them."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from p3dof.model.description import KNEE_Q
from p3dof.model.values import Pose

__all__ = ["ActiveLimit", "Fallback", "LimitKind", "PassiveViolation", "Result"]


class LimitKind(str, enum.Enum):
    """Which motor limit acted on a step."""

    POSITION = "position"
    RATE = "rate"
    ACCEL = "accel"


class Fallback(str, enum.Enum):
    """How a step differs from the one asked for (:attr:`Result.fallback`; equal to its string,
    ``""``, ``"shortened"``, ``"held"``)."""

    NONE = ""
    """The full step was taken."""
    SHORTENED = "shortened"
    """The full step would have folded the mechanism (or failed to assemble): a shorter one was taken."""
    HELD = "held"
    """No valid assembly towards the target: the motors held still."""

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class ActiveLimit:
    """One limit that was active on a motor (``str()`` gives e.g. ``"motor2:rate"``).

    Attributes:
        motor: Motor number, 1-based.
        kind: :class:`LimitKind`.
    """

    motor: int
    kind: LimitKind

    def __str__(self) -> str:
        return f"motor{self.motor}:{self.kind.value}"


@dataclass(frozen=True)
class PassiveViolation:
    """A passive joint outside its allowed range.

    Attributes:
        joint: ``"knee1".."knee3"`` or ``"rod_end1".."rod_end3"``.
        value: The angle [rad] (knee angle, or rod-end misalignment).
        lower, upper: The allowed range [rad].
    """

    joint: str
    value: float
    lower: float
    upper: float

    def __str__(self) -> str:
        if self.joint.startswith("knee"):
            return f"{self.joint} at {math.degrees(self.value):.1f} deg outside the allowed range"
        return f"rod end {self.joint[-1]} misaligned {math.degrees(self.value):.1f} deg"


@dataclass(frozen=True)
class Result:
    """Outcome of :meth:`Solver.solve` or :meth:`Solver.step`.

    Attributes:
        motor_angles: (3,) [rad].
        q: All joint coordinates (9,) [rad], order ``joint_names``.
        joint_names: Names of the entries of ``q``.
        converged: Task error below the solver's tolerance.
        iterations: Iterations (``solve``) or 1 (``step``).
        task_error: (3,) heave [m], roll [rad], pitch [rad] error (achieved - target).
        closure_residual: Largest loop-closure residual [m].
        limited: The limits that were active, as :class:`ActiveLimit` values.
        solve_time: Wall time of the backend work [s].
        pose: Achieved plate pose.
        passive: Passive joints outside their ranges (empty when all are fine).
        warnings: Human-readable notes (the passive violations, an unreachable target).
        fallback: :class:`Fallback`: ``NONE`` (``""``) normally; ``SHORTENED`` if the full step
            would have folded the mechanism (or failed to assemble) and a shorter one was taken;
            ``HELD`` if the motors held still.
    """

    motor_angles: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]
    converged: bool
    iterations: int
    task_error: np.ndarray
    closure_residual: float
    limited: tuple[ActiveLimit, ...]
    solve_time: float
    pose: Pose
    passive: tuple[PassiveViolation, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)
    fallback: Fallback = Fallback.NONE

    @property
    def passive_ok(self) -> bool:
        """Knee angles and rod-end misalignments within the configured ranges."""
        return not self.passive

    @property
    def knee_angles(self) -> np.ndarray:
        return np.asarray(self.q[KNEE_Q])

    @property
    def task_error_norm(self) -> float:
        return math.hypot(*(float(x) for x in self.task_error))

    def limited_kinds(self, kind: LimitKind) -> tuple[int, ...]:
        """Motors (1-based) on which limit ``kind`` was active."""
        return tuple(a.motor for a in self.limited if a.kind == kind)
