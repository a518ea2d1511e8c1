"""The live view without a browser: controls in the pipeline, the server's API and its access
policy over real HTTP/WebSocket on this machine, the terminal status line, the replays."""

import asyncio
import contextlib
import io
import json
import math
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.cueing import load_profile, save_profile
from p3dof.runtime.controls import GAIN_RAMP_PER_S, Controls
from p3dof.runtime.pipeline import Pipeline
from p3dof.runtime.report import ROW_FIELDS
from p3dof.telemetry import GameState, ReplaySource, TelemetrySample, open_source
from p3dof.view.hub import ViewHub
from p3dof.view.policy import parse_view_address
from p3dof.view.replay import RunReplay, read_motors_csv, write_replay_html
from p3dof.view.server import ViewServer
from p3dof.view.terminal import TerminalStatus

aiohttp = pytest.importorskip("aiohttp")

IDX = {n: i for i, n in enumerate(ROW_FIELDS)}


def _braking(T, dt=0.01):
    """A long braking: sustained -6 m/s^2 (tilt cue), a little lateral and vertical."""
    return [
        TelemetrySample(i * dt, (-6.0, 3.0, 0.5), (0.1, 0.05, 0.0), (0, 0, 0), 30.0, GameState.DRIVING)
        for i in range(int(T / dt))
    ]


class _Rows:
    def __init__(self):
        self.rows = []

    def __call__(self, pipe, row):
        self.rows.append(row)


def _pipe(T=40.0, **kw):
    ctl = Controls()
    rec = _Rows()
    pipe = Pipeline(ReplaySource(_braking(T)), rate=100, controls=ctl, observers=[rec], ramp_time=1.0, **kw)
    pipe.source.open()
    pipe.sink.open(pipe.limits)
    return pipe, ctl, rec


def _run(pipe, t0, t1):
    for k in range(round(t0 / pipe.dt), round(t1 / pipe.dt)):
        pipe.tick(k * pipe.dt)


def _tilt(row):
    return math.hypot(row[IDX["target_roll_rad"]], row[IDX["target_pitch_rad"]])


# ------------------------------------------------------------------------------ controls
def test_gain_requests_are_bounded():
    c = Controls()
    for bad in ({"master": 2.0}, {"heave": -0.1}, {"tilt": math.nan}, {"rotation": math.inf}, {"master": True}):
        with pytest.raises(p3dof.InvalidInputError):
            c.set_gains(**bad)
    with pytest.raises(p3dof.InvalidInputError, match="valid: master, heave, tilt, rotation"):
        c.set_gains(yaw=1.0)
    assert c.gains.as_tuple() == (1.0, 1.0, 1.0, 1.0)  # nothing changed
    assert c.set_gains(master=0.5, tilt=2).as_tuple() == (0.5, 1.0, 2.0, 1.0)


def test_estop_latches_and_resume_waits_for_reset():
    c = Controls()
    calls = []

    def boom():
        calls.append("estop")
        raise RuntimeError("link down")

    c.on_estop(boom, lambda: calls.append("reset"))
    errors = c.press_estop()
    assert c.estop and c.paused and calls == ["estop"] and "link down" in errors[0]  # the latch holds
    with pytest.raises(p3dof.InvalidInputError, match="e-stop is latched"):
        c.resume()
    c.reset_estop()
    assert not c.estop and c.paused and calls == ["estop", "reset"]  # still paused after the reset
    c.resume()
    assert not c.paused


def test_pause_eases_out_and_resume_eases_in():
    pipe, ctl, rec = _pipe()
    _run(pipe, 0, 6)  # ramped in, tilt at its cap
    full = _tilt(rec.rows[-1])
    assert full > math.radians(8)
    ctl.pause()
    _run(pipe, 6, 6.3)
    mid = _tilt(rec.rows[-1])
    assert 0.05 * full < mid < full  # easing out, not a jump
    _run(pipe, 6.3, 7.2)
    assert _tilt(rec.rows[-1]) == 0.0 and rec.rows[-1][IDX["active"]] == 0.0  # at the park pose
    assert pipe.counters.watchdog_trips == 0  # a pause is not a telemetry loss
    ctl.resume()
    _run(pipe, 7.2, 7.5)
    assert 0 < _tilt(rec.rows[-1]) < full
    _run(pipe, 7.5, 16)  # the cue's filters start again from rest (tilt rate limit 5 deg/s)
    assert _tilt(rec.rows[-1]) == pytest.approx(full, rel=0.02)
    assert pipe.counters.limit_violations == pipe.counters.rate_violations == 0


def test_estop_stops_commanding_until_reset_and_resume():
    pipe, ctl, rec = _pipe()
    _run(pipe, 0, 3)
    ctl.press_estop()
    assert np.all(pipe.sink.bank.velocity == 0)  # the simulated drivers stop dead
    frozen = pipe.commanded.copy()
    _run(pipe, 3, 5)
    assert np.array_equal(pipe.commanded, frozen) and pipe.counters.estop_ticks == 200
    ctl.reset_estop()
    _run(pipe, 5, 6)
    assert np.allclose(pipe.commanded, pipe.actual, atol=0.01)  # paused: not driven by the cue
    assert rec.rows[-1][IDX["active"]] == 0.0
    ctl.resume()
    _run(pipe, 6, 12)
    assert rec.rows[-1][IDX["active"]] == 1.0
    assert pipe.counters.limit_violations == pipe.counters.rate_violations == 0


def test_park_goes_home_within_the_limits():
    pipe, ctl, rec = _pipe()
    _run(pipe, 0, 5)
    assert np.abs(pipe.commanded).max() > math.radians(3)
    ctl.park()
    _run(pipe, 5, 9)
    assert np.abs(pipe.commanded).max() < 1e-9
    steps = np.abs(np.diff([r[IDX["commanded1_rad"] : IDX["commanded3_rad"] + 1] for r in rec.rows], axis=0))
    assert steps.max() <= pipe.limits.rate * pipe.dt * (1 + 1e-9)


def test_live_gains_ramp_and_scale_the_cue():
    pipe, ctl, rec = _pipe()
    _run(pipe, 0, 8)
    full = _tilt(rec.rows[-1])
    ctl.set_gains(master=0.2)
    _run(pipe, 8, 8.5)
    assert pipe.cueing.live[0] == pytest.approx(1.0 - GAIN_RAMP_PER_S * 0.5, abs=0.011)  # ramping, not jumping
    _run(pipe, 8.5, 16)
    assert pipe.cueing.live[0] == pytest.approx(0.2)
    assert _tilt(rec.rows[-1]) < 0.6 * full  # tilt = asin(0.2 * a / g), well under the 12 deg cap
    # once settled, the same cue as a profile with every gain at 0.2
    prof = load_profile()
    prof.heave.gain = prof.tilt.gain_pitch = prof.tilt.gain_roll = prof.rotation.gain_roll = 0.2
    prof.rotation.gain_pitch = 0.2
    ref, _, rec2 = _pipe(profile=prof)
    _run(ref, 0, 16)
    got, want = np.array(rec.rows[-1][10:13]), np.array(rec2.rows[-1][10:13])
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-6)


@given(
    st.lists(
        st.tuples(
            st.integers(0, 300),
            st.sampled_from(["pause", "resume", "park", "estop", "reset", "gains"]),
            st.floats(0, 1.5),
        ),
        max_size=12,
    )
)
@settings(max_examples=25, deadline=None)
def test_any_control_sequence_keeps_the_commands_in_limits(actions):
    """Every command within the position limit and within rate * dt of the one before — except the
    first after an e-stop reset, which continues from where the motors stopped (rate * dt from the
    actual position, not from the last command they did not finish)."""
    pipe, ctl, rec = _pipe(T=4.0)
    todo = sorted(actions)
    resets = set()
    for k in range(400):
        while todo and todo[0][0] == k:
            _, what, g = todo.pop(0)
            was = ctl.estop
            with contextlib.suppress(p3dof.InvalidInputError):  # resume while e-stopped
                {
                    "pause": ctl.pause,
                    "resume": ctl.resume,
                    "park": ctl.park,
                    "estop": ctl.press_estop,
                    "reset": ctl.reset_estop,
                    "gains": lambda g=g: ctl.set_gains(master=g),
                }[what]()
            if was and not ctl.estop:
                resets.add(k)
        pipe.tick(k * pipe.dt)
    c0, a0 = IDX["commanded1_rad"], IDX["actual1_rad"]
    cmd = np.array([r[c0 : c0 + 3] for r in rec.rows])
    act = np.array([r[a0 : a0 + 3] for r in rec.rows])
    assert np.isfinite(cmd).all() and np.abs(cmd).max() <= pipe.limits.position
    step = pipe.limits.rate * pipe.dt * (1 + 1e-9)
    for k in range(1, len(cmd)):
        ref = act[k - 1] if k in resets else cmd[k - 1]
        assert np.abs(cmd[k] - ref).max() <= step, (k, resets)
    assert pipe.counters.limit_violations == pipe.counters.rate_violations == 0


# --------------------------------------------------------------------------------- hub
def test_hub_is_bounded_and_counts_what_it_drops():
    hub = ViewHub(maxlen=10)
    for i in range(25):
        hub(None, (float(i),))
    rows = hub.take()
    assert [r[0] for r in rows] == list(range(15, 25)) and hub.dropped == 15
    assert hub.take() == []


# ------------------------------------------------------------------------------ server
def test_view_address_parsing():
    assert parse_view_address("8050") == parse_view_address("127.0.0.1:8050")
    assert parse_view_address("0.0.0.0:9").host == "0.0.0.0"
    assert parse_view_address("[::1]:9").loopback
    for bad in ("x", "1:2:x", "70000", "-1"):
        with pytest.raises(p3dof.InvalidInputError):
            parse_view_address(bad)


def _own_address():
    """A non-loopback IPv4 address of this machine, or None."""
    try:
        out = subprocess.run(["hostname", "-I"], capture_output=True, text=True, timeout=5).stdout.split()
    except (OSError, subprocess.SubprocessError):
        out = []
    for a in out:
        if "." in a and not a.startswith("127."):
            return a
    return None


class _Live:
    """A real pipeline on the wall clock in a thread with its view."""

    def __init__(self, address="127.0.0.1:0", token=None, profile_path=None, duration=20.0, sink=None):
        import threading

        self.controls = Controls()
        self.hub = ViewHub()
        self.pipe = Pipeline(open_source("sample"), sink, rate=100, controls=self.controls, observers=[self.hub])
        self.hub.pipeline = self.pipe
        self.server = ViewServer(
            self.hub,
            self.controls,
            parse_view_address(address),
            token=token,
            profile_path=profile_path,
            info={"mode": "live", "source": "sample", "solver": "closed-form", "sink": self.pipe.sink.name},
        )
        self.url = self.server.start()
        self.report = None
        self.thread = threading.Thread(target=self._run, args=(duration,), daemon=True)
        self.thread.start()

    def _run(self, duration):
        self.report = self.pipe.run_realtime(duration=duration)

    def stop(self):
        self.server.stop()

    def stop_run(self):
        """End the run now (e-stop: no parking wait) and the view."""
        self.controls.press_estop()
        self.pipe.stop()
        self.thread.join(timeout=10)
        self.server.stop()

    def base(self, host="127.0.0.1"):
        return f"http://{host}:{self.server.port}"


async def _request(method, url, **kw):
    async with aiohttp.ClientSession() as s, s.request(method, url, **kw) as r:
        try:
            body = await r.json()
        except aiohttp.ContentTypeError:
            body = await r.text()
        return r.status, body


def _http(method, url, **kw):
    return asyncio.run(_request(method, url, **kw))


@pytest.fixture
def live(tmp_path):
    lv = _Live(profile_path=tmp_path / "tuned.toml")
    time.sleep(0.5)
    yield lv
    lv.stop_run()


def test_status_stream_and_controls_on_loopback(live):
    code, st = _http("GET", live.base() + "/api/status")
    assert code == 200 and st["running"] and st["source"]["url"] == "sample"
    assert set(st["motors_rad"]) == {"desired", "commanded", "actual"} and st["limits"]["position_rad"] > 0

    async def stream():
        async with aiohttp.ClientSession() as s, s.ws_connect(live.base() + "/api/stream") as ws:
            hello = json.loads((await ws.receive()).data)
            scene = 0
            while True:
                m = await ws.receive()
                if m.type == aiohttp.WSMsgType.BINARY:
                    scene += 1
                    continue
                if json.loads(m.data)["type"] == "scene_ready":
                    break
            frames = [json.loads((await ws.receive()).data) for _ in range(6)]
            return hello, scene, frames

    hello, scene, frames = asyncio.run(stream())
    assert hello["type"] == "hello" and hello["fields"] == list(ROW_FIELDS)
    from p3dof.view.scene3d import RigScene

    rig = RigScene()
    assert scene == len(rig.setup_commands()) >= 20  # the URDF's visuals (+ the ghost plate, the camera)
    assert all(f["type"] == "frame" for f in frames)
    rows = [r for f in frames for r in f.get("rows", [])]
    ts = [r[0] for r in rows]
    assert len(rows) >= 5 and ts == sorted(ts) and ts[-1] > ts[0]  # the session advances
    last = frames[-1]
    assert len(last["scene"]) >= len(rig.names) and len(last["scene"][0][1]) == 16  # every visual placed
    assert set(last["usage"]["per_dof"]) == {"heave", "roll", "pitch"}

    code, body = _http("POST", live.base() + "/api/gains", json={"master": 0.5})
    assert code == 200 and body["controls"]["gains"]["master"] == 0.5
    code, body = _http("POST", live.base() + "/api/gains", json={"master": 7})
    assert code == 400 and "must be a number in [0, 1.5]" in body["error"]
    code, body = _http("POST", live.base() + "/api/pause", data="x", headers={"Content-Type": "text/plain"})
    assert code == 415
    code, body = _http("POST", live.base() + "/api/pause", json={}, headers={"Origin": "http://evil.example"})
    assert code == 403 and "cross-origin" in body["error"]
    code, body = _http(
        "POST", live.base() + "/api/pause", data="{not json", headers={"Content-Type": "application/json"}
    )
    assert code == 400
    code, body = _http("POST", live.base() + "/api/profile", json={})
    assert code == 200 and body["path"].endswith("tuned.toml")
    assert load_profile(body["path"]).heave.gain == pytest.approx(
        0.5 * load_profile().heave.gain
    )  # master 0.5 folded in
    code, body = _http("POST", live.base() + "/api/estop", json={})
    assert code == 200 and body["controls"]["estop"]
    code, body = _http("POST", live.base() + "/api/resume", json={})
    assert code == 400 and "latched" in body["error"]


def test_token_policy_on_a_non_loopback_bind():
    lv = _Live(address="0.0.0.0:0", duration=10.0)
    try:
        tok = lv.server.token
        assert tok and f"token={tok}" in lv.url
        code, _ = _http("GET", lv.base() + "/api/status")  # loopback client: read-only without the token
        assert code == 200
        code, body = _http("POST", lv.base() + "/api/pause", json={})
        assert code == 403 and "token" in body["error"]
        code, _ = _http("POST", lv.base() + "/api/pause", json={}, headers={"X-P3dof-Token": tok + "x"})
        assert code == 403
        code, _ = _http("POST", lv.base() + "/api/pause", json={}, headers={"X-P3dof-Token": tok})
        assert code == 200 and lv.controls.paused
        code, _ = _http("POST", lv.base() + "/api/estop", json={})  # e-stop: no token needed on loopback
        assert code == 200 and lv.controls.estop
        other = _own_address()
        if other is not None:  # a client on another address of this machine is not loopback
            code, body = _http("GET", lv.base(other) + "/api/status")
            assert code == 403
            code, _ = _http("GET", lv.base(other) + f"/api/status?token={tok}")
            assert code == 200
            code, _ = _http("POST", lv.base(other) + "/api/estop", json={})
            assert code == 403  # off loopback, even the e-stop needs the token
    finally:
        lv.stop_run()


def test_view_server_reports_a_busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        srv = ViewServer(ViewHub(), Controls(), parse_view_address(f"127.0.0.1:{port}"))
        with pytest.raises(p3dof.P3dofError, match="cannot serve the view"):
            srv.start()


def test_save_profile_keeps_comments_and_refuses_unwritable(tmp_path):
    p = save_profile(tmp_path / "p.toml", load_profile(), master=0.5, tilt=2.0)
    text = p.read_text()
    assert "# classical washout value" in text  # the bundled comments came along
    prof = load_profile(p)
    assert prof.heave.gain == pytest.approx(0.15) and prof.tilt.gain_pitch == 1.0 and prof.rotation.gain_roll == 0.5
    p2 = save_profile(p, prof, rotation=2.0)
    assert load_profile(p2).rotation.gain_roll == 1.0 and "# classical washout value" in p2.read_text()
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(p3dof.InvalidInputError, match="cannot write"):
            save_profile(ro / "x.toml", prof)
    with pytest.raises(p3dof.InvalidInputError, match="cannot write"):
        save_profile("/proc/p3dof-no/x.toml", prof)


# ---------------------------------------------------------------------------- terminal
def test_terminal_status_line_on_a_pty_and_in_a_log():
    pipe, ctl, _ = _pipe(T=3.0)
    master, slave = os.openpty()
    with os.fdopen(slave, "w") as tty:
        ts = TerminalStatus(tty, interval=0.0)
        pipe.observers.append(ts)
        _run(pipe, 0, 0.2)
        ts.close()
    out = os.read(master, 1 << 16).decode()
    os.close(master)
    assert out.count("\r") >= 10 and "pkt/s" in out and "margin" in out and "tick p50" in out
    assert "driving" in out
    log = io.StringIO()
    ts2 = TerminalStatus(log, log_interval=0.0)
    pipe.observers = [ts2]
    ctl.press_estop()
    _run(pipe, 0.2, 0.3)
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and all(line.startswith("p3dof: t ") for line in lines) and "E-STOP" in lines[-1]


def test_run_prints_a_status_line_when_not_a_tty():
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "run", "--source", "sample", "--duration", "6.5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "pkt/s" in ln]
    assert 1 <= len(lines) <= 2 and "motors" in lines[0] and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- replays
def test_demo_out_writes_a_self_contained_replay(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--duration", "4", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    html = (tmp_path / "replay.html").read_text()
    assert "<script src" not in html and "http://" not in html.split("<script>")[0]  # nothing fetched
    assert "MeshCat" in html and "p3dof demo" in html
    cols = read_motors_csv(tmp_path)
    assert len(cols["t_s"]) == 401


def test_replay_html_rejects_bad_input(tmp_path):
    with pytest.raises(p3dof.InvalidInputError):
        write_replay_html(tmp_path / "r.html", np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(p3dof.InvalidInputError, match="cannot write"):
        write_replay_html("/proc/p3dof/r.html", np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)))


def test_view_command_replays_a_run_and_refuses_bad_recordings(tmp_path):
    (tmp_path / "motors.csv").write_text("a,b\n1,2\n")
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "view", str(tmp_path), "--duration", "1", "--view", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0 and "not a p3dof motors.csv" in r.stderr and "Traceback" not in r.stderr
    run = tmp_path / "run"
    subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--duration", "2", "--out", str(run)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    replay = RunReplay(run, speed=20.0, loop=False)
    hub = ViewHub(maxlen=1000)
    assert replay.play(hub) == 201
    rows = hub.take()
    assert len(rows) == 201 and len(rows[0]) == len(ROW_FIELDS)
    # cue.csv fills the telemetry and the cue before the soft limit; run.json gives the geometry
    cue = np.loadtxt(run / "cue.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose([r[IDX["ax_mps2"]] for r in rows], cue[:, 1])
    np.testing.assert_allclose([r[IDX["raw_target_roll_rad"]] for r in rows], cue[:, 8])
    assert replay.geometry == p3dof.TABLE_I
    # an older run (motors.csv alone) still replays, with those panels empty
    old = tmp_path / "old"
    old.mkdir()
    (old / "motors.csv").write_bytes((run / "motors.csv").read_bytes())
    replay = RunReplay(old, speed=20.0, loop=False)
    hub = ViewHub(maxlen=1000)
    assert replay.play(hub) == 201 and math.isnan(hub.take()[0][IDX["ax_mps2"]])
    # controls: pause, seek (the plot window at once), speed; bad values refused
    replay = RunReplay(run, speed=1.0, loop=False)
    st = replay.control(play=False, seek_s=1.5, speed=4)
    assert st["playing"] is False and st["speed"] == 4.0
    for bad in ({"play": "yes"}, {"speed": 0}, {"speed": float("nan")}, {"seek_s": "x"}):
        with pytest.raises(p3dof.InvalidInputError):
            replay.control(**bad)
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "view", str(run), "--duration", "1.5", "--view", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and "view: http://127.0.0.1:" in r.stderr and "Traceback" not in r.stderr


_json = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=20),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=10), c, max_size=4),
    max_leaves=12,
)


@pytest.fixture(scope="module")
def idle_view(tmp_path_factory):
    """A view beside a pipeline that is not running (the server and controls are real)."""
    ctl, hub = Controls(), ViewHub()
    pipe = Pipeline(open_source("sample"), controls=ctl, observers=[hub])
    hub.pipeline = pipe
    srv = ViewServer(hub, ctl, profile_path=tmp_path_factory.mktemp("p") / "p.toml")
    srv.start()
    yield srv, ctl
    srv.stop()


@given(
    path=st.sampled_from(["gains", "pause", "resume", "park", "reset", "profile", "estop", "nope"]),
    body=_json,
    raw=st.binary(max_size=40),
    use_raw=st.booleans(),
)
@settings(max_examples=60, deadline=None)
def test_control_endpoints_never_fail_on_bad_bodies(idle_view, path, body, raw, use_raw):
    srv, ctl = idle_view
    url = f"http://127.0.0.1:{srv.port}/api/{path}"
    if use_raw:
        code, out = _http("POST", url, data=raw, headers={"Content-Type": "application/json"})
    else:
        code, out = _http("POST", url, data=json.dumps(body), headers={"Content-Type": "application/json"})
    assert code in (200, 400, 404, 405), (code, out)
    g = ctl.gains.as_dict()
    assert all(math.isfinite(v) and 0 <= v <= 2 for v in g.values()) and g["master"] <= 1.5
    if ctl.estop:
        ctl.reset_estop()


def test_save_profile_into_a_rig_files_inline_table(tmp_path):
    """A rig whose cueing profile is an inline [cueing.profile] table: the live gains go into that
    table, the rest of the rig file (comments included) is untouched and it still loads."""
    from p3dof.model.rig import Rig, template

    text = (
        template()
        .replace('profile = "default"', "")
        .replace(
            "[cueing]",
            "[cueing]\n\n[cueing.profile.heave]\ngain = 0.8   # my heave\n\n[cueing.profile.tilt]\ngain_roll = 1.1\n",
        )
    )
    rig_file = tmp_path / "rig.toml"
    rig_file.write_text(text)
    rig = Rig.load(rig_file)
    assert isinstance(rig.cueing, dict)
    prof = load_profile(rig.cueing)
    save_profile(rig_file, prof, master=0.5, table=("cueing", "profile"))
    new = rig_file.read_text()
    assert "# my heave" in new and "# p3dof rig file" in new  # comments kept
    again = load_profile(Rig.load(rig_file).cueing)
    assert again.heave.gain == pytest.approx(0.4) and again.tilt.gain_roll == pytest.approx(0.55)
    assert again.rotation.gain_roll == pytest.approx(0.5)
    with pytest.raises(p3dof.InvalidInputError, match="does not exist"):
        save_profile(tmp_path / "none.toml", prof, table=("cueing", "profile"))


def test_channel_gains_act_on_their_own_channel():
    """heave = 0 silences the heave washout only; rotation = 0 the rotational cue only; tilt = 0
    the tilt coordination only (each against the same run with all gains at 1)."""
    from p3dof.cueing import MotionCueing

    s = [TelemetrySample(i * 0.01, (-4.0, 2.0, 3.0 * math.sin(i * 0.05)), (0.2, -0.1, 0.0)) for i in range(300)]

    def run(**live):
        c = MotionCueing()
        c.live = (1.0, live.get("heave", 1.0), live.get("tilt", 1.0), live.get("rotation", 1.0))
        for x in s:
            c.update(x, 0.01)
        return c.last

    ref = run()
    assert all(abs(ref[k]) > 1e-4 for k in ("heave", "roll_tilt", "pitch_tilt", "roll_rot", "pitch_rot"))
    no_heave, no_tilt, no_rot = run(heave=0.0), run(tilt=0.0), run(rotation=0.0)
    assert (
        no_heave["heave"] == 0.0
        and no_heave["pitch_tilt"] == ref["pitch_tilt"]
        and no_heave["roll_rot"] == ref["roll_rot"]
    )
    assert no_tilt["roll_tilt"] == no_tilt["pitch_tilt"] == 0.0 and no_tilt["roll_rot"] == ref["roll_rot"]
    assert no_rot["roll_rot"] == no_rot["pitch_rot"] == 0.0 and no_rot["pitch_tilt"] == ref["pitch_tilt"]


def test_a_recorded_run_with_absurd_values_skips_those_rows(tmp_path):
    """A damaged motors.csv (1e308, inf in a row) is replayed without those rows (counted as
    malformed), never drawn: 1e308 would overflow the figures' arithmetic."""
    from p3dof.runtime.report import MOTORS_COLUMNS

    width = len(MOTORS_COLUMNS)
    rows = [",".join(MOTORS_COLUMNS)]
    for i in range(6):
        v = [i * 0.01] + [0.001 * i] * (width - 2) + [1.0]
        if i == 2:
            v[1] = 1e308
        if i == 3:
            v[2] = float("inf")
        rows.append(",".join(repr(x) for x in v))
    (tmp_path / "motors.csv").write_text("\n".join(rows) + "\n")
    cols = read_motors_csv(tmp_path)
    assert len(cols["t_s"]) == 4 and int(cols["_rejected"][0]) == 2
    assert np.all(np.abs(cols["desired1_rad"]) < 1.0)
