"""Motor limits — position (eq. 14), step rate and acceleration — and the one clamp that enforces them.

Three independent safety layers use it: the solvers' step (``solvers.base``), the pipeline's command
path (``p3dof.pipeline``) and the device driver (``p3dof.driver.Device``). They keep their own state
(the previous command, its velocity) but share this code and one :class:`MotorLimits`, passed
explicitly from the geometry and the motor figures, so the three layers cannot disagree.

The rate invariant is exact: after :meth:`MotorLimits.clamp`, ``|angles - previous| <= rate * dt``
holds in floating point, without an epsilon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .exceptions import InvalidInputError

__all__ = ["MOTOR_34HS59", "Clamped", "MotorLimits", "MotorSpec"]


@dataclass(frozen=True)
class MotorSpec:
    """Figures of the drive motor (written into the URDF ``<limit>`` and the default rate limit).

    Attributes:
        name: Motor model.
        max_velocity: Max shaft speed [rad/s]. Default pi rad/s (180 deg/s): an UNO driving three
            step/dir channels manages about 4000 steps/s in total, i.e. ~1333 steps/s per motor,
            which at 1/8 microstepping (1600 steps/rev) is ~300 deg/s; 180 deg/s leaves margin
            for acceleration ramps and the 34HS59-5004D's torque drop with speed.
        holding_torque: Holding torque [N m] (about 12 N m).
        mass: Motor mass [kg].
        steps_per_rev: Full steps per revolution (1.8 deg/step).
    """

    name: str = "34HS59-5004D"
    max_velocity: float = math.pi
    holding_torque: float = 12.0
    mass: float = 5.4
    steps_per_rev: int = 200


MOTOR_34HS59 = MotorSpec()
"""The paper's stepper motor."""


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
        position: |motor angle| <= position [rad] (the paper's eq. 14: 45 deg).
        rate: |d angle/dt| <= rate [rad/s].
        accel: |d^2 angle/dt^2| <= accel [rad/s^2], or ``None`` for no acceleration limit.

    Raises:
        InvalidInputError: A limit that is not positive and finite (position also <= pi/2).
    """

    position: float = math.pi / 4
    rate: float = MOTOR_34HS59.max_velocity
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
        cls,
        geometry: object,
        motor: MotorSpec = MOTOR_34HS59,
        *,
        rate: float | None = None,
        accel: float | None = None,
    ) -> MotorLimits:
        """Limits of a platform: its ``motor_limit`` and the motor's speed (or ``rate`` [rad/s])."""
        return cls(float(geometry.motor_limit), motor.max_velocity if rate is None else rate, accel)  # type: ignore[attr-defined]

    def with_(self, **changes: float | None) -> MotorLimits:
        """A copy with some limits changed (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)

    def step(self, dt: float) -> float:
        """Largest move in ``dt`` seconds [rad]."""
        return self.rate * dt

    def bounds(
        self, previous: np.ndarray, dt: float, velocity: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Absolute bounds (lo, hi) [rad] for the next command after ``previous``.

        Position and rate always hold; the acceleration bound (if set and ``velocity`` [rad/s] given)
        narrows them where it does not conflict with the other two (position and rate take
        precedence: a motor that must stop at a limit may brake harder than ``accel``).
        ``dt = inf`` means no rate limit.
        """
        p = self.position
        prev = np.asarray(previous, float)
        if math.isfinite(dt):
            s = self.rate * dt
            lo = np.maximum(-p, prev - s)
            hi = np.minimum(p, prev + s)
            if self.accel is not None and velocity is not None:
                v = np.asarray(velocity, float)
                alo = np.maximum(lo, prev + (v - self.accel * dt) * dt)
                ahi = np.minimum(hi, prev + (v + self.accel * dt) * dt)
                ok = alo <= ahi
                lo = np.where(ok, alo, lo)
                hi = np.where(ok, ahi, hi)
        else:
            lo = np.full(prev.shape, -p)
            hi = np.full(prev.shape, p)
        # a previous command outside the limits (limits tightened) may only move back inside
        lo = np.minimum(lo, hi)
        return lo, hi

    def clamp(
        self,
        angles: np.ndarray,
        previous: np.ndarray | None = None,
        dt: float = math.inf,
        velocity: np.ndarray | None = None,
    ) -> Clamped:
        """The one clamp: ``angles`` [rad] into the limits, from ``previous`` over ``dt`` [s].

        Non-finite entries are replaced by ``previous`` (or 0): a failure upstream never reaches a
        motor. The rate bound holds exactly in floating point.
        """
        a = np.array(angles, dtype=float).reshape(-1)
        p = self.position
        none = np.zeros(a.shape, bool)
        if previous is None:
            out = np.clip(np.where(np.isfinite(a), a, 0.0), -p, p)
            return Clamped(out, np.abs(out) >= p, none, none.copy())
        prev = np.asarray(previous, float).reshape(-1)
        a = np.where(np.isfinite(a), a, prev)
        lo, hi = self.bounds(prev, dt, velocity)
        out = np.clip(a, lo, hi)
        rate_hit = none
        if math.isfinite(dt):
            s = self.rate * dt
            # exact invariant: step back one ulp where rounding put us beyond prev +- s
            for _ in range(4):
                over = np.abs(out - prev) > s
                if not over.any():
                    break
                out = np.where(over, np.nextafter(out, prev), out)
            rate_hit = np.abs(out - prev) >= s * (1.0 - 1e-9)
        pos_hit = np.abs(out) >= p
        accel_hit = (out != a) & ~rate_hit & ~pos_hit
        return Clamped(out, pos_hit, rate_hit, accel_hit)
