"""The live view in a real browser: headless Chromium driven by selenium with Debian's
chromium-driver (``.ci/run`` installs both; without them these tests skip, saying why)."""

import io
import math
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from p3dof.driver.emulator import Emulator
from p3dof.driver.sink import DeviceSink
from p3dof.runtime.pipeline import Pipeline
from p3dof.runtime.report import ROW_FIELDS
from p3dof.telemetry import open_source
from p3dof.view.scene import CHROMIUM_HEADLESS_FLAGS
from tests.view.test_live_view import _Live

webdriver = pytest.importorskip("selenium.webdriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)",
)
IDX = {n: i for i, n in enumerate(ROW_FIELDS)}


@pytest.fixture(scope="module")
def browser():
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    o = Options()
    for a in (*CHROMIUM_HEADLESS_FLAGS, "--window-size=1400,1000"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(DRIVER), options=o)
    yield d
    d.quit()


@pytest.fixture(autouse=True)
def _blank_page(request):
    """Each test starts on an empty page with the console read out (no errors of the last page)."""
    if "browser" in request.fixturenames:
        b = request.getfixturevalue("browser")
        b.get("about:blank")
        b.get_log("browser")


def _wait(cond, timeout=10.0, step=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(step)
    return cond()


def _errors(browser):
    return [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


def _not_blank(png: bytes) -> tuple[float, int]:
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), float)
    colours = len(np.unique(a.reshape(-1, 3).astype(int) // 8, axis=0))
    return float(a.std()), colours


class _Rec:
    def __init__(self):
        self.rows = []

    def __call__(self, pipe, row):
        self.rows.append(row)


def test_dashboard_loads_draws_and_updates(browser):
    lv = _Live(duration=300.0)  # ended by stop_run; long enough for a loaded machine
    try:
        browser.get(lv.url)
        assert _wait(lambda: browser.execute_script("return window.p3dofView.frames") > 20)
        errors = _errors(browser)
        assert not errors, errors
        scene = browser.find_element("id", "scene")
        std, colours = _not_blank(scene.screenshot_as_png)
        assert std > 12 and colours > 40, (std, colours)  # a rendered rig, not an empty canvas
        last = "const s = window.p3dofView; return [s.t.length, s.t[s.t.length - 1]]"
        n1, t1 = browser.execute_script(last)
        # the plots move with the session (waited for: on a saturated machine a second of wall time
        # can hold less than half a second of session)
        assert _wait(lambda: (lambda n, t: t > t1 + 0.5 and n > n1)(*browser.execute_script(last)), timeout=20.0)
        assert browser.find_element("id", "mode").text == "driving"
        status = browser.find_element("id", "status").text
        assert "packets" in status and "tick latency" in status and "plate pose" in status
    finally:
        lv.stop_run()


@pytest.mark.slow  # on a machine with both cores saturated the device's answers to RESET_ESTOP can exceed
# the driver's 6 x 0.2 s retry window, so the reset at the end is refused (said on the page); the e-stop
# and reset paths are also covered without a browser (test_view, test_driver); `make test-slow` runs this
def test_estop_click_reaches_the_emulated_device_and_freezes_it(browser):
    """The red button latches the emulated device's e-stop and not one step more is made. How fast
    (press to latch, ~10-30 ms on a quiet machine) is printed, not asserted: on a loaded machine it is
    whatever the scheduler gives; the benchmark reports it."""
    with Emulator("tcp") as emu:
        sink = DeviceSink(emu.url, grace=5.0)
        lv = _Live(duration=300.0, sink=sink)  # (ended by stop_run: a loaded machine may be slow to click)
        try:
            browser.get(lv.url)
            assert _wait(lambda: browser.execute_script("return window.p3dofView.frames") > 10)
            assert _wait(lambda: max(abs(p) for p in emu.device.positions) > 50, timeout=10)  # it moves
            button = browser.find_element("id", "btn-estop")
            flipped = []

            def watch():  # when the emulated device latches ESTOP, on the wall clock the page uses too
                end = time.monotonic() + 60
                while not emu.device.estop and time.monotonic() < end:
                    time.sleep(0.0002)
                flipped.append(time.time())

            w = threading.Thread(target=watch)
            w.start()
            button.click()
            w.join()
            pressed = browser.execute_script("return window.p3dofView.estopAt") / 1000.0  # Date.now() [ms]
            dt = flipped[0] - pressed
            assert emu.device.estop, "the e-stop never reached the device"
            print(f"e-stop reached the device {dt * 1e3:.0f} ms after the press")
            frozen = list(emu.device.positions)
            time.sleep(0.3)
            assert list(emu.device.positions) == frozen  # not a step more
            assert _wait(lambda: "latched" in button.get_attribute("class"), timeout=20)
            assert _wait(lambda: browser.find_element("id", "mode").text == "E-STOP", timeout=20)
            assert lv.pipe.counters.estop_ticks > 0
            # reset from the page: the device is re-armed, the platform stays paused
            for _ in range(3):  # (on a loaded machine the device's answer may time out: a person clicks again)
                browser.find_element("id", "btn-reset").click()
                if _wait(lambda: not emu.device.estop, timeout=10):
                    break
            assert not emu.device.estop
            assert _wait(lambda: browser.find_element("id", "mode").text == "paused", timeout=20)
            assert not _errors(browser)
        finally:
            lv.stop_run()


def test_intensity_slider_changes_the_commanded_motion(browser):
    lv = _Live(duration=40.0)
    rec = _Rec()
    lv.pipe.observers.append(rec)
    try:
        browser.get(lv.url)
        assert _wait(lambda: browser.find_elements("id", "gain-master"))
        assert _wait(lambda: rec.rows and rec.rows[-1][0] > 2.0, timeout=10)
        t_change = rec.rows[-1][0]
        browser.execute_script(
            "const s = document.getElementById('gain-master'); s.value = 0;"
            "s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));"
        )
        assert _wait(lambda: lv.controls.gains.master == 0.0, timeout=3)
        assert _wait(lambda: rec.rows[-1][0] > t_change + 10.0, timeout=20)
    finally:
        lv.stop_run()
    # the same session without the slider, offline: the motors must move much less after the change
    # (the gain ramps down in 2 s, the tilt follows within its 5 deg/s rate limit)
    ref = Pipeline(open_source("sample"), rate=100).run_offline(duration=rec.rows[-1][0], progress=False)
    live = np.array(rec.rows)
    window = (live[:, 0] > t_change + 5.0) & (live[:, 0] < t_change + 10.0)
    t = live[window, 0]
    c0 = IDX["commanded1_rad"]
    cmd_live = live[window, c0 : c0 + 3]
    cmd_ref = np.array([np.interp(t, ref.t, ref.commanded[:, j]) for j in range(3)]).T
    rms_live = float(np.sqrt(np.mean(np.square(cmd_live))))
    rms_ref = float(np.sqrt(np.mean(np.square(cmd_ref))))
    assert rms_ref > math.radians(3) and rms_live < 0.25 * rms_ref, (rms_live, rms_ref)
    assert lv.pipe.counters.limit_violations == lv.pipe.counters.rate_violations == 0


def test_replay_html_plays_offline(browser, tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--duration", "5", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    browser.get(Path(tmp_path, "replay.html").resolve().as_uri())
    assert _wait(lambda: browser.execute_script("return !!(window.p3dofReplay && window.p3dofReplay.animator)"))
    t1 = browser.execute_script("return window.p3dofReplay.animator.mixer.time")
    time.sleep(1.0)
    t2 = browser.execute_script("return window.p3dofReplay.animator.mixer.time")
    assert t2 > t1 + 0.3  # the animation clock advances
    assert browser.execute_script("return window.p3dofReplay.animator.duration") == pytest.approx(5.0, abs=0.2)
    std, colours = _not_blank(browser.get_screenshot_as_png())
    assert std > 12 and colours > 40
    # its own bar: pause holds the 3-D view and the plots' cursor, the scrubber moves both, speed changes
    browser.find_element("id", "rp-play").click()
    time.sleep(0.3)
    held = browser.execute_script("return window.p3dofReplayUi.t")
    time.sleep(0.8)
    assert browser.execute_script("return window.p3dofReplayUi.t") == held
    browser.execute_script(
        "const s = document.getElementById('rp-scrub'); s.value = 3.5;"
        "s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));"
    )
    assert _wait(lambda: abs(browser.execute_script("return window.p3dofReplayUi.t") - 3.5) < 0.01)
    assert "3.5 / 5.0 s" in browser.find_element("id", "rp-time").text
    assert browser.execute_script("return window.p3dofReplay.animator.actions[0].time") == pytest.approx(3.5, abs=0.01)
    labels = browser.execute_script("return document.querySelectorAll('.uplot').length")
    assert labels == 2
    assert not _errors(browser)


def test_a_browser_on_the_view_does_not_disturb_the_run(browser):
    """With a browser attached (software WebGL on the same two cores) the run completes, commands stay
    inside the limits and the page gets frames. How timely the loop stays is a figure for
    ``p3dof bench`` (printed, never asserted: a loaded machine preempts any loop)."""
    lv = _Live(duration=6.0)
    try:
        browser.get(lv.url)
        lv.thread.join(timeout=60)
    finally:
        lv.stop()
    s = lv.report.summary
    assert not lv.thread.is_alive()
    assert s.samples > 0 and s.limit_violations == 0 and s.rate_violations == 0
    assert lv.server.frames_sent >= 1 and lv.server.frame_errors == 0
    assert math.isfinite(s.latency_ms_max)


def test_pages_need_no_network(browser):
    """Every script and style the page loads comes from the view server itself (no CDN)."""
    lv = _Live(duration=10.0)
    try:
        browser.get(lv.url)
        assert _wait(lambda: browser.execute_script("return window.p3dofView.frames") > 3)
        urls = browser.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
        assert urls and all(u.startswith(f"http://127.0.0.1:{lv.server.port}/") for u in urls), urls
    finally:
        lv.stop_run()


def _cli_view(args, timeout=120):
    """Start ``p3dof ARGS`` that serves a view; (process, URL) once it prints the URL."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "p3dof", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    url = None
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            break
        if "view: http" in line:
            url = line.split("view: ", 1)[1].split()[0]
            break
    assert url, proc.stderr.read()
    return proc, url


def _stop(proc):
    import signal as _signal

    if proc.poll() is None:
        proc.send_signal(_signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


_AXES_JS = "return state.plots.map(p => [p.id, (p.u.axes[1]._values || []).slice()])"


def _assert_labelled_axes(browser):
    """Every value axis shows several ticks, each labelled with a number (read from uPlot's rendered
    labels)."""
    axes = browser.execute_script(_AXES_JS)
    assert len(axes) == 5
    for pid, labels in axes:
        assert len(labels) >= 3, (pid, labels)
        assert all(lab.strip() and float(lab) == float(lab) for lab in labels), (pid, labels)


def test_after_the_run_the_page_says_finished_and_logs_no_error(browser):
    """demo --view on the wall clock (it lingers by default): when the run ends the page shows
    "finished" with why, the story and the files, its controls disabled; no failed request, no
    error in the console; Ctrl-C then ends the command cleanly."""
    proc, url = _cli_view(["demo", "--view", "127.0.0.1:0", "--duration", "4"])
    try:
        browser.get(url)
        assert _wait(lambda: browser.execute_script("return window.p3dofView.frames") > 3, timeout=30)
        _assert_labelled_axes(browser)
        assert _wait(lambda: not browser.find_element("id", "finished").get_attribute("hidden"), timeout=120)
        text = browser.find_element("id", "finished").text
        assert "Run finished" in text and "requested duration" in text and "the telemetry drove the seat" in text
        assert "cueing score" in text
        assert browser.find_element("id", "mode").text == "finished"
        buttons = browser.find_elements("css selector", "header .buttons button")
        assert buttons and all(not b.is_enabled() for b in buttons)
        browser.find_element("id", "btn-pause").click()  # disabled: nothing is sent, nothing fails
        time.sleep(1.5)  # (the page keeps its stream; no reconnect attempts, no failed fetch)
        assert not _errors(browser)
    finally:
        rc, out, err = _stop(proc)
    assert rc == 0 and "Traceback" not in err, err
    assert "the run has finished; the view stays" in err and "p3dof demo summary" in out


def test_view_dir_plays_pauses_and_scrubs_with_every_panel_filled(browser, tmp_path):
    """A recorded run replayed: labelled replay, the acceleration and raw-cue panels filled from
    cue.csv, play/pause and the scrubber move the 3-D view and the plots together."""
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--duration", "8", "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "run" / "cue.csv").is_file() and (tmp_path / "run" / "run.json").is_file()
    proc, url = _cli_view(["view", str(tmp_path / "run"), "--view", "127.0.0.1:0"])
    try:
        browser.get(url)
        assert _wait(lambda: browser.execute_script("return window.p3dofView.frames") > 3, timeout=30)
        assert browser.find_element("id", "brand").text == "p3dof replay"
        assert not browser.find_element("id", "replaybar").get_attribute("hidden")
        browser.find_element("id", "rp-play").click()  # pause
        assert _wait(lambda: browser.find_element("id", "mode").text == "replay (paused)", timeout=10)
        t_paused = browser.execute_script("return state.replay.t_s")
        time.sleep(1.0)
        assert browser.execute_script("return state.replay.t_s") == t_paused  # it holds
        browser.execute_script(
            "const s = document.getElementById('rp-scrub'); s.value = 6.0; s.dispatchEvent(new Event('change'));"
        )
        assert _wait(lambda: abs(browser.execute_script("return state.replay.t_s") - 6.0) < 0.05, timeout=10)
        assert _wait(lambda: abs(browser.execute_script("return state.t[state.t.length - 1]") - 6.0) < 0.05, timeout=10)
        assert "6.0 / " in browser.find_element("id", "rp-time").text
        # every panel and every series has data, the acceleration and raw cue included (from cue.csv)
        filled = browser.execute_script(
            "return state.plots.map(p => p.data.slice(1).map(d => d.filter(v => v != null && isFinite(v)).length))"
        )
        assert all(n > 50 for series in filled for n in series), filled
        _assert_labelled_axes(browser)
        browser.find_element("id", "rp-play").click()  # play again: time moves on from 6 s
        assert _wait(lambda: browser.execute_script("return state.replay.t_s") > 6.3, timeout=10)
        assert not _errors(browser)
    finally:
        _rc, _out, err = _stop(proc)
    assert "Traceback" not in err, err
