"""Parametric parts of the rig (CadQuery), in millimetres, each in its URDF link's frame.

Frames (``docs/conventions.md``; the same as :mod:`p3dof.model.description`'s links, so the meshes drop
into the URDF unchanged):

* ``base`` — the world frame O (centre of the base at motor-axis height, x towards motor 1, z up).
  The base plate lies ``motor_axis_height`` below O. Per motor n, the *leg frame* is O turned by the
  azimuth about z and moved to A_n: x radially out, y along the motor axis (the leg-plane normal),
  z up. Brackets and motors are built in the leg frame.
* ``crank`` — origin A_n, the arm along -x to the knee B_n at (-l1, 0, 0), joint axes along y.
* ``rod`` — origin B_n, along -x to the ball centre C_n at (-l2, 0, 0), knee axis along y.
* ``plate`` — the plate frame P: origin at the centre of the C_n triangle, C_n at radius r in z = 0,
  x towards C_1. The plate's underside is ``seat_offset`` above the ball centres; a ball stud joins
  each ball to its seat hole.

Each :class:`Part` keeps its joint datums (points, axes) in its frame: the mates of
:mod:`p3dof.cad.assembly` use them, and the tests measure the solids' holes back against them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from p3dof.cad import require
from p3dof.exceptions import InvalidInputError
from p3dof.model.cadspec import CadSpec
from p3dof.model.geometry import PlatformGeometry

__all__ = ["FLAT_PARTS", "Hole", "Part", "Parts", "build_parts", "leg_location"]

FLAT_PARTS = ("base_plate", "crank", "plate")
"""The parts cut from plate (DXF drawings): the base plate, the crank profile, the top plate."""


def _cq() -> Any:
    require()
    import cadquery as cq

    return cq


@dataclass(frozen=True)
class Hole:
    """A through hole of a flat part: centre in the part's drawing plane [mm], diameter [mm], purpose."""

    x: float
    y: float
    diameter: float
    purpose: str


@dataclass
class Part:
    """One generated part.

    Attributes:
        name: Part name (``crank``, ``rod``, ...; one part serves all three legs).
        shape: The solid (a CadQuery ``Shape``) in the part's frame [mm].
        count: How many the rig needs.
        points: Joint datums, name -> point in the part's frame [mm].
        axes: Joint axes, name -> unit direction in the part's frame.
        holes: For a flat part: its holes in the drawing plane [mm] (the DXF's hole table).
        outline: For a flat part: how to draw its outline (``("circle", radius)`` or
            ``("slot", length, width)``) in the drawing plane [mm].
        material: Material note for the sheet.
        thickness: For a flat part: its plate thickness [mm].
        bodies: Named sub-solids for the clearance check (the whole shape if empty).
    """

    name: str
    shape: Any
    count: int = 1
    points: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    axes: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    holes: list[Hole] = field(default_factory=list)
    outline: tuple[Any, ...] = ()
    material: str = ""
    thickness: float = 0.0
    bodies: dict[str, Any] = field(default_factory=dict)


@dataclass
class Parts:
    """The rig's parts and the numbers they were made from (SI)."""

    geometry: PlatformGeometry
    spec: CadSpec
    by_name: dict[str, Part]

    def __getitem__(self, name: str) -> Part:
        return self.by_name[name]

    def __iter__(self) -> Any:
        return iter(self.by_name.values())


def _mm(v: float) -> float:
    return float(v) * 1e3


def leg_location(geometry: PlatformGeometry, n: int) -> Any:
    """The leg frame of motor ``n`` (0-based) as a CadQuery ``Location`` [mm]: at A_n, turned by
    the azimuth about z."""
    cq = _cq()
    az = geometry.azimuths[n]
    A = geometry.motor_points()[n] * 1e3
    return cq.Location(cq.Vector(*A.tolist()), cq.Vector(0, 0, 1), math.degrees(az))


def _bracket_layout(g: PlatformGeometry, s: CadSpec) -> dict[str, float]:
    """Sizes of the motor bracket in the leg frame [mm]."""
    W = _mm(s.motor_flange) + 24.0
    f = _mm(s.flange_offset)
    t = _mm(s.bracket_thickness)
    z0 = -_mm(s.motor_axis_height) + _mm(s.base_thickness)  # base plate top
    foot = min(_mm(s.motor_length), 90.0)
    return {"W": W, "f": f, "t": t, "z0": z0, "foot": foot, "top": W / 2}


def _foot_holes(g: PlatformGeometry, s: CadSpec) -> list[tuple[float, float]]:
    """Bracket foot bolt holes in the leg frame (x, y) [mm]."""
    b = _bracket_layout(g, s)
    xs = (-b["W"] / 2 + 12.0, b["W"] / 2 - 12.0)
    ys = (b["f"] + b["t"] + 15.0, b["f"] + b["foot"] - 12.0)
    return [(x, y) for y in ys for x in xs]


def _plate_with_holes(cq: Any, radius: float, t: float, z0: float, holes: list[Hole]) -> Any:
    wp = cq.Workplane("XY").workplane(offset=z0).circle(radius).extrude(t)
    for h in holes:
        cut = cq.Workplane("XY").workplane(offset=z0 - 1).center(h.x, h.y).circle(h.diameter / 2).extrude(t + 2)
        wp = wp.cut(cut)
    return wp.val()


def base_plate(g: PlatformGeometry, s: CadSpec) -> Part:
    """The base plate: a disc reaching ``base_margin`` past the farthest bracket corner with, per
    motor, a pilot hole under the motor axis (at radius R, azimuth 0/120/240 deg) and the bracket's
    four bolt holes; a centre hole at O."""
    cq = _cq()
    t = _mm(s.base_thickness)
    z0 = -_mm(s.motor_axis_height)
    holes = [Hole(0.0, 0.0, _mm(s.bolt), "centre")]
    for n, az in enumerate(g.azimuths):
        c, sn = math.cos(az), math.sin(az)
        A = g.motor_points()[n] * 1e3
        holes.append(Hole(float(A[0]), float(A[1]), 4.0, f"motor {n + 1} axis (pilot, radius R)"))
        for x, y in _foot_holes(g, s):
            X, Y = A[0] + c * x - sn * y, A[1] + sn * x + c * y
            holes.append(Hole(float(X), float(Y), _mm(s.bolt), f"motor {n + 1} bracket"))
    b = _bracket_layout(g, s)
    radius = math.hypot(_mm(g.R) + b["W"] / 2, b["f"] + b["foot"]) + _mm(s.base_margin)
    shape = _plate_with_holes(cq, radius, t, z0, holes)
    return Part(
        "base_plate",
        shape,
        holes=holes,
        outline=("circle", radius),
        material=f"steel or aluminium plate {t:g} mm",
        thickness=t,
        points={f"A{n + 1}": tuple((g.motor_points()[n] * 1e3).tolist()) for n in range(3)},
    )


def bracket(g: PlatformGeometry, s: CadSpec) -> Part:
    """A motor bracket (an angle: a vertical flange with the motor's pilot bore and bolt square, a
    foot bolted to the base plate), in the leg frame: the flange face ``flange_offset`` from the leg
    plane along the motor axis."""
    cq = _cq()
    b = _bracket_layout(g, s)
    W, f, t, z0 = b["W"], b["f"], b["t"], b["z0"]
    h = b["top"] - z0
    flange = cq.Workplane("XY").box(W, t, h, centered=(True, False, False)).translate((0, f, z0))
    foot = cq.Workplane("XY").box(W, b["foot"], t, centered=(True, False, False)).translate((0, f, z0))
    body = flange.union(foot)
    a = _mm(s.motor_bolt_square) / 2
    cut = cq.Workplane("XZ").workplane(offset=-f - t - 1).circle(_mm(s.motor_pilot) / 2).extrude(-(t + 2))
    body = body.cut(cut)
    for x, z in ((a, a), (-a, a), (a, -a), (-a, -a)):
        c2 = (
            cq.Workplane("XZ").workplane(offset=-f - t - 1).center(x, z).circle(_mm(s.motor_bolt) / 2).extrude(-(t + 2))
        )
        body = body.cut(c2)
    for x, y in _foot_holes(g, s):
        c3 = cq.Workplane("XY").workplane(offset=z0 - 1).center(x, y).circle(_mm(s.bolt) / 2).extrude(t + 2)
        body = body.cut(c3)
    return Part("bracket", body.val(), count=3, material=f"steel angle {t:g} mm", thickness=t)


def motor(g: PlatformGeometry, s: CadSpec) -> Part:
    """The motor as a body for the clearance check: the square body behind the bracket and the shaft
    through the crank, in the leg frame."""
    cq = _cq()
    b = _bracket_layout(g, s)
    F = _mm(s.motor_flange)
    y0 = b["f"] + b["t"]
    body = cq.Workplane("XY").box(F, _mm(s.motor_length), F, centered=(True, False, True)).translate((0, y0, 0))
    yc = _mm(s.crank_thickness) / 2
    shaft = cq.Workplane("XZ").workplane(offset=yc).circle(_mm(s.shaft_bore) / 2).extrude(-(y0 + yc))
    shape = body.union(shaft).val()
    return Part("motor", shape, count=3, material="NEMA 34 stepper (bought)", bodies={"body": body.val()})


def crank(g: PlatformGeometry, s: CadSpec) -> Part:
    """A crank: a slotted link of width ``crank_width``, joint centres l1 apart (A_n at the origin,
    B_n at (-l1, 0, 0)), the shaft bore at A_n and the knee bearing bore at B_n; thickness
    ``crank_thickness`` about the leg plane (y = 0)."""
    cq = _cq()
    L, w, t = _mm(g.l1), _mm(s.crank_width), _mm(s.crank_thickness)
    prof = cq.Workplane("XZ").center(-L / 2, 0).slot2D(L + w, w, 0).extrude(t / 2, both=True)
    prof = prof.cut(cq.Workplane("XZ").circle(_mm(s.shaft_bore) / 2).extrude(t, both=True))
    prof = prof.cut(cq.Workplane("XZ").center(-L, 0).circle(_mm(s.knee_bore) / 2).extrude(t, both=True))
    holes = [
        Hole(0.0, 0.0, _mm(s.shaft_bore), "motor shaft (A_n)"),
        Hole(-L, 0.0, _mm(s.knee_bore), "knee bearing (B_n)"),
    ]
    return Part(
        "crank",
        prof.val(),
        count=3,
        points={"motor": (0.0, 0.0, 0.0), "knee": (-L, 0.0, 0.0)},
        axes={"axis": (0.0, 1.0, 0.0), "arm": (-1.0, 0.0, 0.0)},
        holes=holes,
        outline=("slot", L, w),
        material=f"steel plate {t:g} mm",
        thickness=t,
    )


def rod(g: PlatformGeometry, s: CadSpec) -> Part:
    """A rod: a knee fork straddling the crank (two cheeks with the knee bolt hole at B_n, the
    origin; the bridge joining them :attr:`~p3dof.model.cadspec.CadSpec.fork_length` from B_n), a round
    bar, and the ball-joint housing around C_n at (-l2, 0, 0) (open along the rod's axis for the
    ball stud)."""
    cq = _cq()
    L = _mm(g.l2)
    w = _mm(s.crank_width)
    yin = _mm(s.crank_thickness) / 2 + _mm(s.side_gap)
    ch = _mm(s.fork_cheek)
    bridge = 14.0
    reach = _mm(s.fork_length) - w / 2 + 2.0  # the cheeks' length: the bridge clears the folded crank
    cheeks = None
    for y0 in (yin, -yin - ch):  # a cheek from y0 to y0 + ch (the XZ workplane's normal is -y)
        c = cq.Workplane("XZ").workplane(offset=-(y0 + ch)).center(-reach / 2, 0).slot2D(reach + w, w, 0).extrude(ch)
        cheeks = c if cheeks is None else cheeks.union(c)
    assert cheeks is not None
    yout = yin + ch
    br = cq.Workplane("XY").box(bridge, 2 * yout, w * 0.8).translate((-(reach + w / 2) - bridge / 2 + 2.0, 0, 0))
    fork = cheeks.union(br)
    fork = fork.cut(cq.Workplane("XZ").circle(_mm(s.knee_bolt) / 2).extrude(yout + 1, both=True))
    x0 = reach + w / 2 + bridge - 4.0
    Dh = 1.5 * _mm(s.ball_diameter)
    x1 = L - 0.8 * Dh / 2
    shank = cq.Workplane("YZ").workplane(offset=-x1).circle(_mm(s.rod_diameter) / 2).extrude(x1 - x0)
    housing = cq.Workplane("XY").sphere(Dh / 2).translate((-L, 0, 0))
    opening = cq.Workplane("YZ").workplane(offset=-L - Dh).circle(0.75 * _mm(s.ball_stud)).extrude(Dh)
    housing = housing.cut(opening)
    shape = fork.union(shank).union(housing).val()
    return Part(
        "rod",
        shape,
        count=3,
        points={"knee": (0.0, 0.0, 0.0), "ball": (-L, 0.0, 0.0)},
        axes={"axis": (0.0, 1.0, 0.0)},
        material=f"steel bar {_mm(s.rod_diameter):g} mm, fork cheeks {ch:g} mm",
        bodies={"beyond_knee": br.union(shank).union(housing).val()},  # without the cheeks that hug the crank
    )


def plate(g: PlatformGeometry, s: CadSpec) -> Part:
    """The top plate: a disc of radius r + plate_margin, ``seat_offset`` above the ball centres, with
    the three ball-stud seat holes at radius r (azimuth 0/120/240 deg), the four seat-mount holes
    (seat_depth x seat_width) and a centre hole."""
    cq = _cq()
    t, z0 = _mm(s.plate_thickness), _mm(s.seat_offset)
    holes = [Hole(0.0, 0.0, _mm(s.bolt), "centre")]
    for n, c in enumerate(g.plate_points() * 1e3):
        holes.append(Hole(float(c[0]), float(c[1]), _mm(s.ball_stud), f"ball stud {n + 1} (C_{n + 1}, radius r)"))
    dx, dy = _mm(s.seat_depth) / 2, _mm(s.seat_width) / 2
    for x, y in ((dx, dy), (-dx, dy), (-dx, -dy), (dx, -dy)):
        holes.append(Hole(x, y, _mm(s.seat_hole), "seat mount"))
    radius = _mm(g.r + s.plate_margin)
    shape = _plate_with_holes(cq, radius, t, z0, holes)
    return Part(
        "plate",
        shape,
        holes=holes,
        outline=("circle", radius),
        material=f"aluminium plate {t:g} mm",
        thickness=t,
        points={f"C{n + 1}": tuple(c.tolist()) for n, c in enumerate(g.plate_points() * 1e3)},
    )


def ball_stud(g: PlatformGeometry, s: CadSpec) -> Part:
    """A ball stud: the ball (centre at the origin, C_n) and its stud up through the plate's seat hole
    with a nut on top."""
    cq = _cq()
    z1 = _mm(s.seat_offset + s.plate_thickness) + 8.0
    ball = cq.Workplane("XY").sphere(_mm(s.ball_diameter) / 2)
    stud = cq.Workplane("XY").circle(_mm(s.ball_stud) / 2).extrude(z1)
    nut = (
        cq.Workplane("XY")
        .workplane(offset=_mm(s.seat_offset + s.plate_thickness))
        .polygon(6, 1.9 * _mm(s.ball_stud))
        .extrude(0.8 * _mm(s.ball_stud))
    )
    return Part(
        "ball_stud",
        ball.union(stud).union(nut).val(),
        count=3,
        points={"ball": (0.0, 0.0, 0.0)},
        material=f"ball joint {_mm(s.ball_diameter):g} mm on an M{_mm(s.ball_stud):g} stud (bought)",
    )


def build_parts(geometry: PlatformGeometry, spec: CadSpec | None = None) -> Parts:
    """Every part of the rig (CadQuery solids, mm), keyed by name.

    Raises:
        InvalidInputError: The settings cannot make a part on this geometry
            (:meth:`~p3dof.model.cadspec.CadSpec.problems_with`).
    """
    s = spec if spec is not None else CadSpec()
    bad = s.problems_with(geometry)
    if bad:
        name, _, why = bad[0].partition(": ")
        raise InvalidInputError(name, getattr(s, name), why)
    parts = [base_plate(geometry, s), bracket(geometry, s), motor(geometry, s), crank(geometry, s)]
    parts += [rod(geometry, s), plate(geometry, s), ball_stud(geometry, s)]
    return Parts(geometry, s, {p.name: p for p in parts})


def located(shape: Any, T: np.ndarray) -> Any:
    """``shape`` moved by the homogeneous transform ``T`` (4x4, translation in mm)."""
    cq = _cq()
    from OCP.gp import gp_Trsf

    tr = gp_Trsf()
    tr.SetValues(*[float(v) for v in T[:3, :].reshape(-1)])
    return shape.moved(cq.Location(tr))
