"""The effects layer: off means the washout's output bit for bit; each effect on its own does what
its docstring says, inside the motors' band; the sources fill the optional fields."""

import math
import struct

import numpy as np
import pytest

import p3dof
from p3dof.cueing import MotionCueing, load_profile
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import ReplaySource, TelemetrySample, forza, validate
from p3dof.telemetry import assetto_corsa as ac
from p3dof.telemetry import pcars2 as PC
from p3dof.telemetry import rfactor2 as RF
from p3dof.telemetry.replay import SAMPLE_PATH, read_recording

DT = 0.01


def _run(profile, samples):
    cue = MotionCueing(profile)
    return np.array([cue.update(s, DT).as_array() for s in samples])


def _with_extras(samples, rpm=None, gear=None, susp=None, surface=None):
    out = []
    for i, s in enumerate(samples):
        out.append(
            TelemetrySample(
                s.t,
                s.accel,
                s.angular_velocity,
                s.orientation,
                s.speed,
                s.state,
                rpm=rpm(i) if callable(rpm) else rpm,
                gear=gear(i) if callable(gear) else gear,
                suspension=susp(i) if callable(susp) else susp,
                surface=surface(i) if callable(surface) else surface,
            )
        )
    return out


def test_effects_off_gives_exactly_the_washout():
    base = read_recording(SAMPLE_PATH)[0][:1500]
    extras = _with_extras(base, rpm=lambda i: 3000 + i, gear=lambda i: 1 + (i // 300) % 5, susp=(0.01, 0.02, 0.0, 0.01))
    ref = _run(load_profile(), base)
    assert np.array_equal(_run(load_profile(), extras), ref)
    off = load_profile(
        {"effects": {"road": False, "engine": False, "shift": False, "impacts": False, "engine_mm": 2.0}}
    )
    assert np.array_equal(_run(off, extras), ref)


def _spectrum(x, dt=DT):
    x = x - x.mean()
    f = np.fft.rfftfreq(len(x), dt)
    a = 2 * np.abs(np.fft.rfft(x)) / len(x)
    return f, a


def test_engine_vibration_at_its_frequency_and_faded_beyond_the_band():
    quiet = [TelemetrySample(i * DT, speed=20.0) for i in range(1000)]
    prof = load_profile({"effects": {"engine": True, "engine_mm": 0.5, "engine_order": 0.5, "max_hz": 15.0}})
    h = _run(prof, _with_extras(quiet, rpm=1200.0))[:, 0]  # 1200 rpm * 0.5 / 60 = 10 Hz
    f, a = _spectrum(h)
    assert f[np.argmax(a)] == pytest.approx(10.0, abs=0.2)
    assert a.max() == pytest.approx(0.5e-3 * 1200 / 8000, rel=0.1)
    h_fast = _run(prof, _with_extras(quiet, rpm=3000.0))[:, 0]  # 25 Hz: beyond what the motors render
    assert np.abs(h_fast).max() < 1e-12


def test_gear_shift_kicks_the_pitch_the_right_way():
    quiet = [TelemetrySample(i * DT, speed=20.0) for i in range(100)]
    prof = load_profile({"effects": {"shift": True, "shift_deg": 1.0, "shift_s": 0.1}})
    up = _run(prof, _with_extras(quiet, gear=lambda i: 2 if i < 30 else 3))[:, 2]
    down = _run(prof, _with_extras(quiet, gear=lambda i: 3 if i < 30 else 2))[:, 2]
    assert up.min() == pytest.approx(-math.radians(1.0), rel=0.05) and up.max() <= 1e-12  # thrown back: nose up
    assert down.max() == pytest.approx(math.radians(1.0), rel=0.05)
    assert np.abs(up[45:]).max() < 1e-12  # over after shift_s


def test_road_texture_is_high_passed_and_kerbs_rumble():
    prof = load_profile({"effects": {"road": True, "road_gain": 1.0, "road_hp_hz": 3.0, "kerb_mm": 1.0}})
    n = 1000
    bumps = [TelemetrySample(i * DT, (0, 0, 2.0 * math.sin(2 * math.pi * 8 * i * DT)), speed=20.0) for i in range(n)]
    slow = [TelemetrySample(i * DT, (0, 0, 2.0 * math.sin(2 * math.pi * 0.2 * i * DT)), speed=20.0) for i in range(n)]
    ref_b, ref_s = _run(load_profile(), bumps)[:, 0], _run(load_profile(), slow)[:, 0]
    eff_b = _run(prof, bumps)[:, 0] - ref_b
    eff_s = _run(prof, slow)[:, 0] - ref_s
    assert np.abs(eff_b[200:]).max() == pytest.approx(2e-3, rel=0.15)  # 1 mm per m/s^2 above the corner
    assert np.abs(eff_s[200:]).max() < 0.05 * np.abs(eff_b[200:]).max()
    quiet = [TelemetrySample(i * DT, speed=20.0) for i in range(n)]
    kerb = _run(prof, _with_extras(quiet, surface=lambda i: 1 if 200 <= i < 600 else 0))[:, 0]
    f, a = _spectrum(kerb[200:600])
    assert f[np.argmax(a)] == pytest.approx(10.0, abs=0.3) and np.abs(kerb[650:]).max() < 1e-12


def test_impacts_jolt_and_decay():
    prof = load_profile({"effects": {"impacts": True, "impact_mm": 2.0, "impact_mps3": 150.0, "impact_decay_s": 0.08}})
    samples = [TelemetrySample(i * DT, (0, 0, 5.0 if i >= 50 else 0.0), speed=20.0) for i in range(100)]
    ref = _run(load_profile(), samples)[:, 0]
    jolt = _run(prof, samples)[:, 0] - ref
    peak = int(np.argmax(jolt))
    assert jolt[:50].max() < 1e-12 and 50 <= peak <= 53  # at once (the 15 Hz band limit smooths the edge)
    assert jolt[peak] == pytest.approx(3 * 2e-3, rel=0.35)  # jerk 500 m/s^3: capped at 3x impact_mm
    assert jolt[peak + 10] < 0.3 * jolt[peak]


def test_all_effects_through_the_pipeline_stay_within_the_limits():
    base = read_recording(SAMPLE_PATH)[0][:2000]
    samples = _with_extras(
        base, rpm=lambda i: 900 + 3 * i, gear=lambda i: 1 + (i // 250) % 6, surface=lambda i: int(i % 400 < 40)
    )
    prof = load_profile(
        {"effects": {"road": True, "engine": True, "shift": True, "impacts": True, "road_gain": 5.0, "engine_mm": 5.0}}
    )
    rep = Pipeline(ReplaySource(samples), profile=prof, rate=100).run_offline(progress=False)
    assert rep.summary.limit_violations == rep.summary.rate_violations == 0
    ref = Pipeline(ReplaySource(base), rate=100).run_offline(progress=False)
    assert np.abs(rep.target[:, 0] - ref.target[:, 0]).max() > 1e-3  # the effects are there


def test_the_bundled_session_exercises_each_effect():
    """The bundled session carries rpm, gear, suspension and kerbs: each effect on its own moves the
    seat there (within the motors' band and the limits), and the heave channel has work to do."""
    base = read_recording(SAMPLE_PATH)[0]
    assert all(s.rpm is not None and s.gear is not None and s.suspension is not None for s in base)
    ref = _run(load_profile(), base)
    assert np.ptp(ref[:, 0]) > 0.03  # crests and compressions: heave of several cm before the soft limit
    for effect, channel, at_least in (("road", 0, 8e-4), ("shift", 2, 0.01), ("impacts", 0, 1e-3)):
        out = _run(load_profile({"effects": {effect: True}}), base)
        diff = out - ref
        assert np.abs(diff[:, channel]).max() > at_least, effect
        f, a = _spectrum(diff[:, channel])
        assert (a[f > 20] ** 2).sum() < 0.02 * (a**2).sum(), effect  # little power beyond max_hz (15 Hz)
    # the engine renders only below max_hz: at this session's 4200..7800 rpm it is far above it
    assert np.array_equal(_run(load_profile({"effects": {"engine": True}}), base), ref)


def test_sources_fill_rpm_gear_and_suspension():
    page = bytearray(ac.AC_PHYSICS.size)
    struct.pack_into("<ii", page, 16, 4, 6500)  # AC gear 4 = third
    struct.pack_into("<4f", page, 184, 0.01, 0.02, 0.03, 0.04)
    s = ac.decode_ac_physics(bytes(page), 0.0)
    assert s.gear == 3 and s.rpm == 6500 and s.suspension == pytest.approx((0.01, 0.02, 0.03, 0.04))
    tel = bytearray(PC.encode_pcars2_telemetry((0, 0, 0), (0, 0, 0)))
    struct.pack_into("<H", tel, 40, 7200)
    tel[45] = (6 << 4) | 4
    s = PC.decode_pcars2_telemetry(bytes(tel), 0.0)
    assert s.rpm == 7200 and s.gear == 4
    tel[45] = (6 << 4) | 15
    assert PC.decode_pcars2_telemetry(bytes(tel), 0.0).gear == -1
    assert forza.decode_forza(forza.encode_forza()).rpm == pytest.approx(3000.0)  # CurrentEngineRpm
    page = RF.encode_rf2_page([{"id": 1, "et": 1.0, "rpm": 8100.0, "gear": 5}])
    s = RF.decode_rf2_vehicle(bytes(page[16 : 16 + RF.VEHICLE_SIZE]))
    assert s.rpm == 8100.0 and s.gear == 5


@pytest.mark.parametrize(
    "kw",
    [{"rpm": math.nan}, {"rpm": -5.0}, {"gear": 40}, {"suspension": (0.0, 0.0, math.inf, 0.0)}, {"surface": 7}],
)
def test_implausible_extras_are_rejected(kw):
    with pytest.raises(p3dof.TelemetryError, match=r"implausible|unknown surface"):
        validate(TelemetrySample(0.0, **kw))
