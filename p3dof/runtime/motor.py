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
