"""The rig explorer without Jupyter (p3dof.view.explorer and explorer_pages, p3dof.view.jupyter's
widgets driven from Python), and its 3-D viewer page in a real headless Chromium (skipped without it, saying why)."""

import html
import json
import math
import shutil
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.model import workspace
from p3dof.view import explorer as E
from p3dof.view import explorer_pages as P

TABLE_I = p3dof.Platform()


# ------------------------------------------------------------------------------ pose report
def test_pose_report_is_the_closed_form():
    t = p3dof.Target(0.02, math.radians(8), math.radians(-4))
    rep = E.pose_report(TABLE_I, t)
    ik = TABLE_I.inverse(t)
    assert rep.reachable and not rep.problems and not rep.solution.saturated
    np.testing.assert_allclose(rep.solution.motor_angles, ik.motor_angles, atol=1e-12)
    np.testing.assert_allclose(rep.solution.knee_angles, ik.knee_angles, atol=1e-12)
    # the ghost is the target's own plate pose (parasitic motion included)
    for k in ("x", "y", "z", "roll", "pitch", "yaw", "heave"):
        assert getattr(rep.ghost, k) == pytest.approx(getattr(ik.pose, k), abs=1e-12)
    lines = "\n".join(rep.lines())
    assert "reachable" in lines and f"{math.degrees(ik.pose.yaw):+.3f} deg" in lines
    assert all(f"{v:+7.2f}" in lines for v in np.degrees(ik.motor_angles))


def test_an_unreachable_pose_names_every_failing_leg():
    t = p3dof.Target(0.0, math.radians(25), 0.0)
    with pytest.raises(p3dof.UnreachableError) as ei:
        TABLE_I.inverse(t)
    rep = E.pose_report(TABLE_I, t)
    assert not rep.reachable and rep.solution.saturated
    failing = [s for s in rep.legs if s.problem]
    assert ei.value.leg in [s.leg for s in failing]  # the first the IK meets is among them
    for s in failing:
        assert s.problem in ("rod", "motor_limit")
        if s.problem == "motor_limit":
            assert abs(s.motor_angle) > TABLE_I.geometry.motor_limit
            assert f"{math.degrees(s.motor_angle):+.1f} deg" in s.describe(TABLE_I.geometry.motor_limit)
        else:
            assert abs(s.reach_ratio) > 1.0
    # drawn at the farthest reachable pose on the way there, which reaches
    assert TABLE_I.reachable_one(*rep.solution.target.as_array())
    assert rep.solution.target.roll < t.roll
    assert "UNREACHABLE" in rep.lines()[1] and "leg" in rep.lines()[1]
    # a rod failure is said as such
    far = E.pose_report(TABLE_I, p3dof.Target(0.2, 0.0, 0.0))
    assert {s.problem for s in far.legs} == {"rod"} and "rod cannot reach" in far.problems[0]


@settings(max_examples=60, deadline=None)
@given(h=st.floats(-0.15, 0.15), r=st.floats(-0.7, 0.7), p=st.floats(-0.7, 0.7))
def test_pose_report_agrees_with_reachability(h, r, p):
    rep = E.pose_report(TABLE_I, p3dof.Target(h, r, p))
    assert rep.reachable == bool(TABLE_I.reachable(h, r, p)[0])
    assert np.all(np.abs(rep.solution.motor_angles) <= TABLE_I.geometry.motor_limit)  # never beyond a limit
    assert bool(rep.problems) != rep.reachable


# -------------------------------------------------------------------------------- workspace
@settings(max_examples=12, deadline=None)
@given(
    R=st.floats(0.15, 0.5), r=st.floats(0.08, 0.45), l1=st.floats(0.03, 0.2), l2=st.floats(0.08, 0.5),
    lim=st.floats(math.radians(5), math.radians(90)), h=st.floats(-0.2, 0.2), a=st.floats(-1.0, 1.0),
)  # fmt: skip
def test_any_geometry_the_sliders_allow_is_explored_or_refused(R, r, l1, l2, lim, h, a):
    try:
        g = p3dof.PlatformGeometry(R=R, r=r, l1=l1, l2=l2, motor_limit=lim)
    except p3dof.GeometryError:
        return  # the explorer says so and keeps the last geometry (test_a_geometry_that_cannot...)
    pl = p3dof.Platform(g)
    ws = E.workspace_summary(pl, rays=12, tilts=5)
    assert all(np.isfinite(e).all() for rp in ws.edges for e in rp) and len(ws.lines()) == 5
    rep = E.pose_report(pl, p3dof.Target(h, a, -a / 2))
    assert rep.reachable == bool(pl.reachable(h, a, -a / 2)[0])
    assert np.all(np.abs(rep.solution.motor_angles) <= lim)


def test_workspace_summary_is_the_workspace_modules_edges():
    g = p3dof.PlatformGeometry(l1=0.1)
    pl = p3dof.Platform(g)
    ws = E.workspace_summary(pl, heaves=(0.0, 0.02), rays=36, tilts=11)
    assert ws.extents == workspace.extents(pl)
    for h, (roll, pitch) in zip(ws.heaves, ws.edges):
        r0, p0 = workspace.tilt_boundary(pl, h, n=36)
        np.testing.assert_allclose(roll, r0, atol=1e-6)
        np.testing.assert_allclose(pitch, p0, atol=1e-6)
    for axis, got in (("roll", ws.roll), ("pitch", ws.pitch)):
        _t, lo, hi = workspace.heave_range_vs_tilt(pl, got[0], axis=axis)
        np.testing.assert_allclose(got[1], lo, atol=1e-6)
        np.testing.assert_allclose(got[2], hi, atol=1e-6)
    ref = E.workspace_summary(TABLE_I, rays=36, tilts=11)
    lines = ws.lines(ref)
    assert len(lines) == 5 and all("Table I" in x for x in lines)
    print(f"workspace summary (36 rays x 2 heaves, 11 tilts): {ws.seconds * 1e3:.1f} ms")


def test_workspace_panel_marks_the_pose_and_follows_the_geometry():
    ref = E.workspace_summary(TABLE_I, rays=36, tilts=11)
    panel = P.WorkspacePanel(ref)
    with pytest.raises(p3dof.P3dofError, match="before draw"):
        panel.png()
    panel.draw(ref)
    a = panel.png(p3dof.Target())
    b = panel.png(p3dof.Target(0.02, 0.1, 0.0))
    assert a[:8] == b"\x89PNG\r\n\x1a\n" and a != b
    assert panel.png(p3dof.Target()) == a  # the background is restored, not drawn over
    panel.draw(E.workspace_summary(p3dof.Platform(p3dof.PlatformGeometry(l1=0.11)), rays=36, tilts=11))
    assert panel.png(p3dof.Target()) != a
    assert "±45.0 deg" in panel.ax1.get_title()


# ------------------------------------------------------------------------------- the viewer
def test_viewer_page_is_self_contained():
    msg = P.scene_message(3, [["/meshcat/rig/x", list(np.eye(4).ravel())]], [b"\x81\xa4type\xa3abc"])
    assert msg["setup"] == ["gaR0eXBlo2FiYw=="]  # base64 of the msgpack bytes
    page = P.viewer_html({**msg, "geometry": 0}, "chan-1", height=300)
    doc = html.unescape(page.split('srcdoc="', 1)[1].rsplit('"', 3)[0])
    assert "<script src" not in doc and "<link" not in doc  # nothing fetched: offline
    assert "new MeshCat.Viewer" in doc and '"chan-1"' in doc and "height:300px" in page
    ch = P.channel_html("chan-1", msg)
    assert 'id="chan-1"' in ch and 'data-seq="3"' in ch
    assert json.loads(html.unescape(ch.split(">", 1)[1].rsplit("<", 1)[0])) == msg


def test_ghost_is_drawn_at_the_given_pose():
    from p3dof.view.scene3d import RigScene

    scene = RigScene(TABLE_I)
    t = p3dof.Target(0.0, math.radians(25), 0.0)  # out of reach: rig and ghost apart
    rep = E.pose_report(TABLE_I, t)
    frame = dict(
        (p, np.array(m).reshape(4, 4).T) for p, m in scene.transforms(rep.solution.motor_angles, ghost_pose=rep.ghost)
    )
    plate = [p for p in frame if p.startswith("/meshcat/rig/") and "plate" in p and "plate_c" not in p]
    ghost = [p for p in frame if p.startswith("/meshcat/ghost/")]
    assert plate and ghost
    rig_T = frame[plate[0]]
    ghost_T = frame["/meshcat/ghost/" + plate[0].rsplit("/", 1)[1]]
    # the same visual, offset by the motion from the drawn pose to the target's
    delta = rep.ghost.homogeneous() @ np.linalg.inv(rep.solution.pose.homogeneous())
    np.testing.assert_allclose(ghost_T, delta @ rig_T, atol=1e-5)
    assert not np.allclose(ghost_T, rig_T, atol=1e-3)


# ------------------------------------------------------------------------------ the widgets
@pytest.fixture(scope="module")
def explorer():
    pytest.importorskip("ipywidgets")
    from p3dof.view.jupyter import RigExplorer

    return RigExplorer()


def test_sliders_update_numbers_figure_and_scene(explorer):
    ex = explorer
    ex.sliders["l1"].value = 90.0
    ex.sliders["heave"].value = 0.0
    ex.sliders["roll"].value = 0.0
    fig0, seq0, gseq0 = ex.figure.value, ex.state()["frame_seq"], ex.state()["geometry_seq"]
    ex.sliders["pitch"].value = -6.0
    assert ex.report.target.pitch == pytest.approx(math.radians(-6.0))
    np.testing.assert_allclose(
        ex.report.solution.motor_angles, TABLE_I.inverse(ex.report.target).motor_angles, atol=1e-12
    )
    assert "pitch -6.000 deg" in ex.numbers.value and ex.figure.value != fig0
    assert ex.state()["frame_seq"] == seq0 + 1 and ex.state()["geometry_seq"] == gseq0
    assert set(ex.timings) >= {"ik", "scene", "figure", "total"} and "update" in ex.status.value
    ex.sliders["l2"].value = 250.0
    assert ex.geometry.l2 == pytest.approx(0.25) and ex.state()["geometry_seq"] == gseq0 + 1
    assert f'data-seq="{gseq0 + 1}"' in ex.channel_setup.value
    assert (
        "workspace" in ex.timings and f"{ex.workspace.extents.as_human()['roll_deg']:+8.2f}" in ex.workspace_text.value
    )
    print(
        "explorer update [ms]: "
        + ", ".join(f"{k} {v:.1f}" for k, v in ex.timings.items())
        + " (geometry change; a pose change redraws only the pose's cross)"
    )
    ex.sliders["l2"].value = 241.63


def test_a_geometry_that_cannot_assemble_is_said_and_the_last_one_kept(explorer):
    ex = explorer
    good = ex.geometry
    ex.sliders["l2"].value = 85.0  # |R - l1 - r| = 38.67 mm < 85: still assembles
    assert ex.geometry.l2 == pytest.approx(0.085)
    ex.sliders["r"].value = 100.0  # |281.33 - 90 - 100| = 91.33 mm >= 85: the rod cannot span it
    assert "geometry not changed" in ex.status.value and "rod too short" in ex.status.value
    assert ex.geometry.r == pytest.approx(good.r)
    ex.sliders["r"].value = good.r * 1e3
    ex.sliders["l2"].value = good.l2 * 1e3
    assert ex.geometry == good


def test_a_starting_geometry_beyond_the_sliders_is_refused():
    from p3dof.view.jupyter import RigExplorer

    with pytest.raises(p3dof.InvalidInputError, match=r"R \[mm\] must be in \[120, 500\]"):
        RigExplorer(p3dof.PlatformGeometry(R=0.6, r=0.5, l2=0.3), viewer=False)


def test_save_as_rig_file(explorer, tmp_path):
    ex = explorer
    ex.sliders["l1"].value = 97.5
    out = ex.save(tmp_path / "mine.toml")
    assert out == tmp_path / "mine.toml"
    rig = p3dof.Rig.load(out)
    assert rig.geometry.l1 == pytest.approx(0.0975) and pytest.approx(ex.geometry.R) == rig.geometry.R
    assert "saved" in ex.saved.value
    for bad in (tmp_path, tmp_path / "no" / "such" / "dir.toml"):
        assert ex.save(bad) is None and "not saved" in ex.saved.value
    ex.sliders["l1"].value = 90.0


def test_motion_explorer_runs_and_says_what_is_wrong(explorer, tmp_path):
    from p3dof.view.jupyter import MotionExplorer

    m = MotionExplorer(explorer, duration=4.0)
    assert m.result is not None and len(m.result.report.t) == 401
    assert f"{m.result.quality.score:+.3f}" in m.text.value and m.figure.value[:4] == b"\x89PNG"
    m.source.value = str(tmp_path / "missing.csv")
    assert m.run() is None and "not run" in m.status.value
    m.source.value = "sample"
    m.profile.value = str(tmp_path / "nope.toml")
    assert m.run() is None and "profile" in m.status.value
    m.profile.value = "default"
    for bad in (math.nan, 2.0):
        with pytest.raises(p3dof.InvalidInputError, match="gain"):
            E.run_motion(gain=bad, duration=1.0)
    with pytest.raises(p3dof.InvalidInputError, match="duration"):
        E.run_motion(duration=-1.0)


# ------------------------------------------------------------------------- in a real browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


@pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)",
)
def test_viewer_follows_the_channel_in_chromium(explorer, tmp_path):
    """The page as the widgets lay it out (the viewer's iframe, the two hidden channel elements),
    opened from a file with no network: the viewer draws the rig, then follows pose and geometry
    changes made in Python, written into the channel elements as the widget front-end would."""
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    from p3dof.view.scene import CHROMIUM_HEADLESS_FLAGS

    ex = explorer
    ex.sliders["heave"].value = 0.0
    page = tmp_path / "explorer.html"
    page.write_text(
        "<!DOCTYPE html><html><body>"
        f'<div id="frame-box">{ex.channel.value}</div><div id="setup-box">{ex.channel_setup.value}</div>'
        f"{ex.viewer.value}</body></html>"
    )
    o = Options()
    for a in (*CHROMIUM_HEADLESS_FLAGS, "--window-size=1000,800"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    d = webdriver.Chrome(service=Service(DRIVER), options=o)
    try:
        d.get(page.as_uri())
        frame = d.find_element("css selector", "iframe.p3dof-rig-viewer")
        d.switch_to.frame(frame)

        def wait(cond, timeout=20.0):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                v = d.execute_script(cond)
                if v:
                    return v
                time.sleep(0.05)
            return d.execute_script(cond)

        g0, f0 = ex.state()["geometry_seq"], ex.state()["frame_seq"]
        assert wait(f"return window.p3dofExplorer && window.p3dofExplorer.seq === {f0}")
        assert d.execute_script("return window.p3dofExplorer.geometry") == g0
        path = next(p for p, _ in ex.scene.transforms(ex.report.solution.motor_angles) if "plate" in p)
        js_matrix = (
            "var s = window.p3dofExplorer; var n = s.viewer.scene_tree.find({});"
            " return Array.from(n.object.matrix.elements);".format(json.dumps(path.strip("/").split("/")))
        )
        m0 = np.array(d.execute_script(js_matrix))
        expect0 = dict(ex.scene.transforms(ex.report.solution.motor_angles, ghost_pose=ex.report.ghost))[path]
        np.testing.assert_allclose(m0, expect0, atol=1e-5)
        frames = d.execute_script("return window.p3dofExplorer.frames")
        # a pose change in Python reaches the viewer through the channel
        ex.sliders["heave"].value = 30.0
        d.switch_to.default_content()
        d.execute_script("document.getElementById('frame-box').innerHTML = arguments[0]", ex.channel.value)
        d.switch_to.frame(frame)
        assert wait(f"return window.p3dofExplorer.frames > {frames}")
        m1 = np.array(d.execute_script(js_matrix))
        assert m1[14] - m0[14] == pytest.approx(0.03, abs=1e-4)  # the plate rose 30 mm
        # a geometry change: the frame waits for its scene, then both apply
        ex.sliders["l1"].value = 100.0
        d.switch_to.default_content()
        d.execute_script("document.getElementById('frame-box').innerHTML = arguments[0]", ex.channel.value)
        d.switch_to.frame(frame)
        time.sleep(0.3)
        assert d.execute_script("return window.p3dofExplorer.geometry") == g0  # its scene not there yet: waits
        d.switch_to.default_content()
        d.execute_script("document.getElementById('setup-box').innerHTML = arguments[0]", ex.channel_setup.value)
        d.switch_to.frame(frame)
        assert wait(f"return window.p3dofExplorer.geometry === {g0 + 1}")
        assert wait(f"return window.p3dofExplorer.seq === {ex.state()['frame_seq']}")
        assert d.execute_script("return window.p3dofExplorer.error") is None
        m2 = np.array(d.execute_script(js_matrix))
        expect2 = dict(ex.scene.transforms(ex.report.solution.motor_angles, ghost_pose=ex.report.ghost))[path]
        np.testing.assert_allclose(m2, expect2, atol=1e-5)
        d.switch_to.default_content()
        png = frame.screenshot_as_png
        import io

        from PIL import Image

        a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), float)
        assert a.std() > 5.0, "the 3-D view is blank"
        severe = [e for e in d.get_log("browser") if e["level"] == "SEVERE"]
        assert not severe, severe
    finally:
        d.quit()
        ex.sliders["l1"].value = 90.0
        ex.sliders["heave"].value = 0.0


@pytest.mark.slow
@pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)",
)
def test_dragging_a_slider_in_jupyterlab_moves_the_rig(tmp_path):
    """The notebook in a real JupyterLab in headless Chromium: run all cells, drag the heave
    slider with the mouse, and the kernel's numbers, the 3-D rig and the workspace figure follow."""
    pytest.importorskip("jupyterlab")
    webdriver = pytest.importorskip("selenium.webdriver")
    import os
    import socket
    import subprocess
    import sys
    from pathlib import Path

    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains

    from p3dof.view.scene import CHROMIUM_HEADLESS_FLAGS

    repo = Path(__file__).resolve().parents[2]
    root = tmp_path / "lab"
    root.mkdir()
    shutil.copy(repo / "notebooks" / "rig_explorer.ipynb", root)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(
        os.environ,
        PYTHONPATH=str(repo),
        HOME=str(tmp_path),
        JUPYTER_CONFIG_DIR=str(tmp_path / "cfg"),
        JUPYTER_RUNTIME_DIR=str(tmp_path / "rt"),
        JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "ws"),
    )
    log = (tmp_path / "lab.log").open("w")
    lab = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         "--ServerApp.token=p3dof", f"--ServerApp.root_dir={root}", "--LabApp.expose_app_in_browser=True",
         "--allow-root"],
        env=env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    o = Options()
    for a in (*CHROMIUM_HEADLESS_FLAGS, "--window-size=1400,1100"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    d = webdriver.Chrome(service=Service(DRIVER), options=o)

    def wait(js, timeout=120.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                v = d.execute_script(js)
            except Exception:  # the page is still loading
                v = None
            if v:
                return v
            time.sleep(0.25)
        return d.execute_script(js)

    def inner(js):
        d.switch_to.frame(d.find_element("css selector", "iframe.p3dof-rig-viewer"))
        try:
            return d.execute_script(js)
        finally:
            d.switch_to.default_content()

    idle = (
        "const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;"
        " const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;"
        " return !!k && k.status === 'idle'"
    )
    try:
        for _ in range(200):
            try:
                socket.create_connection(("127.0.0.1", port), 0.5).close()
                break
            except OSError:
                time.sleep(0.2)
        d.get(f"http://127.0.0.1:{port}/lab/tree/rig_explorer.ipynb?token=p3dof")
        assert wait(idle), (tmp_path / "lab.log").read_text()[-2000:]
        d.execute_script("window.jupyterapp.commands.execute('notebook:run-all-cells')")
        # both widgets drawn (the explorer's figure and the motion figure), then the kernel idle
        assert wait("return document.querySelectorAll('.jp-OutputArea-output img').length >= 2", 240)
        assert wait(idle, 240)
        time.sleep(2.0)
        sliders = {
            s.find_element("css selector", "label").text: s for s in d.find_elements("css selector", ".widget-slider")
        }
        heave = sliders["heave [mm]"]
        assert heave.find_element("css selector", ".widget-readout").text == "0.00"
        assert sliders["R [mm]"].find_element("css selector", ".widget-readout").text == "281.33"  # not snapped
        plate = "return Array.from(window.p3dofExplorer.viewer.scene_tree.find(%s).object.matrix.elements)"
        path = json.dumps(["meshcat", "rig"])
        names = inner(f"return Object.keys(window.p3dofExplorer.viewer.scene_tree.find({path}).children)")
        seat = next(n for n in names if "plate" in n and "plate_c" not in n)
        plate = plate % json.dumps(["meshcat", "rig", seat])
        z0 = inner(plate)[14]
        seq0 = inner("return window.p3dofExplorer.seq")
        img0 = d.find_elements("css selector", ".jp-OutputArea-output img")[0].get_attribute("src")
        handle = heave.find_element("css selector", ".noUi-handle")
        d.execute_script("arguments[0].scrollIntoView({block: 'center'})", handle)
        ActionChains(d).click_and_hold(handle).move_by_offset(8, 0).pause(0.2).move_by_offset(8, 0).release().perform()
        assert wait(idle, 60)
        time.sleep(1.0)
        value = float(heave.find_element("css selector", ".widget-readout").text)
        assert value > 0.0
        numbers = [e.text for e in d.find_elements("css selector", ".widget-html pre") if e.text.startswith("target")]
        assert numbers and f"target (heave {value:+.2f} mm" in numbers[0]  # the kernel solved the dragged pose
        assert wait(f"return document.querySelectorAll('.jp-OutputArea-output img')[0].src !== {json.dumps(img0)}")
        end = time.monotonic() + 20
        while inner("return window.p3dofExplorer.seq") == seq0 and time.monotonic() < end:
            time.sleep(0.1)
        assert inner("return window.p3dofExplorer.seq") > seq0 and inner("return window.p3dofExplorer.error") is None
        assert inner(plate)[14] - z0 == pytest.approx(value / 1e3, abs=1e-4)  # the 3-D plate rose by the heave
        severe = [e for e in d.get_log("browser") if e["level"] == "SEVERE"]
        assert not severe, severe
    finally:
        d.quit()
        lab.terminate()
        try:
            lab.wait(20)
        except subprocess.TimeoutExpired:
            lab.kill()
        log.close()
