"""The motor library: datasheet motors for ``[motor]`` (``p3dof motors``, ``p3dof rig init --motor``).

The entries live in ``p3dof/data/motors.toml``, each with its source (the document and where it
is) and one torque curve per supply voltage (and driver): a stepper's pull-out torque, a servo's
peak (intermittent) torque with its continuous (rated) torque beside it. Only numbers from a
maker's document are in it; the file's head lists what was looked for and not found.

:func:`motor` gives the :class:`~p3dof.model.actuators.MotorSpec` of an entry at a supply voltage;
:func:`rig_table` the ``[motor]`` table of a rig file with the source in a comment.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from p3dof.exceptions import InvalidInputError
from p3dof.model.actuators import MotorSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Curve", "LibraryMotor", "get", "library", "motor", "rig_table"]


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
    """A motor of the library (SI units, speeds in rpm as the sheets give them).

    Attributes:
        name, kind, description, source, note: As in ``motors.toml``.
        holding_torque: [N m] (a servo: its rated torque, continuous at standstill).
        rated_torque, peak_torque: [N m] (0: not stated). rated_rpm, max_rpm: [rev/min] (0: not stated).
        rotor_inertia: [kg m^2].
        curves: One per supply voltage, lowest first.
    """

    name: str
    kind: str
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
    extra: dict[str, Any] = field(default_factory=dict)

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
        raise InvalidInputError("--supply-v", supply_v, f"{self.name}'s datasheet has curves at {have} only")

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
                    "curve": "pull-out" if self.kind == "stepper" else "peak",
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
            kind=base["kind"],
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
    raise InvalidInputError("--motor", name, f"not in the library; motors: {', '.join(lib)} (p3dof motors)")


def motor(name: str, supply_v: float | None = None, **changes: Any) -> MotorSpec:
    """The :class:`MotorSpec` of library motor ``name`` at ``supply_v`` [V] (default: the lowest
    voltage its sheet gives); ``changes`` set other fields (``max_step_rate``, ``gearbox_efficiency``)."""
    m = get(name)
    c = m.curve(supply_v)
    spec: dict[str, Any] = {
        "name": m.name,
        "kind": m.kind,
        "holding_torque": m.holding_torque,
        "curve_rpm": c.rpm,
        "curve_torque": c.torque,
        "continuous_rpm": c.continuous_rpm,
        "continuous_torque": c.continuous_torque,
        "rotor_inertia": m.rotor_inertia,
        "rated_torque": m.rated_torque,
        "peak_torque": m.peak_torque,
        "rated_rpm": m.rated_rpm,
        "supply_v": c.supply_v,
        "driver": c.driver,
        "source": m.source,
    }
    spec.update(changes)
    return MotorSpec(**spec)


def _list(v: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def rig_table(name: str, supply_v: float | None = None, max_step_rate_hz: float = 1333.0) -> str:
    """The ``[motor]`` table of a rig file for library motor ``name`` at ``supply_v`` [V], with
    its source and the curve's conditions in comments (``p3dof rig init --motor``)."""
    m = get(name)
    c = m.curve(supply_v)
    what = "pull-out torque" if m.kind == "stepper" else "peak (intermittent) torque"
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
