"""Stepper-motor tracking model: position control with max speed and acceleration, step
quantisation (1.8 deg full steps, configurable microstepping), as the paper's 34HS59-5004D on an
AccelStepper-style driver. It produces the "actual" angles of the paper's Fig. 8.

Each motor runs a trapezoidal profile towards its latest target: accelerate at ``max_accel`` up to
``max_speed`` while the stopping distance is shorter than the remaining distance, decelerate
otherwise; the shaft position is an integer number of microsteps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from p3dof.model.actuators import Actuator, Actuators

__all__ = ["StepperBank", "StepperSettings"]


@dataclass(frozen=True)
class StepperSettings:
    """The simulated stepper: a motor's drive train and the motion limits its driver tracks with.

    Attributes:
        actuator: How the motor is mounted: its full steps, microsteps and gear set the step
            (direction and zero offset do not matter here: the model tracks crank angles).
        max_speed: [rad/s] of the crank (default 1.2 rad/s ~ 69 deg/s: the paper notes its stepper
            could not fully follow the desired angles).
        max_accel: [rad/s^2] of the crank.

    The model of a rig's three motors as its rig file mounts and limits them is :meth:`slowest`.
    """

    actuator: Actuator = field(default_factory=Actuator)
    max_speed: float = 1.2
    max_accel: float = 10.0

    @classmethod
    def slowest(cls, actuators: Actuators) -> StepperSettings:
        """One model for three motors: motor 1's drive train (its steps, microsteps and gear; steps
        and microsteps are the same for all three) with the slowest motor's speed and acceleration."""
        return cls(
            actuators[0],
            min(a.max_speed for a in actuators.motors),
            min(a.max_accel for a in actuators.motors),
        )

    @property
    def step_angle(self) -> float:
        """One microstep as a crank angle [rad] (through the gear)."""
        a = self.actuator
        return 2.0 * math.pi / (a.full_steps_per_rev * a.microsteps * a.gear_ratio)


class StepperBank:
    """Three (or n) steppers under position control.

    Args:
        settings: Motor/driver figures.
        n: Number of motors.
    """

    def __init__(self, settings: StepperSettings | None = None, n: int = 3) -> None:
        self.settings = settings or StepperSettings()
        self.n = n
        self.reset()

    def reset(self, angles: ArrayLike | None = None) -> None:
        a = np.zeros(self.n) if angles is None else np.asarray(angles, float)
        self.steps = np.round(a / self.settings.step_angle).astype(np.int64)
        self._pos = self.steps * self.settings.step_angle  # continuous position [rad]
        self.velocity = np.zeros(self.n)

    @property
    def angles(self) -> np.ndarray:
        """Shaft angles [rad] (quantised to microsteps)."""
        return self.steps * self.settings.step_angle

    def update(self, target: ArrayLike, dt: float) -> np.ndarray:
        """Advance ``dt`` [s] towards ``target`` angles [rad]; return the new shaft angles.

        Per motor: accelerate at ``max_accel`` towards the (microstep-quantised) target up to
        ``max_speed``, brake when the stopping distance reaches the error, and snap onto the target
        on the final approach (no overshoot). Plain floats: three motors are faster without numpy.
        """
        st = self.settings
        step, amax, vmax = st.step_angle, st.max_accel, st.max_speed
        half = 0.5 * step
        tg = np.asarray(target, float).tolist()
        p0 = self._pos.tolist()
        v0 = self.velocity.tolist()
        pos_out, vel_out = [], []
        for t, p, v in zip(tg, p0, v0):
            tq = round(t / step) * step
            err = tq - p
            se, sv = _sign(err), _sign(v)
            a = (se if (abs(err) > v * v / (2.0 * amax) or se != sv) else -sv) * amax
            vn = min(vmax, max(-vmax, v + a * dt))
            pn = p + 0.5 * (v + vn) * dt
            if _sign(tq - pn) != se or abs(err) < half:  # crossed the target, or within half a step
                pn, vn = tq, 0.0
            pos_out.append(pn)
            vel_out.append(vn)
        self._pos = np.array(pos_out)
        self.velocity = np.array(vel_out)
        self.steps = np.round(self._pos / step).astype(np.int64)
        return self.angles


def _sign(x: float) -> int:
    return (x > 0.0) - (x < 0.0)
