"""The meshcat reference-pose scene, rendered by a real browser (headless Chromium)."""

import itertools
import json

import pytest

from p3dof.cli import main
from p3dof.view import scene

pytest.importorskip("meshcat")


def test_scene_html_and_agreement(tmp_path, capsys):
    assert main(["scene", "--out", str(tmp_path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert len(d["poses"]) == 8 and d["max_dC_m"] < 1e-9
    html = (tmp_path / "reference_poses.html").read_text()
    assert len(html) > 100_000 and "<html" in html.lower()
    assert "<title>p3dof reference poses" in html and "<title>MeshCat" not in html
    # one row, left to right, no rig within another's footprint (none hides another from the front)
    ys = [p["offset_m"][1] for p in d["poses"]]
    foot = 2 * (0.28133 + 0.090)
    assert ys == sorted(ys) and min(b - a for a, b in itertools.pairwise(ys)) > foot
    assert d["poses"][0]["name"] == "home"


def test_browser_renders_the_scene(tmp_path, capsys):
    if scene.chromium_path() is None:
        pytest.skip("headless Chromium not installed (Debian package chromium; .ci/run installs it)")
    import matplotlib.image as mpimg

    assert main(["scene", "--out", str(tmp_path), "--screenshot"]) == 0
    img = mpimg.imread(tmp_path / "reference_poses.png")[..., :3]
    assert img.shape[0] >= 600 and img.std() > 0.05  # not a blank page
    red = (img[..., 0] > 0.75) & (img[..., 1] < 0.3) & (img[..., 2] < 0.3)
    assert red.sum() > 200  # the reference C_n spheres are drawn
    dark = img.mean(axis=2) < 0.25
    assert dark.sum() > 2000  # and the mechanism (motors, bases) is there
