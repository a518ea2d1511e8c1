"""The one telemetry sample type every source yields (SI units, ISO 8855 car axes)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from p3dof.exceptions import TelemetryError
from p3dof.model.values import STANDARD_GRAVITY as G

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_SIGNS",
    "EXTRA_COLUMNS",
    "LIMITS",
    "AxisSigns",
    "G",
    "GameState",
    "TelemetryError",
    "TelemetrySample",
    "iso_from_xleft_yup_zback",
    "require_finite",
    "validate",
    "xleft_yup_zback_from_iso",
]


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
        rpm: Engine speed [rev/min], where the game sends it (the effects layer), else None.
        gear: Gear (-1 reverse, 0 neutral, 1.. forward), where the game sends it, else None.
        suspension: Suspension travel per wheel (front left, front right, rear left, rear right)
            [m, compression positive], where the game sends it, else None.
        surface: 0 road, 1 kerb / rumble strip, 2 off the road, where the game says so, else None.

    The optional fields feed :mod:`p3dof.cueing.effects` only; recordings keep them in the optional
    columns :data:`EXTRA_COLUMNS` (an empty cell where the game did not send the field).
    """

    t: float
    accel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed: float = 0.0
    state: GameState = GameState.DRIVING
    rpm: float | None = None
    gear: int | None = None
    suspension: tuple[float, float, float, float] | None = None
    surface: int | None = None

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
"""The columns every recording has (motion, in SI units and ISO 8855 car axes)."""

EXTRA_COLUMNS = ("rpm", "gear", "susp_fl_m", "susp_fr_m", "susp_rl_m", "susp_rr_m", "surface")
"""Optional recording columns: :attr:`TelemetrySample.rpm`, ``gear``, ``suspension`` (front left,
front right, rear left, rear right; compression positive) and ``surface``. A recording without them
(older files, other tools) reads with the fields None; an empty cell is None too."""


LIMITS = {"t": 1e9, "accel": 500.0, "angular_velocity": 100.0, "orientation": 1e4, "speed": 1000.0}
"""Plausibility bounds (absolute values): time [s], acceleration [m/s^2] (about 50 g), angular
velocity [rad/s], orientation [rad] (unwrapped headings allowed), speed [m/s]. A sample beyond
them is rejected as ``out_of_range``."""

_NAMES = ("t", "ax", "ay", "az", "wx", "wy", "wz", "roll", "pitch", "yaw", "speed")


Vec3 = tuple[float, float, float]


def iso_from_xleft_yup_zback(vector: Vec3, axial: Vec3) -> tuple[Vec3, Vec3]:
    """A (vector, axial vector) pair — say an acceleration and an angular velocity — from the
    left-handed car frame x left, y up, z back (rFactor 2, Project CARS 2 / AMS2, RaceRoom) to ISO
    (forward, left, up): vectors (-z, x, y); axial vectors, which the mirror flips, (z, -x, -y)."""
    return (-vector[2], vector[0], vector[1]), (axial[2], -axial[0], -axial[1])


def xleft_yup_zback_from_iso(vector: Vec3, axial: Vec3) -> tuple[Vec3, Vec3]:
    """The inverse of :func:`iso_from_xleft_yup_zback` (the fakes write the games' frames with it)."""
    return (vector[1], vector[2], -vector[0]), (-axial[1], -axial[2], axial[0])


def require_finite(what: str, values: tuple[float, ...] | list[float]) -> None:
    """Raise ``TelemetryError("nonfinite")`` if a raw decoded field is NaN or infinite (decoders call
    it before any arithmetic on the fields)."""
    if not all(math.isfinite(v) for v in values):
        raise TelemetryError("nonfinite", f"{what}: non-finite field in the packet")


def validate(s: TelemetrySample, last_t: float | None = None) -> None:
    """Raise :class:`TelemetryError` if a sample must not reach the cueing.

    Reasons: ``nonfinite`` (a NaN/inf field), ``out_of_range`` (beyond :data:`LIMITS`),
    ``time_backwards``, ``bad_state``.
    """
    try:
        vals = [float(v) for v in (s.t, *s.accel, *s.angular_velocity, *s.orientation, s.speed)]
    except (TypeError, ValueError):
        raise TelemetryError("malformed", "fields must be numbers") from None
    if len(vals) != len(_NAMES):
        raise TelemetryError("malformed", f"{len(vals)} fields, expected {len(_NAMES)}")
    if not all(math.isfinite(v) for v in vals):
        bad = [n for n, v in zip(_NAMES, vals) if not math.isfinite(v)]
        raise TelemetryError("nonfinite", f"non-finite field(s) {', '.join(bad)}")
    bounds = [LIMITS["t"]] + [LIMITS["accel"]] * 3 + [LIMITS["angular_velocity"]] * 3 + [LIMITS["orientation"]] * 3
    bounds.append(LIMITS["speed"])
    over = [f"{n}={v:.4g}" for n, v, b in zip(_NAMES, vals, bounds) if abs(v) > b]
    if over:
        raise TelemetryError("out_of_range", f"implausible field(s) {', '.join(over)}")
    if last_t is not None and s.t < last_t:
        raise TelemetryError("time_backwards", f"t={s.t:.6f} s after t={last_t:.6f} s")
    if s.state not in GameState.__members__.values():
        raise TelemetryError("bad_state", repr(s.state))
    _validate_extras(s)


def _validate_extras(s: TelemetrySample) -> None:
    """The optional effect fields: absent, or finite and plausible (``out_of_range`` otherwise)."""
    if s.rpm is not None and not (isinstance(s.rpm, (int, float)) and math.isfinite(s.rpm) and 0 <= s.rpm <= 30000):
        raise TelemetryError("out_of_range", f"implausible rpm {s.rpm!r}")
    if s.gear is not None and not (isinstance(s.gear, int) and -1 <= s.gear <= 12):
        raise TelemetryError("out_of_range", f"implausible gear {s.gear!r}")
    if s.suspension is not None:
        try:
            ok = len(s.suspension) == 4 and all(math.isfinite(float(x)) and abs(float(x)) < 1.0 for x in s.suspension)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise TelemetryError("out_of_range", f"implausible suspension travel {s.suspension!r}")
    if s.surface is not None and s.surface not in (0, 1, 2):
        raise TelemetryError("out_of_range", f"unknown surface {s.surface!r}")
