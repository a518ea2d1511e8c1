"""The games' current layouts (issue 24): pCARS2/AMS2 patch 5 (559 B) and patch 3 (538 B), rF2's
1888-byte records with the player found through the scoring page, RaceRoom r3e.h 2.x/3.1/3.3/3.5,
X-Plane's usual rows 3/4/16/17 (g-loads) and 17/21, ACC's lateral and yaw, iRacing without gravity.

Each decoder test builds its packet or mapping byte by byte from the layout the game's header gives
(field types, or offsets compiled from the header, cited in each module), independently of the
encoders; each live test runs the fake game in that layout through a real source and the pipeline:
braking lowers the nose, a left turn lowers the right side."""

import logging
import math
import re
import socket
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import GameState, TelemetrySample, open_source, validate
from p3dof.telemetry import iracing as IR
from p3dof.telemetry import pcars2 as PC
from p3dof.telemetry import raceroom as R3
from p3dof.telemetry import rfactor2 as RF
from p3dof.telemetry import xplane as XP
from p3dof.telemetry.assetto_corsa import ACCSharedMemorySource, decode_ac_physics
from p3dof.telemetry.fake import FakeUdpSender, _PCars2, _XPlane
from p3dof.telemetry.fake_shm import FakeSharedMemoryGame
from p3dof.telemetry.flight import FlightKinematics
from p3dof.telemetry.sample import AxisSigns, G
from tests.games import _check_brake_then_turn, run_concurrently


def _free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _brake_then_turn(t_brake=2.0, t_turn=2.5, dt=0.01, yaw_rate=0.0):
    brake = [TelemetrySample(i * dt, (-7.0, 0.0, 0.0), speed=20.0) for i in range(int(t_brake / dt))]
    turn = [
        TelemetrySample(t_brake + i * dt, (0.0, 7.0, 0.0), (0.0, 0.0, yaw_rate), speed=20.0)
        for i in range(int(t_turn / dt))
    ]
    return brake + turn


def _udp_run(sender, duration=4.0):
    src = open_source(sender.url)
    pipe = Pipeline(src, rate=100)
    sender.start()
    try:
        rep = pipe.run_realtime(duration=duration)
    finally:
        sender.stop()
    return rep, src


def _shm_run(fake, url=None, duration=4.0):
    src = open_source(url or fake.url)
    with fake:
        rep = Pipeline(src, rate=100).run_realtime(duration=duration)
    return rep, src


def _poll(src, seconds=0.6):
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += src.poll(0.0)
        time.sleep(0.005)
    return out


# ------------------------------------------------------------------------ Project CARS 2 / AMS2
# sTelemetryData field by field, types as SMS_UDP_Definitions.hpp declares them (pack 1)
_PC2_538 = (
    "<IIBBBB"  # sBase
    "b"
    "BBbB"
    "B"
    "hHhHH"
    "BBBB"
    "f"
    "f"
    "HH"
    "bBBB"
    "f"  # participant .. sOdometerKM
    "3f3f3f3f3f3f3f"  # sOrientation, sLocalVelocity, sWorldVelocity, sAngularVelocity, sLocalAcceleration, ...
    "4B4B"
    "4f4f"
    "4B"
    "4f"
    "4B4B4B"
    "4h"
    "4H4H4H4H4H4H4H4H"  # tyres
    "4f4f4f4f"
    "4H4H"
    "ff"
    "2BB"
    "BB"
    "IB"
    "160s"  # suspension .. sTyreCompound
)
_PC2_559 = _PC2_538 + "f3fBI"  # sTurboBoostPressure, sFullPosition[3], sBrakeBias, sTickCount


def _pc2_packet(size, accel=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), speed=30.0, tick=0):
    fmt = _PC2_559 if size == 559 else _PC2_538
    vals = [1, 1, 1, 1, 0, 2]  # packet number, category, partial index/number, type 0, version 2
    vals += [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, speed, 6000, 8000, 0, (6 << 4) | 3, 0, 0, 0.0]
    vals += [0.01, 0.02, 0.03, 0.0, 0.0, -speed, 0.0, 0.0, -speed, *rates, *accel, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    vals += [0] * 8 + [0.0] * 8 + [0] * 4 + [0.0] * 4 + [0] * 12 + [0] * 4 + [0] * 32
    vals += [0.0] * 8 + [0.01, 0.02, 0.03, 0.04] + [0.0] * 4 + [0] * 8 + [0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, b"soft"]
    if size == 559:
        vals += [1.5, 100.0, 2.0, -300.0, 140, tick]
    return struct.pack(fmt, *vals)


def test_pcars2_559_and_538_layouts_from_the_header_types():
    assert struct.calcsize(_PC2_559) == 559 and struct.calcsize(_PC2_538) == 538
    assert struct.calcsize(_PC2_538 + "f3fB") == 555  # sTickCount at 555
    for size in (559, 538):
        # braking: the car is pushed back (+Z, the frame is x left, y up, z back); turning left: +X,
        # the yaw rate to the left is -Y (a left-handed frame)
        brake = PC.decode_pcars2_telemetry(_pc2_packet(size, accel=(0.0, 0.0, 7.0), tick=99), 1.0)
        assert brake.accel == pytest.approx((-7.0, 0.0, 0.0)) and brake.speed == pytest.approx(30.0)
        assert brake.rpm == 6000 and brake.gear == 3 and brake.suspension == pytest.approx((0.01, 0.02, 0.03, 0.04))
        left = PC.decode_pcars2_telemetry(_pc2_packet(size, accel=(6.0, 0.0, 0.0), rates=(0.0, -0.3, 0.0)), 1.0)
        assert left.accel[1] == pytest.approx(6.0) and left.angular_velocity[2] == pytest.approx(0.3)
    # the encoder (the fake game's) writes the same bytes where the decoder reads
    p = PC.encode_pcars2_telemetry((0.0, 0.0, 7.0), (0.0, -0.3, 0.0), speed=30.0, packet=99)
    ref = _pc2_packet(559, accel=(0.0, 0.0, 7.0), rates=(0.0, -0.3, 0.0), tick=99)
    for off, n in ((36, 4), (88, 24), (555, 4)):
        assert p[off : off + n] == ref[off : off + n], off
    assert len(PC.encode_pcars2_telemetry((0, 0, 0), (0, 0, 0), size=538)) == 538
    for interim in (556, 555):  # the interim header (fields through sBrakeBias): read too
        x = PC.decode_pcars2_telemetry(_pc2_packet(559)[:interim].ljust(interim, b"\0"), 0.0)
        assert x.speed == pytest.approx(30.0)
    for bad in (557, 560, 554, 537):
        with pytest.raises(PC.TelemetryError, match=re.escape("559 (patch 5), 556/555 or 538")) as e:
            PC.decode_pcars2_telemetry(_pc2_packet(559)[:bad].ljust(bad, b"\0"), 0.0)
        assert e.value.reason == "bad_size"


def test_pcars2_source_says_which_layout_it_reads(caplog):
    port = _free_udp_port()
    src = open_source(f"pcars2://127.0.0.1:{port}")
    src.open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert src.layout is None
        with caplog.at_level(logging.INFO, logger="p3dof.telemetry"):
            for size, name in ((559, "patch 5 (559 B)"), (538, "patch 3 (538 B)")):
                tx.sendto(_pc2_packet(size), ("127.0.0.1", port))
                time.sleep(0.05)
                assert len(src.poll(0.0)) == 1 and src.layout == name
                assert name in caplog.text and src.description.endswith(f"{name} telemetry")
        tx.sendto(_pc2_packet(559)[:557], ("127.0.0.1", port))
        time.sleep(0.05)
        assert src.poll(0.0) == [] and src.stats.rejected == {"bad_size": 1}
    finally:
        tx.close()
        src.close()


def test_pcars2_fake_game_brakes_and_turns_in_both_layouts():
    def run(size):
        sender = FakeUdpSender("pcars2", "127.0.0.1", _free_udp_port(), rate=100, samples=_brake_then_turn())
        if size != 559:
            sender._encode = _PCars2(size)
        return lambda: _udp_run(sender)

    reports = run_concurrently({size: run(size) for size in (559, 538)})
    bad = [m for size, (rep, _src) in reports.items() for m in _check_brake_then_turn(size, rep, min_rejected=0)]
    assert not bad, bad
    assert reports[559][1].layout == "patch 5 (559 B)" and reports[538][1].layout == "patch 3 (538 B)"


# ------------------------------------------------------------------------------ rFactor 2 / LMU
def _rf2_telemetry(cars, version=1):
    """$rFactor2SMMP_Telemetry$ by the compiled offsets of rF2State.h (pack 4, 1888-byte records)."""
    page = bytearray(16 + 128 * 1888)
    struct.pack_into("<IIii", page, 0, version, version, 0, len(cars))
    for slot, (mid, et, accel, rot) in enumerate(cars):
        off = 16 + slot * 1888
        struct.pack_into("<i", page, off, mid)  # mID
        struct.pack_into("<d", page, off + 12, et)  # mElapsedTime
        struct.pack_into("<3d", page, off + 184, 0.0, 0.0, -30.0)  # mLocalVel
        struct.pack_into("<3d", page, off + 208, *accel)  # mLocalAccel
        struct.pack_into("<3d", page, off + 304, *rot)  # mLocalRot
        struct.pack_into("<id", page, off + 352, 4, 7000.0)  # mGear, mEngineRPM
    return page


def _rf2_scoring(ids, player, version=1):
    """$rFactor2SMMP_Scoring$: mScoringInfo.mNumVehicles at 116, 584-byte records from 560 (mID 0,
    mIsPlayer 196, mControl 197)."""
    page = bytearray(560 + 128 * 584)
    struct.pack_into("<II", page, 0, version, version)
    struct.pack_into("<i", page, 116, len(ids))
    for slot, mid in enumerate(ids):
        off = 560 + slot * 584
        struct.pack_into("<i", page, off, mid)
        struct.pack_into("<?b", page, off + 196, mid == player, 0 if mid == player else 1)
    return page


def test_rf2_sizes_match_the_compiled_header():
    assert RF.VEHICLE_SIZE == 1888 and RF.SCORING_VEHICLE_SIZE == 584
    assert RF.TELEMETRY_SIZE == 8 + 241672 and RF.SCORING_SIZE == 8 + 75304  # version block + sizeof()
    assert (
        RF.encode_rf2_page([{"id": 1}, {"id": 9, "et": 2.0}])[16 + 1888 : 16 + 1888 + 20]
        == _rf2_telemetry([(1, 0.0, (0, 0, 0), (0, 0, 0)), (9, 2.0, (0, 0, 0), (0, 0, 0))])[16 + 1888 : 16 + 1888 + 20]
    )
    assert (
        RF.encode_rf2_scoring([{"id": 4}, {"id": 8, "player": True}])[: 560 + 2 * 584]
        == _rf2_scoring([4, 8], 8)[: 560 + 2 * 584]
    )


def test_rf2_player_in_any_slot_ids_and_axes(caplog):
    # two AI cars with engines running first, the player third: braking (+z, the car is pushed
    # back) and a right-yawing rotation (+y yaws right in ISI's frame)
    ai = ((0.0, 0.0, 4.0), (0.0, 0.5, 0.0))
    cars = [(3, 5.0, *ai), (5, 5.0, *ai), (7, 5.0, (2.0, 0.1, 7.0), (0.05, -0.3, 0.02))]
    tel, sco = _rf2_telemetry(cars), _rf2_scoring([3, 5, 7], player=7)
    views = {RF.RF2_TELEMETRY: tel, RF.RF2_SCORING: sco}
    with caplog.at_level(logging.INFO, logger="p3dof.telemetry"):
        src = RF.RF2SharedMemorySource("rf2-shm://", views=views)
        (s,) = src.poll(0.0)
    assert src.player_id == 7 and "mID 7 (scoring slot 2)" in caplog.text
    assert src.description.endswith("the player's vehicle (mID 7)")
    assert s.t == 5.0 and s.accel == pytest.approx((-7.0, 2.0, 0.1)) and s.speed == pytest.approx(30.0)
    assert s.angular_velocity == pytest.approx((0.02, -0.05, 0.3))  # -mLocalRot.y: yawing left
    assert src.poll(0.0) == []  # the same page
    for mid, slot in ((3, 0), (5, 1), (7, 2)):  # ?id= reads any slot
        (x,) = RF.RF2SharedMemorySource.from_url(f"rf2-shm://?id={mid}", views=views).poll(0.0)
        assert x.accel == pytest.approx((-cars[slot][2][2], cars[slot][2][0], cars[slot][2][1]))
    # a vehicle that is not there is said and counted, once per new telemetry page
    missing = RF.RF2SharedMemorySource.from_url("rf2-shm://?id=42", views=views)
    with caplog.at_level(logging.WARNING, logger="p3dof.telemetry"):
        assert missing.poll(0.0) == [] and missing.poll(0.0) == []
    assert missing.stats.rejected == {"vehicle_not_found": 1} and "mIDs: 3, 5, 7" in caplog.text
    struct.pack_into("<II", tel, 0, 2, 2)  # a new page: counted again
    assert missing.poll(0.0) == [] and missing.stats.rejected == {"vehicle_not_found": 2}
    # no player on the scoring page (or no scoring page): said, not a guess by engine
    nobody = RF.RF2SharedMemorySource(
        "rf2-shm://", views={RF.RF2_TELEMETRY: tel, RF.RF2_SCORING: _rf2_scoring([3], 99)}
    )
    assert nobody.poll(0.0) == [] and nobody.stats.rejected == {"no_player": 1}
    no_scoring = RF.RF2SharedMemorySource("rf2-shm://", views={RF.RF2_TELEMETRY: tel})
    assert no_scoring.poll(0.0) == [] and no_scoring.stats.rejected == {"no_player": 1}
    # the player changes car (a new scoring page): followed
    struct.pack_into("<II", tel, 0, 3, 3)
    views[RF.RF2_SCORING][:] = _rf2_scoring([3, 5, 7], player=3, version=2)
    (y,) = src.poll(0.0)
    assert src.player_id == 3 and y.accel == pytest.approx((-4.0, 0.0, 0.0))
    # a torn scoring page keeps the last player; a torn telemetry page is read again
    struct.pack_into("<I", views[RF.RF2_SCORING], 0, 9)
    struct.pack_into("<II", tel, 0, 4, 4)
    struct.pack_into("<d", tel, 16 + 12, 6.0)
    assert [z.t for z in src.poll(0.0)] == [6.0] and src.player_id == 3
    struct.pack_into("<I", tel, 0, 77)
    assert src.poll(0.0) == [] and src.torn >= 3


def test_rf2_fake_game_player_third_brakes_and_turns(tmp_path):
    """The fake puts two AI cars with running engines first and the player (mID 7) third."""
    samples = _brake_then_turn()
    runs = {
        "scoring": lambda: _shm_run(FakeSharedMemoryGame("rf2-shm", tmp_path / "a", samples=samples)),
        "id": lambda: _shm_run(
            FakeSharedMemoryGame("rf2-shm", tmp_path / "b", samples=samples), f"rf2-shm://?id=7&dir={tmp_path / 'b'}"
        ),
    }
    reports = run_concurrently(runs)
    bad = [m for k, (rep, _s) in reports.items() for m in _check_brake_then_turn(k, rep, 150, 0)]
    assert not bad, bad
    assert reports["scoring"][1].player_id == 7
    assert all(rep.summary.telemetry["rejected"] == {} for rep, _s in reports.values())


# ---------------------------------------------------------------------------------- RaceRoom
# (version, offsets of game_paused, ticks, game_simulation_time, local_velocity,
#  local_acceleration, local_angular_velocity) compiled from r3e.h at each revision
R3E_HEADERS = [
    ((2, 16), (16, 36, 40, 96, 144, 264)),
    ((3, 1), (16, 36, 40, 96, 144, 264)),
    ((3, 2), (16, 36, 40, 96, 144, 264)),
    ((3, 3), (20, 40, 44, 100, 148, 268)),
    ((3, 4), (20, 44, 48, 104, 152, 272)),
    ((3, 5), (20, 44, 48, 104, 152, 272)),
]


def _r3e_page(version, offsets, t, accel, w=(0.0, 0.0, 0.0), flags=(0, 0, 0)):
    paused, ticks, time_, vel, acc, rot = offsets
    page = bytearray(4096)
    struct.pack_into("<ii", page, 0, *version)
    struct.pack_into("<3i", page, paused, *flags)
    struct.pack_into("<i", page, ticks, round(t * 400))
    struct.pack_into("<d", page, time_, t)
    struct.pack_into("<3d", page, vel, 0.0, 0.0, -30.0)
    struct.pack_into("<3d", page, acc, *accel)
    struct.pack_into("<3d", page, rot, *w)
    return page


@pytest.mark.parametrize(("version", "offsets"), R3E_HEADERS)
def test_r3e_every_header_revision(version, offsets):
    # +X = left, +Y = up, +Z = back (r3e.h): braking pushes the car back (+z), a left turn +x
    brake = R3.decode_r3e(bytes(_r3e_page(version, offsets, 8.0, (0.0, 0.0, 7.0))))
    assert brake.t == 8.0 and brake.accel == pytest.approx((-7.0, 0.0, 0.0)) and brake.speed == pytest.approx(30.0)
    left = R3.decode_r3e(bytes(_r3e_page(version, offsets, 8.1, (6.0, 0.0, 0.0), (0.0, -0.3, 0.0))))
    assert left.accel[1] == pytest.approx(6.0) and left.angular_velocity[2] == pytest.approx(0.3)
    for flags, state in (((1, 0, 0), GameState.PAUSED), ((0, 1, 0), GameState.MENU), ((0, 0, 1), GameState.PAUSED)):
        assert R3.decode_r3e(bytes(_r3e_page(version, offsets, 1.0, (0, 0, 0), flags=flags))).state == state
    enc = R3.encode_r3e_page(8.0, (0.0, 0.0, 7.0), major=version[0], minor=version[1])
    assert enc[: offsets[-1] + 24] == _r3e_page(version, offsets, 8.0, (0.0, 0.0, 7.0))[: offsets[-1] + 24]


def test_r3e_versions_rejected_or_said(caplog):
    for major in (1, 4, 0):
        src = R3.R3ESharedMemorySource("r3e-shm://", views={R3.R3E_NAME: R3.encode_r3e_page(1, (0, 0, 0), major=major)})
        assert src.poll(0.0) == [] and src.stats.rejected == {"bad_version": 1}
    newer = _r3e_page((3, 9), R3E_HEADERS[-1][1], 2.0, (0.0, 0.0, 7.0))  # a future 3.x: read as 3.5, and said
    src = R3.R3ESharedMemorySource("r3e-shm://", views={R3.R3E_NAME: newer})
    with caplog.at_level(logging.INFO, logger="p3dof.telemetry"):
        (s,) = src.poll(0.0)
    assert s.accel[0] == pytest.approx(-7.0) and src.layout == "3.9 (3.4-3.5 layout)" and "read as 3.5" in caplog.text
    old = R3.R3ESharedMemorySource(
        "r3e-shm://", views={R3.R3E_NAME: R3.encode_r3e_page(1.0, (0, 0, 7.0), major=2, minor=16)}
    )
    assert len(old.poll(0.0)) == 1 and old.layout == "2.16 (2.x layout)"
    assert old.description.endswith("r3e.h 2.16 (2.x layout)")
    with pytest.raises(R3.TelemetryError, match="need 296"):
        R3.decode_r3e(bytes(newer[:200]))


def test_r3e_fake_game_in_the_current_and_the_old_layout(tmp_path):
    def run(major, minor):
        fake = FakeSharedMemoryGame("r3e-shm", tmp_path / f"v{major}", samples=_brake_then_turn())
        fake.writer.major, fake.writer.minor = major, minor
        return lambda: _shm_run(fake)

    reports = run_concurrently({v: run(*v) for v in ((3, 5), (2, 16))})
    bad = [m for v, (rep, _s) in reports.items() for m in _check_brake_then_turn(v, rep, 150, 0)]
    assert not bad, bad
    assert reports[(3, 5)][1].layout == "3.5 (3.4-3.5 layout)" and reports[(2, 16)][1].layout == "2.16 (2.x layout)"


# ------------------------------------------------------------------------------------ X-Plane
def _xp(rows):
    """A DATA packet by hand: 'DATA', one byte, then int32 index + 8 float32 per row."""
    out = b"DATA*"
    for idx, vals in rows.items():
        out += struct.pack("<i8f", idx, *(list(vals) + [-999.0] * (8 - len(vals))))
    return out


def _usual(t, normal=1.0, axial=0.0, side=0.0, pitch=0.0, roll=0.0):
    return {
        1: (0.0, t, t),
        3: (0.0, 0.0, 100.0),
        4: (0.2, -999.0, 0.0, -999.0, normal, axial, side),
        16: (0.0, 0.0, 0.0),
        17: (pitch, roll, 90.0, 90.0),
    }


def test_xplane_usual_rows_gloads_with_their_signs():
    kin = FlightKinematics()
    level = XP.decode_xplane(_xp(_usual(5.0)), kin, 0.0)
    assert level.accel == pytest.approx((0.0, 0.0, 0.0), abs=1e-9) and level.speed == pytest.approx(100 * XP.KT)
    # braking on the runway: the specific force points aft, g_axil > 0 (forward = -axial)
    brake = XP.decode_xplane(_xp(_usual(5.02, axial=0.5)), kin, 0.0)
    assert brake.accel == pytest.approx((-0.5 * G, 0.0, 0.0), abs=1e-6)
    # a left turn: the specific force points left, g_side < 0 (+ right)
    left = XP.decode_xplane(_xp(_usual(5.04, side=-0.3)), kin, 0.0)
    assert left.accel == pytest.approx((0.0, 0.3 * G, 0.0), abs=1e-6)
    # a pull-up: 2 g normal is 1 g up once gravity is off
    assert XP.decode_xplane(_xp(_usual(5.06, normal=2.0)), kin, 0.0).accel[2] == pytest.approx(G, abs=1e-6)
    # at rest nose up 10 deg, banked 20 deg: the g-loads are gravity's reaction only -> no acceleration
    th, ph = math.radians(10), math.radians(20)
    rest = _usual(5.08, normal=math.cos(ph) * math.cos(th), axial=-math.sin(th), side=-math.sin(ph) * math.cos(th))
    rest[17] = (10.0, 20.0, 90.0, 90.0)
    assert XP.decode_xplane(_xp(rest), kin, 0.0).accel == pytest.approx((0.0, 0.0, 0.0), abs=1e-5)
    # the fake's encoder is the inverse
    assert XP.gloads_of((0.0, 0.0, 0.0), th, ph) == pytest.approx((rest[4][4], rest[4][5], rest[4][6]))
    assert XP.gloads_of((-0.5 * G, 0.3 * G, 0.0), 0.0, 0.0) == pytest.approx((1.0, 0.5, -0.3))


def test_xplane_prefers_gloads_and_names_the_rows_to_tick():
    kin = FlightKinematics()
    both = _usual(1.0, axial=0.5)
    both[21] = (0.0, 0.0, 0.0, 60.0, 0.0, 0.0)  # flying east at 60 m/s
    XP.decode_xplane(_xp(both), kin, 0.0)
    both = _usual(1.1, axial=0.5)
    both[21] = (0.0, 0.0, 0.0, 50.0, 0.0, 0.0)  # the velocity says -100 m/s^2; the g-loads say -0.5 g
    assert XP.decode_xplane(_xp(both), kin, 0.0).accel[0] == pytest.approx(-0.5 * G, abs=1e-6)
    old = {17: (0.0, 0.0, 90.0, 90.0), 21: (0.0, 0.0, 0.0, 60.0, 0.0, 0.0)}  # the 17/21 set still reads
    kin = FlightKinematics()
    XP.decode_xplane(_xp(old), kin, 0.0)
    assert XP.decode_xplane(_xp({**old, 21: (0.0, 0.0, 0.0, 59.0, 0.0, 0.0)}), kin, 0.02).accel[0] == pytest.approx(
        -50.0, abs=1e-3
    )
    for rows, missing in (({3: (0, 0, 100), 16: (0, 0, 0), 17: (0, 0, 0)}, "row(s) 4:"), ({4: (0,) * 7}, "row(s) 17:")):
        with pytest.raises(XP.TelemetryError, match=re.escape(missing)) as e:
            XP.decode_xplane(_xp(rows), FlightKinematics(), 0.0)
        assert e.value.reason == "missing_rows" and "rows 3 (Speeds), 4 (Mach, VVI, g-load), 16" in str(e.value)
    nan = _usual(2.0)
    nan[4] = (0.2, 0, 0, 0, math.nan, 0, 0)
    with pytest.raises(XP.TelemetryError) as e:
        XP.decode_xplane(_xp(nan), FlightKinematics(), 0.0)
    assert e.value.reason == "nonfinite"


def test_xplane_fake_game_usual_rows_and_the_velocity_rows():
    def run(rows):
        sender = FakeUdpSender("xplane", "127.0.0.1", _free_udp_port(), rate=100, samples=_brake_then_turn())
        sender._encode = _XPlane(rows)
        return lambda: _udp_run(sender)

    sets = {"3/4/16/17": (1, 3, 4, 16, 17), "17/21": (1, 3, 16, 17, 21)}
    reports = run_concurrently({k: run(v) for k, v in sets.items()})
    bad = [m for k, (rep, _s) in reports.items() for m in _check_brake_then_turn(k, rep, min_rejected=0)]
    assert not bad, bad


# ----------------------------------------------------------------------------------------- ACC
def _acc_page(acc_g, w):
    page = bytearray(800)
    struct.pack_into("<f", page, 28, 72.0)  # speedKmh: 20 m/s
    struct.pack_into("<3f", page, 44, *acc_g)  # accG: x right, y up, z forward [g]
    struct.pack_into("<3f", page, 296, *w)  # localAngularVel, same frame
    return bytes(page)


def test_acc_lateral_and_yaw_agree():
    # a left turn at 20 m/s, 0.8 g: accG[0] < 0 (x right) and localAngularVel[1] of the same sign
    # (ACCoach's recording: same sign in 99.9 % of corners), yaw = 9.81 accG[0] / v
    yaw_ac = G * -0.8 / 20.0
    s = decode_ac_physics(_acc_page((-0.8, 1.0, 0.0), (0.0, yaw_ac, 0.0)), 0.0)
    assert s.accel[1] == pytest.approx(0.8 * G, rel=1e-6) and s.angular_velocity[2] == pytest.approx(-yaw_ac, rel=1e-6)
    assert s.angular_velocity[2] == pytest.approx(s.accel[1] / s.speed, rel=1e-6)  # a steady left turn, both +
    # the rate axes follow the frame's mirror: roll rate -z, pitch rate +x
    r = decode_ac_physics(_acc_page((0.0, 1.0, 0.0), (0.1, 0.0, 0.2)), 0.0)
    assert r.angular_velocity == pytest.approx((-0.2, 0.1, 0.0))
    # flipping the lateral axis (a setting) flips the yaw rate with it: they stay in agreement
    f = decode_ac_physics(_acc_page((-0.8, 1.0, 0.0), (0.0, yaw_ac, 0.0)), 0.0, signs=AxisSigns(lateral=-1))
    assert f.accel[1] < 0 and f.angular_velocity[2] < 0


def test_acc_fake_game_left_turn_with_yaw(tmp_path):
    turn = [TelemetrySample(i * 0.01, (0.0, 7.0, 0.0), (0.0, 0.0, 0.35), speed=20.0) for i in range(300)]
    with FakeSharedMemoryGame("acc-shm", tmp_path, samples=turn) as fake:
        src = open_source(fake.url)
        assert isinstance(src, ACCSharedMemorySource)
        got = _poll(src)
    assert len(got) > 10
    assert all(s.accel[1] == pytest.approx(7.0, rel=1e-5) and s.angular_velocity[2] == pytest.approx(0.35) for s in got)


# ------------------------------------------------------------------------------------- iRacing
def _ir(long_, lat, vert, roll=0.0, pitch=0.0):
    page = IR.write_irsdk(
        [
            {
                "SessionTime": 3.0,
                "LongAccel": long_,
                "LatAccel": lat,
                "VertAccel": vert,
                "Roll": roll,
                "Pitch": pitch,
                "Speed": 20.0,
                "IsOnTrack": 1,
            }
        ],
        disk=False,
        tick=5,
    )
    h = IR.parse_header(page)
    return IR.decode_row(bytes(page[max(h.bufs[:3])[1] :]), IR.parse_var_headers(bytes(page), h))


def test_iracing_gravity_off_all_three_accelerations():
    # parked nose down 5 deg on a slope banked 4 deg to the right: the readings are gravity's
    # reaction (including gravity, as an accelerometer): LongAccel -g sin p, LatAccel g cos p sin r
    p, r = math.radians(5), math.radians(4)
    s = _ir(-G * math.sin(p), G * math.cos(p) * math.sin(r), G * math.cos(p) * math.cos(r), roll=r, pitch=p)
    assert s.accel == pytest.approx((0.0, 0.0, 0.0), abs=1e-5)
    assert s.orientation[:2] == pytest.approx((r, p))
    # braking at 0.7 g on the same slope: -0.7 g forward once gravity is off (it was 8.7 % of g off before)
    s = _ir(-0.7 * G - G * math.sin(p), G * math.cos(p) * math.sin(r), G * math.cos(p) * math.cos(r), roll=r, pitch=p)
    assert s.accel == pytest.approx((-0.7 * G, 0.0, 0.0), abs=1e-5)
    # a live dump of a parked car's variables (speed 0.001 m/s): at rest once gravity is off
    parked = _ir(-0.0699517, -0.13333057, 9.80547, roll=-0.013565425, pitch=0.0071268007)
    assert parked.accel == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    level = _ir(-5.0, 3.0, G + 0.5)  # on the level nothing changes: the vertical loses g
    assert level.accel == pytest.approx((-5.0, 3.0, 0.5), abs=1e-5)
    # the writer (the fakes) puts gravity back with the attitude: a round trip
    x = TelemetrySample(1.0, (-6.0, 2.0, 0.3), orientation=(r, p, 0.0), speed=10.0)
    row = IR.row_of(x)
    assert row["LongAccel"] == pytest.approx(-6.0 - G * math.sin(p))
    assert _ir(row["LongAccel"], row["LatAccel"], row["VertAccel"], r, p).accel == pytest.approx(x.accel, abs=1e-5)


def test_iracing_fake_game_on_a_slope(tmp_path):
    tilted = [
        TelemetrySample(i * 0.01, (-7.0, 0.0, 0.0), orientation=(0.07, 0.05, 0.0), speed=20.0) for i in range(300)
    ]
    with FakeSharedMemoryGame("iracing", tmp_path, samples=tilted) as fake:
        got = _poll(open_source(fake.url))
    assert len(got) > 10
    assert all(s.accel == pytest.approx((-7.0, 0.0, 0.0), abs=1e-4) for s in got)


@pytest.mark.parametrize("xp12", [False, True])
def test_xplane_row16_layout_told_by_the_attitude(xp12):
    """X-Plane 12 sends row 16 as P, Q, R in deg/s (ArduPilot's bridge), 11 as Q, P, R in rad/s: the
    source tells them apart by row 17's own rates and reads the rates right either way."""
    t = [i * 0.02 for i in range(120)]
    turning = [TelemetrySample(x, (0.0, 2.0, 0.0), (0.1 * math.cos(2 * x), 0.05, 0.3), speed=60.0) for x in t]
    enc = _XPlane(xp12=xp12)
    src = XP.XPlaneSource("127.0.0.1", 0, "xplane://")
    got = [src.decode(enc(s)) for s in turning]
    assert src.row16.layout == (XP.RATES_XP12 if xp12 else XP.RATES_XP11)
    late = got[-40:]
    want = turning[-40:]
    assert all(g.angular_velocity == pytest.approx(w.angular_velocity, abs=1e-4) for g, w in zip(late, want))
    # before it knows (the first packets), the rates are row 17's derivatives: close, never 57x off
    assert all(abs(g.angular_velocity[2] - 0.3) < 0.05 for g in got[2:20])
    level = XP.Row16Layout()  # flying straight it cannot tell, and does not guess
    for x in t:
        level.update(_usual(x), x)
    assert level.layout is None


# ------------------------------------------------------------------------------ hostile input
@given(st.binary(min_size=0, max_size=700), st.sampled_from([538, 559, 0]))
@settings(max_examples=150)
def test_pcars2_and_r3e_decoders_only_reject(data, size):
    packet = data[:size].ljust(size, b"\0") if size else data
    for decode in (lambda b: PC.decode_pcars2_telemetry(b, 0.0), R3.decode_r3e):
        try:
            validate(decode(packet))
        except PC.TelemetryError as e:
            assert e.reason


@given(
    st.binary(min_size=0, max_size=4 * 1888 + 16),
    st.binary(min_size=0, max_size=560 + 4 * 584),
    st.sampled_from([None, 0, 7, -1]),
)
@settings(max_examples=100)
def test_rf2_source_on_garbled_pages_only_rejects(tel, sco, vid):
    views = {
        RF.RF2_TELEMETRY: bytearray(tel.ljust(RF.TELEMETRY_SIZE, b"\0")),
        RF.RF2_SCORING: bytearray(sco.ljust(RF.SCORING_SIZE, b"\0")),
    }
    src = RF.RF2SharedMemorySource("rf2-shm://", views=views, vehicle_id=vid)
    for s in src.poll(0.0) + src.poll(0.0):
        validate(s)


@given(
    st.lists(
        st.tuples(st.sampled_from([1, 3, 4, 16, 17, 21]), st.lists(st.floats(width=32), min_size=8, max_size=8)),
        max_size=8,
    )
)
@settings(max_examples=150)
def test_xplane_source_on_any_rows_only_rejects(rows):
    src = XP.XPlaneSource("127.0.0.1", 0, "xplane://")
    for _ in range(3):
        packet = b"DATA*" + b"".join(struct.pack("<i8f", i, *v) for i, v in rows)
        try:
            validate(src.decode(packet))
        except XP.TelemetryError as e:
            assert e.reason
