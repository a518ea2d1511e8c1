"""More games in, the controllers people own out: the generic UDP layout, the fake game senders,
and the output-string sinks (serial over a real pty, UDP on loopback), end to end through the CLI."""

import math
import os
import socket
import struct
import subprocess
import sys
import time
import urllib.parse

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.controllers.strings import SerialStringSink, UdpStringSink, parse_format
from p3dof.model.limits import MotorLimits
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import GameState, TelemetrySample, open_source, validate
from p3dof.telemetry.fake import FAKE_GAMES, FakeUdpSender
from p3dof.telemetry.generic import encode_generic, parse_layout
from tests.games import _check_brake_then_turn, _constant, _free_udp_port, _udp_run, run_concurrently

LIM = math.pi / 4


# --------------------------------------------------------------------------- generic UDP
def test_generic_text_layout_with_units_and_skips():
    lay = parse_layout("fields=t,_,ax,ay,az,wz,state&scale=1,1,9.80665,9.80665,9.80665,0.0174533,1&sep=;")
    s = lay.decode(b"12.5;999;-0.5;0.25;1.0;10;0", arrival=0.0)
    assert s.t == 12.5 and s.accel == pytest.approx((-0.5 * 9.80665, 0.25 * 9.80665, 9.80665))
    assert s.angular_velocity[2] == pytest.approx(math.radians(10), rel=1e-5) and s.state == GameState.DRIVING
    assert lay.decode(b"1;2;3;4;5;6;3", 0.0).state == GameState.MENU


def test_generic_binary_layout_and_named_scales():
    lay = parse_layout("fields=ax,ay,state&format=binary&types=<2fB&scale=ax:-1")
    s = lay.decode(struct.pack("<2fB", 2.0, 3.0, 1), arrival=7.0)
    assert s.t == 7.0 and s.accel[:2] == (-2.0, 3.0) and s.state == GameState.PAUSED
    assert lay.decode(encode_generic(lay, s), 7.0) == s  # the fake sender is the inverse


@pytest.mark.parametrize(
    "query, match",
    [
        ("", "required"),
        ("fields=ax,nope", "unknown field"),
        ("fields=ax,ax", "twice"),
        ("fields=ax&format=xml", "text or binary"),
        ("fields=ax,ay&format=binary&types=<f", "2 values"),
        ("fields=ax&format=binary&types=<4s", "numbers only|1 values"),
        ("fields=ax&format=binary&types=<q!", "not a struct format"),
        ("fields=ax,ay&scale=1", "one factor per field"),
        ("fields=ax&scale=ay:2", "not one of the fields"),
        ("fields=ax&scale=x", "numbers"),
        ("fields=ax&sep=ab", "one character"),
        ("fields=ax&colour=red", "unknown setting"),
    ],
)
def test_generic_layout_errors_say_what_is_wrong(query, match):
    with pytest.raises(p3dof.InvalidInputError, match=match):
        parse_layout(query)


@given(st.binary(max_size=80))
@settings(max_examples=200)
def test_generic_decoder_rejects_garbage_with_a_reason(data):
    for lay in (parse_layout("fields=t,ax,ay,az,state"), parse_layout("fields=ax,ay,state&format=binary&types=<2fB")):
        try:
            s = lay.decode(data, 0.0)
        except p3dof.TelemetryError as e:
            assert e.reason in ("bad_size", "malformed", "nonfinite", "bad_state")
        else:
            assert all(math.isfinite(v) for v in (*s.accel, s.t))


def test_each_fake_game_brakes_turns_and_survives_garbage():
    """End to end through each game's own format, one live UDP run per game (all at once): 2 s of
    braking lowers the nose, then a left turn lowers the right side (ISO conventions survive the
    encoding), while a malformed datagram every 25 packets is counted and the run goes on."""
    brake = _constant((-7.0, 0.0, 0.0), T=2.0)
    turn = [
        TelemetrySample(2.0 + s.t, (0.0, 7.0, 0.0), (0, 0, 0), (0, 0, 0), 20.0) for s in _constant((0, 0, 0), T=2.5)
    ]

    def run(game):
        sender = FakeUdpSender(game, "127.0.0.1", _free_udp_port(), rate=100, samples=brake + turn, garbage_every=25)
        return lambda: _udp_run(sender.url, sender, duration=4.0)

    reports = run_concurrently({g: run(g) for g in sorted(FAKE_GAMES)})
    bad = [msg for g, rep in reports.items() for msg in _check_brake_then_turn(g, rep)]
    assert not bad, bad
    assert set(reports) == set(FAKE_GAMES)


def test_paused_state_stops_motion_over_generic_udp():
    port = _free_udp_port()
    samples = _constant((-7.0, 0, 0), T=2.5) + [
        TelemetrySample(2.5 + i * 0.01, (-7.0, 0, 0), state=GameState.PAUSED) for i in range(400)
    ]
    sender = FakeUdpSender("generic-udp", "127.0.0.1", port, rate=100, samples=samples)
    rep = _udp_run(sender.url, sender, duration=5.5)
    assert rep.active[(rep.t > 1.0) & (rep.t < 2.3)].any()
    assert not rep.active[rep.t > 3.2].any() and np.abs(rep.commanded[-1]).max() < 1e-9


def test_fake_game_cli_says_how_to_receive_it():
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "fake-game", "outsim", "--port", str(_free_udp_port()), "--duration", "0.5"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0 and "p3dof run --source 'outsim://127.0.0.1:" in r.stdout and "sent" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "fake-game", "forza", "--layout", "fields=ax"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode != 0 and "only for generic-udp" in r.stderr and "Traceback" not in r.stderr


# ---------------------------------------------------------------------- output strings
def test_format_exact_bytes():
    f = parse_format(r"<A{m1:0-1023}><B{m2:0-1023:d4}>{m3:255-0:b8}\x7E{m1:0-65535:u16be}{m2:0-4095:x3}{{}}\r\n")
    out = f.render(np.array([0.0, LIM, -LIM]), LIM)
    assert out == b"<A512><B1023>\xff\x7e\x80\x00FFF{}\r\n"
    assert f.render(np.array([-LIM, -LIM, LIM]), LIM) == b"<A0><B0000>\x00\x7e\x00\x00000{}\r\n"
    assert parse_format("{m1:0-1000:u16le}").render(np.array([LIM, 0, 0]), LIM) == (1000).to_bytes(2, "little")


@pytest.mark.parametrize(
    "text, match",
    [
        ("<A>", "no motor placeholder"),
        ("{m4:0-1023}", "placeholders|m1, m2, m3"),
        ("{m1:0-1023:b8}", "b8 holds 0..255"),
        ("{m1:-5-1023:u16le}", "0..65535"),
        ("{m1:0-99999:d3}", "does not fit"),
        ("{m1:5-5}", "must differ"),
        ("{m1:0-1023:f32}", "FMT is"),
        ("{m1:0-10}}", "lone"),
        (r"{m1:0-10}\q", "escapes"),
        ("{m1}", "placeholders"),
    ],
)
def test_format_errors(text, match):
    with pytest.raises(p3dof.InvalidInputError, match=match):
        parse_format(text)


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=3, max_size=3))
def test_string_sink_clamps_and_holds_on_nan(vals):
    sink = UdpStringSink("udp-string://127.0.0.1:9?format={m1:0-1000}|{m2:0-1000}|{m3:0-1000}")
    sink.limits = MotorLimits()
    sink.frame(np.array([0.1, 0.2, 0.3]))
    out = sink.frame(np.array(vals)).decode().split("|")
    nums = [int(x) for x in out]
    assert all(0 <= n <= 1000 for n in nums)
    for v, n, prev in zip(vals, nums, (0.1, 0.2, 0.3)):
        want = prev if not math.isfinite(v) else max(-LIM, min(LIM, v))
        assert n == round((want + LIM) / (2 * LIM) * 1000)


def test_serial_string_sink_over_a_pty_decodes_what_was_sent():
    """A run of the bundled session into a pty: the reader decodes every frame back to angles."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    fmt = urllib.parse.quote(r"[A{m1:0-1023}][B{m2:0-1023}][C{m3:0-1023}]\n", safe="")
    sink = SerialStringSink(f"serial-string://{path}?format={fmt}&baud=115200")
    pipe = Pipeline(open_source("sample"), sink, rate=100)
    chunks = []
    os.set_blocking(master, False)

    def drain():
        while True:
            try:
                chunks.append(os.read(master, 65536))
            except BlockingIOError:
                return

    import threading

    stop = threading.Event()

    def reader():
        while not stop.is_set():
            drain()
            time.sleep(0.005)

    th = threading.Thread(target=reader)
    th.start()
    try:
        rep = pipe.run_realtime(duration=3.0)
    finally:
        time.sleep(0.1)
        stop.set()
        th.join()
        drain()
        os.close(master)
        os.close(slave)
    lines = b"".join(chunks).decode().replace("\r", "").split("\n")
    frames = [ln for ln in lines if ln.startswith("[A")]
    assert len(frames) >= sink.sent >= 1  # every frame counted arrived, whole (how many: wall clock, not asserted)
    vals = np.array(
        [[int(x) for x in ln.strip("[]ABC").replace("][B", ",").replace("][C", ",").split(",")] for ln in frames]
    )
    angles = vals / 1023.0 * 2 * LIM - LIM
    assert np.abs(angles).max() <= LIM + 1e-9 and np.abs(angles).max() > math.radians(5)
    np.testing.assert_allclose(angles[: len(rep.commanded)], rep.commanded[: len(angles)], atol=2 * LIM / 1023)
    assert np.abs(angles[-1]).max() < 2 * LIM / 1023  # parked, and the park frame sent last


def test_udp_string_run_through_the_cli_and_bad_urls():
    r_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    r_sock.bind(("127.0.0.1", 0))
    r_sock.settimeout(0.5)
    port = r_sock.getsockname()[1]
    fmt = urllib.parse.quote("{m1:0-255:b8}{m2:0-255:b8}{m3:0-255:b8}", safe="")
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "p3dof",
            "run",
            "--source",
            "sample",
            "--duration",
            "2",
            "--device",
            f"udp-string://127.0.0.1:{port}?format={fmt}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    got = []
    while True:
        try:
            got.append(r_sock.recv(64))
        except TimeoutError:
            if p.poll() is not None:
                break
    out, err = p.communicate(timeout=30)
    r_sock.close()
    assert p.returncode == 0, err
    assert len(got) >= 190 and all(len(g) == 3 for g in got) and "udp-string 127.0.0.1" in out
    assert max(max(abs(b - 127.5) for b in g) for g in got) > 10  # it moved
    for bad, match in (
        ("udp-string://127.0.0.1:9", "needs ?format"),
        ("udp-string://:9?format={m1:0-9}", "HOST:PORT"),
        ("serial-string://?format={m1:0-9}", "serial port"),
        ("serial-string:///dev/nonexistent-p3dof?format={m1:0-9}", "cannot open"),
    ):
        r = subprocess.run(
            [sys.executable, "-m", "p3dof", "run", "--source", "sample", "--duration", "1", "--device", bad],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode != 0 and match in r.stderr and "Traceback" not in r.stderr, (bad, r.stderr)


# --------------------------------------------------------------------------------- F1
from p3dof.telemetry import f1 as F1  # noqa: E402


def test_f1_layout_sizes_and_offsets():
    assert F1.HEADER.size == 29 and F1.CAR_MOTION.size == 60 and F1.MOTION_SIZE == 1349
    m = F1.encode_f1_motion(2024, 12.5, (1, 2, 3), (4, 5, 6), (0, 0, 1), (1, 0, 0), player=3)
    assert len(m) == 1349 and struct.unpack_from("<H", m, 0)[0] == 2024 and m[6] == 0
    assert struct.unpack_from("<f", m, 15)[0] == 12.5 and m[27] == 3  # sessionTime, playerCarIndex
    assert struct.unpack_from("<3f", m, 29 + 3 * 60 + 12) == (4.0, 5.0, 6.0)  # the player's velocity
    assert struct.unpack_from("<3h", m, 29 + 3 * 60 + 24) == (0, 0, 32767)  # forward, normalised int16
    assert len(F1.encode_f1_lapdata(2023, 0, 1)) == 1131 and len(F1.encode_f1_lapdata(2024, 0, 1)) == 1285
    s = F1.encode_f1_session(2025, 0, True)
    assert len(s) == 753 and s[43] == 1


def _f1_source():
    return F1.F1Source("127.0.0.1", 0, "f1://127.0.0.1:0")


@pytest.mark.parametrize("fmt", F1.F1_FORMATS)
def test_f1_acceleration_and_rates_from_the_world_vectors(fmt):
    """A car heading north (world Z), braking at 6 m/s^2 while yawing left at 0.5 rad/s: the decoder
    recovers both from velocity and direction differences, whatever the g-force fields say."""
    src = _f1_source()
    dt, w = 1 / 60, 0.5
    out = []
    for k in range(5):
        t = 10 + k * dt
        h = w * t  # heading, counter-clockwise seen from above = to the left
        fwd = (-math.sin(h), 0.0, math.cos(h))  # X east, Y up, Z north
        right = (math.cos(h), 0.0, math.sin(h))
        speed = 30 - 6 * (t - 10)
        vel = tuple(speed * c for c in fwd)
        out.append(src.decode(F1.encode_f1_motion(fmt, t, (0, 0, 0), vel, fwd, right, g_force=(9, 9, 9))))
    s = out[-1]
    assert s.angular_velocity[2] == pytest.approx(w, rel=2e-3) and abs(s.angular_velocity[0]) < 1e-3
    # d v/dt: -6 along forward, and the centripetal speed * w to the left
    assert s.accel[0] == pytest.approx(-6.0, abs=0.1) and s.accel[1] == pytest.approx(w * 29.9 * 1, rel=0.02)
    assert abs(s.accel[2]) < 1e-3 and s.speed == pytest.approx(30 - 6 * 4 * dt, rel=1e-5)
    assert out[0].accel == (0.0, 0.0, 0.0)  # no previous packet: no derivative


def test_f1_pitch_and_roll_signs():
    src = _f1_source()
    a = math.radians(5)
    nose_down = src.decode(
        F1.encode_f1_motion(2024, 1.0, (0, 0, 0), (0, 0, 0), (0, -math.sin(a), math.cos(a)), (1, 0, 0))
    )
    assert nose_down.orientation[1] == pytest.approx(a, abs=1e-3)
    right_down = src.decode(
        F1.encode_f1_motion(2024, 2.0, (0, 0, 0), (0, 0, 0), (0, 0, 1), (math.cos(a), -math.sin(a), 0))
    )
    assert right_down.orientation[0] == pytest.approx(a, abs=1e-3)


def test_f1_paused_and_pit_states_and_bad_packets():
    port = _free_udp_port()
    src = F1.F1Source("127.0.0.1", port, f"f1://127.0.0.1:{port}")
    src.open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(*packets):
        for p in packets:
            tx.sendto(p, ("127.0.0.1", port))
        time.sleep(0.05)
        return src.poll(0.0)

    mot = lambda t: F1.encode_f1_motion(2024, t, (0, 0, 0), (0, 0, 10), (0, 0, 1), (1, 0, 0))  # noqa: E731
    assert [s.state for s in send(mot(1.0))] == [GameState.DRIVING]
    assert [s.state for s in send(F1.encode_f1_lapdata(2024, 1.01, 2), mot(1.02))] == [GameState.IN_PIT]
    assert [s.state for s in send(F1.encode_f1_session(2024, 1.03, True), mot(1.04))] == [GameState.PAUSED]
    assert [
        s.state for s in send(F1.encode_f1_session(2024, 1.05, False), F1.encode_f1_lapdata(2024, 1.06, 0), mot(1.07))
    ] == [GameState.DRIVING]
    bad = [b"\x01\x02", struct.pack("<H", 2022) + bytes(1347), mot(1.1)[:-5], F1.encode_f1_lapdata(2024, 1.1, 1)[:-3]]
    bad.append(F1.encode_f1_motion(2024, 1.2, (0, 0, 0), (math.nan, 0, 0), (0, 0, 1), (1, 0, 0)))
    assert send(*bad) == []
    assert src.stats.rejected == {"bad_size": 3, "bad_format": 1, "nonfinite": 1}, src.stats.rejected
    src.close()
    tx.close()


@given(st.binary(min_size=29, max_size=1400))
@settings(max_examples=150)
def test_f1_decoder_never_raises_anything_but_a_rejection(data):
    src = _f1_source()
    for d in (data, struct.pack("<H", 2024) + data[2:6] + b"\x00" + data[7:]):
        try:
            validate(src.decode(d))  # a sample that reaches the cueing is valid, or a counted reason
        except p3dof.TelemetryError as e:
            assert e.reason


# ------------------------------------------------------------------------------ pose out
def test_pose_out_sends_the_forward_kinematics_of_the_actual_angles():
    from p3dof.controllers.pose_out import POSE_PACKET, PoseOut, decode_pose

    r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    r.bind(("127.0.0.1", 0))
    r.settimeout(0.5)
    port = r.getsockname()[1]
    out = PoseOut(f"udp://127.0.0.1:{port}")
    rows = []

    class Rec:
        def __call__(self, pipe, row):
            rows.append(row)

    pipe = Pipeline(open_source("sample"), rate=100, observers=[Rec(), out])
    pipe.run_realtime(duration=1.0)  # on the wall clock: the pose thread keeps up (offline it skips ticks)
    out.close()
    got = []
    while True:
        try:
            data = r.recv(100)
        except TimeoutError:
            break
        assert len(data) == POSE_PACKET.size == 40
        got.append(decode_pose(data))
    r.close()
    assert len(got) >= 50 and [g["seq"] for g in got] == sorted(g["seq"] for g in got)
    assert out.sent + out.skipped + out.errors >= len(rows) - 1 and out.errors == 0
    platform = p3dof.Platform()
    by_t = {row[0]: row for row in rows}
    for g in got[-5:]:  # the pose is the FK of the actual motors of that tick
        m = np.array(by_t[g["t_s"]][7:10])
        sol = platform.inverse(p3dof.Target(g["z_m"] - platform.home_height, g["roll_rad"], g["pitch_rad"]))
        np.testing.assert_allclose(sol.motor_angles, m, atol=1e-5)
        assert abs(g["x_m"] - sol.pose.x) < 1e-5 and abs(g["yaw_rad"] - sol.pose.yaw) < 1e-5
    for bad in ("tcp://1.2.3.4:5", "udp://:5", "udp://127.0.0.1:5?format=xml"):
        with pytest.raises(p3dof.InvalidInputError):
            PoseOut(bad)


def test_sinks_send_nothing_after_an_estop():
    """The e-stop at the sink's depth: a write racing the press is ignored, not sent and not an
    error; after the reset the sink sends again."""
    from p3dof.driver.emulator import Emulator
    from p3dof.driver.sink import DeviceSink
    from p3dof.runtime.sinks import SimulatedMotors

    r = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    r.bind(("127.0.0.1", 0))
    r.settimeout(0.2)
    sink = UdpStringSink(f"udp-string://127.0.0.1:{r.getsockname()[1]}?format={{m1:0-1000}}")
    sink.open(MotorLimits())
    sink.write(0.0, np.array([0.1, 0, 0]), 0.01)
    sink.estop()
    sink.write(0.01, np.array([0.2, 0, 0]), 0.01)
    sink.close()  # no park frame after an e-stop either
    got = []
    with pytest.raises(TimeoutError):
        while True:
            got.append(r.recv(64))
    assert got == [b"564"] and sink.sent == 1
    r.close()
    sim = SimulatedMotors()
    sim.open(MotorLimits())
    for k in range(20):
        a = sim.write(k * 0.01, np.array([0.3, 0.3, 0.3]), 0.01)
    assert np.abs(a).max() > 0
    sim.estop()
    for k in range(20):
        assert np.array_equal(sim.write(0.2 + k * 0.01, np.array([0.6, 0.6, 0.6]), 0.01), a)  # held
    sim.reset_estop()
    for k in range(20):
        b = sim.write(0.4 + k * 0.01, np.array([0.6, 0.6, 0.6]), 0.01)
    assert np.all(b > a)
    with Emulator("tcp") as emu:
        dev = DeviceSink(emu.url)
        dev.open(MotorLimits())
        dev.estop()
        dev.write(0.0, np.array([0.2, 0.2, 0.2]), 0.01)  # refused by the device, ignored here
        assert emu.device.estop and dev.device.stats.setpoints_sent == 0
        dev.reset_estop()
        dev.close()
