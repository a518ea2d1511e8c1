"""The solver interface shared by every IK backend.

A solver keeps a state (all joint coordinates q, order :data:`p3dof.model.description.JOINT_NAMES`) and offers:

* :meth:`Solver.reset` — put the state at given motor angles (assembled), home by default;
* :meth:`Solver.solve` — full IK: iterate to convergence (position limits only, no rate limit);
* :meth:`Solver.step` — one differential step of ``dt`` seconds, as a real-time loop calls it.

Every step is bounded twice: the backend's own limits (QP bounds, clamps), then a safety layer here
that clamps the motors with :meth:`p3dof.model.limits.MotorLimits.clamp` (position, ``rate * dt``, and the
acceleration bound) whatever the backend returned, and projects the passive joints back onto the
loop closures. So no backend can leave a limit, even for an unreachable or wildly jumping target.
"""

from __future__ import annotations

import abc
import enum
import math
import numbers
import time
from collections.abc import Iterable
from typing import Any, ClassVar, cast

import numpy as np

import p3dof
from p3dof.engines.pinocchio import PinocchioModel
from p3dof.exceptions import InvalidInputError, InvalidOptionError, P3dofError, PassiveJointError, SolverError
from p3dof.model.description import JOINT_NAMES, KNEE_Q, MOTOR_Q
from p3dof.model.limits import DEFAULT_RATE, MotorLimits
from p3dof.model.values import Pose, Target, euler_zyx

from .results import ActiveLimit, Fallback, LimitKind, PassiveViolation, Result

__all__ = ["DEFAULT_MAX_RATE", "PassivePolicy", "Solver", "coerce_target"]

DEFAULT_MAX_RATE = DEFAULT_RATE
"""Default step-rate limit per motor [rad/s] (180 deg/s, see :data:`p3dof.model.limits.DEFAULT_RATE`)."""


def coerce_target(target: object) -> Target:
    """A :class:`p3dof.Target` from a Target or a (heave, roll, pitch) triple.

    Raises:
        InvalidInputError: Anything else, or a non-finite value.
    """
    if isinstance(target, Target):
        return target
    why = "must be a p3dof.Target or (heave [m], roll [rad], pitch [rad])"
    if isinstance(target, (str, bytes, bytearray, memoryview)):  # iterable, but never three numbers
        raise InvalidInputError("target", target, why)
    try:
        h, r, p = cast("Iterable[float]", target)  # checked below
    except (TypeError, ValueError):
        raise InvalidInputError("target", target, why) from None
    for v in (h, r, p):
        if isinstance(v, bool) or not isinstance(v, (numbers.Real, np.floating, np.integer)):
            raise InvalidInputError("target", target, why + ", each a real number")
    return Target(float(h), float(r), float(p))


class PassivePolicy(str, enum.Enum):
    """What a step does when it would take a passive joint out of its range (``passive=``; the
    strings ``"reject"``, ``"warn"``, ``"raise"`` are accepted as well)."""

    REJECT = "reject"
    """Shorten the step or hold, so the state never enters such a pose from a valid one."""
    WARN = "warn"
    """Accept the pose and flag it in the result."""
    RAISE = "raise"
    """Raise :class:`p3dof.PassiveJointError`; the state is unchanged."""

    def __str__(self) -> str:
        return self.value


class Solver(abc.ABC):
    """Base class of the IK backends.

    Args:
        platform: The platform (geometry); default Table I.
        limits: Motor limits (position, rate, acceleration); default
            ``MotorLimits.from_geometry(platform.geometry)``.
        max_rate: Shortcut: replaces ``limits.rate`` [rad/s].
        max_accel: Shortcut: replaces ``limits.accel`` [rad/s^2].
        tol: Convergence tolerance on the task error (norm of heave [m], roll, pitch [rad]).
        max_iterations: Iteration cap of :meth:`solve`.
        knee_range: Allowed knee angles (lower, upper) [rad].
        max_misalignment: Allowed rod-end misalignment [rad].
        strict_passive: Shortcut for ``passive="raise"``.
        passive: A :class:`PassivePolicy` (or its string): what a step does when it would take a
            passive joint out of its range (a knee beyond ``knee_range``, a rod end misaligned
            beyond ``max_misalignment``: a folded or misassembled mechanism): ``"reject"`` (default)
            shortens the step or holds, so the state never enters such a pose from a valid one;
            ``"warn"`` accepts it and flags it in the result; ``"raise"`` raises
            :class:`p3dof.PassiveJointError` (the state is unchanged).
        **options: Backend options (see each backend's ``OPTIONS``).
    """

    name: ClassVar[str] = ""
    OPTIONS: ClassVar[dict[str, Any]] = {}

    def __init__(
        self,
        platform: p3dof.Platform | None = None,
        *,
        limits: MotorLimits | None = None,
        max_rate: float | None = None,
        max_accel: float | None = None,
        tol: float = 1e-10,
        max_iterations: int = 100,
        knee_range: tuple[float, float] = (math.radians(20.0), math.radians(160.0)),
        max_misalignment: float = math.radians(45.0),
        strict_passive: bool = False,
        passive: PassivePolicy | str = PassivePolicy.REJECT,
        **options: Any,
    ) -> None:
        type(self).check_options(
            limits=limits,
            max_rate=max_rate,
            max_accel=max_accel,
            tol=tol,
            max_iterations=max_iterations,
            knee_range=knee_range,
            max_misalignment=max_misalignment,
            strict_passive=strict_passive,
            passive=passive,
            **options,
        )
        self.platform = platform if platform is not None else p3dof.Platform()
        g = self.platform.geometry
        self.options = {**self.OPTIONS, **options}
        lim = limits if limits is not None else MotorLimits.from_geometry(g)
        if max_rate is not None:
            lim = lim.with_(rate=float(max_rate))
        if max_accel is not None:
            lim = lim.with_(accel=float(max_accel))
        self.limits = lim
        self.tol = float(tol)
        self.max_iterations = int(max_iterations)
        self.knee_range = (float(knee_range[0]), float(knee_range[1]))
        self.max_misalignment = float(max_misalignment)
        self.passive = PassivePolicy.RAISE if strict_passive else PassivePolicy(passive)
        self.joint_names = JOINT_NAMES
        self._referee = PinocchioModel.from_geometry(g)
        self._q = self._referee.home_configuration()
        self._v = np.zeros(3)  # last motor velocity [rad/s]
        self._passive_cache: dict[bytes, list[PassiveViolation]] = {}
        self._evaluated: tuple[bytes, Pose, np.ndarray] | None = None  # the last q evaluated
        self._setup()
        self.reset()

    @classmethod
    def check_options(
        cls,
        *,
        limits: MotorLimits | None = None,
        max_rate: float | None = None,
        max_accel: float | None = None,
        tol: float = 1e-10,
        max_iterations: int = 100,
        knee_range: tuple[float, float] = (math.radians(20.0), math.radians(160.0)),
        max_misalignment: float = math.radians(45.0),
        strict_passive: bool = False,
        passive: PassivePolicy | str = PassivePolicy.REJECT,
        **options: Any,
    ) -> None:
        """Validate the constructor's options without building anything (a rig file's
        ``[solver.options]`` is checked with this when it is loaded).

        Raises:
            InvalidOptionError: An unknown option, or a value out of its domain (the message names it).
        """
        valid = sorted(
            [
                "limits",
                "max_rate",
                "max_accel",
                "tol",
                "max_iterations",
                "knee_range",
                "max_misalignment",
                "strict_passive",
                "passive",
                *cls.OPTIONS,
            ]
        )
        for k in options:
            if k not in cls.OPTIONS:
                raise InvalidOptionError(cls.name, k, valid)
        if limits is not None and not isinstance(limits, MotorLimits):
            raise InvalidOptionError(cls.name, "limits", valid, f"must be a MotorLimits, got {limits!r} for")
        for key, val in (
            ("max_rate", max_rate),
            ("max_accel", max_accel),
            ("tol", tol),
            ("max_misalignment", max_misalignment),
        ):
            if val is not None and not (
                isinstance(val, (int, float)) and not isinstance(val, bool) and math.isfinite(val) and val > 0
            ):
                raise InvalidOptionError(cls.name, key, valid, f"must be a positive finite number, got {val!r} for")
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or not 1 <= max_iterations <= 10**6:
            raise InvalidOptionError(cls.name, "max_iterations", valid, "must be an integer in 1..1000000 for")
        try:
            k_lo, k_hi = (float(x) for x in knee_range)
        except (TypeError, ValueError, OverflowError):
            k_lo, k_hi = math.nan, math.nan
        if not (isinstance(knee_range, (tuple, list)) and math.isfinite(k_lo) and math.isfinite(k_hi) and k_lo < k_hi):
            raise InvalidOptionError(
                cls.name, "knee_range", valid, f"must be (low, high) [rad], low < high, got {knee_range!r} for"
            )
        if not isinstance(strict_passive, bool):
            raise InvalidOptionError(cls.name, "strict_passive", valid, "must be true or false for")
        try:
            PassivePolicy(passive)
        except (ValueError, TypeError):
            raise InvalidOptionError(
                cls.name, "passive", [p.value for p in PassivePolicy], f"unknown value {passive!r} for"
            ) from None
        cls._check_backend_options({**cls.OPTIONS, **options})

    @classmethod  # noqa: B027 - optional hook
    def _check_backend_options(cls, options: dict[str, Any]) -> None:
        """Backend hook: validate the backend's own ``OPTIONS`` values (InvalidOptionError)."""

    @classmethod
    def _require_number(cls, options: dict[str, Any], key: str, lo: float = 0.0, strict: bool = False) -> None:
        """``options[key]`` must be a finite real number >= lo (> lo with ``strict``)."""
        v = options[key]
        ok = (
            isinstance(v, (int, float))
            and not isinstance(v, bool)
            and math.isfinite(v)
            and (v > lo if strict else v >= lo)
        )
        if not ok:
            rel = ">" if strict else ">="
            raise InvalidOptionError(
                cls.name, key, sorted(cls.OPTIONS), f"must be a finite number {rel} {lo:g}, got {v!r} for"
            )

    @property
    def max_rate(self) -> float:
        """Step-rate limit [rad/s] (``limits.rate``)."""
        return self.limits.rate

    @property
    def max_accel(self) -> float | None:
        """Acceleration limit [rad/s^2] or None (``limits.accel``)."""
        return self.limits.accel

    @property
    def limit(self) -> float:
        """Motor position limit [rad] (``limits.position``)."""
        return self.limits.position

    # ----------------------------------------------------------------- backend hooks
    def _setup(self) -> None:  # noqa: B027 - optional hook
        """Build backend structures (called once)."""

    def _on_reset(self) -> None:  # noqa: B027 - optional hook
        """Sync backend state after ``self._q`` changed from outside."""

    @abc.abstractmethod
    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        """Return a proposed q and iteration count, with motor changes meant to stay in [lo, hi]
        (the safety layer clamps anyway). ``dt = inf`` means: no rate limit (used by solve)."""

    def _project(self, q: np.ndarray) -> np.ndarray:
        """Close the loops for q's motor angles (passive joints only), warm-started from q."""
        return self._referee.close_loops(q)

    # ---------------------------------------------------------------------- public API
    def reset(self, motor_angles: object = None) -> Result:
        """Put the state at ``motor_angles`` [rad] (default home), loops closed, velocity zero."""
        if motor_angles is None:
            m = np.zeros(3)
        else:
            try:
                m = np.asarray(motor_angles, float).reshape(-1)
            except (TypeError, ValueError):
                raise InvalidInputError("motor_angles", motor_angles, "must be 3 finite angles [rad]") from None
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
        return np.array(self._q)

    @property
    def motor_angles(self) -> np.ndarray:
        return np.array(self._q[MOTOR_Q])

    def step(self, target: object, dt: float) -> Result:
        """One differential-IK step of ``dt`` [s] towards ``target``.

        Never leaves the motor limits and never moves a motor more than ``max_rate * dt`` (nor
        changes its velocity by more than ``max_accel * dt``, if set), exactly. A step is a
        transaction: the new state is committed only if it is assembled and valid (passive joints
        in range); a step that would fold the mechanism is shortened, or the motors hold.

        Raises:
            InvalidInputError: A malformed target or ``dt``.
            SolverError: The backend failed (:class:`~p3dof.exceptions.QPError`,
                :class:`~p3dof.exceptions.AssemblyError`, ...); the state is unchanged, so the next
                valid step works.
        """
        target = coerce_target(target)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        lo, hi = self._motor_bounds(dt)
        t0 = time.perf_counter()
        try:
            q, iters = self._propose(target, dt, lo, hi)
        except P3dofError:
            self._on_reset()  # the backend's own state back to the committed one
            raise
        except Exception as e:  # a library error (osqp, numpy) never escapes the error tree
            self._on_reset()
            raise SolverError(f"{self.name}: backend failed: {type(e).__name__}: {e}") from e
        q, limited, note = self._safety(q, dt)
        elapsed = time.perf_counter() - t0
        self._v = (q[MOTOR_Q] - self._q[MOTOR_Q]) / dt
        self._q = q
        self._on_reset()
        return self._result(target, iters, elapsed, limited, note)

    def solve(self, target: object, previous: object = None) -> Result:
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
        limited: tuple[ActiveLimit, ...] = ()
        for _ in range(self.max_iterations):
            lo, hi = self._motor_bounds(math.inf)
            try:
                q, n = self._propose(target, math.inf, lo, hi)
            except P3dofError:
                self._on_reset()
                raise
            except Exception as e:
                self._on_reset()
                raise SolverError(f"{self.name}: backend failed: {type(e).__name__}: {e}") from e
            q, limited, _ = self._safety(q, math.inf)
            iters += max(1, n)
            moved = float(np.max(np.abs(q - self._q)))
            self._q = q
            self._on_reset()
            if math.hypot(*self._task_error(q, target)) <= self.tol or moved < 1e-14:
                break
        self._v = np.zeros(3)
        return self._result(target, iters, time.perf_counter() - t0, limited)

    # ------------------------------------------------------------------------ helpers
    def _motor_bounds(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on the motor change of this step [rad] (relative to the current angles)."""
        m = self._q[MOTOR_Q]
        lo, hi = self.limits.bounds(m, dt, self._v)
        return lo - m, hi - m

    def _safety(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, tuple[ActiveLimit, ...], Fallback]:
        """Clamp the motors (:meth:`MotorLimits.clamp`), close the loops, and accept the result only
        if it is assembled and its passive joints are in range (unless the current state is not
        either). Otherwise the motor move is halved (from the current, valid state) until it is,
        down to holding still. Returns (q, active limits, how the step fell back)."""
        q = np.array(q, float)
        m0 = self._q[MOTOR_Q]
        if not np.isfinite(q).all():
            q = self._q.copy()  # a backend failure never reaches the motors
        c = self.limits.clamp(q[MOTOR_Q], m0, dt, self._v)
        q[MOTOR_Q] = c.angles
        note = Fallback.NONE
        good = self._assembled(q, first=True, require_valid=self.passive is PassivePolicy.REJECT)
        if good is not None and self.passive is PassivePolicy.RAISE:
            bad = self._passive_violations(good)
            if bad:
                v = bad[0]
                raise PassiveJointError(v.joint, v.value, v.lower, v.upper)
        if good is None:
            was_ok = not self._passive_violations(self._q)
            d = c.angles - m0
            for frac in (0.5, 0.25, 0.125, 0.0625):
                trial = self._q.copy()
                trial[MOTOR_Q] = m0 + frac * d
                good = self._assembled(
                    trial, first=False, require_valid=was_ok and self.passive is PassivePolicy.REJECT
                )
                if good is not None:
                    note = Fallback.SHORTENED
                    break
            else:
                good, note = self._q.copy(), Fallback.HELD
        q = good
        m = q[MOTOR_Q]
        limited = []
        for n in range(3):
            if abs(m[n]) >= self.limits.position:
                limited.append(ActiveLimit(n + 1, LimitKind.POSITION))
            if note is Fallback.NONE and c.rate[n]:
                limited.append(ActiveLimit(n + 1, LimitKind.RATE))
            elif note is Fallback.NONE and c.accel[n]:
                limited.append(ActiveLimit(n + 1, LimitKind.ACCEL))
        return q, tuple(limited), note

    def _assembled(self, q: np.ndarray, first: bool, require_valid: bool = True) -> np.ndarray | None:
        """q with the loops closed for its motor angles, or None if that fails or (with
        ``require_valid``) folds the mechanism. The backend's projection first (warm-started from
        q), then the referee from the current, valid state."""
        out = None
        if first:
            try:
                out = self._project(q)
            except P3dofError:
                out = None
        if out is None:
            try:
                start = self._q.copy()
                start[MOTOR_Q] = q[MOTOR_Q]
                out = self._referee.close_loops(start)
            except P3dofError:
                return None
        if not np.isfinite(out).all():
            return None
        if require_valid and self._passive_violations(out):
            was_ok = not self._passive_violations(self._q)
            if was_ok:
                return None
        return out

    def _task_error(self, q: np.ndarray, target: Target) -> np.ndarray:
        T = self._referee.frame_placement(q, "plate")
        roll, pitch, _ = euler_zyx(T[:3, :3])
        return np.array([T[2, 3] - self.platform.home_height - target.heave, roll - target.roll, pitch - target.pitch])

    def _evaluate(self, q: np.ndarray, key: bytes | None = None) -> tuple[Pose, np.ndarray]:
        """The referee's plate pose and closure residual of q, memoised for the last q (a step's
        passive check and its result evaluate the same state: one kinematics pass, not two)."""
        key = q.tobytes() if key is None else key
        hit = self._evaluated
        if hit is not None and hit[0] == key:
            return hit[1], hit[2]
        pose, res = self._referee.evaluate(q)
        self._evaluated = (key, pose, res)
        return pose, res

    def _passive_violations(self, q: np.ndarray, pose: Pose | None = None) -> list[PassiveViolation]:
        """Passive joints of q outside their ranges (memoised for the last two q: a step checks its
        result and then reports it)."""
        key = q.tobytes()
        hit = self._passive_cache.get(key)
        if hit is not None:
            return hit
        if pose is None:
            pose = self._evaluate(q, key)[0]
        out = []
        k = q[KNEE_Q]
        mis = self.platform.rod_end_misalignment(q[MOTOR_Q], k, pose.rotation)
        for n in range(3):
            if not self.knee_range[0] <= k[n] <= self.knee_range[1]:
                out.append(PassiveViolation(f"knee{n + 1}", float(k[n]), *self.knee_range))
            if not mis[n] <= self.max_misalignment:
                out.append(PassiveViolation(f"rod_end{n + 1}", float(mis[n]), 0.0, self.max_misalignment))
        if len(self._passive_cache) >= 2:
            self._passive_cache.pop(next(iter(self._passive_cache)))
        self._passive_cache[key] = out
        return out

    def _result(
        self,
        target: Target,
        iters: int,
        elapsed: float,
        limited: tuple[ActiveLimit, ...],
        note: Fallback = Fallback.NONE,
    ) -> Result:
        q = self._q.copy()
        pose, res = self._evaluate(q)
        err = np.array([pose.heave - target.heave, pose.roll - target.roll, pose.pitch - target.pitch])
        closure = float(np.max(np.abs(res)))
        passive = self._passive_violations(q, pose)
        warnings = [str(v) for v in passive]
        converged = bool(np.max(np.abs(err)) <= self.tol) and math.hypot(*err) <= self.tol  # no overflow
        if not converged and any(a.kind == LimitKind.POSITION for a in limited):
            warnings.append("target out of reach: saturated at the motor limits")
        if note is Fallback.SHORTENED:
            warnings.append("step shortened: the full step would fold the mechanism or not assemble")
        elif note is Fallback.HELD:
            warnings.append("motors held: no valid assembly towards the target from here")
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
            passive=tuple(passive),
            warnings=tuple(warnings),
            fallback=note,
        )
