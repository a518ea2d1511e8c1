"""The generated URDF: drift check, parsers that must accept it, structure and malformed loops."""

import math
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import p3dof
from p3dof.engines.constraints import parse_constraints
from p3dof.exceptions import DescriptionError
from p3dof.model.description import generate_urdf

ROOT = Path(__file__).resolve().parents[2]
URDF = ROOT / "robot_description" / "p3dof.urdf"


def test_checked_in_urdf_is_generator_output():
    assert URDF.read_text() == generate_urdf(), (
        "robot_description/p3dof.urdf is stale: run `p3dof urdf --out robot_description/p3dof.urdf`"
    )


def test_generator_is_deterministic_and_geometry_dependent():
    g = p3dof.PlatformGeometry(R=0.3, l2=0.25)
    assert generate_urdf(g) == generate_urdf(g)
    assert generate_urdf(g) != generate_urdf()
    assert 'xyz="0.3 0 0"' in generate_urdf(g)


def test_structure():
    root = ET.fromstring(URDF.read_text())
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {el.get("name") for el in root.findall("link")}
    for n in (1, 2, 3):
        m = joints[f"motor{n}"]
        assert m.get("type") == "revolute"
        lim = m.find("limit")
        assert float(lim.get("lower")) == pytest.approx(-math.pi / 4)
        assert float(lim.get("upper")) == pytest.approx(math.pi / 4)
        assert float(lim.get("velocity")) > 0 and float(lim.get("effort")) > 0
        assert joints[f"knee{n}"].get("type") == "revolute"
        assert {f"crank{n}", f"rod{n}", f"rod{n}_tip", f"plate_c{n}"} <= links
    for ax in "zyx":
        assert joints[f"ball1_{ax}"].get("type") == "revolute"
    assert {"plate", "plate_center", "seat", "base_link"} <= links
    loops = parse_constraints(URDF.read_text())
    assert [(c.name, c.predecessor, c.successor) for c in loops] == [
        ("loop2", "rod2_tip", "plate_c2"),
        ("loop3", "rod3_tip", "plate_c3"),
    ]
    comp = root.find("mujoco/compiler")
    assert comp.get("fusestatic") == "false" and comp.get("discardvisual") == "false"
    # every moving link but the massless gimbal links has a positive mass
    for el in root.findall("link"):
        inr = el.find("inertial")
        if el.get("name") in ("crank1", "rod1", "plate", "seat"):
            assert float(inr.find("mass").get("value")) > 0
    # visuals for every physical part
    for name in ("base_link", "crank1", "rod1", "plate", "seat", "rod1_tip"):
        assert root.find(f"link[@name='{name}']/visual") is not None


def test_yourdfpy_loads_and_builds_scene():
    yourdfpy = pytest.importorskip("yourdfpy")
    u = yourdfpy.URDF.load(str(URDF))
    assert u.validate()
    assert {"plate", "seat", "rod2_tip", "plate_c2"} <= set(u.link_map)
    assert len(u.scene.geometry) > 10
    # yourdfpy's FK agrees with the closed form for the motor chain
    sol = p3dof.Platform().inverse(p3dof.Target(0.01, 0.05, -0.03))
    cfg = {f"motor{n}": sol.motor_angles[n - 1] for n in (1, 2, 3)}
    cfg.update({f"knee{n}": sol.knee_angles[n - 1] for n in (1, 2, 3)})
    u.update_cfg(cfg)
    for n in (2, 3):
        T = u.get_transform(f"rod{n}_tip", "base_link")
        np.testing.assert_allclose(T[:3, 3], sol.ball_points[n - 1], atol=1e-9)


def test_check_urdf_accepts_it():
    exe = shutil.which("check_urdf")
    if exe is None:
        pytest.skip("check_urdf not installed (Debian package liburdfdom-tools; .ci/run installs it)")
    r = subprocess.run([exe, str(URDF)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Successfully Parsed XML" in r.stdout


def _with_constraint(xml: str) -> str:
    text = generate_urdf()
    return text.replace("</robot>", xml + "\n</robot>")


@pytest.mark.parametrize(
    ("xml", "match"),
    [
        (
            '<constraint name="bad" type="position"><predecessor link="nope"/><successor link="plate"/></constraint>',
            "'nope' is not in the URDF; links: base_link",
        ),
        ('<constraint name="bad" type="position"><predecessor link="rod2_tip"/></constraint>', "missing <successor"),
        (
            '<constraint name="bad" type="gear"><predecessor link="rod2_tip"/><successor link="plate"/></constraint>',
            "unsupported type 'gear'; supported: position",
        ),
        (
            '<constraint name="bad" type="position"><predecessor link="rod2_tip"><origin xyz="1 2"/></predecessor>'
            '<successor link="plate"/></constraint>',
            "three finite numbers",
        ),
    ],
)
def test_malformed_constraints(xml, match):
    with pytest.raises(DescriptionError, match=match) as ei:
        parse_constraints(_with_constraint(xml))
    assert ei.value.element == "bad"


def test_malformed_xml():
    with pytest.raises(DescriptionError, match="well-formed"):
        parse_constraints("<robot><link></robot>")


def test_cli_urdf(tmp_path, capsys):
    from p3dof.cli import main

    out = tmp_path / "x.urdf"
    assert main(["urdf", "--out", str(out), "--R", "300"]) == 0
    assert out.read_text() == generate_urdf(p3dof.PlatformGeometry(R=0.3))
    assert main(["urdf"]) == 0
    assert capsys.readouterr().out == generate_urdf()
