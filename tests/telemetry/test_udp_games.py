"""More game sources: Project CARS 2 / AMS2, DiRT (Codemasters extradata), X-Plane and DCS World
(with the bundled Lua exporter run by a real Lua 5.1 interpreter and LuaSocket, as DCS runs it).

Packets are built from the published layouts (offsets asserted here), decoded, and sent live over
loopback; the live end-to-end runs through each game's fake are in ``tests/controllers/test_generic_fake_games_strings.py``."""

import math
import os
import shutil
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import GameState, TelemetrySample, open_source, validate
from p3dof.telemetry import codemasters as CM
from p3dof.telemetry import pcars2 as PC
from p3dof.telemetry import xplane as XP
from p3dof.telemetry.dcs import DCS_EXPORT_LUA, DcsSource, encode_dcs
from p3dof.telemetry.f1 import WorldVectorKinematics
from p3dof.telemetry.fake import FakeUdpSender
from p3dof.telemetry.flight import FlightKinematics


def _free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Live:
    """A source bound on loopback and a sender: send datagrams, poll what came of them."""

    def __init__(self, scheme):
        self.port = _free_udp_port()
        self.src = open_source(f"{scheme}://127.0.0.1:{self.port}")
        self.src.open()
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, *packets):
        for p in packets:
            self.tx.sendto(p, ("127.0.0.1", self.port))
        time.sleep(0.05)
        return self.src.poll(0.0)

    def close(self):
        self.src.close()
        self.tx.close()


# ----------------------------------------------------------------------- Project CARS 2 / AMS2
# the 559- and 538-byte layouts byte by byte: tests/telemetry/test_game_layouts.py


def test_pcars2_braking_and_left_turn_signs():
    brake = PC.decode_pcars2_telemetry(PC.encode_pcars2_telemetry((0, 0, 7.0), (0, 0, 0)), 0)  # pushed back: +Z
    assert brake.accel[0] == pytest.approx(-7.0)
    left = PC.decode_pcars2_telemetry(PC.encode_pcars2_telemetry((5.0, 0, 0), (0, -0.3, 0)), 0)
    assert left.accel[1] == pytest.approx(5.0) and left.angular_velocity[2] == pytest.approx(0.3)


def test_pcars2_game_state_packets_and_bad_packets():
    live = _Live("pcars2")
    tel = PC.encode_pcars2_telemetry((0, 0, 0), (0, 0, 0), speed=20)
    try:
        assert [s.state for s in live.send(tel)] == [GameState.DRIVING]
        for code, state in ((3, GameState.PAUSED), (1, GameState.MENU), (6, GameState.PAUSED), (2, GameState.DRIVING)):
            assert [s.state for s in live.send(PC.encode_pcars2_state(code), tel)] == [state]
        race = bytearray(308)
        race[10] = 1  # race definition: not motion, ignored
        bad = [b"\x00" * 5, tel[:-1], PC.encode_pcars2_state(2)[:-2], bytes(race)]
        nan = bytearray(tel)
        struct.pack_into("<f", nan, 100, math.nan)
        bad.append(bytes(nan))
        odd = bytearray(tel)
        odd[10] = 42
        bad.append(bytes(odd))
        assert live.send(*bad) == []
        assert live.src.stats.rejected == {"bad_size": 3, "nonfinite": 1, "bad_type": 1}, live.src.stats.rejected
        assert live.src.ignored == 1
    finally:
        live.close()


def test_pcars2_pause_stops_a_live_run():
    """The fake sends game-state packets; the paused state reaches the pipeline and stops the motion."""
    brake = [TelemetrySample(i * 0.01, (-7.0, 0, 0), speed=20.0) for i in range(250)]
    paused = [TelemetrySample(2.5 + i * 0.01, (-7.0, 0, 0), speed=20.0, state=GameState.PAUSED) for i in range(400)]
    sender = FakeUdpSender("pcars2", "127.0.0.1", _free_udp_port(), rate=100, samples=brake + paused)
    pipe = Pipeline(open_source(sender.url), rate=100)
    sender.start()
    try:
        rep = pipe.run_realtime(duration=5.0)
    finally:
        sender.stop()
    assert rep.active[(rep.t > 1.0) & (rep.t < 2.3)].any()
    assert not rep.active[rep.t > 3.5].any() and np.abs(rep.commanded[-1]).max() < 1e-9


# --------------------------------------------------------------------------- DiRT / Codemasters
def test_codemasters_layout_and_derivatives():
    assert CM.CODEMASTERS_SIZES == {264: 66, 280: 70}
    kin = WorldVectorKinematics()
    dt, w = 1 / 60, 0.4
    out = []
    for k in range(4):
        t = 3 + k * dt
        h = w * t  # turning left (counter-clockwise from above) in an X east, Y up, Z north world
        fwd = (-math.sin(h), 0.0, math.cos(h))
        right = (math.cos(h), 0.0, math.sin(h))
        v = 25 + 4 * (t - 3)
        p = CM.encode_codemasters(t, tuple(v * c for c in fwd), right, fwd)
        assert len(p) == 264 and struct.unpack_from("<f", p, 0)[0] == pytest.approx(t)
        assert struct.unpack_from("<3f", p, 44) == pytest.approx(right)  # m_xr.. at float 11
        assert struct.unpack_from("<3f", p, 56) == pytest.approx(fwd)  # m_xd.. at float 14
        out.append(CM.decode_codemasters(p, kin))
    s = out[-1]
    assert s.accel[0] == pytest.approx(4.0, abs=0.05) and s.accel[1] > 9.0  # speeding up, centripetal left
    assert s.angular_velocity[2] == pytest.approx(w, rel=1e-2) and out[0].accel == (0.0, 0.0, 0.0)
    assert len(CM.encode_codemasters(1, (0, 0, 1), (1, 0, 0), (0, 0, 1), n=70)) == 280


def test_codemasters_pits_and_bad_packets():
    live = _Live("codemasters")
    try:
        base = CM.encode_codemasters(1.0, (0, 0, 10), (1, 0, 0), (0, 0, 1))
        pit = CM.encode_codemasters(1.02, (0, 0, 10), (1, 0, 0), (0, 0, 1), in_pits=1.0)
        assert [s.state for s in live.send(base, pit)] == [GameState.DRIVING, GameState.IN_PIT]
        nan = CM.encode_codemasters(1.1, (math.nan, 0, 10), (1, 0, 0), (0, 0, 1))
        zero = CM.encode_codemasters(1.2, (0, 0, 10), (0, 0, 0), (0, 0, 0))
        assert live.send(b"\x01" * 100, base[:-4], nan, zero) == []
        assert live.src.stats.rejected == {"bad_size": 2, "nonfinite": 1, "malformed": 1}, live.src.stats.rejected
    finally:
        live.close()


# ------------------------------------------------------------------------------------ X-Plane
def _xp_rows(t, pitch_deg=0.0, roll_deg=0.0, hdg_deg=90.0, v_east=60.0, v_up=0.0, v_south=0.0, pqr=(0, 0, 0)):
    return {
        1: (0.0, t, t),
        3: (0.0, 0.0, 120.0),
        16: (pqr[1], pqr[0], pqr[2]),
        17: (pitch_deg, roll_deg, hdg_deg, hdg_deg),
        21: (0.0, 0.0, 0.0, v_east, v_up, v_south),
    }


def test_xplane_rows_offsets_and_signs():
    p = XP.encode_xplane(_xp_rows(10.0, pitch_deg=5.0, roll_deg=10.0, pqr=(0.1, 0.2, 0.3)))
    assert p[:4] == b"DATA" and len(p) == 5 + 5 * 36
    assert struct.unpack_from("<i8f", p, 5 + 3 * 36)[:4] == (17, 5.0, 10.0, 90.0)
    kin = FlightKinematics()
    s = XP.decode_xplane(p, kin, 0.0)
    assert s.t == 10.0 and s.speed == pytest.approx(120 * 0.514444)
    assert s.orientation[0] == pytest.approx(math.radians(10)) and s.orientation[1] == pytest.approx(-math.radians(5))
    assert s.angular_velocity == pytest.approx((0.1, -0.2, -0.3))  # P right wing down, Q nose up, R nose right
    # flying east, level, slowing by 5 m/s in 0.1 s: -50 m/s^2 along forward; climbing: + up
    s2 = XP.decode_xplane(XP.encode_xplane(_xp_rows(10.1, v_east=55.0, v_up=1.0)), kin, 0.0)
    assert s2.accel == pytest.approx((-50.0, 0.0, 10.0), abs=1e-3)
    # heading east, the velocity turning toward south (right): lateral acceleration to the right (-y)
    s3 = XP.decode_xplane(XP.encode_xplane(_xp_rows(10.2, v_east=55.0, v_up=1.0, v_south=2.0)), kin, 0.0)
    assert s3.accel[1] == pytest.approx(-20.0, abs=1e-3)


def test_xplane_missing_rows_pause_and_garbage():
    live = _Live("xplane")
    try:
        got = live.send(XP.encode_xplane(_xp_rows(1.0)), XP.encode_xplane(_xp_rows(1.02)))
        assert [s.state for s in got] == [GameState.DRIVING] * 2
        stalled = [XP.encode_xplane(_xp_rows(1.02)) for _ in range(3)]  # the sim clock stops: paused
        assert [s.state for s in live.send(*stalled)] == [GameState.DRIVING, GameState.PAUSED, GameState.PAUSED]
        assert [s.state for s in live.send(XP.encode_xplane(_xp_rows(1.04)))] == [GameState.DRIVING]
        rows = _xp_rows(1.06)
        del rows[21]
        bad = [XP.encode_xplane(rows), b"DATA*" + b"\x00" * 35, b"DREF0" + bytes(36)]
        assert live.send(*bad) == []
        assert live.src.stats.rejected == {"missing_rows": 1, "bad_size": 1, "bad_header": 1}, live.src.stats.rejected
    finally:
        live.close()
    with pytest.raises(p3dof.TelemetryError, match=r"rows 3 \(Speeds\), 4 \(Mach, VVI, g-load\), 16"):
        XP.decode_xplane(XP.encode_xplane(rows), FlightKinematics(), 0.0)


@given(st.binary(max_size=300))
@settings(max_examples=150)
def test_xplane_and_dcs_decoders_only_reject(data):
    for d in (data, b"DATA*" + data[: len(data) // 36 * 36], b"p3dof-dcs 1 " + data):
        for decode in (
            lambda b: XP.decode_xplane(b, FlightKinematics(), 0.0),
            DcsSource("127.0.0.1", 0, "dcs://").decode,
        ):
            try:
                validate(decode(d))
            except p3dof.TelemetryError as e:
                assert e.reason


# --------------------------------------------------------------------------------- DCS World
def test_dcs_datagrams_menu_and_bad_values():
    live = _Live("dcs")
    try:
        lat, lon = 42.0, 41.5
        m_per_deg = math.radians(1) * 6371000.0
        pk = [
            encode_dcs(5.0 + i * 0.02, lat + (50 * 0.02 * i) / m_per_deg, lon, 1000.0, 0.0, 0.0, 0.0, 50.0)
            for i in range(4)
        ]
        got = live.send(*pk)
        assert [s.state for s in got] == [GameState.DRIVING] * 4
        assert got[-1].accel == pytest.approx((0, 0, 0), abs=1e-3) and got[-1].speed == 50.0  # steady: no acceleration
        assert [s.state for s in live.send(b"p3dof-dcs 1 menu")] == [GameState.MENU]
        bad = [b"hello", b"p3dof-dcs 2 1 2 3 4 5 6 7 8", b"p3dof-dcs 1 1 2 3", b"p3dof-dcs 1 1 x 3 4 5 6 7 8"]
        bad += [b"p3dof-dcs 1 1 nan 3 4 5 6 7 8", b"p3dof-dcs 1 1 95 3 4 5 6 7 8", b"\xff\xfe"]
        assert live.send(*bad) == []
        assert live.src.stats.rejected == {"malformed": 4, "bad_format": 1, "nonfinite": 1, "out_of_range": 1}
    finally:
        live.close()


def test_dcs_exporter_script_is_bundled_and_installs_with_the_cli(tmp_path):
    assert os.path.isfile(DCS_EXPORT_LUA) and "LuaExportAfterNextFrame" in Path(DCS_EXPORT_LUA).read_text()
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "dcs-export", "--to", str(tmp_path)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "p3dof_export.lua").read_text() == Path(DCS_EXPORT_LUA).read_text()
    assert "dofile(lfs.writedir()..[[Scripts\\p3dof_export.lua]])" in r.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "p3dof", "dcs-export", "--to", str(tmp_path / "no" / "such")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode != 0 and "Traceback" not in bad.stderr and "no/such" in bad.stderr.replace("\\", "/")


_HARNESS = r"""
-- A stand-in for DCS's export environment: the API functions the exporter calls, a frame loop.
local socket = require("socket")
lfs = { writedir = function() return "./" end }
local t0 = socket.gettime()
local t = 0
function LoGetModelTime() return t end
function LoGetTrueAirSpeed() return 80 end
function LoGetSelfData()
  -- flying north at 80 m/s, speeding up at 2 m/s^2, in a right bank of 10 degrees
  local v = 80 + 2 * t
  local north = 80 * t + t * t
  return { LatLongAlt = { Lat = 42 + north / 111194.93, Long = 41.5, Alt = 1000 },
           Heading = 0.0, Pitch = 0.0, Bank = math.rad(10) }
end
dofile(arg[1])
LuaExportStart()
while socket.gettime() - t0 < tonumber(arg[2]) do
  t = socket.gettime() - t0
  LuaExportAfterNextFrame()
  socket.sleep(0.005)
end
LuaExportStop()
"""


def _lua():
    lua = shutil.which("lua5.1")
    if lua is None:
        pytest.skip("lua5.1 not installed (apt-get install lua5.1 lua-socket; CI installs them)")
    if subprocess.run([lua, "-e", "require('socket')"], capture_output=True).returncode != 0:
        pytest.skip("LuaSocket not installed (apt-get install lua-socket; CI installs it)")
    return lua


def test_dcs_exporter_runs_in_lua_and_feeds_the_source(tmp_path):
    """The shipped Lua file, run by Lua 5.1 with LuaSocket (DCS's own runtime), sending to a live
    dcs:// source: the source sees a 2 m/s^2 acceleration and the right bank."""
    lua = _lua()
    port = _free_udp_port()
    script = tmp_path / "p3dof_export.lua"
    script.write_text(Path(DCS_EXPORT_LUA).read_text().replace("local P3DOF_PORT = 7788", f"local P3DOF_PORT = {port}"))
    harness = tmp_path / "dcs.lua"
    harness.write_text(_HARNESS)
    src = open_source(f"dcs://127.0.0.1:{port}")
    src.open()
    proc = subprocess.Popen([lua, str(harness), str(script), "1.5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    got = []
    try:
        deadline = time.monotonic() + 10
        while proc.poll() is None and time.monotonic() < deadline:
            got += src.poll(0.0)
            time.sleep(0.01)
        got += src.poll(0.0)
    finally:
        proc.kill()
        src.close()
    _, err = proc.communicate()
    assert proc.returncode == 0, err.decode()
    assert len(got) > 50, (len(got), src.stats.as_dict())
    tail = got[len(got) // 2 :]
    assert np.median([s.accel[0] for s in tail]) == pytest.approx(2.0, abs=0.3)
    assert np.median([s.orientation[0] for s in tail]) == pytest.approx(math.radians(10), abs=1e-4)  # right side down
    assert src.stats.rejected_total == 0


# ------------------------------------------------------------------------------------- SMC3
def test_smc3_frames_exact_bytes_and_bad_urls():
    import math as m

    from p3dof.controllers.smc3 import ENABLE, Smc3Sink, smc3_format
    from p3dof.model.limits import MotorLimits
    from p3dof.model.rig import Rig
    from p3dof.model.rigschema import Smc3

    assert smc3_format(((100, 923), (900, 120), (0, 1023))) == (
        "[A{m1:100-923:u16be}][B{m2:900-120:u16be}][C{m3:0-1023:u16be}]"
    )
    rig = Rig(smc3=Smc3(pots=((100, 923), (900, 120), (0, 1023))))
    sink = Smc3Sink("smc3://?port=loop://", rig=rig)
    sink.open(MotorLimits())
    assert sink._ser.read(5) == ENABLE
    f = sink.frame(np.array([0.0, m.pi / 4, -m.pi / 2]))  # the last is clamped to -45 deg
    assert f == b"[A\x02\x00][B\x00\x78][C\x00\x00]"  # 512; motor 2 reversed: +limit -> 120; 0
    sink.close()
    for bad, match in (("smc3://", "serial port"), ("smc3://?port=loop://&speed=3", "unknown setting")):
        with pytest.raises(p3dof.InvalidInputError, match=match):
            Smc3Sink(bad)


def test_smc3_run_through_the_cli_into_a_pty(tmp_path):
    """`p3dof run --device smc3://PTY` with a rig file's pot ranges: a reader parsing the frames as
    the SMC3 firmware does (start byte, command, two data bytes, end byte) gets [ena], then targets
    that map back onto the run's commanded angles, the park frame last."""
    import os
    import threading

    from p3dof.model.rig import template

    rig = tmp_path / "rig.toml"
    rig.write_text(
        template().replace(
            "# [smc3.motor1]\n# pot_at_min = 100\n# pot_at_max = 923",
            "[smc3.motor1]\npot_at_min = 200\npot_at_max = 800\n[smc3.motor2]\npot_at_min = 900\npot_at_max = 120",
        )
    )
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.set_blocking(master, False)
    chunks, stop = [], threading.Event()

    def reader():
        while not stop.is_set():
            try:
                chunks.append(os.read(master, 65536))
            except BlockingIOError:
                time.sleep(0.005)

    th = threading.Thread(target=reader)
    th.start()
    try:
        r = subprocess.run(
            [
                *(sys.executable, "-m", "p3dof", "run", "--source", "sample", "--duration", "2", "--rig", str(rig)),
                *("--device", f"smc3://{path}", "--out", str(tmp_path / "run")),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        time.sleep(0.1)
        stop.set()
        th.join()
        os.close(master)
        os.close(slave)
    assert r.returncode == 0, r.stderr
    data = b"".join(chunks)
    assert data.startswith(b"[ena]")
    frames, i = [], 5
    while i + 5 <= len(data):  # the firmware's parser: '[' cmd hi lo ']'
        if data[i] == 0x5B and data[i + 4] == 0x5D:
            frames.append((chr(data[i + 1]), data[i + 2] * 256 + data[i + 3]))
            i += 5
        else:
            i += 1
    a = [v for c, v in frames if c == "A"]
    b = [v for c, v in frames if c == "B"]
    assert len(a) >= 150 and len(a) == len(b) and all(200 <= v <= 800 for v in a) and all(120 <= v <= 900 for v in b)
    cols = np.genfromtxt(tmp_path / "run" / "motors.csv", delimiter=",", names=True, comments="#")
    lim = math.pi / 4
    want_a = 200 + (cols["commanded1_rad"] + lim) / (2 * lim) * 600
    want_b = 900 + (cols["commanded2_rad"] + lim) / (2 * lim) * (120 - 900)
    n = min(len(want_a), len(a))
    assert np.abs(np.array(a[:n]) - want_a[:n]).max() <= 1.01 and np.abs(np.array(b[:n]) - want_b[:n]).max() <= 1.01
    assert max(a) - min(a) > 20  # it moved
    assert a[-1] == 500 and b[-1] == 510  # parked at home, the park frame last


def test_smc3_rig_settings_are_checked():
    import tomllib

    from p3dof.model.rig import Rig, RigError, template

    base = tomllib.loads(template())
    base["smc3"] = {"baud": 250000, "motor1": {"pot_at_min": 10, "pot_at_max": 1000}, "motor3": {"pot_at_max": 2000}}
    base["smc3"]["motor2"] = {"pot_at_min": 5, "pot_at_max": 5, "gain": 2}
    with pytest.raises(RigError) as e:
        Rig.from_dict(base)
    text = str(e.value)
    assert "smc3.motor3.pot_at_max: 2000 is outside [0, 1023]" in text and "must differ" in text
    assert "smc3.motor2.gain: unknown key" in text
    del base["smc3"]["motor2"], base["smc3"]["motor3"]
    rig = Rig.from_dict(base)
    assert rig.smc3.baud == 250000 and rig.smc3.pots == ((10, 1000), (100, 923), (100, 923))
    assert any(line.startswith("smc3: 250000 baud") for line in rig.describe())


def test_a_fake_game_says_where_it_sends_and_refuses_what_it_cannot_send_to():
    """An IPv6 host is bracketed in the URL it prints (a URL the source accepts), and the datagrams
    reach that source; a port 0 or a host that does not resolve is one clear error, not a sender
    that counts packets it never sent."""
    import socket as _socket
    import time as _time

    from p3dof.exceptions import InvalidInputError
    from p3dof.telemetry.fake import FakeUdpSender

    with pytest.raises(InvalidInputError, match="port"):
        FakeUdpSender("forza", "127.0.0.1", 0)
    with pytest.raises(InvalidInputError, match="cannot resolve"):
        FakeUdpSender("forza", "999.1.1.1", 5300)
    try:
        probe = _socket.socket(_socket.AF_INET6, _socket.SOCK_DGRAM)
        probe.bind(("::1", 0))
        port = probe.getsockname()[1]
        probe.close()
    except OSError:
        pytest.skip("no IPv6 loopback on this machine")
    sender = FakeUdpSender("forza", "::1", port, rate=100)
    assert sender.url == f"forza://[::1]:{port}"
    src = open_source(sender.url)
    src.open()
    sender.start()
    try:
        got = []
        end = _time.monotonic() + 10
        while not got and _time.monotonic() < end:
            got = src.poll(0.0)
            _time.sleep(0.02)
    finally:
        sender.stop()
        src.close()
    assert got and sender.sent > 0 and sender.send_errors == 0
