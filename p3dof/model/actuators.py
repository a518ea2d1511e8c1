"""From crank angles to motor steps and back: microstepping, gearing, direction and zero offset.

Each motor turns its crank through a gear (``gear_ratio`` motor turns per crank turn), may be
mounted the other way round (``direction`` -1: positive steps lower the crank), and its step 0 sits
at ``zero_offset`` (the crank angle where the shaft was when it was zeroed — ``p3dof device
set-zero`` measures it). So, for motor n::

    steps = round(direction * gear_ratio * (theta - zero_offset) / step_angle)
    step_angle = 2 pi / (full_steps_per_rev * microsteps)          [rad of the motor shaft]

The device only knows steps; the host maps both ways with :class:`Actuators`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from p3dof.exceptions import InvalidInputError

__all__ = ["MOTOR_KINDS", "Actuator", "Actuators", "Homing", "MotorSpec"]

MICROSTEPS = (1, 2, 4, 8, 16, 32, 64, 128)


@dataclass(frozen=True)
class Actuator:
    """One motor and its drive train (SI units).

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
    max_speed: float = math.pi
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

    def to_steps(self, angles: Any) -> tuple[int, int, int]:
        """Microsteps of the three motors for crank angles [rad]."""
        a = np.asarray(angles, float).reshape(-1)
        s1, s2, s3 = (m.to_steps(float(x)) for m, x in zip(self.motors, a))
        return (s1, s2, s3)

    def from_steps(self, steps: Any) -> np.ndarray:
        """Crank angles [rad] of three microstep counts."""
        return np.array([m.from_steps(int(s)) for m, s in zip(self.motors, steps)])

    def to_steps_within(self, angles: Any, limit: float) -> tuple[int, int, int]:
        """:meth:`Actuator.to_steps_within` for the three motors: the nearest steps inside
        ``+-limit`` [rad]."""
        a = np.asarray(angles, float).reshape(-1)
        s1, s2, s3 = (m.to_steps_within(float(x), limit) for m, x in zip(self.motors, a))
        return (s1, s2, s3)

    def quantise_within(self, angles: Any, limit: float) -> np.ndarray:
        """The crank angles the motors can take nearest to ``angles`` inside ``+-limit`` [rad]."""
        return self.from_steps(self.to_steps_within(angles, limit))

    def quantise(self, angles: Any) -> np.ndarray:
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

    def with_offsets(self, offsets: Any) -> Actuators:
        """A copy with new zero offsets [rad] (3,)."""
        o = np.asarray(offsets, float).reshape(-1)
        a, b, c = (m.with_(zero_offset=float(x)) for m, x in zip(self.motors, o))
        return Actuators((a, b, c))


def _generic_pullout(holding: float, rpm: tuple[float, ...], corner_rpm: float = 200.0) -> tuple[float, ...]:
    """A generic hybrid-stepper pull-out curve: 85 % of the holding torque at standstill, falling as
    1 / sqrt(1 + (n / corner)^2) when the winding current can no longer follow. An assumption in
    the shape of typical NEMA 34 curves, **not a datasheet measurement**: at 48 V it is 1.7-2.4x
    above the maker's chart of the 34HS59-5004S beyond 150 rpm. Only the explicit, warned fallback
    of :meth:`MotorSpec.generic_for` (a rig file with a holding torque and no curve) uses it."""
    return tuple(round(0.85 * holding / math.sqrt(1.0 + (n / corner_rpm) ** 2), 3) for n in rpm)


_CURVE_RPM = (0.0, 60.0, 120.0, 240.0, 360.0, 480.0, 600.0, 900.0)

# The maker's pull-out chart of the 34HS59-5004S (StepperOnline, "PULL OUT TORQUE CURVE OF
# 34HS59-5004S", DM860T driver, 2000 microsteps/rev, 4.86 A; kept in the public GitHub repository
# sorennohr/hod_ur, doc/34HS59-5004S_Torque_Curve.pdf; values read off the chart to about
# +/-0.05 N m, 60 rpm at 48 V hidden under the 60 V marker: ~8.5). The -5004D is the dual-shaft
# version of the same winding. Also in p3dof/data/motors.toml (the library, ``p3dof motors``).
CHART_34HS59_RPM = (30.0, 60.0, 90.0, 120.0, 150.0, 180.0, 210.0, 240.0, 270.0, 300.0, 360.0, 420.0, 450.0)
CHART_34HS59_48V = (9.37, 8.5, 7.37, 6.02, 4.85, 4.26, 3.71, 3.11, 2.83, 2.53, 2.16, 1.85, 1.75)
CHART_34HS59_60V = (9.11, 8.53, 8.14, 6.98, 6.00, 5.23, 4.66, 4.26, 3.69, 3.30, 2.81, 2.43, 2.14)
SOURCE_34HS59 = (
    "StepperOnline 34HS59-5004S datasheet (10.30.2020) and pull-out torque curve (DM860T, 2000 microsteps/rev,"
    " 4.86 A), github.com/sorennohr/hod_ur doc/34HS59-5004S.pdf and doc/34HS59-5004S_Torque_Curve.pdf"
)

MOTOR_KINDS = ("stepper", "servo", "dc")
"""``stepper``: the curve is the pull-out torque (exceeding it loses steps). ``servo``: the curve is
the peak (intermittent) torque; the continuous (rated) curve bounds the RMS torque. ``dc``: the
curve is the torque-speed line at the supply voltage; the continuous curve bounds the RMS torque."""


@dataclass(frozen=True)
class MotorSpec:
    """What a motor can give at its shaft: the figures the torque report (``p3dof size``) uses.

    The default is the paper's 34HS59-5004D (NEMA 34, 1.8 deg, 5.0 A/phase) on a DM860T at 48 V,
    from the maker's datasheet and pull-out chart (:data:`SOURCE_34HS59`): holding torque 13.0 N m,
    rotor inertia 3600 g cm^2 = 3.6e-4 kg m^2, the chart's 13 points from 30 to 450 rpm. The
    library of datasheet motors is :mod:`p3dof.model.motorlib` (``p3dof motors``).

    Attributes:
        name: Free text.
        holding_torque: [N m] at standstill, rated current (a servo or DC motor: its continuous
            torque at standstill).
        curve_rpm, curve_torque: The torque limit against motor shaft speed [rev/min] -> [N m]:
            a stepper's pull-out curve, a servo's peak (intermittent) torque, a DC motor's
            torque-speed line. Below the first point its first value holds; **beyond the last
            point the datasheet says nothing**: p3dof does not extrapolate, it counts no torque
            there (:meth:`beyond`) and the report says "beyond the datasheet curve".
        rotor_inertia: [kg m^2] (accelerated with the crank, through the gear).
        gearbox_efficiency: Share of the motor torque reaching the crank through a gear (0..1;
            used only when ``gear_ratio`` is not 1).
        max_step_rate: Microsteps (step pulses) per second one motor channel can be given [1/s]
            (the rig file's ``max_step_rate_hz``; a controller that reports its own rate overrides
            it, see :func:`p3dof.sizing.torque.assess_torque`).
        kind: One of :data:`MOTOR_KINDS`.
        continuous_rpm, continuous_torque: A servo's or DC motor's continuous (rated) torque
            against speed (empty for a stepper): the RMS torque over a session must stay below it.
        rated_torque, peak_torque, rated_rpm: The sheet's figures (0: not stated).
        supply_v: The supply voltage the curve holds for [V] (0: not stated). driver: The driver
            the curve was measured with. source: The document and where it is.
        generic: True if the curve is the generic shape (:func:`_generic_pullout`), not a datasheet.

    Raises:
        InvalidInputError: A value out of range, or a curve that is not increasing in speed.
    """

    name: str = "34HS59-5004D"
    holding_torque: float = 13.0
    curve_rpm: tuple[float, ...] = CHART_34HS59_RPM
    curve_torque: tuple[float, ...] = CHART_34HS59_48V
    rotor_inertia: float = 3.6e-4
    gearbox_efficiency: float = 0.9
    max_step_rate: float = 4000.0 / 3.0
    kind: str = "stepper"
    continuous_rpm: tuple[float, ...] = ()
    continuous_torque: tuple[float, ...] = ()
    rated_torque: float = 0.0
    peak_torque: float = 0.0
    rated_rpm: float = 0.0
    supply_v: float = 48.0
    driver: str = "DM860T, 4.86 A"
    source: str = SOURCE_34HS59
    generic: bool = False

    def __post_init__(self) -> None:
        for name, lo, hi in (
            ("holding_torque", 1e-3, 1e4),
            ("rotor_inertia", 0.0, 10.0),
            ("gearbox_efficiency", 0.05, 1.0),
            ("max_step_rate", 1.0, 1e7),
            ("rated_torque", 0.0, 1e4),
            ("peak_torque", 0.0, 1e5),
            ("rated_rpm", 0.0, 1e5),
            ("supply_v", 0.0, 1e4),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
                raise InvalidInputError(name, v, f"must be a number in [{lo:g}, {hi:g}]")
        if self.kind not in MOTOR_KINDS:
            raise InvalidInputError("kind", self.kind, f"must be one of {', '.join(MOTOR_KINDS)}")
        for which, rpm, tq in (
            ("curve", self.curve_rpm, self.curve_torque),
            ("continuous", self.continuous_rpm, self.continuous_torque),
        ):
            if which == "continuous" and len(rpm) == 0 and len(tq) == 0:
                continue
            n, t = np.asarray(rpm, float), np.asarray(tq, float)
            if n.ndim != 1 or n.shape != t.shape or len(n) < 2:
                raise InvalidInputError(which, (rpm, tq), "needs 2+ (rpm, torque) pairs")
            if not (np.isfinite(n).all() and np.isfinite(t).all()) or np.any(np.diff(n) <= 0) or n[0] < 0:
                raise InvalidInputError(f"{which}_rpm", rpm, "must be finite, >= 0 and increasing")
            if np.any(t < 0) or t.max() > 10 * self.holding_torque:
                raise InvalidInputError(f"{which}_torque", tq, "must be >= 0 and near the holding torque")

    @classmethod
    def generic_for(cls, holding_torque: float, **changes: Any) -> MotorSpec:
        """The explicit fallback: a stepper of this holding torque with the *generic* pull-out
        shape (:func:`_generic_pullout`; ``generic`` is set and every report warns)."""
        base: dict[str, Any] = {
            "name": "generic stepper",
            "holding_torque": holding_torque,
            "curve_rpm": _CURVE_RPM,
            "curve_torque": _generic_pullout(holding_torque, _CURVE_RPM),
            "rotor_inertia": 4.0e-4,
            "supply_v": 0.0,
            "driver": "",
            "source": "generic shape scaled to the holding torque (no datasheet curve)",
            "generic": True,
        }
        base.update(changes)
        return cls(**base)

    @property
    def curve_name(self) -> str:
        """What the curve is: ``pull-out`` (stepper), ``peak`` (servo), ``torque-speed`` (DC)."""
        return {"stepper": "pull-out", "servo": "peak", "dc": "torque-speed"}[self.kind]

    @property
    def top_rpm(self) -> float:
        """The last speed the curve covers [rev/min]."""
        return float(self.curve_rpm[-1])

    def pullout(self, rpm: Any) -> np.ndarray:
        """The torque limit [N m] at motor shaft speeds [rev/min] (sign ignored; the first value
        below the curve's first speed, 0 beyond its last: not extrapolated)."""
        return np.asarray(np.interp(np.abs(np.asarray(rpm, float)), self.curve_rpm, self.curve_torque, right=0.0))

    def beyond(self, rpm: Any) -> np.ndarray:
        """True where a speed [rev/min] lies beyond the datasheet curve's last point."""
        return np.asarray(np.abs(np.asarray(rpm, float)) > self.top_rpm * (1 + 1e-9))

    def continuous(self, rpm: Any) -> np.ndarray | None:
        """The continuous (rated) torque [N m] at speeds [rev/min], or None (a stepper, or no
        continuous curve); 0 beyond its last point."""
        if not self.continuous_rpm:
            return None
        n = np.abs(np.asarray(rpm, float))
        return np.asarray(np.interp(n, self.continuous_rpm, self.continuous_torque, right=0.0))

    def incremental_torque(self, microsteps: int) -> float:
        """Torque [N m] that moves the rotor one microstep from rest: T_hold sin(pi / (2 m)) (the
        usual sine model of a hybrid stepper's torque against rotor angle)."""
        return self.holding_torque * math.sin(math.pi / (2 * microsteps))
