"""The rig's home and homing figures in the device's steps: the SET_HOME payload (protocol v3).

A pure conversion (:func:`home_config`), used by :meth:`p3dof.driver.Device.home_config`: crank 0
(the rig's zero offsets) and the ``[homing]`` crank angles and speeds through each motor's
microsteps, gear and direction.
"""

from __future__ import annotations

import numpy as np

from p3dof.driver import protocol as P
from p3dof.exceptions import DeviceError
from p3dof.model.actuators import Actuator, Actuators, Homing

__all__ = ["home_config"]


def _distance(m: Actuator, angle: float) -> int:
    """A crank distance [rad] in motor microsteps (at least 1)."""
    return max(1, round(m.gear_ratio * angle / m.step_angle))


def home_config(homing: Homing, actuators: Actuators, *, switches: bool, max_step_rate: int | None) -> P.HomeConfig:
    """``homing`` in the device's steps: each motor's home (``actuators.to_steps(0)``), switch
    position, seek and re-seek speeds [microsteps/s], back-off and maximum travel [microsteps].

    Args:
        homing: Crank angles [rad] and speeds [rad/s] of the rig's homing.
        actuators: The three motors (microsteps, gear, direction, zero offset).
        switches: The device has homing switches; without, the switch positions mean nothing to
            it and are kept just below each home (so the figures stay valid).
        max_step_rate: The device's maximum microsteps/s per motor (None: not known).

    Raises:
        DeviceError: Figures the device cannot take (a switch on the wrong side, a speed above
            its step rate, a travel beyond 65535 steps).
    """
    acts = actuators.motors
    try:
        cfg = P.HomeConfig(
            actuators.to_steps(np.zeros(3)),
            actuators.to_steps(homing.switch_at),
            tuple(m.steps_per_s(homing.seek_speed) for m in acts),  # type: ignore[arg-type]
            tuple(m.steps_per_s(homing.reseek_speed) for m in acts),  # type: ignore[arg-type]
            tuple(_distance(m, homing.backoff) for m in acts),  # type: ignore[arg-type]
            tuple(_distance(m, homing.max_travel) for m in acts),  # type: ignore[arg-type]
        )
    except (ValueError, OverflowError) as e:
        raise DeviceError(f"[homing]: cannot convert to steps: {e}") from None
    if not switches:  # the switch positions mean nothing to it: keep them valid
        sw = tuple(min(s, h - 1) for s, h in zip(cfg.switch_at, cfg.home))
        cfg = P.HomeConfig(cfg.home, sw, cfg.seek_speed, cfg.reseek_speed, cfg.backoff, cfg.max_travel)  # type: ignore[arg-type]
    bad = cfg.problems(max_step_rate)
    if bad:
        raise DeviceError(
            "[homing] in steps (with the rig's microsteps, gear, direction and zero offsets): " + "; ".join(bad)
        )
    return cfg
