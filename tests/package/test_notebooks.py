"""Notebooks are executed (so they cannot rot) and stored without outputs."""

import html
import json
import math
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[2] / "notebooks").glob("*.ipynb"))
FIGURES = {"workspace_analysis.ipynb": 4, "solver_comparison.ipynb": 1, "rig_explorer.ipynb": 0}
"""Figures each notebook must embed when executed (inline backend; the rig explorer's are in widgets)."""
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"


def test_there_are_notebooks():
    assert {p.name for p in NOTEBOOKS} >= {"workspace_analysis.ipynb", "solver_comparison.ipynb", "rig_explorer.ipynb"}


_PROBE = """
import json
before, fig0 = explorer.state(), explorer.figure.value
explorer.sliders["heave"].value = 20.0
explorer.sliders["roll"].value = 8.0
after, fig1, nums = explorer.state(), explorer.figure.value, explorer.numbers.value
explorer.sliders["l1"].value = 100.0
geo, fig2, ws_text = explorer.state(), explorer.figure.value, explorer.workspace_text.value
explorer.sliders["roll"].value = 30.0
far, nums_far = explorer.state(), explorer.numbers.value
saved = explorer.save(SAVE_TO)
motion.gain.value = 0.5
motion.duration.value = 10.0
res = motion.run()
print("PROBE" + json.dumps(dict(
    before=before, after=after, geo=geo, far=far, nums=nums, nums_far=nums_far, ws_text=ws_text,
    figs_differ=[fig0 != fig1, fig1 != fig2], saved=str(saved), score=res.quality.score, gain=res.gain,
    ticks=len(res.report.t), motion_text=motion.text.value, channel=explorer.channel.value,
)))
"""
"""Run in the rig explorer's kernel after the notebook: sliders set from the kernel, the new values read."""


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name}: strip outputs before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_executes(path, tmp_path, tmp_path_factory):
    nb = nbformat.read(path, as_version=4)
    probe = path.name == "rig_explorer.ipynb"
    if probe:  # one kernel for the notebook and the probe (the notebook runs once)
        save_to = tmp_path_factory.mktemp("rig") / "saved_rig.toml"
        nb.cells.append(nbformat.v4.new_code_cell(f"SAVE_TO = {str(save_to)!r}\n" + _PROBE))
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pngs = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(pngs) == FIGURES[path.name], f"{path.name}: {len(pngs)} embedded figures"
    # no matplotlib artist leaked as a cell's value (e.g. "Text(0.5, 1.0, '...')")
    texts = [o["data"]["text/plain"] for o in outputs if o.output_type == "execute_result" and "text/plain" in o.data]
    assert not [t for t in texts if t.startswith(("Text(", "<matplotlib", "[<matplotlib"))], texts
    assert list(tmp_path.iterdir()) == [], "a notebook left files behind"
    if probe:
        _check_explorer(nb, outputs, save_to)


def _check_explorer(nb, outputs, save_to):
    """The explorer's widgets and 3-D view are in the outputs; the probe's slider moves changed
    the numbers and the figure; the saved rig file loads."""
    import p3dof

    views = [o for o in outputs if WIDGET_VIEW in o.get("data", {})]
    assert len(views) == 2, "the explorer and the motion section are widgets"
    state = nb.metadata["widgets"][WIDGET_STATE]["state"]
    models = {m["model_name"] for m in state.values()}
    assert {"FloatSliderModel", "ButtonModel", "ImageModel", "HTMLModel", "ComboboxModel"} <= models
    sliders = {m["state"]["description"] for m in state.values() if m["model_name"] == "FloatSliderModel"}
    assert {
        "R [mm]",
        "r [mm]",
        "l1 [mm]",
        "l2 [mm]",
        "motor limit [deg]",
        "heave [mm]",
        "roll [deg]",
        "pitch [deg]",
    } <= sliders
    viewers = [m["state"]["value"] for m in state.values() if "p3dof-rig-viewer" in str(m["state"].get("value", ""))]
    assert len(viewers) == 1
    doc = html.unescape(viewers[0].split('srcdoc="', 1)[1])
    assert "new MeshCat.Viewer" in doc and "set_transform" in doc
    assert "<script src" not in doc, "the 3-D view must not load anything (offline, no CDN)"

    text = "".join(o["text"] for o in outputs if o.get("name") == "stdout")
    probe = json.loads(text.split("PROBE", 1)[1])
    assert "heave =  40.0: update" in text and "l1 =  95.0: update" in text and "workspace" in text
    assert "UNREACHABLE — leg" in text
    # the pose sliders: the report is the IK of the new pose, and the numbers say so
    before, after, geo, far = probe["before"], probe["after"], probe["geo"], probe["far"]
    assert before["report"]["target"] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(after["report"]["target"], [0.02, math.radians(8), 0.0], atol=1e-12)
    ik = p3dof.Platform().inverse(p3dof.Target(0.02, math.radians(8), 0.0))
    np.testing.assert_allclose(after["report"]["motor_angles"], ik.motor_angles, atol=1e-9)
    np.testing.assert_allclose(after["report"]["parasitic"]["x"], ik.pose.x, atol=1e-9)
    for v in np.degrees(ik.motor_angles):
        assert f"{v:+7.2f}" in probe["nums"]
    assert "heave +20.00 mm, roll +8.000 deg" in probe["nums"]
    assert after["frame_seq"] > before["frame_seq"]
    assert f'data-seq="{far["frame_seq"]}"' in probe["channel"]
    # the geometry slider: a new URDF scene, a new workspace, another figure
    assert geo["geometry"]["l1"] == pytest.approx(0.1) and geo["geometry_seq"] == before["geometry_seq"] + 1
    assert geo["extents"]["heave_up_mm"] != before["extents"]["heave_up_mm"]
    assert f"{geo['extents']['heave_up_mm']:+8.2f}" in probe["ws_text"]
    assert probe["figs_differ"] == [True, True]
    # out of reach: which leg, why
    assert not far["report"]["reachable"] and far["report"]["problems"]
    assert all(p.startswith("leg ") for p in far["report"]["problems"])
    assert "UNREACHABLE" in probe["nums_far"]
    # the rig file
    rig = p3dof.Rig.load(probe["saved"])
    assert Path(probe["saved"]) == save_to
    assert rig.geometry.l1 == pytest.approx(0.1) and pytest.approx(p3dof.TABLE_I.R) == rig.geometry.R
    # the motion section re-ran with the new gain
    assert probe["gain"] == 0.5 and probe["ticks"] == 1001 and math.isfinite(probe["score"])
    assert f"{probe['score']:+.3f}" in probe["motion_text"]
