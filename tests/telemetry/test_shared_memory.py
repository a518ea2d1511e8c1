"""Shared-memory games (ACC, rFactor 2 / LMU, RaceRoom, iRacing) and iRacing ``.ibt`` files.

The Windows mappings are stood in for by buffers and file-backed memory maps written in the
published layouts (the same bytes a game writes); every source reads them through its real code
path, and the fakes (``p3dof fake-game NAME --dir DIR``) drive live runs end to end."""

import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import GameState, TelemetrySample, open_source, validate
from p3dof.telemetry import iracing as IR
from p3dof.telemetry import raceroom as R3
from p3dof.telemetry import rfactor2 as RF
from p3dof.telemetry.assetto_corsa import AC_PHYSICS, ACCSharedMemorySource
from p3dof.telemetry.fake_shm import SHM_GAMES, FakeSharedMemoryGame
from p3dof.telemetry.replay import SAMPLE_PATH, read_recording
from p3dof.telemetry.sample import G


# ------------------------------------------------------------------------------------ iRacing
def test_irsdk_layout_sizes():
    assert IR.HEADER_SIZE == 112 and IR.VAR_HEADER.size == 144 and IR.DISK_SUB.size == 32


def _row(t, ax=0.0, ay=0.0, az=0.0, **kw):
    r = {"SessionTime": t, "LongAccel": ax, "LatAccel": ay, "VertAccel": az + G, "Speed": 30.0, "IsOnTrack": 1}
    r.update(kw)
    return r


def test_irsdk_var_headers_and_conventions():
    page = IR.write_irsdk([_row(12.5, -6.0, 3.0, 0.5, YawRate=0.2, OnPitRoad=1)], disk=False, tick=42)
    h = IR.parse_header(page)
    assert h.status == 1 and h.num_buf == 3 and max(h.bufs[:3])[0] == 42
    variables = IR.parse_var_headers(bytes(page), h)
    assert variables["SessionTime"].type == 5 and variables["LatAccel"].unit == "m/s^2"
    s = IR.decode_row(bytes(page[max(h.bufs[:3])[1] :]), variables)
    assert s.t == 12.5 and s.accel == pytest.approx((-6.0, 3.0, 0.5), abs=1e-5)  # gravity off the vertical
    assert s.angular_velocity[2] == pytest.approx(0.2) and s.state == GameState.IN_PIT
    assert IR.decode_row(bytes(page[max(h.bufs[:3])[1] :]), {**variables}).speed == 30.0


def test_iracing_live_map_ticks_states_and_rejections():
    buf = bytearray(64 * 1024)
    src = IR.IRacingSource("iracing://", views={IR.IRSDK_MAP: buf})
    src.open()
    assert src.poll(0.0) == []  # zeros: iRacing not running
    page = IR.write_irsdk([_row(1.0, -5.0)], disk=False, tick=10)
    buf[: len(page)] = page
    got = src.poll(0.0)
    assert len(got) == 1 and got[0].accel[0] == pytest.approx(-5.0) and got[0].state == GameState.DRIVING
    assert src.poll(0.0) == []  # the same tick: nothing new
    for t, kw, state in ((1.02, {"IsReplayPlaying": 1}, GameState.PAUSED), (1.04, {"IsOnTrack": 0}, GameState.MENU)):
        page = IR.write_irsdk([_row(t, **kw)], disk=False, tick=10 + int(t * 100))
        buf[: len(page)] = page
        assert [s.state for s in src.poll(0.0)] == [state]
    page = IR.write_irsdk([_row(1.06)], disk=False, tick=200, status=0)  # disconnected
    buf[: len(page)] = page
    assert src.poll(0.0) == []
    page = IR.write_irsdk([_row(1.08, math.nan)], disk=False, tick=300)
    buf[: len(page)] = page
    assert src.poll(0.0) == [] and src.stats.rejected == {"nonfinite": 1}
    no_speed = tuple(v for v in IR.STANDARD_VARS if v[0] != "Speed")
    page = IR.write_irsdk([_row(1.1)], variables=no_speed, disk=False, tick=400)
    buf[: len(page)] = page
    assert src.poll(0.0) == [] and src.stats.rejected["missing_vars"] == 1


def _ibt(tmp_path, samples, extra=None):
    rows = [IR.row_of(s) for s in samples]  # the accelerations with gravity, as iRacing writes them
    rows += extra or []
    path = tmp_path / "session.ibt"
    path.write_bytes(IR.write_irsdk(rows, disk=True))
    return path, rows


def test_ibt_file_replays_the_session(tmp_path):
    samples = read_recording(SAMPLE_PATH)[0][:1000]
    path, _ = _ibt(tmp_path, samples, [_row(samples[-1].t + 0.01, math.nan)])
    got, rejected = IR.read_ibt(path)
    assert len(got) == len(samples) and rejected == {"nonfinite": 1}
    a = np.array([s.accel for s in got])
    assert np.abs(a - np.array([s.accel for s in samples])).max() < 1e-4  # float32 in the file
    cut = tmp_path / "cut.ibt"
    cut.write_bytes(path.read_bytes()[:-1000])
    got2, rej2 = IR.read_ibt(cut)
    assert rej2["truncated"] > 0 and len(got2) < len(got)
    src = open_source(f"ibt://{path}")
    assert src.replay and src.duration == pytest.approx(samples[-1].t - samples[0].t, abs=1e-6)


def test_ibt_through_the_cli_and_bad_files(tmp_path):
    path, _ = _ibt(tmp_path, read_recording(SAMPLE_PATH)[0][:300])
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "run", "--source", f"ibt://{path}", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "telemetry: 300 accepted" in r.stdout and (out / "motors.csv").exists()
    (tmp_path / "junk.ibt").write_bytes(b"\x01" * 300)
    for bad, match in ((tmp_path / "junk.ibt", "iRacing"), (tmp_path / "none.ibt", "no such")):
        r = subprocess.run(
            [sys.executable, "-m", "p3dof", "run", "--source", f"ibt://{bad}", "--duration", "1"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode != 0 and match in r.stderr and "Traceback" not in r.stderr, r.stderr


# rFactor 2 / LMU and RaceRoom: the layouts, player choice and versions are in tests/telemetry/test_game_layouts.py


# ----------------------------------------------------------------------------------------- ACC
def test_acc_pages_packet_ids_and_status():
    phys, graph = bytearray(2048), bytearray(2048)
    src = ACCSharedMemorySource("acc-shm://", views={"Local\\acpmf_physics": phys, "Local\\acpmf_graphics": graph})
    struct.pack_into("<i", phys, 0, 5)
    struct.pack_into("<3f", phys, 44, 0.0, 0.0, -0.5)  # accG: lateral, vertical, longitudinal [g]
    struct.pack_into("<ii", graph, 0, 1, 2)
    (s,) = src.poll(0.0)
    assert s.accel[0] == pytest.approx(-0.5 * G) and s.state == GameState.DRIVING and len(phys) >= AC_PHYSICS.size
    assert src.poll(0.0) == []
    struct.pack_into("<i", phys, 0, 6)
    struct.pack_into("<ii", graph, 0, 2, 3)
    assert [x.state for x in src.poll(0.0)] == [GameState.PAUSED]


# ------------------------------------------------------------------------------- all of them
@pytest.mark.parametrize("scheme", ["acc-shm", "rf2-shm", "r3e-shm", "iracing"])
def test_shared_memory_sources_say_windows_only_without_dir(scheme):
    if sys.platform == "win32":
        pytest.skip("on Windows the mappings may exist")
    with pytest.raises(p3dof.TelemetryError, match="only on Windows"):
        open_source(f"{scheme}://").open()
    with pytest.raises(p3dof.TelemetryError, match="fake-game"):
        open_source(f"{scheme}://?dir=/nonexistent-p3dof").open()
    with pytest.raises(p3dof.InvalidInputError, match="unknown setting"):
        open_source(f"{scheme}://?colour=red")


def test_braking_and_left_turn_through_each_shared_memory_fake(tmp_path):
    """The fakes write each game's layout into memory-mapped files at its rate while live runs read
    them (all four at once): braking lowers the nose, then a left turn lowers the right side."""
    from tests.games import _check_brake_then_turn, run_concurrently

    brake = [TelemetrySample(i * 0.01, (-7.0, 0, 0), speed=20.0) for i in range(200)]
    turn = [TelemetrySample(2.0 + i * 0.01, (0, 7.0, 0), speed=20.0) for i in range(300)]

    def run(game):
        def go():
            with FakeSharedMemoryGame(game, tmp_path / game, samples=brake + turn) as fake:
                return Pipeline(open_source(fake.url), rate=100).run_realtime(duration=4.0)

        return go

    games = ["acc-shm", "rf2-shm", "r3e-shm", "iracing"]
    reports = run_concurrently({g: run(g) for g in games})
    bad = [m for g, rep in reports.items() for m in _check_brake_then_turn(g, rep, min_accepted=150, min_rejected=0)]
    assert not bad, bad
    assert all(rep.summary.telemetry["rejected"] == {} for rep in reports.values())


def test_fake_game_ibt_writes_a_file_the_source_replays(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "fake-game", "ibt", "--dir", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    path = tmp_path / "p3dof-session.ibt"
    assert f"ibt://{path}" in r.stdout
    got, rejected = IR.read_ibt(path)
    want = read_recording(SAMPLE_PATH)[0]
    assert len(got) == len(want) and not rejected
    assert np.abs(np.array([s.accel for s in got]) - np.array([s.accel for s in want])).max() < 1e-4


def test_fake_game_cli_for_shared_memory(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "fake-game", "rf2-shm", "--dir", str(tmp_path), "--duration", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert f"rf2-shm://?dir={tmp_path}" in r.stdout and "wrote" in r.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "p3dof", "fake-game", "forza", "--dir", str(tmp_path), "--duration", "0.2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode != 0 and "only for the shared-memory games" in bad.stderr and "Traceback" not in bad.stderr
    assert set(SHM_GAMES) >= {"acc-shm", "rf2-shm", "r3e-shm", "iracing"}


@given(st.binary(min_size=0, max_size=4096))
@settings(max_examples=100)
def test_shared_memory_decoders_only_reject(data):
    decoders = [lambda b: R3.decode_r3e(b), lambda b: RF.decode_rf2_vehicle(b.ljust(RF.VEHICLE_SIZE, b"\0"))]
    for decode in decoders:
        try:
            validate(decode(data))
        except p3dof.TelemetryError as e:
            assert e.reason
    buf = bytearray(data.ljust(64 * 1024, b"\0"))
    src = IR.IRacingSource("iracing://", views={IR.IRSDK_MAP: buf})
    for s in src.poll(0.0):  # whatever the bytes, no exception: samples that are valid, or counted rejections
        validate(s)


@pytest.mark.parametrize("scheme", ["acc-shm", "r3e-shm"])
def test_a_truncated_or_shrinking_mapped_file_is_said_with_source_and_file(tmp_path, scheme):
    """Half a mapped file: one error naming the source URL and the file (was 'mmap closed or invalid');
    a file cut while it is mapped is caught before the read (that would be a SIGBUS, killing the run)."""
    from p3dof.exceptions import TelemetryError
    from p3dof.telemetry.shm import mapping_file

    src = open_source(f"{scheme}://?dir={tmp_path}")
    for name, size in src.mappings.items():
        mapping_file(tmp_path, name).write_bytes(bytes(size))
    src.open()  # whole files map
    victim = mapping_file(tmp_path, next(iter(src.mappings)))
    with open(victim, "r+b") as f:
        f.truncate(16)
    with pytest.raises(TelemetryError, match="shrank") as ei:
        src.poll(1.0)
    assert str(victim) in str(ei.value) and scheme in str(ei.value)
    src.close()
    src = open_source(f"{scheme}://?dir={tmp_path}")
    with pytest.raises(TelemetryError, match="too small") as ei:
        src.open()
    assert str(victim) in str(ei.value) and scheme in str(ei.value)
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "run", "--source", f"{scheme}://?dir={tmp_path}", "--duration", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0 and "Traceback" not in r.stderr and str(victim) in r.stderr, r.stderr
