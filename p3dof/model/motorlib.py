"""The motor: its datasheet figures (:class:`MotorSpec`) and the library of datasheet motors for
``[motor]`` (``p3dof motors``, ``p3dof rig init --motor``).

A :class:`MotorSpec` is what one motor gives at its shaft at one supply voltage (holding torque,
rotor inertia, the torque curve); how it is mounted (steps, microsteps, gear, direction, zero) is
:class:`p3dof.model.actuators.Actuator`. :data:`MOTOR_34HS59` is the paper's motor, the default.

The library's entries live in ``p3dof/data/motors.toml``, each with its source (the document and
where it is) and one torque curve per supply voltage (and driver): a stepper's pull-out torque, a
servo's peak (intermittent) torque with its continuous (rated) torque beside it. Only numbers from a
maker's document are in it; the file's head lists what was looked for and not found.

:func:`motor` gives the :class:`MotorSpec` of an entry at a supply voltage; :func:`rig_table` the
``[motor]`` table of a rig file with the source in a comment.
"""

from __future__ import annotations

import enum
import math
import sys
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "CHART_34HS59_48V",
    "CHART_34HS59_60V",
    "CHART_34HS59_RPM",
    "MOTOR_34HS59",
    "SOURCE_34HS59",
    "Curve",
    "LibraryMotor",
    "MotorKind",
    "MotorSpec",
    "get",
    "library",
    "motor",
    "rig_table",
]


class MotorKind(str, enum.Enum):
    """What a motor's torque curve means (``kind`` in ``[motor]`` and in ``motors.toml``)."""

    STEPPER = "stepper"
    """The curve is the pull-out torque (exceeding it loses steps)."""
    SERVO = "servo"
    """The curve is the peak (intermittent) torque; the continuous (rated) curve bounds the RMS torque."""
    DC = "dc"
    """The curve is the torque-speed line at the supply voltage; the continuous curve bounds the RMS torque."""

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

    @property
    def curve_name(self) -> str:
        """What the curve is: ``pull-out`` (stepper), ``peak`` (servo), ``torque-speed`` (DC)."""
        return {MotorKind.STEPPER: "pull-out", MotorKind.SERVO: "peak", MotorKind.DC: "torque-speed"}[self]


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


@dataclass(frozen=True)
class MotorSpec:
    """What a motor can give at its shaft — its datasheet at one supply voltage: the figures the torque
    report (``p3dof size``) uses, and the URDF's motor joint ``<limit>`` and base mass.

    The default is the paper's 34HS59-5004D (NEMA 34, 1.8 deg, 5.0 A/phase) on a DM860T at 48 V,
    from the maker's datasheet and pull-out chart (:data:`SOURCE_34HS59`): holding torque 13.0 N m,
    rotor inertia 3600 g cm^2 = 3.6e-4 kg m^2, the chart's 13 points from 30 to 450 rpm
    (:data:`MOTOR_34HS59`). How a motor is mounted (steps, microsteps, gear, direction, zero) is
    :class:`p3dof.model.actuators.Actuator`; the library of datasheet motors is :func:`library`.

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
        kind: A :class:`MotorKind` (its value is accepted: ``"stepper"``, ``"servo"``, ``"dc"``).
        continuous_rpm, continuous_torque: A servo's or DC motor's continuous (rated) torque
            against speed (empty for a stepper): the RMS torque over a session must stay below it.
        rated_torque, peak_torque, rated_rpm: The sheet's figures (0: not stated).
        supply_v: The supply voltage the curve holds for [V] (0: not stated). driver: The driver
            the curve was measured with. source: The document and where it is.
        generic: True if the curve is the generic shape (:func:`_generic_pullout`), not a datasheet.
        mass: The motor's mass [kg] (the URDF's base link carries three; 0: not stated).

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
    kind: MotorKind = MotorKind.STEPPER
    continuous_rpm: tuple[float, ...] = ()
    continuous_torque: tuple[float, ...] = ()
    rated_torque: float = 0.0
    peak_torque: float = 0.0
    rated_rpm: float = 0.0
    supply_v: float = 48.0
    driver: str = "DM860T, 4.86 A"
    source: str = SOURCE_34HS59
    generic: bool = False
    mass: float = 5.4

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
            ("mass", 0.0, 1e4),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
                raise InvalidInputError(name, v, f"must be a number in [{lo:g}, {hi:g}]")
        try:
            object.__setattr__(self, "kind", MotorKind(self.kind))
        except ValueError:
            raise InvalidInputError(
                "kind", self.kind, f"must be one of {', '.join(k.value for k in MotorKind)}"
            ) from None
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
            "mass": 0.0,
        }
        base.update(changes)
        return cls(**base)

    @property
    def curve_name(self) -> str:
        """What the curve is: ``pull-out`` (stepper), ``peak`` (servo), ``torque-speed`` (DC)."""
        return self.kind.curve_name

    @property
    def top_rpm(self) -> float:
        """The last speed the curve covers [rev/min]."""
        return float(self.curve_rpm[-1])

    def pullout(self, rpm: ArrayLike) -> np.ndarray:
        """The torque limit [N m] at motor shaft speeds [rev/min] (sign ignored; the first value
        below the curve's first speed, 0 beyond its last: not extrapolated)."""
        return np.asarray(np.interp(np.abs(np.asarray(rpm, float)), self.curve_rpm, self.curve_torque, right=0.0))

    def beyond(self, rpm: ArrayLike) -> np.ndarray:
        """True where a speed [rev/min] lies beyond the datasheet curve's last point."""
        return np.asarray(np.abs(np.asarray(rpm, float)) > self.top_rpm * (1 + 1e-9))

    def continuous(self, rpm: ArrayLike) -> np.ndarray | None:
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


MOTOR_34HS59 = MotorSpec()
"""The paper's stepper motor, the 34HS59-5004D, on a DM860T at 48 V (the default everywhere)."""


@dataclass(frozen=True)
class Curve:
    """One torque curve of a library motor (motor shaft rpm -> N m) at a supply voltage."""

    supply_v: float
    driver: str
    rpm: tuple[float, ...]
    torque: tuple[float, ...]
    continuous_rpm: tuple[float, ...] = ()
    continuous_torque: tuple[float, ...] = ()


@dataclass(frozen=True)
class LibraryMotor:
    """A motor of the library: its datasheet as printed, with a curve per supply voltage (SI units,
    speeds in rpm as the sheets give them); :meth:`spec` is the :class:`MotorSpec` at one voltage.

    Attributes:
        name, kind, description, source, note: As in ``motors.toml``.
        holding_torque: [N m] (a servo: its rated torque, continuous at standstill).
        rated_torque, peak_torque: [N m] (0: not stated). rated_rpm, max_rpm: [rev/min] (0: not stated).
        rotor_inertia: [kg m^2].
        curves: One per supply voltage, lowest first.
        full_steps_per_rev: Full steps per revolution (a stepper; 0: not stated).
        same_as: The entry whose data this one shares (a twin), or "".
    """

    name: str
    kind: MotorKind
    description: str
    source: str
    holding_torque: float
    rotor_inertia: float
    curves: tuple[Curve, ...]
    rated_torque: float = 0.0
    peak_torque: float = 0.0
    rated_rpm: float = 0.0
    max_rpm: float = 0.0
    note: str = ""
    full_steps_per_rev: int = 0
    same_as: str = ""

    @property
    def voltages(self) -> tuple[float, ...]:
        return tuple(c.supply_v for c in self.curves)

    def curve(self, supply_v: float | None = None) -> Curve:
        """The curve at ``supply_v`` [V] (default: the lowest voltage the sheet gives).

        Raises:
            InvalidInputError: The sheet has no curve at that voltage (the ones it has are named).
        """
        if supply_v is None:
            return self.curves[0]
        for c in self.curves:
            if math.isclose(c.supply_v, supply_v, abs_tol=1e-6):
                return c
        have = ", ".join(f"{v:g} V" for v in self.voltages)
        raise InvalidInputError("supply_v", supply_v, f"{self.name}'s datasheet has curves at {have} only")

    def spec(self, supply_v: float | None = None, **changes: Any) -> MotorSpec:
        """The :class:`MotorSpec` of this motor at ``supply_v`` [V] (default: the lowest voltage its
        sheet gives); ``changes`` set other fields (``max_step_rate``, ``gearbox_efficiency``).

        Raises:
            InvalidInputError: The sheet has no curve at that voltage.
        """
        c = self.curve(supply_v)
        fields: dict[str, Any] = {
            "name": self.name,
            "kind": self.kind,
            "holding_torque": self.holding_torque,
            "curve_rpm": c.rpm,
            "curve_torque": c.torque,
            "continuous_rpm": c.continuous_rpm,
            "continuous_torque": c.continuous_torque,
            "rotor_inertia": self.rotor_inertia,
            "rated_torque": self.rated_torque,
            "peak_torque": self.peak_torque,
            "rated_rpm": self.rated_rpm,
            "supply_v": c.supply_v,
            "driver": c.driver,
            "source": self.source,
            "mass": 0.0,  # not in the library's sheets
        }
        fields.update(changes)
        return MotorSpec(**fields)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "description": self.description,
            "source": self.source,
            "note": self.note,
            "holding_torque_Nm": self.holding_torque,
            "rated_torque_Nm": self.rated_torque or None,
            "peak_torque_Nm": self.peak_torque or None,
            "rated_rpm": self.rated_rpm or None,
            "max_rpm": self.max_rpm or None,
            "rotor_inertia_kgm2": self.rotor_inertia,
            "curves": [
                {
                    "supply_v": c.supply_v,
                    "driver": c.driver,
                    "curve": "pull-out" if self.kind is MotorKind.STEPPER else "peak",
                    "rpm": list(c.rpm),
                    "Nm": list(c.torque),
                    **(
                        {"continuous_rpm": list(c.continuous_rpm), "continuous_Nm": list(c.continuous_torque)}
                        if c.continuous_rpm
                        else {}
                    ),
                }
                for c in self.curves
            ],
        }


def _floats(v: Any) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def library() -> dict[str, LibraryMotor]:
    """Every motor of ``p3dof/data/motors.toml`` by name (``same_as`` entries share their twin's data)."""
    text = resources.files("p3dof").joinpath("data/motors.toml").read_text()
    raw = tomllib.loads(text)["motor"]
    by_name = {m["name"]: m for m in raw}
    out: dict[str, LibraryMotor] = {}
    for m in raw:
        base = by_name[m["same_as"]] if "same_as" in m else m
        curves = tuple(
            sorted(
                (
                    Curve(
                        float(c["supply_v"]),
                        str(c.get("driver", "")),
                        _floats(c["rpm"]),
                        _floats(c["Nm"]),
                        _floats(c.get("continuous_rpm", ())),
                        _floats(c.get("continuous_Nm", ())),
                    )
                    for c in base["curve"]
                ),
                key=lambda c: c.supply_v,
            )
        )
        rated = float(base.get("rated_torque_Nm", 0.0))
        out[m["name"]] = LibraryMotor(
            name=m["name"],
            kind=MotorKind(base["kind"]),
            description=m.get("description", base.get("description", "")),
            source=base["source"],
            holding_torque=float(base.get("holding_torque_Nm", rated)),
            rotor_inertia=float(base["rotor_inertia_kgm2"]),
            curves=curves,
            rated_torque=rated,
            peak_torque=float(base.get("peak_torque_Nm", 0.0)),
            rated_rpm=float(base.get("rated_rpm", 0.0)),
            max_rpm=float(base.get("max_rpm", 0.0)),
            note=base.get("note", ""),
            full_steps_per_rev=int(base.get("full_steps_per_rev", 0)),
            same_as=m.get("same_as", ""),
        )
    return out


def get(name: str) -> LibraryMotor:
    """A library motor by name (case-insensitive).

    Raises:
        InvalidInputError: No such motor (the library's names are listed).
    """
    lib = library()
    for k, v in lib.items():
        if k.lower() == name.strip().lower():
            return v
    raise InvalidInputError("motor", name, f"not in the library; motors: {', '.join(lib)} (p3dof motors)")


def motor(name: str, supply_v: float | None = None, **changes: Any) -> MotorSpec:
    """The :class:`MotorSpec` of library motor ``name`` at ``supply_v`` [V] (default: the lowest
    voltage its sheet gives); ``changes`` set other fields (``max_step_rate``, ``gearbox_efficiency``).

    Raises:
        InvalidInputError: No such motor (field ``motor``), or no curve at that voltage (``supply_v``).
    """
    return get(name).spec(supply_v, **changes)


def _list(v: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def rig_table(name: str, supply_v: float | None = None, max_step_rate_hz: float = 1333.0) -> str:
    """The ``[motor]`` table of a rig file for library motor ``name`` at ``supply_v`` [V], with
    its source and the curve's conditions in comments (``p3dof rig init --motor``)."""
    m = get(name)
    c = m.curve(supply_v)
    what = "pull-out torque" if m.kind is MotorKind.STEPPER else "peak (intermittent) torque"
    lines = [
        "[motor]",
        f"# {m.name} from the p3dof motor library (`p3dof motors`): {m.description}.",
        f"# Source: {m.source}.",
        f"# The curve: {what} at {c.supply_v:g} V" + (f" on a {c.driver}" if c.driver else "") + "; beyond its",
        f"# last point ({c.rpm[-1]:g} rpm) p3dof counts no torque (it does not extrapolate the sheet).",
    ]
    if m.note:
        lines.append(f"# Note: {m.note}.")
    lines += [
        f'name = "{m.name}"',
        f'kind = "{m.kind}"',
        f"supply_v = {c.supply_v:g}",
        f'driver = "{c.driver}"',
        f'source = "{m.source}"',
        f"holding_torque_Nm = {m.holding_torque:g}",
    ]
    if m.rated_torque:
        lines.append(f"rated_torque_Nm = {m.rated_torque:g}")
    if m.peak_torque:
        lines.append(f"peak_torque_Nm = {m.peak_torque:g}")
    if m.rated_rpm:
        lines.append(f"rated_rpm = {m.rated_rpm:g}")
    lines += [f"pullout_rpm = {_list(c.rpm)}", f"pullout_Nm = {_list(c.torque)}"]
    if c.continuous_rpm:
        lines += [
            f"continuous_rpm = {_list(c.continuous_rpm)}   # the rated (continuous) torque: bounds the RMS",
            f"continuous_Nm = {_list(c.continuous_torque)}",
        ]
    lines += [
        f"rotor_inertia_kgm2 = {m.rotor_inertia:g}",
        "gearbox_efficiency = 0.9 # used only with gear_ratio != 1",
        f"max_step_rate_hz = {max_step_rate_hz:g}  # step pulses/s per motor the controller can issue",
    ]
    return "\n".join(lines) + "\n"
