"""The CAD (``p3dof[cad]``): parts measured back from their exported files, the CAD check
(CadQuery's assembly solver vs p3dof's FK at every reference pose), DXF holes, STEP re-import,
clearances, the ``[cad]`` rig table and the message without CadQuery.

OCCT is slow: the rig is generated and assembled once per session (``built``)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from p3dof.engines import reference
from p3dof.exceptions import InvalidInputError
from p3dof.model.cadspec import CAD_KEYS, CadSpec
from p3dof.model.geometry import TABLE_I
from p3dof.model.rig import Rig, RigError, template

try:
    import cadquery as cq
    import ezdxf
except ImportError:  # pragma: no cover
    cq = None
    ezdxf = None

needs_cad = pytest.mark.skipif(cq is None or ezdxf is None, reason="CadQuery / ezdxf not installed (p3dof[cad])")


@pytest.fixture(scope="session")
def parts():
    if cq is None:
        pytest.skip("CadQuery not installed (p3dof[cad])")
    from p3dof.cad.parts import build_parts

    return build_parts(TABLE_I)


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    if cq is None or ezdxf is None:
        pytest.skip("CadQuery / ezdxf not installed (p3dof[cad])")
    from p3dof.cad.build import build

    out = tmp_path_factory.mktemp("cad")
    # the report's CAD check, the STEP/STL/DXF files and the sheet; the clearance check has its own test
    rep = build(TABLE_I, None, out, rig_name="Table I", clearance=False)
    return out, rep


# ------------------------------------------------------------------ measuring the exported geometry
def _faces(shape, kind):
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Cylinder, GeomAbs_Sphere

    want = {"cylinder": GeomAbs_Cylinder, "sphere": GeomAbs_Sphere}[kind]
    out = []
    for f in shape.Faces():
        s = BRepAdaptor_Surface(f.wrapped)
        if s.GetType() != want:
            continue
        g = s.Cylinder() if kind == "cylinder" else s.Sphere()
        loc = g.Position().Location() if kind == "cylinder" else g.Location()
        ax = g.Position().Direction() if kind == "cylinder" else None
        out.append(
            (
                g.Radius(),
                np.array([loc.X(), loc.Y(), loc.Z()]),
                None if ax is None else np.array([ax.X(), ax.Y(), ax.Z()]),
            )
        )
    return out


def _step(out: Path, name: str):
    return cq.importers.importStep(str(out / "parts" / f"{name}.step")).val()


def _axis_point(c, d, plane_normal):
    """The point where a hole's axis (point c, direction d) crosses the part's mid-plane through 0."""
    n = np.asarray(plane_normal, float)
    t = -float(np.dot(c, n)) / float(np.dot(d, n))
    return c + t * d


def test_crank_hole_centres_are_l1_apart(built):
    out, _ = built
    s = CadSpec()
    holes = {}
    for rad, c, d in _faces(_step(out, "crank"), "cylinder"):
        for name, dia in (("shaft", s.shaft_bore), ("knee", s.knee_bore)):
            if abs(rad - dia * 500) < 1e-6:
                holes[name] = _axis_point(c, d, (0, 1, 0))
    assert set(holes) == {"shaft", "knee"}
    assert np.linalg.norm(holes["shaft"] - holes["knee"]) == pytest.approx(TABLE_I.l1 * 1e3, abs=1e-6)
    np.testing.assert_allclose(holes["shaft"], 0.0, atol=1e-9)


def test_rod_knee_hole_to_ball_centre_is_l2(built):
    out, _ = built
    rod = _step(out, "rod")
    knee = [
        _axis_point(c, d, (0, 1, 0)) for r, c, d in _faces(rod, "cylinder") if abs(r - CadSpec().knee_bolt * 500) < 1e-6
    ]
    balls = [c for r, c, _ in _faces(rod, "sphere")]
    assert knee and len(balls) == 1
    for k in knee:
        assert np.linalg.norm(balls[0] - k) == pytest.approx(TABLE_I.l2 * 1e3, abs=1e-6)


@pytest.mark.parametrize(("part", "diameter", "radius"), [("base_plate", 4.0, TABLE_I.R), ("plate", 12.0, TABLE_I.r)])
def test_mount_and_seat_holes_sit_on_R_and_r_at_0_120_240(built, part, diameter, radius):
    out, _ = built
    centres = sorted(
        (c[:2] for r, c, _ in _faces(_step(out, part), "cylinder") if abs(r - diameter / 2) < 1e-6),
        key=lambda p: math.atan2(p[1], p[0]) % (2 * math.pi),
    )
    assert len(centres) == 3
    for p, az in zip(centres, (0.0, 120.0, 240.0)):
        assert math.hypot(*p) == pytest.approx(radius * 1e3, abs=1e-6)
        assert math.degrees(math.atan2(p[1], p[0])) % 360 == pytest.approx(az, abs=1e-7)


# --------------------------------------------------------------------------------- the CAD check
def test_cad_assembly_matches_the_fk_at_every_reference_pose(built):
    _, rep = built
    names = [c.name for c in rep.checks]
    assert names == [r.name for r in reference.load()]
    for c in rep.checks:
        print(f"{c.name:<26} |dp| {c.d_position_mm:.2e} mm  angle {c.d_angle_deg:.2e} deg  ({c.iterations} iterations)")
        assert c.d_position_mm <= 1e-3, c  # 1e-6 m
        assert c.d_angle_deg <= 1e-6, c
        assert c.d_ball_mm <= 1e-3, c
    assert rep.check_passed


def test_cad_assembly_matches_mujocos_reference_poses_too(parts):
    from p3dof.cad.assembly import home_locations, solve_pose

    ref = {r.name: r for r in reference.load()}["max_roll"]
    solved = solve_pose(parts, ref.motor_angles, start=home_locations(parts))
    assert np.linalg.norm(solved.pose.position - ref.pose.position) < 1e-6
    np.testing.assert_allclose(
        [solved.pose.roll, solved.pose.pitch, solved.pose.yaw], [ref.pose.roll, ref.pose.pitch, ref.pose.yaw], atol=1e-6
    )


def test_clearance_at_the_edge(parts):
    from p3dof.cad.assembly import clearances, fk_locations
    from p3dof.model.kinematics import Platform

    pl = Platform()
    fk = pl.forward(np.full(3, -TABLE_I.motor_limit))
    rows = clearances(parts, "all_-45deg", fk_locations(parts, fk.motor_angles, fk.knee_angles, fk.pose))
    pairs = {(c.a, c.b) for c in rows}
    assert ("rod1", "rod2") in pairs and ("rod1", "crank1") in pairs and ("crank1", "plate") in pairs
    assert all(c.clearance_mm > 0.0 for c in rows), [c for c in rows if c.clearance_mm <= 0]
    exact = [c for c in rows if not c.lower_bound]
    assert min(c.clearance_mm for c in exact) < 20.0  # something is close: the rods to the plate's rim


# ------------------------------------------------------------------------------------ the files
def test_dxf_files_have_the_holes_and_their_dimensions(built):
    out, _ = built
    g, s = TABLE_I, CadSpec()
    doc = ezdxf.readfile(out / "drawings" / "crank.dxf")
    circles = sorted(
        (round(e.dxf.center.x, 6), round(e.dxf.center.y, 6), round(2 * e.dxf.radius, 6))
        for e in doc.modelspace().query("CIRCLE")
    )
    assert circles == [(-g.l1 * 1e3, 0.0, s.knee_bore * 1e3), (0.0, 0.0, s.shaft_bore * 1e3)]
    dims = doc.modelspace().query("DIMENSION")
    assert any(abs(_measured(d) - g.l1 * 1e3) < 1e-9 for d in dims)
    assert doc.header["$INSUNITS"] == 4  # mm
    plate = ezdxf.readfile(out / "drawings" / "plate.dxf").modelspace()
    seats = [e.dxf.center for e in plate.query("CIRCLE") if abs(2 * e.dxf.radius - s.ball_stud * 1e3) < 1e-9]
    expect = g.plate_points()[:, :2] * 1e3
    assert len(seats) == 3
    for c in seats:
        assert np.min(np.linalg.norm(expect - [c.x, c.y], axis=1)) < 1e-6
    assert any(abs(_measured(d) - g.r * 1e3) < 1e-9 for d in plate.query("DIMENSION"))
    # every hole centre has its ordinate pair (x and y from the part's origin)
    ords = [d.get_measurement() for d in plate.query("DIMENSION") if not isinstance(d.get_measurement(), float)]
    assert len(ords) == 2 * (len(list(plate.query("CIRCLE"))) - 2)  # not the rim, not the centre hole
    base = ezdxf.readfile(out / "drawings" / "base_plate.dxf").modelspace()
    pilots = [e.dxf.center for e in base.query("CIRCLE") if abs(e.dxf.radius - 2.0) < 1e-9]
    assert sorted(round(math.hypot(c.x, c.y), 6) for c in pilots) == [round(g.R * 1e3, 6)] * 3


def _measured(d) -> float:
    m = d.get_measurement()
    return float(m) if isinstance(m, float) else math.nan


def test_step_files_reimport(built, parts):
    out, rep = built
    for p in parts:
        back = _step(out, p.name)
        assert back.isValid() and back.Volume() == pytest.approx(p.shape.Volume(), rel=1e-6), p.name
    assy = cq.Assembly.importStep(str(out / "assembly" / "home.step"))
    names = {name.split("/")[-1] for name, _ in assy.traverse()}
    assert {"plate", "rod1", "crank3", "motor2", "base_plate"} <= names
    top = cq.importers.importStep(str(out / "assembly" / "home.step")).val().BoundingBox().zmax
    s = CadSpec()
    assert top == pytest.approx(
        (TABLE_I.home_height + s.seat_offset + s.plate_thickness + 0.8 * s.ball_stud) * 1e3, abs=1e-3
    )  # the nuts on top
    assert len(rep.files["assembly_step"]) == len(reference.load())
    assert all(Path(f).stat().st_size > 1000 for f in rep.files["stl"])
    assert (out / "sheet.png").stat().st_size > 20000
    js = json.loads((out / "cad.json").read_text())
    assert js["cad_check"]["passed"] is True and len(js["cad_check"]["poses"]) == 8


# ---------------------------------------------------------------------------- settings and CLI
def test_cad_table_in_the_rig_file():
    import tomllib

    d = tomllib.loads(template())
    assert Rig.from_dict(d).cad == CadSpec()
    d["cad"] = {"crank_width_mm": 50.0, "plate_thickness_mm": 8}
    rig = Rig.from_dict(d)
    assert rig.cad.crank_width == 0.05 and rig.cad.plate_thickness == 0.008
    d["cad"] = {"knee_bolt_mm": 40.0, "nope_mm": 1, "rod_diameter_mm": "thick", "ball_stud_mm": -3}
    with pytest.raises(RigError) as e:
        Rig.from_dict(d)
    text = str(e.value)
    for key in (
        "cad.nope_mm: unknown key",
        "cad.rod_diameter_mm: must be a number",
        "cad.ball_stud_mm",
        "cad.knee_bolt_mm",
    ):
        assert key in text, text
    assert set(CadSpec().as_mm()) == set(CAD_KEYS)


@pytest.mark.parametrize(
    "bad", [{"crank_width": math.nan}, {"knee_bolt": 0.03}, {"flange_offset": 0.001}, {"bolt": 5.0}]
)
def test_cadspec_rejects_impossible_parts(bad):
    with pytest.raises(InvalidInputError):
        CadSpec(**bad)


def test_cli_without_cadquery_says_so_in_one_line(monkeypatch, tmp_path, capsys):
    from p3dof.cli import main

    monkeypatch.setitem(sys.modules, "cadquery", None)
    assert main(["cad", "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["p3dof: error: the CAD needs cadquery: pip install 'p3dof[cad]'"]


def test_cli_unwritable_out(tmp_path, capsys):
    if cq is None:
        pytest.skip("CadQuery not installed (p3dof[cad])")
    from p3dof.cli import main

    f = tmp_path / "file"
    f.write_text("x")
    assert main(["cad", "--out", str(f / "sub")]) == 74
    assert "error" in capsys.readouterr().err
    assert main(["cad", "--out", ""]) == 64  # not the current folder by accident
    assert "give an output folder" in capsys.readouterr().err


@pytest.mark.slow
@needs_cad
def test_cli_writes_everything_for_an_edited_rig(tmp_path, capsys):
    from p3dof.cli import main

    text = template().replace("l1_mm = 90.0", "l1_mm = 100.0").replace("r_mm = 230.0", "r_mm = 220.0")
    text += "crank_width_mm = 46.0\n"
    rig = tmp_path / "rig.toml"
    rig.write_text(text)
    out = tmp_path / "cad"
    assert main(["cad", "--rig", str(rig), "--out", str(out), "--json", "--no-clearance"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["cad_check"]["passed"] and js["geometry_mm"]["l1"] == 100.0 and js["cad_mm"]["crank_width_mm"] == 46.0
    doc = ezdxf.readfile(out / "drawings" / "crank.dxf")
    xs = sorted(e.dxf.center.x for e in doc.modelspace().query("CIRCLE"))
    assert xs == pytest.approx([-100.0, 0.0], abs=1e-9)


# ------------------------------------------------------------------- the same parts everywhere
def _stl_points(path: Path) -> np.ndarray:
    data = path.read_bytes()
    n = int.from_bytes(data[80:84], "little")
    rec = np.frombuffer(data[84 : 84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    return rec["v"].reshape(-1, 3).astype(float)


def test_urdf_visuals_are_the_generated_parts_and_collisions_stay_simple():
    import xml.etree.ElementTree as ET

    from p3dof.model.description import MESH_DIR, URDF_PATH, generate_urdf, shipped_meshes

    root = ET.fromstring(URDF_PATH.read_text())
    for link in ("base_link", "crank1", "rod3", "plate"):
        el = root.find(f"link[@name='{link}']")
        (vis,) = el.findall("visual")
        mesh = vis.find("geometry/mesh")
        assert (URDF_PATH.parent / mesh.get("filename")).is_file()
        assert el.findall("collision") and all(c.find("geometry/mesh") is None for c in el.findall("collision"))
    assert shipped_meshes() is not None and (MESH_DIR / "meshes.json").is_file()
    other = TABLE_I.with_(l1=0.1)
    assert shipped_meshes(other) is None and "<mesh " not in generate_urdf(other)  # primitives for another rig
    # the robot_description copy has the meshes beside it, byte for byte
    repo = Path(__file__).resolve().parents[2] / "robot_description" / "meshes"
    for p in MESH_DIR.iterdir():
        assert (repo / p.name).read_bytes() == p.read_bytes(), p.name


def test_shipped_meshes_are_the_parts_cad_generates(parts):
    import json as _json

    from p3dof.model.description import MESH_DIR

    made = _json.loads((MESH_DIR / "meshes.json").read_text())
    assert made["cad_mm"] == CadSpec().as_mm() and made["geometry"]["l2"] == TABLE_I.l2
    for name in ("crank", "rod"):
        pts = _stl_points(MESH_DIR / f"{name}.stl")
        bb = parts[name].shape.BoundingBox()
        np.testing.assert_allclose(pts.min(axis=0), [bb.xmin, bb.ymin, bb.zmin], atol=0.5)
        np.testing.assert_allclose(pts.max(axis=0), [bb.xmax, bb.ymax, bb.zmax], atol=0.5)
    assert sum(p.stat().st_size for p in MESH_DIR.iterdir()) < 400_000  # small enough to ship


def test_parts_that_do_not_fit_the_geometry_are_refused_by_key():
    import tomllib

    small = TABLE_I.with_(l1=0.02)
    assert any(p.startswith("knee_bore:") for p in CadSpec().problems_with(small))
    assert CadSpec().problems_with(TABLE_I) == []
    d = tomllib.loads(template().replace("l1_mm = 90.0", "l1_mm = 20.0"))
    assert Rig.from_dict(d).geometry.l1 == 0.02  # no [cad] settings: the rig is fine, the CAD says no later
    d["cad"] = {"crank_width_mm": 40.0}
    with pytest.raises(RigError, match=r"cad.knee_bore_mm: the crank's bores leave no 3 mm web"):
        Rig.from_dict(d)
    if cq is not None:
        from p3dof.cad.parts import build_parts

        with pytest.raises(InvalidInputError, match="knee_bore"):
            build_parts(small)


def test_any_cad_table_loads_or_lists_its_problems():
    import tomllib
    from hypothesis import given
    from hypothesis import strategies as st

    base = tomllib.loads(template())
    value = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**6), 10**6), st.text(max_size=5), st.booleans()
    )
    keys = st.sampled_from([*CAD_KEYS, "bogus_mm"])

    @given(st.dictionaries(keys, value, max_size=6))
    def check(table):
        d = dict(base, cad=table)
        try:
            rig = Rig.from_dict(d)
        except RigError as e:
            assert e.problems and all(p.startswith(("cad.", "[cad]")) for p in e.problems), e.problems
        else:
            assert rig.cad.problems() == [] and rig.cad.problems_with(rig.geometry) == []

    check()


def test_rig_show_names_the_changed_part_settings():
    import tomllib

    d = tomllib.loads(template())
    assert Rig.from_dict(d).describe()[-1] == "cad: default part settings"
    d["cad"] = {"crank_width_mm": 45.0}
    assert Rig.from_dict(d).describe()[-1] == "cad: crank_width_mm 45"
