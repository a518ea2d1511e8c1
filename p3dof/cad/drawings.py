"""Drawings of the flat parts: DXF for laser / water-jet cutting or drilling by hand, and a PNG sheet.

A DXF is cut from the solid itself: the part is sectioned at its mid-plane (OCCT), the section's
edges go into the drawing through CadQuery's ``DxfDocument`` (ezdxf underneath) on layer
``OUTLINE``, and ezdxf adds on layer ``DIMENSIONS`` an ordinate dimension pair (x, y from the
part's origin) for every hole centre, a diameter dimension per hole size, the key distance (l1 for
the crank; R and r as radius dimensions to the motor-axis pilots and the ball-stud seats), and a hole
table (MTEXT). Units: millimetres (``$INSUNITS`` = mm). The drawing plane is the part's x-y plane
(the crank: its x-z plane, turned flat).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.cad.parts import FLAT_PARTS, Part, Parts

__all__ = ["flat_section", "sheet", "write_dxf"]


def flat_section(part: Part) -> Any:
    """The part's mid-plane section as a face in the drawing plane (z = 0) [mm]."""
    import cadquery as cq

    shape = part.shape
    if part.name == "crank":
        shape = shape.rotate(cq.Vector(0, 0, 0), cq.Vector(1, 0, 0), -90)  # x-z plane -> x-y plane
    bb = shape.BoundingBox()
    zc = (bb.zmin + bb.zmax) / 2
    sec: Any = cq.Workplane("XY").add(shape).section(zc).val()
    return sec.translate(cq.Vector(0, 0, -zc))


def write_dxf(part: Part, path: str | Path) -> Path:
    """Write ``part``'s drawing (outline from the solid, dimensioned hole centres) to ``path``."""
    from cadquery.occ_impl.exporters.dxf import DxfDocument

    dxf = DxfDocument(setup=True, metadata={"p3dof": f"{part.name} ({part.material})"})
    dxf.add_layer("OUTLINE", color=7)
    dxf.add_layer("DIMENSIONS", color=1)
    dxf.add_layer("NOTES", color=3)
    dxf.add_shape(flat_section(part), "OUTLINE")
    msp = dxf.msp
    attrs = {"layer": "DIMENSIONS"}
    ext = _extent(part)
    off = 0.12 * ext + 15.0
    for h in part.holes:
        if h.x == 0.0 and h.y == 0.0:
            continue
        # ordinate dimensions from the origin (x: leader downwards, y: leader to the left)
        msp.add_ordinate_x_dim(feature_location=(h.x, h.y), offset=(0.0, -(ext + off) - h.y), dxfattribs=attrs).render()
        msp.add_ordinate_y_dim(feature_location=(h.x, h.y), offset=(-(ext + off) - h.x, 0.0), dxfattribs=attrs).render()
    done: set[float] = set()
    for h in part.holes:
        if round(h.diameter, 6) in done:
            continue
        done.add(round(h.diameter, 6))
        msp.add_diameter_dim(
            center=(h.x, h.y), radius=h.diameter / 2, angle=45.0, dimstyle="EZ_RADIUS", dxfattribs=attrs
        ).render()
    if part.name == "crank":
        (a, b) = part.holes[0], part.holes[1]
        msp.add_linear_dim(
            base=(0.0, -part.outline[2] / 2 - off / 2), p1=(a.x, a.y), p2=(b.x, b.y), dxfattribs=attrs
        ).render()
    else:
        seen = set()
        for h in part.holes:
            rad = math.hypot(h.x, h.y)
            key = h.purpose.split(" ")[0]
            if rad > 0 and ("radius" in h.purpose) and key not in seen:
                seen.add(key)
                msp.add_radius_dim(
                    center=(0.0, 0.0), radius=rad, angle=math.degrees(math.atan2(h.y, h.x)), dxfattribs=attrs
                ).render()
    lines = [
        f"{part.name}: {part.material}, {part.count} off; origin = part frame; units mm",
        "hole  x  y  dia  purpose",
    ]
    for i, h in enumerate(part.holes, start=1):
        lines.append(f"H{i}  {h.x:.3f}  {h.y:.3f}  {h.diameter:.2f}  {h.purpose}")
    msp.add_mtext("\\P".join(lines), dxfattribs={"layer": "NOTES", "char_height": 0.012 * ext + 2.0}).set_location(
        (ext + off, ext, 0.0)
    )
    out = Path(path)
    dxf.document.saveas(out)
    return out


def _extent(part: Part) -> float:
    kind = part.outline[0]
    return float(part.outline[1]) if kind == "circle" else float(part.outline[1] + part.outline[2])


# ---------------------------------------------------------------------------------- the sheet
def _edges_xy(face: Any, n: int = 96) -> list[np.ndarray]:
    out = []
    for e in face.Edges():
        pts = np.array([e.positionAt(t).toTuple() for t in np.linspace(0.0, 1.0, n)])
        out.append(pts[:, :2])
    return out


def sheet(parts: Parts, path: str | Path, title: str) -> Path:
    """A PNG sheet: the flat parts drawn from their sections with the key dimensions, a side view of
    crank and rod at home, and the part settings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g, s = parts.geometry, parts.spec
    fig = plt.figure(figsize=(16, 10.5), constrained_layout=True)
    gs = fig.add_gridspec(2, 3, height_ratios=[1.25, 1])
    fig.suptitle(title, fontsize=13)
    panels = {"base_plate": gs[0, 0], "plate": gs[0, 1], "crank": gs[1, 0]}
    for name in FLAT_PARTS:
        part = parts[name]
        ax = fig.add_subplot(panels[name])
        for pts in _edges_xy(flat_section(part)):
            ax.plot(pts[:, 0], pts[:, 1], color="k", lw=0.9)
        for h in part.holes:
            ax.plot(h.x, h.y, "+", color="tab:red", ms=6)
        if name == "crank":
            ax.annotate(
                "", xy=(-g.l1 * 1e3, -32), xytext=(0, -32), arrowprops={"arrowstyle": "<->", "color": "tab:blue"}
            )
            ax.text(-g.l1 * 500, -30, f"l1 = {g.l1 * 1e3:.2f}", ha="center", va="bottom", color="tab:blue")
            ax.text(0, 24, f"shaft {s.shaft_bore * 1e3:g}", ha="center", fontsize=8)
            ax.text(-g.l1 * 1e3, 24, f"bearing {s.knee_bore * 1e3:g}", ha="center", fontsize=8)
            ax.set_ylim(-60, 50)
            ax.set_title(f"crank x3 ({part.material}); centres l1 apart", fontsize=10)
        else:
            key = "A" if name == "base_plate" else "C"
            rad = g.R if name == "base_plate" else g.r
            for h in part.holes:
                if "radius" in h.purpose:
                    ax.plot([0, h.x], [0, h.y], color="tab:blue", lw=0.8, ls="--")
            h1 = next(h for h in part.holes if "radius" in h.purpose)
            ax.text(
                h1.x / 2, h1.y / 2 + 8, f"{'R' if key == 'A' else 'r'} = {rad * 1e3:.2f}", color="tab:blue", ha="center"
            )
            ax.text(0, -part.outline[1] * 0.93, f"outer radius {part.outline[1]:.1f}", ha="center", fontsize=8)
            label = (
                "base plate (motor-axis pilots at R, 0/120/240 deg)" if key == "A" else "top plate (ball seats at r)"
            )
            ax.set_title(f"{label}; {part.material}", fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]" if name != "crank" else "z [mm]")
        ax.grid(alpha=0.25)
    # side view of one leg at home: crank and rod with their joint centres
    ax = fig.add_subplot(gs[1, 1])
    A = np.array([g.R, 0.0]) * 1e3
    B = A - np.array([g.l1 * 1e3, 0.0])
    C = np.array([g.r * 1e3, g.home_height * 1e3])
    ax.plot([A[0], B[0]], [A[1], B[1]], color="0.4", lw=6, solid_capstyle="round", label="crank")
    ax.plot([B[0], C[0]], [B[1], C[1]], color="0.75", lw=4, solid_capstyle="round", label="rod")
    for p, lab in ((A, "A_n"), (B, "B_n"), (C, "C_n")):
        ax.plot(*p, "o", color="tab:red")
        ax.text(p[0] + 6, p[1] + 4, lab)
    ax.text((B[0] + C[0]) / 2 + 8, (B[1] + C[1]) / 2, f"l2 = {g.l2 * 1e3:.2f}", color="tab:blue")
    ax.text((A[0] + B[0]) / 2, -16, f"l1 = {g.l1 * 1e3:.2f}", color="tab:blue", ha="center")
    top = (g.home_height + s.seat_offset) * 1e3
    ax.fill_between([C[0] - 80, C[0] + 40], top, top + s.plate_thickness * 1e3, color="tab:blue", alpha=0.3)
    ax.text(C[0] - 80, top + s.plate_thickness * 1e3 + 4, "top plate", fontsize=8)
    zb = -s.motor_axis_height * 1e3
    ax.fill_between([A[0] - 150, A[0] + 60], zb, zb + s.base_thickness * 1e3, color="0.5", alpha=0.4)
    ax.text(A[0] - 150, zb + s.base_thickness * 1e3 + 4, "base plate", fontsize=8)
    ax.set_aspect("equal")
    ax.set_title(f"leg at home (radial section): home height {g.home_height * 1e3:.2f}", fontsize=10)
    ax.set_xlabel("radius [mm]")
    ax.set_ylabel("z [mm]")
    ax.grid(alpha=0.25)
    # settings table
    ax = fig.add_subplot(gs[:, 2])
    ax.axis("off")
    rows = [("R", g.R), ("r", g.r), ("l1", g.l1), ("l2", g.l2)]
    text = "geometry [mm]\n" + "\n".join(f"  {k:<4} {v * 1e3:9.2f}" for k, v in rows)
    text += "\n\n[cad] part settings [mm]\n" + "\n".join(f"  {k:<22} {v:8.2f}" for k, v in s.as_mm().items())
    text += "\n\nparts\n" + "\n".join(f"  {p.name:<11} x{p.count}  {p.material}" for p in parts)
    ax.text(0.0, 1.0, text, va="top", ha="left", family="monospace", fontsize=8.5, transform=ax.transAxes)
    out = Path(path)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
