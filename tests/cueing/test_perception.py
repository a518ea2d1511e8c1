"""Perceived motion and the cueing-quality report: the vestibular models against the cited transfer
functions, the metrics on constructed signals, the seat's specific force from poses, and the report
through the CLI (demo, assess)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import p3dof
from p3dof.cueing.perception import (
    OTOLITH,
    SCC,
    THRESHOLDS,
    canal,
    channel_quality,
    otolith,
    seat_signals,
)
from p3dof.model.values import STANDARD_GRAVITY as G
from p3dof.signals import smooth


def _gain_phase(model, w, dt=0.005, cycles=12):
    """Gain and phase [rad] of ``model`` at ``w`` [rad/s] from its steady sinusoidal response."""
    T = max(300.0, cycles * 2 * math.pi / w)
    t = np.arange(0.0, T, dt)
    y = model(np.sin(w * t), dt)
    keep = t > T / 2
    A = np.column_stack([np.sin(w * t[keep]), np.cos(w * t[keep])])
    (a, b), *_ = np.linalg.lstsq(A, y[keep] - y[keep].mean(), rcond=None)
    return math.hypot(a, b), math.atan2(b, a)


@pytest.mark.parametrize("w", [0.1, 0.5, 2.0, 10.0])
def test_otolith_matches_the_published_transfer_function(w):
    p = OTOLITH
    s = 1j * w
    H = p["K"] * (p["tau_a"] * s + 1) / ((p["tau_L"] * s + 1) * (p["tau_S"] * s + 1))
    g, ph = _gain_phase(lambda x, dt: otolith(x, dt) - otolith(np.zeros_like(x), dt), w)
    assert g == pytest.approx(abs(H), rel=0.01) and ph == pytest.approx(np.angle(H), abs=0.02)
    assert OTOLITH == {"K": 0.4, "tau_a": 13.2, "tau_L": 5.33, "tau_S": 0.66}  # Telban & Cardullo 2005


@pytest.mark.parametrize("w", [0.1, 1.0, 5.0, 20.0])
def test_canal_matches_the_published_transfer_function(w):
    p = SCC
    s = 1j * w
    H = p["tau_a"] * p["tau_1"] * s**2 / ((p["tau_a"] * s + 1) * (p["tau_1"] * s + 1) * (p["tau_2"] * s + 1))
    g, ph = _gain_phase(canal, w, dt=0.002)
    assert g == pytest.approx(abs(H), rel=0.01) and ph == pytest.approx(np.angle(H), abs=0.03)
    if 0.5 <= w <= 10:
        assert g == pytest.approx(1.0, abs=0.05)  # the canals' unity midband


def test_otolith_step_response_settles_at_its_dc_gain():
    dt = 0.01
    y = otolith(np.concatenate([np.zeros(100), np.ones(6000)]), dt)
    assert y[-1] == pytest.approx(OTOLITH["K"], rel=0.01)  # DC gain K
    peak = int(np.argmax(y))
    assert y[peak] > 2 * y[-1] and 0.5 < (peak - 100) * dt < 3.0  # the onset is felt more than the sustained force


def test_metrics_on_constructed_signals():
    dt = 0.01
    t = np.arange(0, 60, dt)
    rng = np.random.default_rng(3)
    car = np.sin(0.7 * t) + 0.5 * np.sin(2.3 * t)
    seat = np.roll(car, 25)  # 250 ms late
    seat[:25] = car[0]
    q = channel_quality(car, seat, 0.1, dt, "m/s^2")
    assert q.delay_s == pytest.approx(0.25, abs=dt)
    noisy = car + rng.normal(0, np.std(car), len(car))  # r = 1 / sqrt(2)
    assert channel_quality(car, noisy, 0.1, dt, "m/s^2").correlation == pytest.approx(1 / math.sqrt(2), abs=0.02)
    q = channel_quality(car, -0.5 * car, 0.1, dt, "m/s^2")
    assert q.correlation == pytest.approx(-1.0) and q.rms_error == pytest.approx(1.5 * np.sqrt(np.mean(car**2)))
    expected = ((np.abs(0.5 * car) > 0.1) & (car != 0)).sum() * dt
    assert q.false_cue_s == pytest.approx(expected) and 0 < q.false_cue_fraction < 1
    flat = channel_quality(np.zeros(100), car[:100], 0.1, dt, "m/s^2")
    assert flat.correlation is None and flat.delay_s is None and flat.false_cue_s == 0.0


def test_seat_specific_force_includes_tilt_and_translation():
    dt, n = 0.01, 200
    th = math.radians(5)
    R = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])  # +pitch: nose down
    s = seat_signals(np.zeros((n, 3)), np.repeat(R[None], n, axis=0), dt)
    assert np.allclose(s["longitudinal"], -G * math.sin(th))  # felt as braking: pushed forward
    assert np.allclose(s["vertical"], G * math.cos(th)) and np.allclose(s["pitch_rate"], 0)
    t = np.arange(n) * dt
    pos = np.column_stack([0.5 * 2.0 * t**2, np.zeros(n), np.zeros(n)])  # accelerating forward at 2 m/s^2
    s = seat_signals(pos, np.repeat(np.eye(3)[None], n, axis=0), dt)
    assert np.allclose(s["longitudinal"], 2.0) and np.allclose(s["vertical"], G)
    w = 0.3
    rolls = [
        np.array([[1, 0, 0], [0, math.cos(w * x), -math.sin(w * x)], [0, math.sin(w * x), math.cos(w * x)]]) for x in t
    ]
    s = seat_signals(np.zeros((n, 3)), np.array(rolls), dt)
    assert np.allclose(s["roll_rate"], w, rtol=1e-4)
    assert np.allclose(smooth(np.arange(10.0)[:, None], 0.05, dt)[2:-2, 0], np.arange(10.0)[2:-2])  # linear: unchanged


def test_thresholds_are_the_cited_ones():
    assert THRESHOLDS["longitudinal"] == THRESHOLDS["lateral"] == 0.17 and THRESHOLDS["vertical"] == 0.28
    assert math.degrees(THRESHOLDS["roll_rate"]) == pytest.approx(3.0) and math.degrees(THRESHOLDS["pitch_rate"]) == 3.6


def test_demo_and_assess_print_the_report_and_draw_it(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "assess", "sample", "--duration", "12", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "p3dof assess summary" in r.stdout and "cueing quality" in r.stdout and "score" in r.stdout
    assert "time in the soft-limit zone" in r.stdout and "saturated" not in r.stdout
    assert (tmp_path / "perception.png").stat().st_size > 20_000
    assert "motor torque (34HS59-5004D" in r.stdout and (tmp_path / "torque.png").stat().st_size > 20_000
    j = subprocess.run(
        [sys.executable, "-m", "p3dof", "assess", "sample", "--duration", "12", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    d = json.loads(j.stdout)
    ch = d["perception"]["channels"]
    assert set(ch) == {"longitudinal", "lateral", "vertical", "roll_rate", "pitch_rate"}
    assert -2 <= d["perception"]["score"] <= 1 and ch["lateral"]["correlation"] > 0.3  # the seat follows the car
    assert d["soft_limit_ticks"] >= d["beyond_edge_ticks"] >= 0
    assert d["torque"]["verdict"] in ("OK", "marginal", "will miss steps") and len(d["torque"]["motors"]) == 3
    for bad, match in (("forza://:5300", "must be a recording"), (str(tmp_path / "none.csv"), "no such")):
        b = subprocess.run([sys.executable, "-m", "p3dof", "assess", bad], capture_output=True, text=True, timeout=60)
        assert b.returncode != 0 and match in b.stderr and "Traceback" not in b.stderr


def test_tune_improves_the_score_and_its_profile_loads_and_runs(tmp_path):
    """A short, seeded search on the first 10 s of the bundled session: the score goes up, the
    workspace stays within the margin, and the written (commented) profile loads and runs."""
    prof = tmp_path / "tuned.toml"
    cmd = [
        sys.executable,
        "-m",
        "p3dof",
        "tune",
        "sample",
        "--duration",
        "10",
        "--evaluations",
        "8",
        "--out",
        str(prof),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    text = prof.read_text()
    assert text.startswith("# tuned by `p3dof tune sample --algorithm classical`") and "[tilt]" in text
    before, after = (float(x) for x in text.splitlines()[1].split("score ")[1].split(" (")[0].split(" -> "))
    assert after > before + 0.01, text.splitlines()[:3]
    from p3dof.cueing import load_profile

    load_profile(prof)
    run = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--profile", str(prof), "--duration", "10", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    d = json.loads(run.stdout)
    assert d["perception"]["score"] == pytest.approx(after, abs=0.02)  # the same score when run again
    assert d["limit_violations"] == d["rate_violations"] == 0
    for bad, match in ((["--algorithm", "fuzzy"], "invalid choice"), (["--evaluations", "1"], "at least 2")):
        b = subprocess.run(
            [*cmd[:-2], "--out", str(tmp_path / "x.toml"), *bad], capture_output=True, text=True, timeout=120
        )
        assert b.returncode != 0 and match in b.stderr and "Traceback" not in b.stderr
    unwritable = subprocess.run(
        [*cmd[:-2], "--out", str(tmp_path / "no" / "such" / "x.toml")], capture_output=True, text=True, timeout=120
    )
    assert unwritable.returncode != 0 and "cannot write" in unwritable.stderr  # said at once, before the search


def test_tune_the_mpc_weights(tmp_path):
    """``--algorithm mpc`` searches the [mpc] weights and bounds (log scale for the weights) from the
    bundled MPC profile; the result is an MPC profile that scores what the search said."""
    from p3dof.cueing import load_profile
    from p3dof.model.rig import Rig
    from p3dof.studies.tuning import MPC_PARAMETERS, evaluate, tune
    from p3dof.telemetry.replay import SAMPLE_PATH, read_recording

    samples = [s for s in read_recording(SAMPLE_PATH)[0] if s.t <= 6.0]
    start = load_profile("mpc")
    res = tune(samples, start, Rig(), evaluations=6, seed=1)
    assert res.profile.algorithm == "mpc" and set(res.values) == set(MPC_PARAMETERS)
    assert res.after.score >= res.before.score and res.evaluations <= 6
    for name, (a, b) in res.values.items():
        lo, hi = MPC_PARAMETERS[name][2:]
        assert lo <= b <= hi and a == pytest.approx(getattr(start.mpc, MPC_PARAMETERS[name][1]))
    _, q = evaluate(samples, res.profile, Rig())
    assert q.score == pytest.approx(res.after.score)  # reproducible
    # a classical profile tuned as MPC runs the MPC; classical keys are not MPC keys
    assert tune(samples, load_profile(), Rig(), evaluations=2, algorithm="mpc").profile.algorithm == "mpc"
    with pytest.raises(p3dof.InvalidInputError, match="unknown for mpc"):
        tune(samples, start, Rig(), evaluations=2, parameters=("tilt.gain_roll",))
    # the CLI writes it as an MPC profile, commented, that loads
    out = tmp_path / "mpc_tuned.toml"
    cmd = ["tune", "sample", "--algorithm", "mpc", "--duration", "4", "--evaluations", "3", "--out", str(out)]
    r = subprocess.run([sys.executable, "-m", "p3dof", *cmd], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert out.read_text().startswith("# tuned by `p3dof tune sample --algorithm mpc`")
    assert load_profile(out).algorithm == "mpc"


def test_sigterm_during_tune_stops_it_and_writes_nothing(tmp_path):
    """A signal that lands inside one of the search's runs (the pipeline ends a run cleanly on
    Ctrl-C / SIGTERM) must stop the search, not let it go on with a truncated run's score."""
    import signal
    import time

    out = tmp_path / "t.toml"
    cmd = [sys.executable, "-m", "p3dof", "tune", "sample", "--algorithm", "mpc", "--duration", "20", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = ""
    deadline = time.monotonic() + 240
    while "run 1/" not in seen and time.monotonic() < deadline:
        seen += proc.stderr.readline()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, seen + err
    assert "Traceback" not in err and not out.exists()
