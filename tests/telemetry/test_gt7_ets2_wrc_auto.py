"""Gran Turismo 7, Euro Truck Simulator 2 / American Truck Simulator (scs-sdk-plugin) and EA SPORTS
WRC, and ``--source auto``.

Packets and pages are built to each game's public layout (offsets asserted here), decoded with the
signs checked (braking -> nose down, a left turn -> right side down), and sent live through each
game's fake; ``auto`` has to find every fake by itself, and applies the found game's profile."""

import importlib.util
import json
import math
import socket
import struct
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import GameState, TelemetrySample, open_source, validate
from p3dof.telemetry import eawrc as W
from p3dof.telemetry import gt7 as GT
from p3dof.telemetry import scs as SCS
from p3dof.telemetry.auto import UDP_GAMES, AutoSource
from p3dof.telemetry.f1 import WorldVectorKinematics
from p3dof.telemetry.fake import FAKE_GAMES, FakeUdpSender
from p3dof.telemetry.fake_gt7 import FakeGT7Console
from p3dof.telemetry.fake_shm import SHM_GAMES, FakeSharedMemoryGame
from tests.games import _free_udp_port, run_concurrently

needs_crypto = pytest.mark.skipif(
    importlib.util.find_spec("Crypto") is None, reason="GT7 needs pycryptodome: pip install 'p3dof[gt7]'"
)


def _signs(game, rep):
    """Braking lowers the nose, a left turn the right side: judged on the ticks whose sample was
    braking / turning (the last 10 of each, the most developed), not on a time window, so a loaded
    machine that runs the loop late changes the amounts, never the verdict."""
    braking = rep.active & (rep.telemetry[:, 0] < -5.0)
    turning = rep.active & (rep.telemetry[:, 1] > 5.0)
    if braking.sum() < 10 or turning.sum() < 10:
        return [f"{game}: {braking.sum()} braking and {turning.sum()} turning ticks"]
    pitch_b, roll_b = rep.target[braking, 2][-10:].mean(), rep.target[braking, 1][-10:].mean()
    roll_t = rep.target[turning, 1][-10:].mean()
    bad = []
    if not (pitch_b > math.radians(1) and abs(roll_b) < math.radians(0.5)):
        bad.append(f"{game}: braking pitch {pitch_b:.4f} roll {roll_b:.4f}")
    if not roll_t > math.radians(1):
        bad.append(f"{game}: left turn roll {roll_t:.4f}")
    if rep.summary.limit_violations or rep.summary.rate_violations:
        bad.append(f"{game}: limit violations")
    return bad


def _brake_turn():
    brake = [TelemetrySample(i * 0.01, (-7.0, 0, 0), speed=20.0) for i in range(200)]
    turn = [TelemetrySample(2.0 + i * 0.01, (0, 7.0, 0), speed=20.0) for i in range(300)]
    return brake + turn


# ----------------------------------------------------------------------------- Gran Turismo 7
@needs_crypto
def test_gt7_cipher_layout_and_iv_in_clear():
    p = GT.encode_gt7(1234, (1.0, 2.0, 30.0), (0.0, 0.0, 0.0, 1.0), position=(5.0, 6.0, 7.0), iv1=0xCAFEF00D)
    assert len(p) == 0x128 and struct.unpack_from("<I", p, 0x40)[0] == 0xCAFEF00D  # the seed stays in clear
    assert struct.unpack_from("<I", p, 0)[0] != GT.GT7_MAGIC  # the rest is encrypted
    plain = GT.decrypt_gt7(p)
    assert plain[:4] == b"0S7G" and struct.unpack_from("<I", plain)[0] == 0x47375330
    assert struct.unpack_from("<3f", plain, 0x04) == (5.0, 6.0, 7.0)  # position
    assert struct.unpack_from("<3f", plain, 0x10) == (1.0, 2.0, 30.0)  # velocity
    assert struct.unpack_from("<4f", plain, 0x1C) == (0.0, 0.0, 0.0, 1.0)  # rotation quaternion x, y, z, w
    assert struct.unpack_from("<i", plain, 0x70)[0] == 1234 and plain[0x90] & 0x0F == 3
    # the cipher is Salsa20 with the documented key and nonce (iv1 ^ 0xDEADBEAF, iv1): decrypting
    # with pycryptodome directly gives the same plain text
    from Crypto.Cipher import Salsa20

    nonce = struct.pack("<II", 0xCAFEF00D ^ 0xDEADBEAF, 0xCAFEF00D)
    direct = Salsa20.new(key=b"Simulator Interface Packet GT7 ver 0.0"[:32], nonce=nonce).decrypt(p)
    assert direct[:0x40] == plain[:0x40] and direct[0x44:] == plain[0x44:]
    for size, xor in ((0x13C, 0xDEADBEEF), (0x158, 0x55FABB4F)):  # GT7 1.42's longer packets
        q = GT.encode_gt7(7, (0, 0, 1.0), (0, 0, 0, 1.0), size=size)
        assert GT.GT7_SIZES[size] == xor and GT.decrypt_gt7(q)[:4] == b"0S7G"


@needs_crypto
def test_gt7_rejects_other_sizes_and_wrong_keys():
    with pytest.raises(p3dof.TelemetryError) as e:
        GT.decrypt_gt7(b"\0" * 100)
    assert e.value.reason == "bad_size"
    with pytest.raises(p3dof.TelemetryError) as e:
        GT.decrypt_gt7(bytes(range(256)) + bytes(40))
    assert e.value.reason == "bad_magic"
    wrong = bytearray(GT.encode_gt7(1, (0, 0, 1.0), (0, 0, 0, 1.0)))
    struct.pack_into("<I", wrong, 0x40, 0x11111111)  # another seed: the magic does not come out
    with pytest.raises(p3dof.TelemetryError, match="magic"):
        GT.decrypt_gt7(bytes(wrong))


def _gt7_run(velocities, rotations, flags=GT.FLAG_ON_TRACK):
    kin = WorldVectorKinematics()
    out = []
    for i, (v, q) in enumerate(zip(velocities, rotations)):
        out.append(GT.decode_gt7(GT.decrypt_gt7(GT.encode_gt7(600 + i, v, q, flags=flags)), kin))
    return out


@needs_crypto
def test_gt7_braking_and_left_turn_signs():
    # heading world +Z, braking at 6 m/s^2 (60 packets per second)
    s = _gt7_run([(0, 0, 30 - 6 * i / 60) for i in range(4)], [(0, 0, 0, 1.0)] * 4)[-1]
    assert s.accel == pytest.approx((-6.0, 0, 0), abs=1e-3) and s.t == pytest.approx(603 / 60)
    # yawing left (towards world +X: car X is left) at 0.5 rad/s at 20 m/s
    hs = [0.5 * i / 60 for i in range(4)]
    vel = [(20 * math.sin(h), 0.0, 20 * math.cos(h)) for h in hs]
    rot = [(0.0, math.sin(h / 2), 0.0, math.cos(h / 2)) for h in hs]
    s = _gt7_run(vel, rot)[-1]
    assert s.accel[1] == pytest.approx(10.0, rel=1e-3) and s.angular_velocity[2] == pytest.approx(0.5, rel=1e-3)
    assert s.orientation[2] == pytest.approx(hs[-1], abs=1e-6) and s.rpm == 4000.0 and s.gear == 3
    # nose down by 5 degrees: a rotation about the car's left axis (X)
    a = math.radians(5)
    s = _gt7_run([(0, 0, 20.0)] * 2, [(math.sin(a / 2), 0, 0, math.cos(a / 2))] * 2)[-1]
    assert s.orientation[1] == pytest.approx(a, abs=1e-6)


@needs_crypto
def test_gt7_flags_set_the_state():
    assert _gt7_run([(0, 0, 1.0)], [(0, 0, 0, 1.0)], GT.FLAG_ON_TRACK | GT.FLAG_PAUSED)[0].state == GameState.PAUSED
    assert _gt7_run([(0, 0, 1.0)], [(0, 0, 0, 1.0)], GT.FLAG_LOADING)[0].state == GameState.PAUSED
    assert _gt7_run([(0, 0, 1.0)], [(0, 0, 0, 1.0)], 0)[0].state == GameState.MENU
    with pytest.raises(p3dof.TelemetryError, match="quaternion"):
        _gt7_run([(0, 0, 1.0)], [(0, 0, 0, 0.0)])


def test_gt7_url_settings():
    src = open_source("gt7://192.168.1.20?listen=34001")
    assert src.consoles == [("192.168.1.20", 33739)] and src.port == 34001
    assert "heartbeat to 192.168.1.20:33739" in src.description
    assert open_source("gt7://").consoles == [("255.255.255.255", 33739)]
    with pytest.raises(p3dof.InvalidInputError, match="unknown setting"):
        open_source("gt7://1.2.3.4?colour=red")
    with pytest.raises(p3dof.InvalidInputError, match="listen"):
        open_source("gt7://1.2.3.4?listen=abc")


def test_gt7_nothing_without_a_heartbeat():
    console = FakeGT7Console("127.0.0.1", _free_udp_port(), samples=_brake_turn())
    with console:
        time.sleep(0.3)
    assert console.sent == 0 and console.heartbeats == 0


# ------------------------------------------------------------------- ETS2 / ATS, scs-sdk-plugin
def test_scs_layout_offsets():
    page = SCS.encode_scs_page(12.5, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3), speed=-4.0, rotation_turns=(0.25, 0.01, -0.02))
    assert len(page) == 32 * 1024 and SCS.SCS_NAME == "Local\\SCSTelemetry"
    assert page[0] == 1 and page[4] == 0  # sdkActive, paused
    assert struct.unpack_from("<Q", page, 8)[0] == 12_500_000  # time [us]
    assert struct.unpack_from("<II", page, 40) == (10, 1) and struct.unpack_from("<I", page, 52)[0] == 1
    assert struct.unpack_from("<f", page, 948)[0] == -4.0  # truck_f.speed
    assert struct.unpack_from("<3f", page, 1880) == pytest.approx((0.1, 0.2, 0.3))  # angular velocity [rot/s]
    assert struct.unpack_from("<3f", page, 1892) == pytest.approx((1.0, 2.0, 3.0))  # linear acceleration
    assert struct.unpack_from("<3d", page, 2224) == (0.25, 0.01, -0.02)  # heading, pitch, roll [turns]
    s = SCS.decode_scs(page)
    # local X right, Y up, Z back -> ISO (-z, -x, y); rotations per second -> rad/s
    assert s.accel == pytest.approx((-3.0, -1.0, 2.0))
    assert s.angular_velocity == pytest.approx((-0.3 * 2 * math.pi, -0.1 * 2 * math.pi, 0.2 * 2 * math.pi))
    assert s.orientation == pytest.approx((-0.02 * 2 * math.pi, -0.01 * 2 * math.pi, math.pi / 2))
    assert s.t == 12.5 and s.speed == 4.0 and s.gear == 5 and s.rpm == 1400.0


def test_scs_braking_left_turn_and_states():
    assert SCS.decode_scs(SCS.encode_scs_page(1.0, (0, 0, 7.0))).accel[0] == pytest.approx(-7.0)  # pushed back: +Z
    left = SCS.decode_scs(SCS.encode_scs_page(1.0, (-7.0, 0, 0), (0, 0.05, 0)))  # pushed left (-X), yawing left
    assert left.accel[1] == pytest.approx(7.0) and left.angular_velocity[2] > 0
    assert SCS.decode_scs(SCS.encode_scs_page(1.0, (0, 0, 0), paused=True)).state == GameState.PAUSED
    for page, reason in (
        (SCS.encode_scs_page(1.0, (0, 0, 0), active=False), "not_active"),
        (SCS.encode_scs_page(1.0, (0, 0, 0), revision=9), "bad_version"),
        (bytes(100), "bad_size"),
    ):
        with pytest.raises(p3dof.TelemetryError) as e:
            SCS.decode_scs(page)
        assert e.value.reason == reason
    src = SCS.SCSSharedMemorySource("scs-shm://", views={SCS.SCS_NAME: SCS.encode_scs_page(2.0, (0, 0, 1.0), game=2)})
    assert len(src.poll(0.0)) == 1 and src.poll(0.0) == []  # a new sample only when the time moves
    assert "American Truck Simulator" in src.description


@needs_crypto
def test_gt7_scs_and_eawrc_live_through_their_fakes(tmp_path):
    """All three at once (the runs mostly sleep): the fake console streams after the heartbeat, the
    fake truck writes the plugin's page, the fake rally car sends the wrc structure (with a garbage
    datagram every 25 packets); braking lowers the nose, then the left turn the right side."""
    console = FakeGT7Console("127.0.0.1", _free_udp_port(), samples=_brake_turn())
    gt7 = open_source(f"gt7://127.0.0.1:{console.address[1]}?listen={_free_udp_port()}")

    truck = FakeSharedMemoryGame("scs-shm", tmp_path, samples=_brake_turn())
    rally = FakeUdpSender("eawrc", "127.0.0.1", _free_udp_port(), rate=100, samples=_brake_turn(), garbage_every=25)
    pipes = {
        "gt7": Pipeline(gt7, rate=100),
        "scs-shm": Pipeline(open_source(truck.url), rate=100),
        "eawrc": Pipeline(open_source(rally.url), rate=100),
    }

    def run(pipe, fake):  # the pipeline is built first: the fake's session starts with the run
        def go():
            with fake:
                return pipe.run_realtime(duration=4.0)

        return go

    fakes = {"gt7": console, "scs-shm": truck, "eawrc": rally}
    reports = run_concurrently({g: run(pipes[g], fakes[g]) for g in fakes})
    bad = [m for g, rep in reports.items() for m in _signs(g, rep)]
    assert not bad, bad
    assert console.heartbeats >= 1 and gt7.heartbeats >= 1
    assert reports["gt7"].summary.game == "Gran Turismo 7"
    assert reports["scs-shm"].summary.game == "Euro Truck Simulator 2"
    assert all(rep.summary.telemetry["accepted"] > 50 for rep in reports.values())
    assert set(reports["eawrc"].summary.telemetry["rejected"]) == {"bad_size"}  # the garbage, counted
    assert reports["gt7"].summary.telemetry["rejected"] == {} == reports["scs-shm"].summary.telemetry["rejected"]


# ------------------------------------------------------------------------------- EA SPORTS WRC
def test_eawrc_builtin_layout_offsets():
    lay = W.DEFAULT_LAYOUT
    assert lay.size == 237 and len(W.WRC_CHANNELS) == 59 and lay.names[0] == "packet_uid"
    off = {}
    o = 0
    for name, code in zip(lay.names, lay.codes):
        off[name] = o
        o += struct.calcsize("<" + code)
    # offsets the public readers agree on
    assert (off["vehicle_gear_index"], off["vehicle_speed"]) == (37, 41)
    assert (off["vehicle_velocity_z"], off["vehicle_acceleration_x"], off["stage_length"]) == (69, 73, 229)
    p = W.encode_eawrc(3.5, (1.0, 2.0, 3.0), (0, 0, 1.0), (1.0, 0, 0), rpm=6100.0, gear=10)
    assert struct.unpack_from("<f", p, 8)[0] == 3.5 and struct.unpack_from("<3f", p, 61) == (1.0, 2.0, 3.0)
    s = W.decode_eawrc(p, lay, WorldVectorKinematics())
    assert s.gear == -1 and s.rpm == pytest.approx(6100.0) and s.speed == pytest.approx(math.sqrt(14))


def test_eawrc_braking_and_left_turn_signs():
    kin = WorldVectorKinematics()
    for i in range(3):  # world Z forward, braking at 6 m/s^2
        s = W.decode_eawrc(
            W.encode_eawrc(i / 60, (0, 0, 30 - 6 * i / 60), (0, 0, 1.0), (1.0, 0, 0)), W.DEFAULT_LAYOUT, kin
        )
    assert s.accel == pytest.approx((-6.0, 0, 0), abs=1e-3)
    kin = WorldVectorKinematics()
    for i in range(3):  # heading turning towards world +X (left) at 0.5 rad/s
        h = 0.5 * i / 60
        f, left = (math.sin(h), 0, math.cos(h)), (math.cos(h), 0, -math.sin(h))
        s = W.decode_eawrc(W.encode_eawrc(i / 60, tuple(20 * c for c in f), f, left), W.DEFAULT_LAYOUT, kin)
    assert s.accel[1] == pytest.approx(10.0, rel=1e-3) and s.angular_velocity[2] == pytest.approx(0.5, rel=1e-3)
    with pytest.raises(p3dof.TelemetryError) as e:
        W.decode_eawrc(b"\0" * 264, W.DEFAULT_LAYOUT, kin)
    assert e.value.reason == "bad_size"


def test_eawrc_layout_from_the_games_own_json_files(tmp_path):
    # a custom structure the way the game's files describe one: a header channel, another order
    chans = [("packet_4cc", "fourcc"), *reversed(W.WRC_CHANNELS)]
    W.write_game_files(tmp_path, chans, structure="p3dof", header=("packet_4cc",))
    src = open_source(f"eawrc://127.0.0.1:0?telemetry={tmp_path}&structure=p3dof")
    assert src.layout.size == 241 and src.layout.names[0] == "packet_4cc" and src.layout.names[1] == "stage_length"
    assert "p3dof.json" in src.description
    kin = WorldVectorKinematics()
    for i in range(3):
        p = W.encode_eawrc(i / 60, (0, 0, 30 - 6 * i / 60), (0, 0, 1.0), (1.0, 0, 0), layout=src.layout)
        s = W.decode_eawrc(p, src.layout, kin)
    assert s.accel[0] == pytest.approx(-6.0, abs=1e-3)
    # the game's own udp/NAME.json wins over readme/udp/NAME.json, and it may be UTF-16
    (tmp_path / "udp").mkdir()
    doc = json.loads((tmp_path / "readme" / "udp" / "p3dof.json").read_text())
    doc["packets"][0]["channels"] = doc["packets"][0]["channels"][:-3]  # drops three (not motion) channels
    (tmp_path / "udp" / "p3dof.json").write_bytes(json.dumps(doc).encode("utf-16"))
    assert W.layout_from_game_files(tmp_path, "p3dof").size < src.layout.size


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda ch, st: st["packets"][0]["channels"].remove("vehicle_velocity_x"), "lacks the motion"),
        (lambda ch, st: st["packets"][0]["channels"].append("no_such_channel"), "not in channels.json"),
        (
            lambda ch, st: (
                ch["channels"].append({"id": "odd", "type": "float16"}) or st["packets"][0]["channels"].append("odd")
            ),
            "unknown channel type",
        ),
        (lambda ch, st: st["packets"][0].update(id="session_start"), "no packet 'session_update'"),
    ],
)
def test_eawrc_game_file_errors_say_what_is_wrong(tmp_path, edit, match):
    W.write_game_files(tmp_path)
    cp, sp = tmp_path / "readme" / "channels.json", tmp_path / "readme" / "udp" / "wrc.json"
    ch, stc = json.loads(cp.read_text()), json.loads(sp.read_text())
    edit(ch, stc)
    cp.write_text(json.dumps(ch))
    sp.write_text(json.dumps(stc))
    with pytest.raises(p3dof.InvalidInputError, match=match):
        open_source(f"eawrc://127.0.0.1:0?telemetry={tmp_path}")


def test_eawrc_missing_or_garbled_files(tmp_path):
    with pytest.raises(p3dof.InvalidInputError, match="cannot read"):
        open_source(f"eawrc://?telemetry={tmp_path}")
    W.write_game_files(tmp_path)
    (tmp_path / "readme" / "channels.json").write_bytes(b"\xff\x00{garbled")
    with pytest.raises(p3dof.InvalidInputError, match="not a JSON"):
        open_source(f"eawrc://?telemetry={tmp_path}")
    with pytest.raises(p3dof.InvalidInputError, match="needs"):
        open_source("eawrc://?structure=wrc")


@given(st.binary(min_size=0, max_size=400))
@settings(max_examples=100)
def test_new_decoders_only_reject(data):
    """Garbage is a counted rejection with a reason, or a valid sample; never an exception."""
    kin = WorldVectorKinematics()
    for decode in (
        lambda b: GT.decode_gt7(GT.decrypt_gt7(b), kin),
        lambda b: GT.decode_gt7(b.ljust(0x128, b"\0"), kin),
        lambda b: W.decode_eawrc(b.ljust(237, b"\0")[:237] if len(b) > 200 else b, W.DEFAULT_LAYOUT, kin),
        lambda b: SCS.decode_scs(b"\x01\0\0\0" + b.ljust(SCS.PAGE, b"\0")),
    ):
        try:
            validate(decode(data))
        except p3dof.TelemetryError as e:
            assert e.reason


# -------------------------------------------------------------------------------- --source auto
def _auto(tmp_path, ports, consoles=()):
    games = tuple((scheme, ports[scheme]) for scheme, _ in UDP_GAMES)
    return AutoSource(
        "auto",
        directory=str(tmp_path),
        consoles=list(consoles) or ["127.0.0.1:9"],
        host="127.0.0.1",
        udp_games=games,
    )


def _ports():
    shared = _free_udp_port()  # F1, DiRT and EA WRC share one port, as at 20777
    ports = {s: _free_udp_port() for s in ("forza", "pcars2", "outsim", "xplane", "dcs", "gt7")}
    return {**ports, "f1": shared, "codemasters": shared, "eawrc": shared}


def _wait_for_game(src, timeout=5.0):
    t0 = time.monotonic()
    with src:
        while src.chosen is None and time.monotonic() - t0 < timeout:
            src.poll(time.monotonic() - t0)
            time.sleep(0.005)
        return src.chosen_url


@pytest.mark.parametrize(
    "game",
    [
        *sorted(set(FAKE_GAMES) - {"generic-udp"}),
        pytest.param("gt7", marks=needs_crypto),
        *sorted(SHM_GAMES.keys() - {"ac-shm"}),
    ],
)
def test_auto_finds_each_fake_game(tmp_path, game):
    ports = _ports()
    if game == "gt7":
        fake = FakeGT7Console("127.0.0.1", _free_udp_port(), samples=_brake_turn())
        src = _auto(tmp_path, ports, consoles=[f"127.0.0.1:{fake.address[1]}"])
    elif game in SHM_GAMES:
        fake = FakeSharedMemoryGame(game, tmp_path, samples=_brake_turn())
        src = _auto(tmp_path, ports)
    else:
        fake = FakeUdpSender(game, "127.0.0.1", ports[game], rate=100, samples=_brake_turn())
        src = _auto(tmp_path, ports)
    with fake:
        url = _wait_for_game(src)
    assert url is not None and url.split("://")[0] == game, (game, url)
    assert src.game and src.stats.accepted >= 3 and "found by auto" in src.description


def test_auto_takes_the_first_and_ignores_the_others(tmp_path):
    ports = _ports()
    src = _auto(tmp_path, ports)
    with FakeUdpSender("forza", "127.0.0.1", ports["forza"], rate=100, samples=_brake_turn()):
        assert _wait_for_game(src) == f"forza://127.0.0.1:{ports['forza']}"
    src.open()  # open again after the lock: nothing to bind
    with FakeUdpSender("outsim", "127.0.0.1", ports["outsim"], rate=100, samples=_brake_turn()):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", ports["outsim"]))  # the other games' ports were let go
        assert src.chosen_url.startswith("forza://")


def test_auto_says_when_a_port_is_taken_and_unknown_settings(tmp_path):
    ports = _ports()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", ports["dcs"]))
        src = _auto(tmp_path, ports)
        src.open()
        try:
            assert ports["dcs"] in src.skipped and ports["forza"] not in src.skipped
            assert "any game: UDP ports" in src.description
        finally:
            src.close()
    with pytest.raises(p3dof.InvalidInputError, match="unknown setting"):
        open_source("auto://?colour=red")
    assert isinstance(open_source("auto"), AutoSource) and isinstance(open_source("auto://?gt7=10.0.0.2"), AutoSource)


def test_auto_live_run_applies_the_games_profile_and_names_it(tmp_path, capfd):
    """``p3dof run --source auto`` with a rig whose [cueing.sources.scs-shm] profile inverts the
    pitch: the fake truck (braking all along) is found, its profile applies (braking now lifts the
    nose), and the summary names the game."""
    from p3dof.cli import main
    from p3dof.model.rig import template

    rig = tmp_path / "rig.toml"
    rig.write_text(template() + "\n[cueing.sources.scs-shm.tilt]\ninvert_pitch = true\n")
    shm = tmp_path / "shm"
    braking = [TelemetrySample(i * 0.01, (-7.0, 0, 0), speed=20.0) for i in range(6000)]
    argv = ["run", "--source", f"auto://?dir={shm}", "--duration", "2.5", "--rig", str(rig), "--json"]
    with FakeSharedMemoryGame("scs-shm", shm, samples=braking):
        code = main(argv)
    r = capfd.readouterr()
    assert code == 0, r.err
    assert "auto: found Euro Truck Simulator 2 on shared memory" in r.err
    assert "auto: cueing profile [cueing.sources.scs-shm] of the rig" in r.err
    summary = json.loads(r.out)
    assert summary["game"] == "Euro Truck Simulator 2" and summary["source"].startswith("auto -> scs-shm://")
    # nose down (the default for braking) turns motor 1 negative and motors 2, 3 positive (Table I
    # geometry: pitch +10 deg -> -27.8, +12.6, +12.6 deg); the inverted profile lifts the nose instead
    m1, m2 = summary["motors_deg"]["motor1"], summary["motors_deg"]["motor2"]
    assert m1["max"] > 2 and m1["min"] > -0.5 and m2["min"] < -2, summary["motors_deg"]


def test_auto_names_the_game_in_the_live_view_and_moves_its_save_target(tmp_path):
    """The CLI's detection hook on a real (not started) view server: the view's info names the
    game and the source, and "save to profile" writes into the game's table of the rig file."""
    import argparse

    from p3dof.cli.run import _on_detect
    from p3dof.model.rig import Rig, template
    from p3dof.runtime.controls import Controls
    from p3dof.view.hub import ViewHub
    from p3dof.view.policy import parse_view_address
    from p3dof.view.server import ViewServer

    rig_path = tmp_path / "rig.toml"
    rig_path.write_text(template() + "\n[cueing.sources.forza.tilt]\ngain_pitch = 0.5\n")
    rig = Rig.load(rig_path)
    ports = _ports()
    src = _auto(tmp_path, ports)
    pipe = Pipeline(src, rate=100)
    server = ViewServer(ViewHub(), Controls(), parse_view_address("127.0.0.1:0"), info={"source": "auto"})
    from p3dof.cueing import load_profile

    _on_detect(
        src, pipe, {"forza": load_profile(rig.cueing_by_source["forza"])}, argparse.Namespace(profile=None), rig, server
    )
    with FakeUdpSender("forza", "127.0.0.1", ports["forza"], rate=100, samples=_brake_turn()):
        assert _wait_for_game(src).startswith("forza://")
    assert server.info["game"] == "Forza (Data Out)" and server.info["source"].startswith("auto -> forza://")
    assert server.profile_path == rig_path and server.profile_table == ("cueing", "sources", "forza")
    assert pipe.profile.tilt.gain_pitch == 0.5


def test_fake_game_gt7_cli(capfd):
    from p3dof.cli import main

    port = _free_udp_port()
    assert main(["fake-game", "gt7", "--port", str(port), "--duration", "0.3"]) == 0
    r = capfd.readouterr()
    assert f"gt7://127.0.0.1:{port}" in r.out and "0 heartbeats, sent 0 packets" in r.err
    assert main(["fake-game", "gt7", "--rate", "30", "--duration", "0.3"]) != 0
    assert "60 Hz" in capfd.readouterr().err
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", port))
        assert main(["fake-game", "gt7", "--port", str(port), "--duration", "0.3"]) != 0
    err = capfd.readouterr().err
    assert "cannot listen" in err and "Traceback" not in err


@given(st.lists(st.binary(min_size=0, max_size=1500), min_size=1, max_size=20))
@settings(max_examples=40, deadline=None)
def test_every_auto_candidate_rejects_garbage(datagrams):
    """``auto`` offers every datagram of a port to each of its games: garbage is rejected by all,
    quietly, and never raises."""
    cands = [open_source(f"{scheme}://127.0.0.1:1") for scheme, _ in UDP_GAMES]
    for c in cands:
        c.quiet = True
        for d in datagrams:
            s = c.feed(d)
            if s is not None:
                validate(s)


def test_auto_does_not_pick_a_game_on_garbage(tmp_path):
    import random

    ports = _ports()
    src = _auto(tmp_path, ports)
    rng = random.Random(7)
    with src, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for _ in range(60):
            tx.sendto(
                rng.randbytes(rng.choice([24, 237, 264, 296, 538, 1349, rng.randrange(1, 1500)])),
                ("127.0.0.1", ports["f1"]),
            )
        time.sleep(0.1)
        assert src.poll(0.0) == [] and src.poll(0.1) == []
        assert src.chosen is None and src.stats.received == 60 and src.stats.accepted == 0


def test_scs_says_windows_only_without_dir():
    if sys.platform == "win32":
        pytest.skip("on Windows the mapping may exist")
    with pytest.raises(p3dof.TelemetryError, match="only on Windows"):
        open_source("scs-shm://").open()
    with pytest.raises(p3dof.TelemetryError, match="fake-game"):
        open_source("scs-shm://?dir=/nonexistent-p3dof").open()


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("gt7://999.1.1.1", "not an IPv4 address"),
        ("gt7://[::1]", "IPv4 address or host name"),
        ("gt7://a%20b", "IPv4 address or host name"),
        ("gt7://?listen=0", "not in 1..65535"),
        ("gt7://10.0.0.5:0", "1..65535"),
    ],
)
def test_gt7_urls_that_cannot_reach_a_console_are_refused(url, why):
    from p3dof.exceptions import InvalidInputError

    with pytest.raises(InvalidInputError, match=why):
        open_source(url)
    assert "ps5.local" in open_source("gt7://ps5.local").description
