"""p3dof bench: the report is complete (every backend, every figure, the ratios); no timing is asserted."""

from __future__ import annotations

import json
import math

from p3dof.studies.bench import run_bench, write_plots
from p3dof.studies.bench_cases import bare_inverse, numpy_inverse


def test_baselines_compute_the_closed_form():
    import numpy as np

    import p3dof

    pl = p3dof.Platform()
    g = pl.geometry
    t = p3dof.Target(0.02, math.radians(5), math.radians(-4))
    ref = pl.inverse(t).motor_angles
    np.testing.assert_allclose(
        bare_inverse(g.R, g.r, g.l1, g.l2, t.heave, t.roll, t.pitch, g.home_height), ref, atol=1e-12
    )
    b = numpy_inverse(g.R, g.r, g.l1, g.l2, np.array([t.heave]), np.array([t.roll]), np.array([t.pitch]), g.home_height)
    np.testing.assert_allclose(b[0], ref, atol=1e-12)


def test_small_bench_report_is_complete(tmp_path):
    r = run_bench(
        quick=True,
        solvers_=["closed-form", "pinocchio-qp"],
        n_solve=3,
        n_step=60,
        tick_duration=0.5,
        realtime_duration=0.2,
        view_duration=1.0,
    )
    assert [s.solver for s in r.solvers] == ["closed-form", "pinocchio-qp"]
    for s in r.solvers:
        assert s.limit_violations == 0 and s.rate_violations == 0
        assert s.solve_err_max_deg < 1e-4 and s.closure_max_m < 1e-9
        assert s.step_100hz_us.median > 0 and s.step_1khz_us.p99 >= s.step_1khz_us.median
    for key in ("inverse_over_bare_ik", "closed_form_step_over_bare_ik", "pinocchio_qp_step_p99_over_median"):
        assert r.ratios[key] > 0
    assert set(r.realtime_1khz) == {"closed-form", "pinocchio-qp"}
    for rt in r.realtime_1khz.values():  # a wall-clock 1 kHz replay per backend, as `p3dof run` reports it
        assert rt["ticks"] >= 1 and rt["latency_ms_max"] >= rt["latency_ms_p99"] >= rt["latency_ms_p50"] > 0
    md = r.markdown()
    assert "| closed-form |" in md and "| ratio | measured | target |" in md
    assert "| 1 kHz real-time replay |" in md
    # the view's cost: measured without it, with it and no client, and with a client on the page
    assert "without view" in r.view_latency and "view, no client" in r.view_latency
    assert len(r.view_latency) == 3 and all("error" not in v for v in r.view_latency.values()), r.view_latency
    attached = next(v for k, v in r.view_latency.items() if k.startswith("view +"))
    assert attached["ticks"] >= 1 and attached["frames_sent"] >= 1 and attached["latency_ms_p99"] > 0
    assert "| live view (closed form, 100 Hz) |" in md
    d = json.loads(json.dumps(r.as_dict()))
    assert d["machine"]["versions"]["numpy"] and d["baselines"]["bare_ik_us"] > 0
    assert d["targets"]["closed_form_step_over_bare_ik"] == "<= 5" and set(d["targets"]) <= set(d["ratios"])
    # issue 27: jumping / smooth per backend, the route before, design time per candidate (figures only)
    for name in ("closed_form", "pinocchio_qp"):
        assert d["targets"][f"{name}_jump_over_smooth_step"] == "<= 2" and r.ratios[f"{name}_jump_over_smooth_step"] > 0
    assert d["targets"]["design_ms_per_candidate"] == "<= 1" and r.ratios["design_before_over_after"] > 0
    assert "| issue 27, side by side |" in md and "| closed-form (before) |" in md and "Design sweep:" in md
    files = write_plots(r, tmp_path)
    assert all(f.stat().st_size > 5000 for f in files)


def test_cli_bench_out_writes_table_json_and_plots(tmp_path, capsys):
    from p3dof.cli import main

    assert main(["bench", "--quick", "--no-view", "--out", str(tmp_path / "b")]) == 0  # the view: the test above
    printed = capsys.readouterr().out
    assert "| ratio | measured | target |" in printed and "| 1 kHz real-time replay |" in printed
    d = json.loads((tmp_path / "b" / "bench.json").read_text())
    assert {s["solver"] for s in d["solvers"]} >= {"closed-form", "pinocchio-qp"}
    assert all(s["limit_violations"] == 0 and s["rate_violations"] == 0 for s in d["solvers"])
    assert (tmp_path / "b" / "bench.md").read_text().startswith("| solver |")
    assert (tmp_path / "b" / "step_times.png").stat().st_size > 5000
    for name in ("bench.json", "bench.md", "step_times.png", "tracking.png"):
        assert f"wrote {tmp_path / 'b' / name}" in printed
