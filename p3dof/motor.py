"""Stepper-motor tracking model: position control with max speed and acceleration, step
quantisation (1.8 deg full steps, configurable microstepping), as the paper's 34HS59-5004D on an
AccelStepper-style driver. It produces the "actual" angles of the paper's Fig. 8.

Each motor runs a trapezoidal profile towards its latest target: accelerate at ``max_accel`` up to
``max_speed`` while the stopping distance is shorter than the remaining distance, decelerate
otherwise; the shaft position is an integer number of microsteps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["StepperBank", "StepperSettings"]


@dataclass(frozen=True)
class StepperSettings:
    """Figures of the simulated stepper and its driver.

    Attributes:
        full_steps_per_rev: 200 for a 1.8 deg motor.
        microsteps: Driver microstepping (1, 2, 4, 8, 16, ...).
        max_speed: [rad/s] (default 1.2 rad/s ~ 69 deg/s: the paper notes its stepper could not
            fully follow the desired angles).
        max_accel: [rad/s^2].
        gear_ratio: Motor turns per crank turn (angles and speeds here are crank angles).
    """

    full_steps_per_rev: int = 200
    microsteps: int = 8
    max_speed: float = 1.2
    max_accel: float = 10.0
    gear_ratio: float = 1.0

    @property
    def step_angle(self) -> float:
        """One microstep as a crank angle [rad] (through the gear)."""
        return 2.0 * math.pi / (self.full_steps_per_rev * self.microsteps * self.gear_ratio)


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
        """Advance ``dt`` [s] towards ``target`` angles [rad]; return the new shaft angles."""
        st = self.settings
        tgt = np.round(np.asarray(target, float) / st.step_angle) * st.step_angle
        err = tgt - self._pos
        v = self.velocity
        stop = v * v / (2.0 * st.max_accel)
        towards = np.sign(err) == np.sign(v)
        accel = np.where((np.abs(err) > stop) | ~towards, np.sign(err), -np.sign(v)) * st.max_accel
        v_new = np.clip(v + accel * dt, -st.max_speed, st.max_speed)
        pos = self._pos + 0.5 * (v + v_new) * dt
        # do not overshoot the target on the final approach
        crossed = np.sign(tgt - pos) != np.sign(err)
        pos = np.where(crossed | (np.abs(err) < 0.5 * st.step_angle), tgt, pos)
        v_new = np.where(crossed | (np.abs(err) < 0.5 * st.step_angle), 0.0, v_new)
        self._pos = pos
        self.velocity = v_new
        self.steps = np.round(pos / st.step_angle).astype(np.int64)
        return self.angles
