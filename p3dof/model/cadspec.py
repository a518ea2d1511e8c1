"""Part settings for the generated CAD (the rig file's ``[cad]`` table), SI units.

The rig file's four numbers (R, r, l1, l2) fix the joint centres; these settings give the parts their
material: plate thicknesses, bores and bolts, the knee bearing, the rod and its ball joint, the
seat-mount holes and the motor (its flange bolt pattern and body, for the clearance check). Every
field is validated here, so :mod:`p3dof.model.rig` can list every problem of a ``[cad]`` table at once and
:mod:`p3dof.cad` (which needs CadQuery) never sees an impossible part.

Defaults: a NEMA 34 motor (86 x 150 mm body, the 34HS59-5004D of ``/work/shared/reference/motors.md``;
flange after NEMA ICS 16: 69.58 mm bolt square, 73.0 mm pilot boss, 14 mm shaft), a 6000-series knee
bearing (10 x 26 x 8 mm), M8 bolts, a 20 mm rod and a 25 mm ball joint on an M12 ball stud.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from p3dof.exceptions import InvalidInputError
from p3dof.model.values import m_to_mm, mm_to_m

__all__ = ["CAD_KEYS", "KNEE_FOLD", "CadSpec"]

KNEE_FOLD = math.radians(150.0)
"""The knee angle up to which the rod's fork clears the crank (Table I reaches about 135 deg at the
workspace edge) [rad]."""


@dataclass(frozen=True)
class CadSpec:
    """Dimensions of the generated parts [m] (the rig file gives them in mm, ``[cad]`` table).

    Attributes:
        base_thickness: Base plate thickness.
        base_margin: Base plate radius beyond the farthest motor-bracket corner.
        motor_axis_height: Motor axis (the world origin's height) above the base plate's underside.
        plate_thickness: Top plate thickness.
        plate_margin: Top plate radius beyond r.
        seat_offset: Top plate underside above the ball centres C_n (the ball stud's length to it).
        crank_thickness: Crank plate thickness.
        crank_width: Crank width (the diameter of its rounded ends).
        shaft_bore: Motor-end bore of the crank (the motor shaft).
        knee_bore: Knee-end bore of the crank (the knee bearing's outer diameter).
        knee_bolt: Knee bolt (the bearing's inner diameter; the rod fork's holes).
        rod_diameter: Rod (round bar) diameter.
        fork_cheek: Thickness of each cheek of the rod's knee fork.
        side_gap: Gap between the crank and each fork cheek (the bearing's shoulder washers).
        ball_diameter: Ball of the ball joint at C_n.
        ball_stud: Ball stud diameter (the top plate's seat holes).
        bolt: Mounting bolt holes (motor brackets to the base).
        seat_hole: Seat-mount holes in the top plate.
        seat_width: Seat-mount hole pattern across (y) the platform.
        seat_depth: Seat-mount hole pattern along (x) the platform.
        motor_flange: Motor flange (square side).
        motor_length: Motor body length behind the flange.
        motor_bolt_square: Motor flange bolt pattern (square side).
        motor_bolt: Motor flange bolt holes.
        motor_pilot: Motor pilot boss (the bracket's centre bore).
        bracket_thickness: Motor bracket plate thickness.
        flange_offset: Motor bracket flange face from the leg plane (along the motor axis).
    """

    base_thickness: float = 0.010
    base_margin: float = 0.015
    motor_axis_height: float = 0.120
    plate_thickness: float = 0.012
    plate_margin: float = 0.04
    seat_offset: float = 0.025
    crank_thickness: float = 0.015
    crank_width: float = 0.040
    shaft_bore: float = 0.014
    knee_bore: float = 0.026
    knee_bolt: float = 0.010
    rod_diameter: float = 0.020
    fork_cheek: float = 0.008
    side_gap: float = 0.002
    ball_diameter: float = 0.025
    ball_stud: float = 0.012
    bolt: float = 0.0085
    seat_hole: float = 0.0085
    seat_width: float = 0.300
    seat_depth: float = 0.250
    motor_flange: float = 0.086
    motor_length: float = 0.150
    motor_bolt_square: float = 0.06958
    motor_bolt: float = 0.0055
    motor_pilot: float = 0.073
    bracket_thickness: float = 0.010
    flange_offset: float = 0.030

    def __post_init__(self) -> None:
        for msg in self.problems():
            name, _, why = msg.partition(": ")
            raise InvalidInputError(name, getattr(self, name, None), why)

    def problems(self) -> list[str]:
        """``"field: why"`` for every invalid value (empty when valid): each a finite length in
        (0, 2 m], and the combinations a part needs (a bore smaller than its part, a bolt smaller
        than its bore, the fork clear of the crank, the motor behind the bracket)."""
        out: list[str] = []
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                out.append(f"{f.name}: must be a finite length [m], got {v!r}")
            elif not 0.0 < v <= 2.0:
                out.append(f"{f.name}: {v!r} m is outside (0, 2] m")
        if out:
            return out
        need = (
            (self.shaft_bore < self.crank_width * 0.8, "shaft_bore", "must be below 0.8 x crank_width"),
            (self.knee_bore < self.crank_width * 0.8, "knee_bore", "must be below 0.8 x crank_width"),
            (self.knee_bolt < self.knee_bore, "knee_bolt", "must be smaller than knee_bore (the bearing fits on it)"),
            (self.ball_stud < self.ball_diameter, "ball_stud", "must be smaller than ball_diameter"),
            (self.rod_diameter < self.crank_width * 2.5, "rod_diameter", "must be below 2.5 x crank_width"),
            (self.seat_offset > self.ball_diameter / 2, "seat_offset", "must exceed the ball's radius"),
            (self.motor_bolt_square < self.motor_flange, "motor_bolt_square", "must be smaller than motor_flange"),
            (
                self.motor_pilot < math.sqrt(2.0) * self.motor_bolt_square - self.motor_bolt,
                "motor_pilot",
                "must leave the motor's bolt holes (below sqrt(2) x motor_bolt_square - motor_bolt)",
            ),
            (
                self.flange_offset > self.crank_thickness / 2 + self.side_gap + self.fork_cheek,
                "flange_offset",
                "must clear the crank and the rod's fork (crank_thickness/2 + side_gap + fork_cheek)",
            ),
            (
                self.motor_axis_height > self.motor_flange / 2 + self.base_thickness,
                "motor_axis_height",
                "must be above half the motor flange plus the base plate",
            ),
        )
        out += [f"{name}: {why}" for ok, name, why in need if not ok]
        return out

    @property
    def fork_length(self) -> float:
        """From the knee B_n to the inner face of the rod fork's bridge [m]: far enough that the bridge
        (0.8 x crank_width high) clears the crank by 5 mm with the knee folded to
        :data:`KNEE_FOLD` (150 deg between the crank's extension and the rod)."""
        phi = math.pi - KNEE_FOLD
        return (self.crank_width / 2 + 0.005 + 0.4 * self.crank_width * math.cos(phi)) / math.sin(phi)

    def problems_with(self, geometry: Any) -> list[str]:
        """``"field: why"`` for parts these settings cannot make on ``geometry`` (a
        :class:`~p3dof.model.geometry.PlatformGeometry`): the crank's bores must leave a 3 mm web within
        l1, the rod's fork, bar and ball housing must fit within l2, the plate must hold its seats."""
        out: list[str] = []
        web = (self.shaft_bore + self.knee_bore) / 2 + 0.003
        if geometry.l1 <= web:
            out.append(f"knee_bore: the crank's bores leave no 3 mm web within l1 = {geometry.l1 * 1e3:g} mm")
        if geometry.l2 <= self.fork_length + 0.014 + 0.75 * self.ball_diameter + 0.005:  # fork, bridge, housing
            out.append(f"crank_width: the rod's fork and ball housing do not fit within l2 = {geometry.l2 * 1e3:g} mm")
        if max(self.seat_depth, self.seat_width) / 2 >= geometry.r + self.plate_margin - self.seat_hole:
            out.append("seat_width: the seat-mount holes fall outside the top plate (r + plate_margin)")
        return out

    @classmethod
    def from_mm(cls, values: dict[str, float]) -> CadSpec:
        """Build from ``{"<field>_mm": value}`` (the rig file's keys)."""
        return cls(**{k.removesuffix("_mm"): mm_to_m(v) for k, v in values.items()})

    def as_mm(self) -> dict[str, float]:
        """The settings as the rig file writes them (``<field>_mm``, mm)."""
        return {f"{f.name}_mm": m_to_mm(getattr(self, f.name)) for f in fields(self)}

    def as_dict(self) -> dict[str, Any]:
        """The settings in SI units."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


CAD_KEYS = tuple(f"{f.name}_mm" for f in fields(CadSpec))
"""The keys of the rig file's ``[cad]`` table (all in mm)."""
