"""From crank angles to motor steps and back: microstepping, gearing, direction and zero offset.

Each motor turns its crank through a gear (``gear_ratio`` motor turns per crank turn), may be
mounted the other way round (``direction`` -1: positive steps lower the crank), and its step 0 sits
at ``zero_offset`` (the crank angle where the shaft was when it was zeroed — ``p3dof device
set-zero`` measures it). So, for motor n::

    steps = round(direction * gear_ratio * (theta - zero_offset) / step_angle)
    step_angle = 2 pi / (full_steps_per_rev * microsteps)          [rad of the motor shaft]

The device only knows steps; the host maps both ways with :class:`Actuators`. This is how a motor
is mounted; what the motor itself can give (its datasheet: holding torque, rotor inertia, torque
curves) is :class:`p3dof.model.motorlib.MotorSpec`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError
from p3dof.model.limits import DEFAULT_RATE

__all__ = ["MICROSTEPS", "Actuator", "Actuators", "Homing"]

MICROSTEPS = (1, 2, 4, 8, 16, 32, 64, 128)


@dataclass(frozen=True)
class Actuator:
    """How one motor is mounted: its steps, microstepping, gear, direction and zero (SI units), and
    the crank speed and acceleration it may be driven at.

    Attributes:
        full_steps_per_rev: Full steps per motor revolution (200 for a 1.8 deg motor).
        microsteps: Driver microstepping (a power of two, 1..128).
        gear_ratio: Motor revolutions per crank revolution (>= 1 for a reduction).
        direction: +1, or -1 if positive steps lower the crank.
        zero_offset: Crank angle at the motor's step 0 [rad].
        max_speed: Largest crank speed [rad/s].
        max_accel: Largest crank acceleration [rad/s^2].

    Raises:
        InvalidInputError: A value out of its range (the field is named).
    """

    full_steps_per_rev: int = 200
    microsteps: int = 8
    gear_ratio: float = 1.0
    direction: int = 1
    zero_offset: float = 0.0
    max_speed: float = DEFAULT_RATE
    max_accel: float = 10.0 * math.pi

    def __post_init__(self) -> None:
        for msg in self.problems():
            field, _, why = msg.partition(": ")
            raise InvalidInputError(field, getattr(self, field, None), why)

    def problems(self) -> list[str]:
        """``"field: why"`` for every invalid value (empty when valid)."""
        out = []
        spr, ms = self.full_steps_per_rev, self.microsteps
        if not (isinstance(spr, int) and not isinstance(spr, bool) and 1 <= spr <= 10000):
            out.append(f"full_steps_per_rev: must be an integer in 1..10000, got {spr!r}")
        if ms not in MICROSTEPS or isinstance(ms, bool):
            out.append(f"microsteps: must be one of {', '.join(map(str, MICROSTEPS))}, got {ms!r}")
        for name, lo, hi in (
            ("gear_ratio", 0.01, 1000.0),
            ("zero_offset", -math.pi, math.pi),
            ("max_speed", 1e-3, 100.0),
            ("max_accel", 1e-3, 1e5),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
                out.append(f"{name}: must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            out.append(f"direction: must be 1 or -1, got {self.direction!r}")
        return out

    @property
    def step_angle(self) -> float:
        """One microstep of the motor shaft [rad]."""
        return 2.0 * math.pi / (self.full_steps_per_rev * self.microsteps)

    @property
    def crank_step(self) -> float:
        """One microstep as a crank angle [rad]."""
        return self.step_angle / self.gear_ratio

    def to_steps(self, theta: float) -> int:
        """Microsteps for crank angle ``theta`` [rad]."""
        return round(self.direction * self.gear_ratio * (theta - self.zero_offset) / self.step_angle)

    def from_steps(self, steps: int) -> float:
        """Crank angle [rad] of a microstep count."""
        return self.zero_offset + self.direction * steps * self.step_angle / self.gear_ratio

    def to_steps_within(self, theta: float, limit: float) -> int:
        """Microsteps nearest to crank angle ``theta`` [rad] whose angle stays within ``+-limit``
        [rad]: :meth:`to_steps`, except that a target at (or beyond) the limit which is not a whole
        number of steps rounds inwards (a +-40 deg limit with 0.225 deg steps: 177 steps, 39.825
        deg, not 178 = 40.05 deg). A limit narrower than one step around the offset gives the step
        nearest to 0 deg."""
        t = min(limit, max(-limit, theta))
        exact = self.direction * self.gear_ratio * (t - self.zero_offset) / self.step_angle
        best: int | None = None
        for s in (round(exact), math.floor(exact), math.ceil(exact)):
            if abs(self.from_steps(s)) <= limit + 1e-12 and (
                best is None or abs(self.from_steps(s) - t) < abs(self.from_steps(best) - t)
            ):
                best = s
        return best if best is not None else self.to_steps(0.0)

    def steps_per_s(self, crank_rate: float) -> int:
        """A crank rate [rad/s] (or acceleration [rad/s^2]) in microsteps per second (or s^2)."""
        return max(1, round(self.gear_ratio * crank_rate / self.step_angle))

    def with_(self, **changes: Any) -> Actuator:
        return replace(self, **changes)


@dataclass(frozen=True)
class Homing:
    """How the device homes, in crank angles (the rig file's ``[homing]``; the host converts it to
    each motor's steps with its microsteps, gear, direction and zero offset and sends it, protocol
    v3 SET_HOME).

    Attributes:
        seek_speed: Crank speed towards the switch [rad/s].
        reseek_speed: Crank speed of the second, precise approach [rad/s].
        backoff: Crank angle off the switch between the two approaches [rad].
        max_travel: Crank angle of one seek without the switch before the motor's homing fails [rad].
        switch_at: Per motor, the crank angle where its homing switch opens [rad] (below the zero on
            the side homing seeks: negative steps).

    The defaults are the firmware's ``config.h`` figures on the paper's rig (8 microsteps, no gear:
    400 and 100 microsteps/s, 40 microsteps, the switch at -210 microsteps), with the maximum
    travel cut from 270 deg to 120 deg.
    """

    seek_speed: float = math.radians(90.0)
    reseek_speed: float = math.radians(22.5)
    backoff: float = math.radians(9.0)
    max_travel: float = math.radians(120.0)
    switch_at: tuple[float, float, float] = (math.radians(-47.25),) * 3


@dataclass(frozen=True)
class Actuators:
    """The three motors' :class:`Actuator` (motor 1, 2, 3).

    The p3dof controller drives the three step/dir channels with one configuration, so full steps
    per revolution and microstepping must be the same for all three (gear, direction, offset and
    speed may differ: the host maps them).
    """

    motors: tuple[Actuator, Actuator, Actuator] = (Actuator(), Actuator(), Actuator())

    def __post_init__(self) -> None:
        a, b, c = self.motors
        if not (a.full_steps_per_rev == b.full_steps_per_rev == c.full_steps_per_rev):
            raise InvalidInputError(
                "full_steps_per_rev", [m.full_steps_per_rev for m in self.motors], "must be the same for the 3 motors"
            )
        if not (a.microsteps == b.microsteps == c.microsteps):
            raise InvalidInputError(
                "microsteps", [m.microsteps for m in self.motors], "must be the same for the 3 motors"
            )

    @classmethod
    def uniform(cls, actuator: Actuator | None = None) -> Actuators:
        a = actuator or Actuator()
        return cls((a, a, a))

    def __getitem__(self, i: int) -> Actuator:
        return self.motors[i]

    def to_steps(self, angles: ArrayLike) -> tuple[int, int, int]:
        """Microsteps of the three motors for crank angles [rad]."""
        a = np.asarray(angles, float).reshape(-1)
        s1, s2, s3 = (m.to_steps(float(x)) for m, x in zip(self.motors, a))
        return (s1, s2, s3)

    def from_steps(self, steps: Sequence[int] | np.ndarray) -> np.ndarray:
        """Crank angles [rad] of three microstep counts."""
        return np.array([m.from_steps(int(s)) for m, s in zip(self.motors, steps)])

    def to_steps_within(self, angles: ArrayLike, limit: float) -> tuple[int, int, int]:
        """:meth:`Actuator.to_steps_within` for the three motors: the nearest steps inside
        ``+-limit`` [rad]."""
        a = np.asarray(angles, float).reshape(-1)
        s1, s2, s3 = (m.to_steps_within(float(x), limit) for m, x in zip(self.motors, a))
        return (s1, s2, s3)

    def quantise_within(self, angles: ArrayLike, limit: float) -> np.ndarray:
        """The crank angles the motors can take nearest to ``angles`` inside ``+-limit`` [rad]."""
        return self.from_steps(self.to_steps_within(angles, limit))

    def quantise(self, angles: ArrayLike) -> np.ndarray:
        """The crank angles the motors can actually take nearest to ``angles`` [rad]."""
        return self.from_steps(self.to_steps(angles))

    def soft_limit_steps(self, limit: float) -> int:
        """The symmetric device soft limit [microsteps] covering ``|theta| <= limit`` [rad] for every
        motor (the host clamps the exact range; the device limit is the outer fence)."""
        worst = 0.0
        for m in self.motors:
            for th in (-limit, limit):
                worst = max(worst, abs(m.direction * m.gear_ratio * (th - m.zero_offset) / m.step_angle))
        return min(32767, math.floor(worst + 1e-9))

    def with_offsets(self, offsets: ArrayLike) -> Actuators:
        """A copy with new zero offsets [rad] (3,)."""
        o = np.asarray(offsets, float).reshape(-1)
        a, b, c = (m.with_(zero_offset=float(x)) for m, x in zip(self.motors, o))
        return Actuators((a, b, c))
