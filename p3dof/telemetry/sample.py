"""The one telemetry sample type every source yields (SI units, ISO 8855 car axes)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from ..exceptions import P3dofError

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_SIGNS",
    "AxisSigns",
    "G",
    "GameState",
    "TelemetryError",
    "TelemetrySample",
    "validate",
]

G = 9.80665
"""Standard gravity [m/s^2] (telemetry often comes in g)."""


class TelemetryError(P3dofError):
    """A telemetry packet or record is malformed (kept: ``reason`` for counting)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


@dataclass(frozen=True)
class AxisSigns:
    """Sign of each source axis when mapped onto ISO car axes (a setting: the games' docs are
    silent or contradictory). Default +1: see ``docs/telemetry.md`` for the reasoning."""

    longitudinal: float = 1.0
    lateral: float = 1.0
    vertical: float = 1.0


DEFAULT_SIGNS = AxisSigns()


class GameState(enum.IntEnum):
    """What the game is doing; only DRIVING moves the platform."""

    DRIVING = 0
    PAUSED = 1
    IN_PIT = 2
    MENU = 3


@dataclass(frozen=True)
class TelemetrySample:
    """One telemetry sample in car axes (x forward, y left, z up).

    Attributes:
        t: Time [s] (source clock, monotonic within a session).
        accel: Linear acceleration of the car, gravity excluded, (ax, ay, az) [m/s^2].
        angular_velocity: (wx, wy, wz) = roll, pitch, yaw rates [rad/s].
        orientation: (roll, pitch, yaw) of the car body [rad] (positive roll: right side down,
            positive pitch: nose down, as the platform conventions).
        speed: [m/s].
        state: :class:`GameState`.
    """

    t: float
    accel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed: float = 0.0
    state: GameState = GameState.DRIVING

    def as_row(self) -> list[float]:
        return [self.t, *self.accel, *self.angular_velocity, *self.orientation, self.speed, int(self.state)]


CSV_COLUMNS = (
    "t_s",
    "ax_mps2",
    "ay_mps2",
    "az_mps2",
    "wx_radps",
    "wy_radps",
    "wz_radps",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "speed_mps",
    "state",
)


def validate(s: TelemetrySample, last_t: float | None = None) -> None:
    """Raise :class:`TelemetryError` if a sample must not reach the cueing.

    Reasons: ``nonfinite`` (a NaN/inf field), ``time_backwards``, ``bad_state``.
    """
    vals = [s.t, *s.accel, *s.angular_velocity, *s.orientation, s.speed]
    if not all(math.isfinite(v) for v in vals):
        names = ["t", "ax", "ay", "az", "wx", "wy", "wz", "roll", "pitch", "yaw", "speed"]
        bad = [n for n, v in zip(names, vals) if not math.isfinite(v)]
        raise TelemetryError("nonfinite", f"non-finite field(s) {', '.join(bad)}")
    if last_t is not None and s.t < last_t:
        raise TelemetryError("time_backwards", f"t={s.t:.6f} s after t={last_t:.6f} s")
    if s.state not in GameState.__members__.values():
        raise TelemetryError("bad_state", repr(s.state))
