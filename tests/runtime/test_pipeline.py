"""The pipeline: watchdog, pause, bad telemetry, Ctrl-C parking, demo and live run end to end."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import p3dof
from p3dof.runtime.pipeline import Pipeline
from p3dof.runtime.sinks import CsvSink
from p3dof.telemetry import GameState, ReplaySource, Source, TelemetrySample, open_source
from p3dof.telemetry.fake_ac import FakeACServer

LIM = math.pi / 4


def _corner(T, dt=0.01, state=GameState.DRIVING, t0=0.0):
    return [
        TelemetrySample(t0 + i * dt, (-6.0, 8.0, 1.0), (0.2, -0.1, 0.3), (0, 0, 0), 30.0, state)
        for i in range(int(T / dt))
    ]


def _check_safe(rep, max_rate, dt):
    assert np.all(np.isfinite(rep.commanded)) and np.all(np.abs(rep.commanded) <= LIM)
    steps = np.abs(np.diff(np.vstack([np.zeros(3), rep.commanded]), axis=0))
    assert steps.max() <= max_rate * dt * (1 + 1e-9)
    assert rep.summary.limit_violations == 0 and rep.summary.rate_violations == 0


def test_watchdog_parks_within_its_time():
    src = ReplaySource(_corner(3.0))
    pipe = Pipeline(src, rate=100, watchdog_timeout=0.3)
    rep = pipe.run_offline(duration=8.0, progress=False)
    _check_safe(rep, pipe.max_rate, pipe.dt)
    moved = np.abs(rep.desired[np.searchsorted(rep.t, 2.9)]).max()
    assert moved > math.radians(5)  # the corner really moved the platform
    # after the last sample (t = 2.99 s): watchdog at +0.3 s, then at most moved / max_rate to home
    t_home = 2.99 + 0.3 + moved / pipe.max_rate + 0.05
    after = rep.t >= t_home
    assert np.abs(rep.commanded[after]).max() < 1e-12
    assert rep.summary.watchdog_trips == 1
    assert not rep.active[rep.t > 3.3].any()


def test_paused_game_goes_home():
    samples = _corner(2.0) + _corner(3.0, state=GameState.PAUSED, t0=2.0)
    pipe = Pipeline(ReplaySource(samples), rate=100)
    rep = pipe.run_offline(progress=False)
    _check_safe(rep, pipe.max_rate, pipe.dt)
    assert np.abs(rep.commanded[-1]).max() < 1e-12
    assert rep.active[rep.t < 1.9].all() and not rep.active[rep.t > 2.05].any()


def test_bad_telemetry_never_reaches_the_motors():
    s = _corner(2.0)
    s[50] = TelemetrySample(s[50].t, (float("nan"), 0, 0))
    s[60] = TelemetrySample(s[60].t, (0, float("inf"), 0))
    s[70] = TelemetrySample(0.01, (1.0, 0, 0))  # time going backwards
    s[80] = TelemetrySample(s[80].t, (0, 0, 0), (float("nan"), 0, 0))
    pipe = Pipeline(ReplaySource(s), rate=100)
    rep = pipe.run_offline(progress=False)
    assert rep.summary.telemetry["rejected"] == {"nonfinite": 3, "time_backwards": 1}
    assert rep.summary.samples_rejected == 4
    _check_safe(rep, pipe.max_rate, pipe.dt)
    assert np.all(np.isfinite(rep.target)) and np.all(np.isfinite(rep.desired))


class _Interrupting(Source):
    """A live-like source that raises KeyboardInterrupt (as Ctrl-C) after n polls."""

    url = "test://ctrl-c"

    def __init__(self, n):
        super().__init__()
        self.n = n
        self.i = 0

    def poll(self, now):
        self.i += 1
        if self.i > self.n:
            raise KeyboardInterrupt
        return [TelemetrySample(now, (-8.0, 9.0, 0.0), (0.5, 0.5, 0))]


def test_ctrl_c_parks_before_returning():
    pipe = Pipeline(_Interrupting(60), rate=200)
    rep = pipe.run_realtime(duration=None, park_timeout=5.0)
    assert rep.summary.interrupted is True
    assert np.abs(rep.desired).max() > 0.01  # it had moved
    np.testing.assert_allclose(pipe.commanded, 0.0, atol=1e-12)
    np.testing.assert_allclose(pipe.actual, 0.0, atol=1e-3)


def test_realtime_short_run():
    pipe = Pipeline(open_source("sample"), rate=200)
    rep = pipe.run_realtime(duration=0.5)
    assert rep.summary.samples >= 1 and rep.summary.active_samples > 0  # (how many: wall clock, not asserted)
    assert rep.summary.interrupted is False
    _check_safe(rep, pipe.max_rate, pipe.dt)


def test_csv_sink(tmp_path):
    f = tmp_path / "cmd.csv"
    pipe = Pipeline(ReplaySource(_corner(1.0)), CsvSink(f), rate=100)
    pipe.run_offline(progress=False)
    rows = f.read_text().splitlines()
    assert rows[0] == "t_s,motor1_rad,motor2_rad,motor3_rad" and len(rows) == 1 + 100


@pytest.mark.parametrize("solver", ["closed-form", "pinocchio-qp"])
def test_solver_choice(solver):
    pipe = Pipeline(ReplaySource(_corner(1.0)), solver=solver, rate=100)
    rep = pipe.run_offline(progress=False)
    assert rep.summary.solver == solver
    _check_safe(rep, pipe.max_rate, pipe.dt)


def test_bad_rate():
    with pytest.raises(ValueError, match="rate"):
        Pipeline(ReplaySource(_corner(1.0)), rate=0)


def test_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["samples"] == 5001 and s["active_samples"] == 5001
    assert s["limit_violations"] == 0 and s["rate_violations"] == 0 and s["samples_rejected"] == 0
    assert set(s["motors_deg"]) == {"motor1", "motor2", "motor3"}
    for m in s["motors_deg"].values():
        assert -45 <= m["min"] < 0 < m["max"] <= 45
    for name in ("motors.csv", "fig7_motor_angles.png", "fig8_desired_vs_actual.png", "cueing.png"):
        f = out / name
        assert f.exists() and f.stat().st_size > 1000, name
    assert (out / "fig7_motor_angles.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (out / "motors.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,desired1_rad") and "actual3_rad" in header and "target_heave_m" in header
    assert set(s["gain_k_rms_deg"]) == {"0", "0.5", "1", "2"}


def test_demo_human_summary(capsys, tmp_path):
    from p3dof.cli import main

    assert main(["demo", "--out", str(tmp_path), "--duration", "5"]) == 0
    out = capsys.readouterr().out
    assert "limit violations: 0" in out and "rate violations: 0" in out and "real-time factor" in out
    assert "motor1: min" in out


def test_live_run_against_fake_ac_server(tmp_path):
    with FakeACServer(rate=100, garbage_every=20) as srv:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "p3dof",
                "run",
                "--source",
                srv.url,
                "--duration",
                "1.5",
                "--json",
                "--out",
                str(tmp_path),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["telemetry"]["accepted"] > 0 and s["active_samples"] > 0
    assert s["telemetry"]["rejected"].get("bad_size", 0) >= 3
    assert s["limit_violations"] == 0 and s["rate_violations"] == 0
    assert (tmp_path / "fig8_desired_vs_actual.png").exists()


def test_record_cli(tmp_path):
    from p3dof.cli import main
    from p3dof.telemetry import read_recording

    src = tmp_path / "in.csv"
    from p3dof.telemetry import write_recording

    write_recording(src, _corner(0.5))
    out = tmp_path / "rec.csv.gz"
    assert main(["record", "--source", f"file://{src}", "--out", str(out), "--duration", "2"]) == 0
    got, rej = read_recording(out)
    assert len(got) == 50 and not rej


def test_unknown_source_is_an_error(capsys):
    from p3dof.cli import main

    assert main(["run", "--source", "bogus://x", "--duration", "0.1"]) == 1
    assert "unknown telemetry source" in capsys.readouterr().err


def test_platform_never_leaves_workspace_in_demo_targets():
    pipe = Pipeline(open_source("sample"), rate=50)
    rep = pipe.run_offline(duration=20, progress=False)
    plat = p3dof.Platform()
    for tgt in rep.target[::10]:
        plat.inverse(p3dof.Target(*tgt))


def test_the_summary_tells_the_whole_story_of_an_e_stopped_run(capsys):
    """An e-stop at 7.5 s that stays latched: the summary says so (text and JSON) with the events and
    their times, and the cueing score covers the driven 7.5 s only, marked partial."""
    from p3dof.cli.run import print_summary
    from p3dof.cueing.perception import assess_report
    from p3dof.runtime.controls import Controls

    ctl = Controls()

    def operator(pipe, row):
        t = row[0]
        if abs(t - 3.0) < 1e-9:
            ctl.pause()
        elif abs(t - 4.0) < 1e-9:
            ctl.resume()
        elif abs(t - 7.5) < 1e-9:
            ctl.press_estop()

    pipe = Pipeline(open_source("sample"), controls=ctl, observers=[operator])
    rep = pipe.run_offline(duration=12.0, progress=False)
    s = rep.summary
    ev = [(e["t_s"], e["event"]) for e in s.events]
    names = [e for _, e in ev]
    assert names.index("pause") < names.index("resume") < names.index("e-stop")
    assert dict((e, t) for t, e in ev)["e-stop"] == pytest.approx(7.51, abs=0.011)  # seen at the next tick
    assert s.estop_latched_at_s == pytest.approx(7.51, abs=0.011) and s.cut_short
    assert s.ended_by == "duration" and s.driven_s < 7.6
    d = json.loads(json.dumps(s.as_dict()))
    assert d["estop_latched_at_s"] == s.estop_latched_at_s and d["events"] == s.events
    q = assess_report(rep, pipe.platform)
    assert q.partial and "e-stop at 7.5 s" in q.partial and q.span_s[1] < 7.6
    full = assess_report(Pipeline(open_source("sample")).run_offline(duration=12.0, progress=False), pipe.platform)
    assert full.partial is None and full.span_s[1] == pytest.approx(12.0, abs=0.011)
    print_summary(s, "t", q)
    out = capsys.readouterr().out
    assert "E-STOP latched at 7.5 s" in out and "PARTIAL: scored over the driven" in out
    assert "3.00 s pause" in out.replace("3.01 s", "3.00 s") and "e-stop" in out


def test_a_string_sink_summary_has_its_own_counters_not_none(capsys):
    from p3dof.cli.run import print_summary
    from p3dof.runtime.report import RunSummary

    s = RunSummary(
        solver="closed-form",
        source="sample",
        sink="udp-string",
        rate_hz=100,
        samples=1,
        active_samples=1,
        telemetry={"accepted": 1, "received": 1, "rejected": {}},
        samples_rejected=0,
        soft_limit_ticks=0,
        beyond_edge_ticks=0,
        limit_violations=0,
        rate_violations=0,
        watchdog_trips=0,
        overruns=0,
        latency_ms_p50=0.1,
        latency_ms_p99=0.1,
        latency_ms_max=0.1,
        sim_time_s=1,
        wall_time_s=1,
        real_time_factor=1,
        motor_gain_k=1,
        device={"frames_sent": 5, "bytes_sent": 80, "write_errors": 0},
    )
    print_summary(s)
    out = capsys.readouterr().out
    assert "None" not in out and "udp-string: frames sent 5, bytes sent 80, write errors 0" in out
