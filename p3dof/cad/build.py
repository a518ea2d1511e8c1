"""``p3dof cad``: every file a builder needs, and the CAD check, from one rig.

Layout of the output folder::

    parts/<part>.step, parts/<part>.stl     one of each part, in its own frame (mm)
    assembly/home.step                      the rig assembled by CadQuery's solver at home
    assembly/<reference pose>.step          ... and at each reference pose
    drawings/<flat part>.dxf                base plate, crank, top plate (hole centres dimensioned)
    sheet.png                               the parts with their key dimensions
    cad.json                                the report: files, CAD check, clearances
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.cad import require
from p3dof.exceptions import P3dofError
from p3dof.model.cadspec import CadSpec
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.kinematics import Platform

__all__ = ["CHECK_TOLERANCE_M", "LINK_MESHES", "CadReport", "build", "write_assembly", "write_link_meshes"]

LINK_MESHES = ("base_link", "crank", "rod", "plate")
"""The visual meshes of the URDF's links (``<link>.stl``, mm, in the link's frame); the shipped ones
(``p3dof/data/meshes/``) are the Table I rig with the default part settings."""

CHECK_TOLERANCE_M = 1e-6
"""The CAD check passes when the CAD-solved plate is within this of p3dof's FK at every pose [m]."""

_COLORS = {
    "base_plate": (0.55, 0.55, 0.6),
    "bracket": (0.6, 0.6, 0.65),
    "motor": (0.15, 0.15, 0.15),
    "crank": (0.6, 0.6, 0.65),
    "rod": (0.8, 0.8, 0.82),
    "plate": (0.25, 0.35, 0.55),
    "ball_stud": (0.9, 0.5, 0.1),
}


@dataclass
class CadReport:
    """What ``p3dof cad`` wrote and found (figures in mm and degrees, labelled)."""

    rig: str
    geometry_mm: dict[str, float]
    spec_mm: dict[str, float]
    files: dict[str, list[str]] = field(default_factory=dict)
    checks: list[Any] = field(default_factory=list)  # PoseCheck
    clearances: list[Any] = field(default_factory=list)  # Clearance
    skipped_poses: list[str] = field(default_factory=list)

    @property
    def worst_position_mm(self) -> float:
        return max((c.d_position_mm for c in self.checks), default=math.nan)

    @property
    def worst_angle_deg(self) -> float:
        return max((c.d_angle_deg for c in self.checks), default=math.nan)

    @property
    def check_passed(self) -> bool:
        return bool(self.checks) and self.worst_position_mm <= CHECK_TOLERANCE_M * 1e3

    def min_clearance(self) -> Any:
        return min(self.clearances, key=lambda c: c.clearance_mm) if self.clearances else None

    def pair_minima(self) -> list[dict[str, Any]]:
        """Per pair of parts: the smallest clearance over the poses and where."""
        best: dict[tuple[str, str], Any] = {}
        for c in self.clearances:
            k = (c.a, c.b)
            if k not in best or c.clearance_mm < best[k].clearance_mm:
                best[k] = c
        rows = sorted(best.values(), key=lambda c: c.clearance_mm)
        return [{"a": c.a, "b": c.b, "min_clearance_mm": c.clearance_mm, "pose": c.pose} for c in rows]

    def as_dict(self) -> dict[str, Any]:
        mc = self.min_clearance()
        return {
            "rig": self.rig,
            "geometry_mm": self.geometry_mm,
            "cad_mm": self.spec_mm,
            "files": self.files,
            "cad_check": {
                "method": "CadQuery assembly constraint solver (mates only, initial guess: home) vs p3dof FK",
                "tolerance_m": CHECK_TOLERANCE_M,
                "passed": self.check_passed,
                "worst_position_mm": self.worst_position_mm,
                "worst_angle_deg": self.worst_angle_deg,
                "poses": [c.as_dict() for c in self.checks],
            },
            "clearance": {
                "min_clearance_mm": None if mc is None else mc.clearance_mm,
                "min_pair": None if mc is None else [mc.a, mc.b, mc.pose],
                "interferences": [c.as_dict() for c in self.clearances if c.clearance_mm <= 0.0],
                "pairs": self.pair_minima(),
                "per_pose": [c.as_dict() for c in self.clearances],
                "skipped_poses": self.skipped_poses,
            },
        }


def _assembly(parts: Any, locs: dict[str, np.ndarray], name: str) -> Any:
    import cadquery as cq

    from p3dof.cad.assembly import leg_matrix, matrix_location

    assy = cq.Assembly(name=name)

    def add(part: str, inst: str, T: np.ndarray) -> None:
        assy.add(parts[part].shape, name=inst, loc=matrix_location(T), color=cq.Color(*_COLORS[part]))

    add("base_plate", "base_plate", np.eye(4))
    P = locs["plate"]
    for n in range(3):
        L = leg_matrix(parts, n)
        add("bracket", f"bracket{n + 1}", L)
        add("motor", f"motor{n + 1}", L)
        add("crank", f"crank{n + 1}", locs[f"crank{n + 1}"])
        add("rod", f"rod{n + 1}", locs[f"rod{n + 1}"])
        S = P.copy()
        S[:3, 3] = P[:3, :3] @ (parts.geometry.plate_points()[n] * 1e3) + P[:3, 3]
        add("ball_stud", f"ball_stud{n + 1}", S)
    add("plate", "plate", P)
    return assy


def write_assembly(parts: Any, locs: dict[str, np.ndarray], path: str | Path, name: str = "rig") -> Path:
    """The whole rig placed by ``locs`` (part name -> 4x4 [mm]) as one STEP file."""
    out = Path(path)
    _assembly(parts, locs, name).export(str(out))
    return out


def write_link_meshes(parts: Any, folder: str | Path, tolerance: float = 0.4, angular: float = 0.6) -> list[Path]:
    """One binary STL per URDF link (:data:`LINK_MESHES`) in the link's frame [mm]: the base with its
    brackets and motors, a crank, a rod, the plate with its ball studs. Coarse (``tolerance`` [mm],
    ``angular`` [rad]) so the files stay small: they are for viewing."""
    import cadquery as cq

    from p3dof.cad.assembly import leg_matrix
    from p3dof.cad.parts import located

    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    base = [parts["base_plate"].shape]
    for n in range(3):
        L = leg_matrix(parts, n)
        base += [located(parts["bracket"].shape, L), located(parts["motor"].shape, L)]
    plate = [parts["plate"].shape]
    for c in parts.geometry.plate_points() * 1e3:
        T = np.eye(4)
        T[:3, 3] = c
        plate.append(located(parts["ball_stud"].shape, T))
    shapes = {
        "base_link": cq.Compound.makeCompound(base),
        "crank": parts["crank"].shape,
        "rod": parts["rod"].shape,
        "plate": cq.Compound.makeCompound(plate),
    }
    import json

    manifest = {
        "made_by": "p3dof.cad.build.write_link_meshes (CadQuery, OCCT)",
        "units": "mm, each link's frame",
        "geometry": {k: getattr(parts.geometry, k) for k in ("R", "r", "l1", "l2")},
        "cad_mm": parts.spec.as_mm(),
        "links": list(LINK_MESHES),
    }
    (d / "meshes.json").write_text(json.dumps(manifest, indent=1) + "\n")
    out = [d / "meshes.json"]
    for name in LINK_MESHES:
        path = d / f"{name}.stl"
        cq.exporters.export(
            shapes[name], str(path), tolerance=tolerance, angularTolerance=angular, opt={"ascii": False}
        )
        out.append(path)
    return out


def build(
    geometry: PlatformGeometry,
    spec: CadSpec | None,
    out: str | Path,
    *,
    rig_name: str = "rig",
    refs: list[Any] | None = None,
    clearance: bool = True,
    progress: Callable[[str], None] | None = None,
) -> CadReport:
    """Generate, draw, assemble and check the rig; write everything under ``out``.

    Args:
        geometry: The rig's geometry.
        spec: Part settings (default :class:`CadSpec`).
        out: Output folder (created; must be writable).
        rig_name: For titles and the report.
        refs: Reference poses (default: the shipped ones for Table I, else MuJoCo-assembled ones for
            this geometry, :func:`p3dof.engines.reference.generate`).
        clearance: Also run the clearance check (reference poses and the workspace edge).
        progress: Called with a line of text at each stage.
    """
    require()
    import cadquery as cq

    from p3dof.cad.assembly import clearances, compare, edge_poses, fk_locations, home_locations, solve_pose
    from p3dof.cad.drawings import sheet, write_dxf
    from p3dof.cad.parts import FLAT_PARTS, build_parts
    from p3dof.engines import reference
    from p3dof.model.geometry import TABLE_I
    from p3dof.outputs import check_output_dir

    say = progress or (lambda m: None)
    s = spec if spec is not None else CadSpec()
    root = check_output_dir(out)
    dirs = {k: root / k for k in ("parts", "assembly", "drawings")}
    for d in dirs.values():
        d.mkdir(parents=True, exist_ok=True)
    platform = Platform(geometry)
    say("generating parts")
    parts = build_parts(geometry, s)
    rep = CadReport(
        rig_name,
        {k: geometry.as_dict()[k] * 1e3 for k in ("R", "r", "l1", "l2")},
        s.as_mm(),
        {"step": [], "stl": [], "assembly_step": [], "dxf": [], "png": [], "json": []},
    )
    for p in parts:
        step, stl = dirs["parts"] / f"{p.name}.step", dirs["parts"] / f"{p.name}.stl"
        cq.exporters.export(p.shape, str(step))
        cq.exporters.export(p.shape, str(stl), tolerance=0.05, angularTolerance=0.2)
        rep.files["step"].append(str(step))
        rep.files["stl"].append(str(stl))
    say("drawings")
    for name in FLAT_PARTS:
        rep.files["dxf"].append(str(write_dxf(parts[name], dirs["drawings"] / f"{name}.dxf")))
    rep.files["png"].append(
        str(
            sheet(
                parts, root / "sheet.png", f"p3dof parts for {rig_name} (dimensions in mm; drawings in drawings/*.dxf)"
            )
        )
    )
    if refs is None:
        refs = reference.load() if geometry == TABLE_I else reference.generate(geometry)
    poses = [("home", np.zeros(3))] + [(r.name, r.motor_angles) for r in refs if r.name != "home"]
    start = home_locations(parts)
    solved_locs: dict[str, dict[str, np.ndarray]] = {}
    for name, m in poses:
        say(f"CAD check: {name}")
        solved = solve_pose(parts, m, start=start)
        rep.checks.append(compare(name, solved, platform))
        solved_locs[name] = solved.locations
        path = write_assembly(parts, solved.locations, dirs["assembly"] / f"{name}.step", name)
        rep.files["assembly_step"].append(str(path))
    if clearance:
        for name, m in poses + edge_poses(platform):
            try:
                fk = platform.forward(m)
            except P3dofError:  # the FK cannot assemble these motor angles (beyond the workspace)
                rep.skipped_poses.append(name)
                continue
            locs = solved_locs.get(name) or fk_locations(parts, fk.motor_angles, fk.knee_angles, fk.pose)
            say(f"clearance: {name}")
            rep.clearances += clearances(parts, name, locs)
    js = root / "cad.json"
    rep.files["json"].append(str(js))
    js.write_text(json.dumps(rep.as_dict(), indent=2))
    return rep
