"""URDF generated from a :class:`~p3dof.model.geometry.PlatformGeometry`.

The mechanism is a closed chain; URDF is a tree, so it is opened (see ``robot_description/README.md``):

    base_link ─ motor{n} ─ crank{n} ─ knee{n} ─ rod{n} ─ rod{n}_tip          (n = 1, 2, 3)
    rod1 ─ ball1_z ─ ball1_z_link ─ ball1_y ─ ball1_y_link ─ ball1_x ─ ball1_link ─ plate
    plate ─ plate_c1, plate_c2, plate_c3, plate_center, seat

Rods 2 and 3 are closed onto the plate by point constraints between ``rod{n}_tip`` and
``plate_c{n}``, declared by robot-level URDF+ style elements::

    <constraint name="loop2" type="position">
      <predecessor link="rod2_tip"/>
      <successor link="plate_c2"/>
    </constraint>

which stock parsers ignore and :mod:`p3dof.engines.constraints` reads. All lengths in metres.

Joint frames: the motor joint sits at A_n with rpy (0, 0, azimuth_n): its x axis points radially
outwards, y along the leg-plane normal, z up. Motor and knee joints turn about +y, so the crank
(along -x of its frame) rises for a positive angle and the joint angles equal the paper's theta_n1,
theta_n2 exactly. The ball joint origin is rotated so that all three ball angles are 0 at home.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.exceptions import DescriptionError
from p3dof.files import DATA_DIR
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.limits import DEFAULT_RATE
from p3dof.model.motorlib import MOTOR_34HS59, MotorSpec

__all__ = [
    "BALL_JOINTS",
    "BALL_Q",
    "JOINT_NAMES",
    "KNEE_JOINTS",
    "KNEE_Q",
    "MESH_DIR",
    "MOTOR_JOINTS",
    "MOTOR_Q",
    "PASSIVE_JOINTS",
    "PASSIVE_Q",
    "SEAT_HEIGHT",
    "URDF_PATH",
    "LinkMaterials",
    "generate_urdf",
    "read_stl",
    "shipped_meshes",
    "strip_mesh_visuals",
]

# ------------------------------------------------------------------ the one joint table
MOTOR_JOINTS = ("motor1", "motor2", "motor3")
"""Actuated joints (theta_n1), motor n at azimuth (n - 1) * 120 deg."""
KNEE_JOINTS = ("knee1", "knee2", "knee3")
"""Passive knees (theta_n2)."""
BALL_JOINTS = ("ball1_z", "ball1_y", "ball1_x")
"""The ball joint at C_1 as three revolute joints (Z-Y-X)."""
PASSIVE_JOINTS = KNEE_JOINTS + BALL_JOINTS
JOINT_NAMES = ("motor1", "knee1", "ball1_z", "ball1_y", "ball1_x", "motor2", "knee2", "motor3", "knee3")
"""Order of the joint vector q in both engines and the solvers (depth-first over the URDF tree)."""


def _indices(names: tuple[str, ...]) -> np.ndarray:
    a = np.array([JOINT_NAMES.index(j) for j in names], dtype=np.intp)
    a.setflags(write=False)
    return a


MOTOR_Q = _indices(MOTOR_JOINTS)
"""Indices of the motors in q (read-only index array)."""
KNEE_Q = _indices(KNEE_JOINTS)
BALL_Q = _indices(BALL_JOINTS)
PASSIVE_Q = _indices(PASSIVE_JOINTS)

URDF_PATH = DATA_DIR / "p3dof.urdf"
"""The Table I URDF as installed with the package (``robot_description/p3dof.urdf`` is the same file)."""

MESH_SCALE_DEFAULT = 1e-3
"""The generated meshes are in millimetres."""

MESH_DIR = DATA_DIR / "meshes"
"""The generated parts as visual meshes (``<link>.stl`` in mm, in each link's frame; ``p3dof cad``
made them from the Table I rig with the default ``[cad]`` settings; ``meshes.json`` says so)."""


def shipped_meshes(geometry: PlatformGeometry | None = None) -> dict[str, Path] | None:
    """The shipped link meshes (``base_link``, ``crank``, ``rod``, ``plate`` -> STL path [mm]) when
    they were generated for ``geometry`` (default Table I), else None (draw primitives instead)."""
    import json

    g = geometry if geometry is not None else TABLE_I
    try:
        made = json.loads((MESH_DIR / "meshes.json").read_text())
    except (OSError, ValueError):
        return None
    if any(made.get("geometry", {}).get(k) != getattr(g, k) for k in ("R", "r", "l1", "l2")):
        return None
    paths = {name: MESH_DIR / f"{name}.stl" for name in made.get("links", [])}
    return paths if paths and all(p.is_file() for p in paths.values()) else None


def read_stl(path: str | Path, scale: float = MESH_SCALE_DEFAULT) -> tuple[np.ndarray, np.ndarray]:
    """A binary STL's triangles: vertices (3M, 3) times ``scale`` (default mm -> m) and faces (M, 3)
    indexing them (each triangle its own three vertices).

    Raises:
        DescriptionError: Not a binary STL (too short, or the triangle count does not match the size).
    """
    data = Path(path).read_bytes()
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    if n < 0 or len(data) < 84 + 50 * n:
        raise DescriptionError(f"{path}: not a binary STL", None)
    rec = np.frombuffer(data[84 : 84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    vertices = rec["v"].reshape(-1, 3).astype(float) * scale
    return vertices, np.arange(3 * n, dtype=np.int64).reshape(n, 3)


SEAT_HEIGHT = 0.10
"""Height of the ``seat`` frame (seat pan) above the plate centre [m]."""


@dataclass(frozen=True)
class LinkMaterials:
    """Densities [kg/m^3] and payload for the inertial values."""

    steel: float = 7850.0
    aluminium: float = 2700.0
    seat_mass: float = 15.0
    driver_mass: float = 80.0
    base_mass: float = 40.0
    payload_com_height: float = 0.30
    """Height of the seat + driver centre of mass above the seat pan [m]."""


def _fmt(v: float) -> str:
    # shortest repr that round-trips exactly, so the URDF carries the geometry to the last bit
    v = float(v)
    if v == 0.0:
        return "0"
    s = repr(v)
    return s[:-2] if s.endswith(".0") else s


def _vec(*v: float) -> str:
    return " ".join(_fmt(x) for x in v)


def _origin(parent: ET.Element, xyz: Sequence[float] = (0.0, 0.0, 0.0), rpy: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(*xyz), rpy=_vec(*rpy))


def _box_inertia(m: float, a: float, b: float, c: float) -> tuple[float, float, float]:
    return (m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0, m * (a * a + b * b) / 12.0)


def _inertial(link: ET.Element, mass: float, com: Sequence[float], diag: Sequence[float]) -> None:
    inr = ET.SubElement(link, "inertial")
    _origin(inr, com)
    ET.SubElement(inr, "mass", value=_fmt(mass))
    ET.SubElement(inr, "inertia", ixx=_fmt(diag[0]), iyy=_fmt(diag[1]), izz=_fmt(diag[2]), ixy="0", ixz="0", iyz="0")


def _shape(
    link: ET.Element,
    kind: str,
    geom: dict[str, Any],
    xyz: Sequence[float] = (0, 0, 0),
    rpy: Sequence[float] = (0, 0, 0),
    material: str | None = None,
    visual: bool = True,
) -> None:
    for tag in ("visual", "collision") if visual else ("collision",):
        el = ET.SubElement(link, tag)
        _origin(el, xyz, rpy)
        g = ET.SubElement(el, "geometry")
        attrs: dict[str, str] = {k: (_vec(*v) if isinstance(v, tuple) else _fmt(v)) for k, v in geom.items()}
        ET.SubElement(g, kind, attrs)
        if tag == "visual" and material:
            ET.SubElement(el, "material", name=material)


MESH_SCALE = MESH_SCALE_DEFAULT


def _mesh_visual(link: ET.Element, mesh: str, material: str) -> None:
    """The link's visual: the generated part ``meshes/<mesh>.stl`` (relative to the URDF file)."""
    el = ET.SubElement(link, "visual")
    _origin(el)
    g = ET.SubElement(el, "geometry")
    ET.SubElement(g, "mesh", filename=f"meshes/{mesh}.stl", scale=_vec(MESH_SCALE, MESH_SCALE, MESH_SCALE))
    ET.SubElement(el, "material", name=material)


def strip_mesh_visuals(urdf_text: str) -> str:
    """The URDF without its mesh visuals (for an engine that would try to load the files)."""
    if "<mesh " not in urdf_text:
        return urdf_text
    root = ET.fromstring(urdf_text)
    for link in root.findall("link"):
        for v in link.findall("visual"):
            if v.find("geometry/mesh") is not None:
                link.remove(v)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _joint(
    robot: ET.Element,
    name: str,
    jtype: str,
    parent: str,
    child: str,
    xyz: Sequence[float] = (0, 0, 0),
    rpy: Sequence[float] = (0, 0, 0),
    axis: Sequence[float] | None = None,
    limit: dict[str, float] | None = None,
) -> ET.Element:
    j = ET.SubElement(robot, "joint", name=name, type=jtype)
    _origin(j, xyz, rpy)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    if axis is not None:
        ET.SubElement(j, "axis", xyz=_vec(*axis))
    if limit is not None:
        ET.SubElement(j, "limit", {k: _fmt(v) for k, v in limit.items()})
    return j


def generate_urdf(
    geometry: PlatformGeometry | None = None,
    *,
    motor: MotorSpec = MOTOR_34HS59,
    materials: LinkMaterials | None = None,
    name: str = "p3dof",
    seat_height: float = SEAT_HEIGHT,
    meshes: bool | None = None,
) -> str:
    """Build the URDF text of the platform.

    The visuals of ``base_link``, the cranks, the rods and the plate are the parts ``p3dof cad``
    generates (``meshes/<link>.stl`` next to the URDF file, in mm, scale 0.001) when the shipped
    meshes fit the geometry (:func:`shipped_meshes`), otherwise boxes and cylinders; collision shapes
    are always the simple ones.

    Args:
        geometry: Platform geometry (default Table I).
        motor: The motor's datasheet: its holding torque is the motor joints' ``<limit>`` effort, its
            mass (three motors) part of the base link's; the velocity is :data:`~p3dof.model.limits.DEFAULT_RATE`.
        materials: Densities and payload masses for the inertial values.
        name: Robot name.
        seat_height: Height of the ``seat`` frame above the plate centre [m].
        meshes: Mesh visuals (None: when the shipped meshes fit the geometry).

    Returns:
        The URDF as a string (deterministic: the same input gives the same bytes).
    """
    g = geometry if geometry is not None else TABLE_I
    mat = materials if materials is not None else LinkMaterials()
    mesh = shipped_meshes(g) is not None if meshes is None else meshes
    robot = ET.Element("robot", name=name)
    robot.append(ET.Comment(" Generated by p3dof.model.description.generate_urdf; do not edit by hand. "))
    robot.append(
        ET.Comment(
            f" Geometry [m]: R={_fmt(g.R)} r={_fmt(g.r)} l1={_fmt(g.l1)} l2={_fmt(g.l2)} "
            f"motor_limit={_fmt(g.motor_limit)} rad "
        )
    )
    mj = ET.SubElement(robot, "mujoco")
    # boundmass/boundinertia: MuJoCo needs a non-zero mass on moving bodies; the massless gimbal links
    # of the ball joint get 1e-6 kg there only (Pinocchio reads them massless).
    ET.SubElement(
        mj,
        "compiler",
        fusestatic="false",
        discardvisual="false",
        inertiafromgeom="false",
        boundmass="1e-6",
        boundinertia="1e-10",
    )
    for mname, rgba in (
        ("steel", "0.6 0.6 0.65 1"),
        ("aluminium", "0.8 0.8 0.82 1"),
        ("motor", "0.15 0.15 0.15 1"),
        ("plate", "0.25 0.35 0.55 1"),
        ("seat", "0.1 0.1 0.1 1"),
        ("joint", "0.9 0.5 0.1 1"),
    ):
        m = ET.SubElement(robot, "material", name=mname)
        ET.SubElement(m, "color", rgba=rgba)

    # ------------------------------------------------------------------ base and motors
    motor_height = 0.12  # motor axis above the floor [m]
    base = ET.SubElement(robot, "link", name="base_link")
    _inertial(base, mat.base_mass + 3 * motor.mass, (0, 0, -motor_height), _box_inertia(mat.base_mass, 0.7, 0.7, 0.02))
    if mesh:
        _mesh_visual(base, "base_link", "steel")
    _shape(
        base,
        "cylinder",
        {"radius": g.R + 0.08, "length": 0.02},
        xyz=(0, 0, -motor_height + 0.01),
        material="steel",
        visual=not mesh,
    )
    motor_size = 0.086  # NEMA 34 flange
    for az in g.azimuths:
        ca, sa = math.cos(az), math.sin(az)
        # motor body behind the crank along the leg-plane normal, pedestal down to the base
        _shape(
            base,
            "box",
            {"size": (motor_size, 0.16, motor_size)},
            xyz=(g.R * ca - 0.11 * sa, g.R * sa + 0.11 * ca, 0),
            rpy=(0, 0, az),
            material="motor",
            visual=not mesh,
        )
        _shape(
            base,
            "box",
            {"size": (0.06, 0.06, motor_height - motor_size / 2)},
            xyz=(g.R * ca - 0.11 * sa, g.R * sa + 0.11 * ca, -(motor_height + motor_size / 2) / 2),
            rpy=(0, 0, az),
            material="steel",
            visual=not mesh,
        )

    # ------------------------------------------------------------------------- legs
    crank_w, crank_t = 0.04, 0.015
    rod_radius = 0.012
    crank_mass = mat.steel * g.l1 * crank_w * crank_t
    rod_mass = mat.aluminium * math.pi * rod_radius**2 * g.l2
    lim = g.motor_limit
    for n, az in enumerate(g.azimuths, start=1):
        A = (g.R * math.cos(az), g.R * math.sin(az), 0.0)
        crank = ET.SubElement(robot, "link", name=f"crank{n}")
        _inertial(crank, crank_mass, (-g.l1 / 2, 0, 0), _box_inertia(crank_mass, g.l1, crank_t, crank_w))
        if mesh:
            _mesh_visual(crank, "crank", "steel")
        _shape(
            crank, "box", {"size": (g.l1, crank_t, crank_w)}, xyz=(-g.l1 / 2, 0, 0), material="steel", visual=not mesh
        )
        _shape(
            crank,
            "cylinder",
            {"radius": 0.02, "length": 0.03},
            rpy=(math.pi / 2, 0, 0),
            material="joint",
            visual=not mesh,
        )
        _joint(
            robot,
            f"motor{n}",
            "revolute",
            "base_link",
            f"crank{n}",
            xyz=A,
            rpy=(0, 0, az),
            axis=(0, 1, 0),
            limit={"lower": -lim, "upper": lim, "velocity": DEFAULT_RATE, "effort": motor.holding_torque},
        )
        rod = ET.SubElement(robot, "link", name=f"rod{n}")
        _inertial(rod, rod_mass, (-g.l2 / 2, 0, 0), _box_inertia(rod_mass, g.l2, 2 * rod_radius, 2 * rod_radius))
        if mesh:
            _mesh_visual(rod, "rod", "aluminium")
        _shape(
            rod,
            "cylinder",
            {"radius": rod_radius, "length": g.l2},
            xyz=(-g.l2 / 2, 0, 0),
            rpy=(0, math.pi / 2, 0),
            material="aluminium",
            visual=not mesh,
        )
        _shape(
            rod,
            "cylinder",
            {"radius": 0.016, "length": 0.03},
            rpy=(math.pi / 2, 0, 0),
            material="joint",
            visual=not mesh,
        )
        # Passive knee: the home branch has the knee angle in (0, pi).
        _joint(
            robot,
            f"knee{n}",
            "revolute",
            f"crank{n}",
            f"rod{n}",
            xyz=(-g.l1, 0, 0),
            axis=(0, 1, 0),
            limit={"lower": 0.0, "upper": math.pi, "velocity": 100.0, "effort": 0.0},
        )
        tip = ET.SubElement(robot, "link", name=f"rod{n}_tip")
        _shape(tip, "sphere", {"radius": 0.02}, material="joint")
        _joint(robot, f"rod{n}_tip_joint", "fixed", f"rod{n}", f"rod{n}_tip", xyz=(-g.l2, 0, 0))

    # -------------------------------------------------- ball joint on rod 1 and the plate
    home_elev = g.home_knee_angle  # rod elevation at home (motor at 0)
    ball_limit = {"lower": -math.pi / 2, "upper": math.pi / 2, "velocity": 100.0, "effort": 0.0}
    parent = "rod1"
    for k, (axis_name, axis) in enumerate((("z", (0, 0, 1)), ("y", (0, 1, 0)), ("x", (1, 0, 0)))):
        child = f"ball1_{axis_name}_link" if k < 2 else "ball1_link"
        ET.SubElement(robot, "link", name=child)  # massless gimbal link
        _joint(
            robot,
            f"ball1_{axis_name}",
            "revolute",
            parent,
            child,
            xyz=(-g.l2, 0, 0) if k == 0 else (0, 0, 0),
            rpy=(0, -home_elev, 0) if k == 0 else (0, 0, 0),
            axis=axis,
            limit=ball_limit,
        )
        parent = child
    plate_radius = g.r + 0.04
    plate_t = 0.012
    plate_mass = mat.aluminium * math.pi * plate_radius**2 * plate_t
    plate = ET.SubElement(robot, "link", name="plate")
    _inertial(
        plate,
        plate_mass,
        (0, 0, plate_t / 2),
        (
            plate_mass * (3 * plate_radius**2 + plate_t**2) / 12,
            plate_mass * (3 * plate_radius**2 + plate_t**2) / 12,
            plate_mass * plate_radius**2 / 2,
        ),
    )
    if mesh:
        _mesh_visual(plate, "plate", "plate")
    _shape(
        plate,
        "cylinder",
        {"radius": plate_radius, "length": plate_t},
        xyz=(0, 0, plate_t / 2),
        material="plate",
        visual=not mesh,
    )
    _joint(robot, "plate_mount", "fixed", "ball1_link", "plate", xyz=(-g.r, 0, 0))
    for n, c in enumerate(g.plate_points(), start=1):
        cl = ET.SubElement(robot, "link", name=f"plate_c{n}")
        _shape(cl, "sphere", {"radius": 0.022}, material="joint")
        _joint(robot, f"plate_c{n}_joint", "fixed", "plate", f"plate_c{n}", xyz=tuple(c))
    ET.SubElement(robot, "link", name="plate_center")
    _joint(robot, "plate_center_joint", "fixed", "plate", "plate_center")
    seat = ET.SubElement(robot, "link", name="seat")
    payload = mat.seat_mass + mat.driver_mass
    # seat + driver: centre of mass payload_com_height (0.30 m) above the seat pan
    _inertial(seat, payload, (0, 0, mat.payload_com_height), _box_inertia(payload, 0.5, 0.5, 0.9))
    _shape(seat, "box", {"size": (0.45, 0.45, 0.06)}, xyz=(0, 0, 0.03), material="seat")
    _shape(seat, "box", {"size": (0.06, 0.45, 0.55)}, xyz=(-0.21, 0, 0.30), rpy=(0, -0.2, 0), material="seat")
    _joint(robot, "seat_joint", "fixed", "plate", "seat", xyz=(0, 0, seat_height))

    # ------------------------------------------------------------- loop closures (URDF+)
    for n in (2, 3):
        c = ET.SubElement(robot, "constraint", name=f"loop{n}", type="position")
        ET.SubElement(c, "predecessor", link=f"rod{n}_tip")
        ET.SubElement(c, "successor", link=f"plate_c{n}")

    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
