"""Telemetry decoders (from packets built from the documented layouts), sources, recordings."""

import math
import socket
import struct
import time

import numpy as np
import pytest

from p3dof.telemetry import (
    GameState,
    TelemetryError,
    TelemetrySample,
    forza,
    open_source,
    outsim,
    read_recording,
    synthetic,
    write_recording,
)
from p3dof.telemetry import assetto_corsa as ac
from p3dof.telemetry.fake_ac import FakeACServer
from p3dof.telemetry.replay import SAMPLE_PATH, ReplaySource
from p3dof.telemetry.sample import AxisSigns, G


def test_struct_sizes_match_documented_layouts():
    assert struct.calcsize("<iii") == ac.AC_CLIENT.size == 12
    assert ac.AC_HANDSHAKE_RESPONSE.size == 408
    assert ac.AC_CARINFO.size == 328
    assert ac.AC_PHYSICS.size == 580  # through localVelocity
    assert forza.FORZA_SLED.size == 232
    assert outsim.OUTSIM.size == 64


def _carinfo_by_offsets(speed=20.0, vert=0.1, horiz=0.2, front=0.3, in_pit=False, ident=b"a", size=328):
    """An RTCarInfo built field by field at the documented offsets (independent of the Struct)."""
    b = bytearray(328)
    b[0:1] = ident
    struct.pack_into("<i", b, 4, size)
    struct.pack_into("<3f", b, 8, speed * 3.6, speed * 2.237, speed)
    b[24] = int(in_pit)
    struct.pack_into("<3f", b, 28, vert, horiz, front)
    struct.pack_into("<i", b, 76, 3)
    return bytes(b)


def test_decode_ac_carinfo_fields():
    s = ac.decode_ac_carinfo(_carinfo_by_offsets(), 1.5)
    assert s.t == 1.5 and s.speed == pytest.approx(20.0)
    assert s.accel == pytest.approx((0.3 * G, 0.2 * G, 0.1 * G), rel=1e-6)
    assert s.state == GameState.DRIVING
    assert ac.decode_ac_carinfo(_carinfo_by_offsets(in_pit=True), 0).state == GameState.IN_PIT
    # the encoder used by the fake server agrees with the offsets
    assert ac.encode_ac_carinfo(20.0, (0.1, 0.2, 0.3))[28:40] == _carinfo_by_offsets()[28:40]


def test_axis_signs_setting():
    s = ac.decode_ac_carinfo(_carinfo_by_offsets(), 0, AxisSigns(longitudinal=-1, lateral=-1))
    assert s.accel[0] == pytest.approx(-0.3 * G, rel=1e-6) and s.accel[1] == pytest.approx(-0.2 * G, rel=1e-6)


@pytest.mark.parametrize(
    ("pkt", "reason"),
    [
        (_carinfo_by_offsets()[:100], "bad_size"),
        (_carinfo_by_offsets() + b"\0", "bad_size"),
        (_carinfo_by_offsets(ident=b"x"), "bad_identifier"),
        (_carinfo_by_offsets(size=300), "bad_size"),
    ],
)
def test_ac_carinfo_rejections(pkt, reason):
    with pytest.raises(TelemetryError) as ei:
        ac.decode_ac_carinfo(pkt, 0)
    assert ei.value.reason == reason


def test_ac_handshake_round_trip():
    h = ac.decode_ac_handshake(ac.encode_ac_handshake("car", "me", "monza", "gp"))
    assert h == {"car": "car", "driver": "me", "identifier": 4242, "version": 1, "track": "monza", "config": "gp"}
    with pytest.raises(TelemetryError):
        ac.decode_ac_handshake(b"x" * 10)


def test_decode_ac_physics_from_raw_page():
    page = bytearray(800)
    struct.pack_into("<f", page, 28, 72.0)  # speedKmh
    struct.pack_into("<3f", page, 44, 0.5, 1.0, -0.8)  # accG: lateral(right), vertical, longitudinal
    struct.pack_into("<3f", page, 208, 1.0, 0.05, 0.02)  # heading, pitch, roll
    struct.pack_into("<3f", page, 296, 0.1, 0.2, 0.3)  # localAngularVel
    s = ac.decode_ac_physics(bytes(page), 2.0, status=2)
    assert s.speed == pytest.approx(20.0)
    assert s.accel == pytest.approx((-0.8 * G, -0.5 * G, 1.0 * G), rel=1e-6)
    assert s.orientation[0] == pytest.approx(0.02) and s.state == GameState.DRIVING
    assert ac.decode_ac_physics(bytes(page), 0, status=3).state == GameState.PAUSED
    with pytest.raises(TelemetryError, match="580"):
        ac.decode_ac_physics(bytes(100), 0)


def test_ac_shm_off_windows_is_a_clear_error():
    import sys

    src = open_source("ac-shm://")
    if sys.platform == "win32":
        pytest.skip("on Windows the mapping may exist")
    with pytest.raises(TelemetryError, match="only on Windows"):
        src.open()


@pytest.mark.parametrize("size", [232, 311, 324])
def test_decode_forza_axes(size):
    pkt = forza.encode_forza(1500, accel_xyz=(1.0, 2.0, 3.0), velocity_xyz=(0, 0, 30), ypr=(0.1, 0.2, 0.3), size=size)
    assert len(pkt) == size
    s = forza.decode_forza(pkt)
    assert s.t == 1.5 and s.speed == pytest.approx(30)
    assert s.accel == pytest.approx((3.0, -1.0, 2.0))  # x = Z fwd, y = -X (right), z = Y up
    assert s.orientation == pytest.approx((0.3, 0.2, 0.1))
    assert forza.decode_forza(forza.encode_forza(race_on=False)).state == GameState.PAUSED
    with pytest.raises(TelemetryError, match="232, 311 or 324"):
        forza.decode_forza(pkt[:200])


def test_decode_outsim_rotates_into_car_axes():
    # heading 0: the car faces north (+y world); world accel north = car forward
    s = outsim.decode_outsim(outsim.encode_outsim(2000, accel=(0.0, 2.0, 1.0), vel=(0, 10, 0)))
    assert s.t == 2.0 and s.accel == pytest.approx((2.0, 0.0, 1.0), abs=1e-6) and s.speed == pytest.approx(10)
    # heading +90 deg (turned left, facing west): world accel west (-x) = car forward
    s = outsim.decode_outsim(outsim.encode_outsim(0, hpr=(math.pi / 2, 0, 0), accel=(-3.0, 0.0, 0.0), with_id=True))
    assert s.accel == pytest.approx((3.0, 0.0, 0.0), abs=1e-6)
    with pytest.raises(TelemetryError):
        outsim.decode_outsim(b"\0" * 63)


def test_recording_round_trip_and_rejections(tmp_path):
    samples = [TelemetrySample(i * 0.01, (i, 2.0, 3.0), (0.1, 0.2, 0.3), (0.01, 0.02, 0.03), 10.0) for i in range(50)]
    f = tmp_path / "r.csv"
    assert write_recording(f, samples) == 50
    back, rej = read_recording(f)
    assert len(back) == 50 and not rej
    assert back[7].accel == pytest.approx((7.0, 2.0, 3.0))
    # corrupt: a NaN, time going backwards, a garbled row
    lines = f.read_text().splitlines()
    hdr = next(i for i, ln in enumerate(lines) if ln.startswith("t_s"))
    lines[hdr + 5] = lines[hdr + 5].replace(",10.0,", ",nan,", 1)
    lines[hdr + 10] = "0.001," + lines[hdr + 10].split(",", 1)[1]
    lines[hdr + 20] = "garbage,row"
    f.write_text("\n".join(lines) + "\n")
    src = open_source(f"file://{f}")
    got = src.poll(1e9)
    assert src.stats.rejected == {"malformed_row": 1, "nonfinite": 1, "time_backwards": 1}
    assert len(got) == 47 and all(np.isfinite(s.as_row()).all() for s in got)


def test_recording_missing_column_named(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("t_s,ax_mps2\n0,1\n")
    with pytest.raises(TelemetryError, match="'ay_mps2' missing"):
        open_source(f"file://{f}")


def test_unknown_scheme_lists_supported():
    with pytest.raises(ValueError, match=r"available: .*ac-udp.*file.*forza.*outsim.*sample"):
        open_source("udp://x")


def test_sample_session_is_50s_synthetic_and_current():
    src = open_source("sample")
    assert src.duration == pytest.approx(50.0)
    with __import__("gzip").open(SAMPLE_PATH, "rt") as fh:
        head = fh.read(800)
    assert "SYNTHETIC" in head
    fresh = synthetic.generate()
    # the shipped file is what the generator makes: same samples, equal to its printing precision (six
    # significant digits; another CPU or libm may round the last one the other way: 12 of 60000 values
    # differ by one unit there between two x86 machines), the integer fields exactly
    assert len(fresh) == len(src.samples)
    np.testing.assert_allclose([s.as_row() for s in fresh], [s.as_row() for s in src.samples], rtol=2e-5, atol=1e-12)
    for name in ("rpm", "suspension"):
        np.testing.assert_allclose(
            [getattr(s, name) for s in fresh], [getattr(s, name) for s in src.samples], rtol=2e-5, atol=1e-12
        )
    assert [(s.gear, s.surface, s.state) for s in fresh] == [(s.gear, s.surface, s.state) for s in src.samples]
    a = np.array([s.as_row() for s in fresh])
    # it has what the issues ask for: acceleration, braking, left and right corners ...
    assert a[:, 1].max() > 3 and a[:, 1].min() < -7 and a[:, 2].max() > 7 and a[:, 2].min() < -7
    # ... and vertical content: crests (the car goes light for a second), compressions, road texture
    az = a[:, 3]
    slow = np.convolve(az, np.ones(50) / 50, mode="same")  # 0.5 s means: the hills, not the texture
    assert slow.min() < -2.0 and slow.max() > 1.5
    surface = np.array([s.surface for s in fresh])
    road = surface == 0
    assert 0.2 < np.std(az[road] - slow[road]) < 1.5  # texture: felt, not violent
    f = np.fft.rfftfreq(len(az), 0.01)
    spec = np.abs(np.fft.rfft(az))
    assert spec[(f > 3) & (f < 15)].sum() > 0.2 * spec[f < 3].sum()  # content in the effects' band
    # kerbs: marked as surface 1 and shaking the inside wheels at ~12 Hz
    travel = np.array([s.suspension for s in fresh])
    assert 0.02 < surface.mean() < 0.1
    on = surface == 1
    assert np.std(np.diff(travel[on], axis=0)) > 3 * np.std(np.diff(travel[road], axis=0))
    # braking compresses the front, a left turn the right-hand wheels
    brake, left = a[:, 1] < -6, a[:, 2] > 6
    assert travel[brake, :2].mean() > travel[brake, 2:].mean() + 0.01
    assert travel[left][:, [1, 3]].mean() > travel[left][:, [0, 2]].mean() + 0.01
    # an engine and a gearbox: rpm within the rev range, shifts up and down
    rpm = np.array([s.rpm for s in fresh])
    gear = np.array([s.gear for s in fresh])
    assert rpm.min() > 1000 and rpm.max() < 8000 and (np.diff(gear) > 0).sum() >= 3 and (np.diff(gear) < 0).sum() >= 3


def test_forza_listener_over_real_udp():
    src = open_source("forza://127.0.0.1:0")
    src.open()
    try:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(5):
            tx.sendto(forza.encode_forza(1000 + 10 * i, accel_xyz=(0, 0, 2.0)), ("127.0.0.1", src.port))
        tx.sendto(b"short", ("127.0.0.1", src.port))
        tx.close()
        got = []
        end = time.monotonic() + 2
        while len(got) < 5 and time.monotonic() < end:
            got += src.poll(0)
            time.sleep(0.01)
        got += src.poll(0)
    finally:
        src.close()
    assert len(got) == 5 and got[0].accel[0] == pytest.approx(2.0)
    assert src.stats.rejected["bad_size"] == 1


def _collect(src, n, timeout=5.0):
    got = []
    end = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < end:
        got += src.poll(0)
        time.sleep(0.005)
    return got


def test_ac_udp_handshake_subscribe_dismiss_with_fake_server():
    with FakeACServer(rate=200, garbage_every=10, nan_every=25) as srv:
        src = open_source(srv.url)
        src.open()
        got = _collect(src, 60)
        src.close()
        time.sleep(0.1)
        assert srv.ops[:2] == [ac.AC_HANDSHAKE, ac.AC_SUBSCRIBE_UPDATE]
        assert srv.ops[-1] == ac.AC_DISMISS
    assert src.session["track"] == "test track"
    assert len(got) >= 60
    assert src.stats.rejected["bad_size"] >= 5 and src.stats.rejected["nonfinite"] >= 2
    assert all(math.isfinite(x) for s in got for x in s.as_row())


def test_ac_udp_rehandshakes_when_the_game_goes_away():
    with FakeACServer(rate=200, pause_after=20) as srv:
        src = open_source(srv.url, timeout=0.2)
        src.open()
        got = _collect(src, 45, timeout=6)
        src.close()
    assert src.handshakes >= 3
    assert len(got) >= 45


def test_replay_source_poll_by_time():
    src = ReplaySource([TelemetrySample(10.0 + i * 0.1) for i in range(10)])
    assert len(src.poll(0.0)) == 1 and len(src.poll(0.25)) == 2 and src.poll(0.25) == []
    assert len(src.poll(5)) == 7 and src.exhausted
