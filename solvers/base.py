"""The solver interface shared by every IK backend.

A solver keeps a state (all joint coordinates q, order :data:`p3dof.model.JOINT_NAMES`) and offers:

* :meth:`Solver.reset` — put the state at given motor angles (assembled), home by default;
* :meth:`Solver.solve` — full IK: iterate to convergence (position limits only, no rate limit);
* :meth:`Solver.step` — one differential step of ``dt`` seconds, as a real-time loop calls it.

Every step is bounded twice: the backend's own limits (QP bounds, clamps), then a safety layer here
that clips each motor into ``[-limit, limit]`` and to ``max_rate * dt`` (and the acceleration bound)
whatever the backend returned, and projects the passive joints back onto the loop closures. So no
backend can leave a limit, even for an unreachable or wildly jumping target.
"""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

import p3dof
from p3dof.description import MOTOR_34HS59
from p3dof.exceptions import InvalidInputError, InvalidOptionError, PassiveJointError
from p3dof.kinematics import Target, euler_zyx
from p3dof.model import JOINT_NAMES, PinocchioModel

__all__ = ["DEFAULT_MAX_RATE", "Result", "Solver", "coerce_target"]

DEFAULT_MAX_RATE = MOTOR_34HS59.max_velocity
"""Default step-rate limit per motor [rad/s] (180 deg/s, see :class:`p3dof.description.MotorSpec`)."""

MOTOR_Q = np.array([JOINT_NAMES.index(f"motor{n}") for n in (1, 2, 3)])
KNEE_Q = np.array([JOINT_NAMES.index(f"knee{n}") for n in (1, 2, 3)])
BALL_Q = np.array([JOINT_NAMES.index(j) for j in ("ball1_z", "ball1_y", "ball1_x")])
PASSIVE_Q = np.r_[KNEE_Q, BALL_Q]
SNAP = 1e-7  # a motor within this of its limit [rad] is put exactly on it


def coerce_target(target) -> Target:
    if isinstance(target, Target):
        return target
    try:
        h, r, p = target
    except (TypeError, ValueError):
        raise InvalidInputError("target", target, "must be a p3dof.Target or (heave, roll, pitch)") from None
    return Target(h, r, p)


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
        limited: Limits that were active, e.g. ``("motor1:position", "motor2:rate")``.
        solve_time: Wall time of the backend work [s].
        pose: Achieved plate pose.
        passive_ok: Knee angles and rod-end misalignments within the configured ranges.
        warnings: Human-readable notes (passive-joint violations, unreachable target).
    """

    motor_angles: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...]
    converged: bool
    iterations: int
    task_error: np.ndarray
    closure_residual: float
    limited: tuple[str, ...]
    solve_time: float
    pose: p3dof.Pose
    passive_ok: bool = True
    warnings: tuple[str, ...] = field(default_factory=tuple)

    @property
    def knee_angles(self) -> np.ndarray:
        return self.q[KNEE_Q]

    @property
    def task_error_norm(self) -> float:
        return float(np.linalg.norm(self.task_error))


class Solver(abc.ABC):
    """Base class of the IK backends.

    Args:
        platform: The platform (geometry); default Table I.
        max_rate: Step-rate limit per motor [rad/s].
        max_accel: Optional acceleration limit per motor [rad/s^2]; ``None`` disables it.
        tol: Convergence tolerance on the task error (norm of heave [m], roll, pitch [rad]).
        max_iterations: Iteration cap of :meth:`solve`.
        knee_range: Allowed knee angles (lower, upper) [rad].
        max_misalignment: Allowed rod-end misalignment [rad].
        strict_passive: Raise :class:`p3dof.PassiveJointError` instead of flagging.
        **options: Backend options (see each backend's ``OPTIONS``).
    """

    name: ClassVar[str] = ""
    OPTIONS: ClassVar[dict[str, object]] = {}

    def __init__(
        self,
        platform: p3dof.Platform | None = None,
        *,
        max_rate: float = DEFAULT_MAX_RATE,
        max_accel: float | None = None,
        tol: float = 1e-10,
        max_iterations: int = 100,
        knee_range: tuple[float, float] = (math.radians(20.0), math.radians(160.0)),
        max_misalignment: float = math.radians(45.0),
        strict_passive: bool = False,
        **options,
    ) -> None:
        self.platform = platform if platform is not None else p3dof.Platform()
        g = self.platform.geometry
        valid = sorted(
            [
                "max_rate",
                "max_accel",
                "tol",
                "max_iterations",
                "knee_range",
                "max_misalignment",
                "strict_passive",
                *self.OPTIONS,
            ]
        )
        for k in options:
            if k not in self.OPTIONS:
                raise InvalidOptionError(self.name, k, valid)
        self.options = {**self.OPTIONS, **options}
        for key, val, positive in (("max_rate", max_rate, True), ("tol", tol, True)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and (val > 0 or not positive)):
                raise InvalidOptionError(self.name, key, valid, f"must be a positive finite number, got {val!r} for")
        if max_accel is not None and not (math.isfinite(max_accel) and max_accel > 0):
            raise InvalidOptionError(self.name, "max_accel", valid, "must be positive or None, got for")
        if int(max_iterations) < 1:
            raise InvalidOptionError(self.name, "max_iterations", valid, "must be >= 1 for")
        self.max_rate = float(max_rate)
        self.max_accel = None if max_accel is None else float(max_accel)
        self.tol = float(tol)
        self.max_iterations = int(max_iterations)
        self.knee_range = (float(knee_range[0]), float(knee_range[1]))
        self.max_misalignment = float(max_misalignment)
        self.strict_passive = bool(strict_passive)
        self.limit = g.motor_limit
        self.joint_names = JOINT_NAMES
        self._referee = PinocchioModel(g, g)
        self._q = self._referee.home_configuration()
        self._v = np.zeros(3)  # last motor velocity [rad/s]
        self._setup()
        self.reset()

    # ----------------------------------------------------------------- backend hooks
    def _setup(self) -> None:  # noqa: B027 - optional hook
        """Build backend structures (called once)."""

    def _on_reset(self) -> None:  # noqa: B027 - optional hook
        """Sync backend state after ``self._q`` changed from outside."""

    @abc.abstractmethod
    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        """Return a proposed q and iteration count, with motor changes meant to stay in [lo, hi]
        (the safety layer clips anyway). ``dt = inf`` means: no rate limit (used by solve)."""

    def _project(self, q: np.ndarray) -> np.ndarray:
        """Close the loops for q's motor angles (passive joints only), warm-started from q."""
        return self._referee._newton(q[MOTOR_Q], q, 1e-13, 20)

    # ---------------------------------------------------------------------- public API
    def reset(self, motor_angles=None) -> Result:
        """Put the state at ``motor_angles`` [rad] (default home), loops closed, velocity zero."""
        if motor_angles is None:
            m = np.zeros(3)
        else:
            m = np.asarray(motor_angles, float).reshape(-1)
            if m.shape != (3,) or not np.isfinite(m).all():
                raise InvalidInputError("motor_angles", motor_angles, "must be 3 finite angles [rad]")
            if np.any(np.abs(m) > self.limit + 1e-12):
                raise InvalidInputError("motor_angles", motor_angles, f"beyond the +/-{self.limit:.4f} rad limit")
        self._q = self._referee.assemble(m)
        self._v = np.zeros(3)
        self._on_reset()
        return self._result(Target(), 0, 0.0, ())

    @property
    def q(self) -> np.ndarray:
        return self._q.copy()

    @property
    def motor_angles(self) -> np.ndarray:
        return self._q[MOTOR_Q].copy()

    def step(self, target, dt: float) -> Result:
        """One differential-IK step of ``dt`` [s] towards ``target``.

        Never leaves the motor limits and never moves a motor more than ``max_rate * dt`` (nor
        changes its velocity by more than ``max_accel * dt``, if set).
        """
        target = coerce_target(target)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        lo, hi = self._motor_bounds(dt)
        t0 = time.perf_counter()
        q, iters = self._propose(target, dt, lo, hi)
        q, limited = self._safety(q, lo, hi, dt)
        elapsed = time.perf_counter() - t0
        self._v = (q[MOTOR_Q] - self._q[MOTOR_Q]) / dt
        self._q = q
        self._on_reset()
        return self._result(target, iters, elapsed, limited)

    def solve(self, target, previous=None) -> Result:
        """Full IK: iterate from the current state (or ``previous``) to convergence.

        Args:
            target: Heave [m], roll, pitch [rad].
            previous: A :class:`Result` or motor angles (3,) to start from.
        """
        target = coerce_target(target)
        if previous is not None:
            self.reset(previous.motor_angles if isinstance(previous, Result) else previous)
        t0 = time.perf_counter()
        iters = 0
        limited: tuple[str, ...] = ()
        for _ in range(self.max_iterations):
            lo = -self.limit - self._q[MOTOR_Q]
            hi = self.limit - self._q[MOTOR_Q]
            q, n = self._propose(target, math.inf, lo, hi)
            q, limited = self._safety(q, lo, hi, math.inf)
            iters += max(1, n)
            moved = float(np.max(np.abs(q - self._q)))
            self._q = q
            self._on_reset()
            if np.linalg.norm(self._task_error(q, target)) <= self.tol or moved < 1e-14:
                break
        self._v = np.zeros(3)
        return self._result(target, iters, time.perf_counter() - t0, limited)

    # ------------------------------------------------------------------------ helpers
    def _motor_bounds(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        m = self._q[MOTOR_Q]
        lo = np.maximum(-self.limit - m, -self.max_rate * dt)
        hi = np.minimum(self.limit - m, self.max_rate * dt)
        if self.max_accel is not None:
            alo = np.maximum(lo, (self._v - self.max_accel * dt) * dt)
            ahi = np.minimum(hi, (self._v + self.max_accel * dt) * dt)
            ok = alo <= ahi  # position/rate take precedence where the bounds conflict
            lo = np.where(ok, alo, lo)
            hi = np.where(ok, ahi, hi)
        return lo, hi

    def _safety(self, q: np.ndarray, lo, hi, dt: float) -> tuple[np.ndarray, tuple[str, ...]]:
        q = np.array(q, float)
        if not np.isfinite(q).all():
            q = self._q.copy()  # a backend failure never reaches the motors
        m0 = self._q[MOTOR_Q]
        d = np.clip(q[MOTOR_Q] - m0, lo, hi)
        m = m0 + d
        m = np.where(np.abs(m - self.limit) < SNAP, self.limit, m)
        m = np.where(np.abs(m + self.limit) < SNAP, -self.limit, m)
        m = np.clip(m, -self.limit, self.limit)
        q[MOTOR_Q] = m
        q = self._project(q)
        limited = []
        for n in range(3):
            if abs(abs(m[n]) - self.limit) <= 1e-12:
                limited.append(f"motor{n + 1}:position")
            if math.isfinite(dt) and abs(m[n] - m0[n]) >= self.max_rate * dt * (1 - 1e-9):
                limited.append(f"motor{n + 1}:rate")
            elif (
                self.max_accel is not None
                and math.isfinite(dt)
                and abs((m[n] - m0[n]) / dt - self._v[n]) >= self.max_accel * dt * (1 - 1e-9)
            ):
                limited.append(f"motor{n + 1}:accel")
        return q, tuple(limited)

    def _task_error(self, q: np.ndarray, target: Target) -> np.ndarray:
        T = self._referee.frame_placement(q, "plate")
        roll, pitch, _ = euler_zyx(T[:3, :3])
        return np.array([T[2, 3] - self.platform.home_height - target.heave, roll - target.roll, pitch - target.pitch])

    def _result(self, target: Target, iters: int, elapsed: float, limited: tuple[str, ...]) -> Result:
        q = self._q.copy()
        pose, res = self._referee.evaluate(q)
        err = np.array([pose.heave - target.heave, pose.roll - target.roll, pose.pitch - target.pitch])
        closure = float(np.max(np.abs(res)))
        warnings = []
        k = q[KNEE_Q]
        mis = self.platform.rod_end_misalignment(q[MOTOR_Q], k, pose.rotation)
        for n in range(3):
            if not self.knee_range[0] <= k[n] <= self.knee_range[1]:
                if self.strict_passive:
                    raise PassiveJointError(f"knee{n + 1}", float(k[n]), *self.knee_range)
                warnings.append(f"knee{n + 1} at {math.degrees(k[n]):.1f} deg outside the allowed range")
            if mis[n] > self.max_misalignment:
                if self.strict_passive:
                    raise PassiveJointError(f"rod_end{n + 1}", float(mis[n]), 0.0, self.max_misalignment)
                warnings.append(f"rod end {n + 1} misaligned {math.degrees(mis[n]):.1f} deg")
        converged = float(np.linalg.norm(err)) <= self.tol
        if not converged and any(s.endswith(":position") for s in limited):
            warnings.append("target out of reach: saturated at the motor limits")
        return Result(
            motor_angles=q[MOTOR_Q].copy(),
            q=q,
            joint_names=self.joint_names,
            converged=converged,
            iterations=iters,
            task_error=err,
            closure_residual=closure,
            limited=limited,
            solve_time=elapsed,
            pose=pose,
            passive_ok=not any(w.startswith(("knee", "rod end")) for w in warnings),
            warnings=tuple(warnings),
        )
