"""Motor limits — position (eq. 14), step rate and acceleration — and the one clamp that enforces them.

Three independent safety layers use it: the solvers' step (``solvers.base``), the pipeline's command
path (``p3dof.runtime.pipeline``) and the device driver (``p3dof.driver.Device``). They keep their own state
(the previous command, its velocity) but share this code and one :class:`MotorLimits`, passed
explicitly from the geometry and the motor figures, so the three layers cannot disagree.

The rate invariant is exact: after :meth:`MotorLimits.clamp`, ``|angles - previous| <= rate * dt``
holds in floating point, without an epsilon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from p3dof.exceptions import InvalidInputError
from p3dof.model.geometry import PlatformGeometry

__all__ = ["DEFAULT_RATE", "Clamped", "MotorLimits"]


DEFAULT_RATE = math.pi
"""The default motor rate limit [rad/s] (180 deg/s): an UNO driving three step/dir channels manages
about 4000 steps/s in total, i.e. ~1333 steps/s per motor, which at 1/8 microstepping (1600
steps/rev) is ~300 deg/s; 180 deg/s leaves margin for acceleration ramps and the 34HS59-5004D's
torque drop with speed (its datasheet is :data:`p3dof.model.motorlib.MOTOR_34HS59`)."""


class Clamped(NamedTuple):
    """Result of :meth:`MotorLimits.clamp`: the safe angles and, per motor, which limit acted."""

    angles: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    accel: np.ndarray

    @property
    def any(self) -> bool:
        return bool(self.position.any() or self.rate.any() or self.accel.any())


def _positive(name: str, v: float) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InvalidInputError(name, v, "must be a positive number") from None
    if not (math.isfinite(f) and f > 0.0):
        raise InvalidInputError(name, v, "must be a positive finite number")
    return f


@dataclass(frozen=True)
class MotorLimits:
    """Symmetric motor limits, the same for the three motors.

    Attributes:
        position: ``|motor angle| <= position`` [rad] (the paper's eq. 14: 45 deg).
        rate: ``|d angle/dt| <= rate`` [rad/s].
        accel: ``|d^2 angle/dt^2| <= accel`` [rad/s^2], or ``None`` for no acceleration limit.

    Raises:
        InvalidInputError: A limit that is not positive and finite (position also <= pi/2).
    """

    position: float = math.pi / 4
    rate: float = DEFAULT_RATE
    accel: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _positive("position", self.position))
        if self.position > math.pi / 2:
            raise InvalidInputError("position", self.position, "must be at most pi/2 rad")
        object.__setattr__(self, "rate", _positive("rate", self.rate))
        if self.accel is not None:
            object.__setattr__(self, "accel", _positive("accel", self.accel))

    @classmethod
    def from_geometry(
        cls, geometry: PlatformGeometry, *, rate: float = DEFAULT_RATE, accel: float | None = None
    ) -> MotorLimits:
        """Limits of a platform: its ``motor_limit``, ``rate`` [rad/s] (default :data:`DEFAULT_RATE`)
        and ``accel`` [rad/s^2] (default none)."""
        return cls(float(geometry.motor_limit), rate, accel)

    def with_(self, **changes: Any) -> MotorLimits:
        """A copy with some limits changed (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)

    def step(self, dt: float) -> float:
        """Largest move in ``dt`` seconds [rad]."""
        return self.rate * dt

    def _bounds_scalar(self, prev: float, dt: float, v: float | None) -> tuple[float, float]:
        p = self.position
        if dt == math.inf:
            return -p, p
        s = self.rate * dt
        lo = max(-p, prev - s)
        hi = min(p, prev + s)
        if self.accel is not None and v is not None:
            alo = max(lo, prev + (v - self.accel * dt) * dt)
            ahi = min(hi, prev + (v + self.accel * dt) * dt)
            if alo <= ahi:  # position and rate take precedence where the bounds conflict
                lo, hi = alo, ahi
        # a previous command outside the limits (limits tightened) may only move back inside
        return min(lo, hi), hi

    def bounds(
        self, previous: np.ndarray, dt: float, velocity: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Absolute bounds (lo, hi) [rad] for the next command after ``previous``.

        Position and rate always hold; the acceleration bound (if set and ``velocity`` [rad/s] given)
        narrows them where it does not conflict with the other two (position and rate take
        precedence: a motor that must stop at a limit may brake harder than ``accel``).
        ``dt = inf`` means no rate limit.
        """
        prev = np.asarray(previous, float).reshape(-1)
        vel = None if velocity is None else np.asarray(velocity, float).reshape(-1)
        b = [self._bounds_scalar(float(prev[i]), dt, None if vel is None else float(vel[i])) for i in range(len(prev))]
        return np.array([x[0] for x in b]), np.array([x[1] for x in b])

    @staticmethod
    def _accelerate(x: float, prev: float, v: float, dt: float, a: float) -> float:
        """Towards ``x`` from ``prev`` moving at ``v``, with |dv| <= a dt, never faster than what can
        still stop at ``x`` (sqrt(2 a d)), never past ``x``: arrives without ringing."""
        d = x - prev
        vb = math.sqrt(2.0 * a * abs(d))  # the speed from which braking at ``a`` stops within d
        v_new = min(vb, max(-vb, d / dt))  # the speed we would like, braking included
        v_new = min(v + a * dt, max(v - a * dt, v_new))  # what the acceleration allows
        y = prev + v_new * dt
        if (d >= 0.0 and y > x) or (d <= 0.0 and y < x):
            y = x  # do not overshoot the command
        return y

    def clamp(
        self,
        angles: np.ndarray,
        previous: np.ndarray | None = None,
        dt: float = math.inf,
        velocity: np.ndarray | None = None,
        braking: bool = False,
    ) -> Clamped:
        """The one clamp: ``angles`` [rad] into the limits, from ``previous`` over ``dt`` [s].

        With an acceleration limit and the previous ``velocity`` [rad/s], the speed changes by at most
        ``accel * dt`` (strictly, as the solvers need). With ``braking`` (a target-following layer:
        the pipeline's commands), the move also slows in time to stop at ``angles`` and never passes
        them, so a fixed target is reached without ringing (the last tick may brake harder).
        Non-finite entries are replaced by ``previous`` (or 0): a failure upstream never reaches a
        motor. The rate bound holds exactly in floating point: ``|out - previous| <= rate * dt``.
        """
        a = [float(x) for x in np.asarray(angles, float).reshape(-1)]
        n = len(a)
        p = self.position
        out = [0.0] * n
        pos = [False] * n
        rate = [False] * n
        acc = [False] * n
        if previous is None:
            for i, x in enumerate(a):
                y = min(p, max(-p, x)) if math.isfinite(x) else 0.0
                out[i] = y
                pos[i] = abs(y) >= p
        else:
            prev = [float(x) for x in np.asarray(previous, float).reshape(-1)]
            vel = None if velocity is None else [float(x) for x in np.asarray(velocity, float).reshape(-1)]
            s = self.rate * dt
            braking = braking and self.accel is not None and vel is not None and dt != math.inf
            for i in range(n):
                x = a[i] if math.isfinite(a[i]) else prev[i]
                y, rate[i] = self._clamp_one(x, prev[i], dt, s, None if vel is None else vel[i], braking)
                out[i] = y
                pos[i] = abs(y) >= p
                acc[i] = y != x and not rate[i] and not pos[i]
        return Clamped(np.array(out), np.array(pos), np.array(rate), np.array(acc))

    def _clamp_one(
        self, x: float, prev: float, dt: float, s: float, v: float | None, braking: bool
    ) -> tuple[float, bool]:
        """One motor of :meth:`clamp` (``x`` finite, ``s = rate * dt``): the command and whether the
        rate limit acted."""
        if braking:
            assert v is not None and self.accel is not None
            lo, hi = self._bounds_scalar(prev, dt, None)  # position and rate
            y = min(hi, max(lo, self._accelerate(x, prev, v, dt, self.accel)))
        else:
            lo, hi = self._bounds_scalar(prev, dt, v)
            y = min(hi, max(lo, x))
        if dt == math.inf:
            return y, False
        # exact invariant: step back one ulp where rounding put y beyond prev +- s (a previous
        # command outside tightened limits is the only case where the position limit wins over the
        # rate limit)
        for _ in range(4):
            if abs(y - prev) <= s:
                break
            y = math.nextafter(y, prev)
        return y, abs(y - prev) >= s * (1.0 - 1e-9)

    def clamp_floats(self, angles: list[float], previous: list[float], dt: float) -> tuple[list[float], list[bool]]:
        """:meth:`clamp` of finite plain floats without a velocity (no acceleration bound acts): the
        commands and which motors the rate limit held; the same arithmetic, for the solvers' real-time
        fast paths (no arrays made)."""
        s = self.rate * dt
        out = []
        rate = []
        for x, prev in zip(angles, previous):
            y, r = self._clamp_one(x if math.isfinite(x) else prev, prev, dt, s, None, False)
            out.append(y)
            rate.append(r)
        return out, rate
