"""``p3dof bench``: the solver comparison users read to pick a backend, with in-process baselines.

Every available backend does the same work: random reachable targets (``solve``), a driving-like
trajectory stepped at 100 Hz and at 1 kHz (``step``), a step input, and targets far out of reach. Per
backend: error against the closed form (max, p99), closure residual, limit and rate violations
(must be 0), iterations, time per ``solve`` and per ``step`` (median, p99, max). Baselines run in the
same process, so the ratios compare like with like on this machine: a bare ``math`` transcription of
the closed-form IK, a plain numpy transcription of the batch IK, and a naive mink step (``solve_ik``
rebuilt on every call with a plate task and the closure equality task). Times are wall clock after a
warm-up; nothing here is asserted (the tests only check that the report is complete).

This module runs the cases and reports them (:class:`BenchReport`: the table, the ratios with their
targets, the plots); :mod:`p3dof.studies.bench_cases` holds the individual measurements.
"""

from __future__ import annotations

import math
import platform as _platform
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.model.kinematics import Platform
from p3dof.model.values import Target
from p3dof.studies.bench_cases import (
    SolverRun,
    bare_inverse,
    datagram_latency,
    design_speed,
    jump_vs_smooth,
    naive_mink_step,
    numpy_inverse,
    pipeline_tick_us,
    realtime_1khz,
    run_solver,
    timed,
    trajectory,
    view_latency,
)

__all__ = ["Baselines", "BenchReport", "machine_info", "run_bench", "write_plots"]


@dataclass
class Baselines:
    """In-process baselines [us]: bare-math IK of one pose, plain numpy batch IK per pose, and one
    naive mink step (None without mink)."""

    bare_ik_us: float
    inverse_us: float
    numpy_batch_us_per_pose: float
    inverse_batch_us_per_pose: float
    naive_mink_step_us: float | None


@dataclass
class BenchReport:
    """Everything ``p3dof bench`` measured, with where and when."""

    machine: dict[str, object]
    quick: bool
    baselines: Baselines
    solvers: list[SolverRun]
    pipeline_tick_us: dict[str, float]
    ratios: dict[str, float]
    realtime_1khz: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per backend, a 1 kHz real-time replay of the sample: ``duration_s``, ``ticks``,
    ``latency_ms_p50``/``p99``/``max`` and ``overruns`` (late ticks)."""
    speed: dict[str, dict[str, float]] = field(default_factory=dict)
    """Issue 27, measured side by side in this process: per backend ``smooth_us``/``jump_us``
    (median step on the smooth trajectory and on jumping targets, rate limit binding, interleaved
    tick by tick), and ``design``: ``ms_per_candidate`` (vectorised sweep), ``before_ms_per_candidate``
    (the per-candidate code); ``closed-form (before)``: the generic layer with the numpy Newton FK."""
    view_latency: dict[str, dict[str, float | str]] = field(default_factory=dict)
    datagram_latency: dict[str, dict[str, object]] = field(default_factory=dict)
    """Telemetry datagram arrival -> setpoint frame written (:func:`bench_cases.datagram_latency`)."""
    """The live view's cost to the control loop: the closed form at 100 Hz on the wall clock
    ``without view``, ``view, no client`` and ``view + browser`` (headless Chromium on the page;
    where Chromium is missing, a WebSocket client reading the stream instead, and said so)."""

    def as_dict(self) -> dict[str, object]:
        """Plain data for JSON (without the per-step series the plots use)."""
        d: dict[str, Any] = asdict(self)
        for s in d["solvers"]:
            s.pop("step_times_100hz_us", None)
            s.pop("track_err_deg", None)
        d["targets"] = {k: _target(k) for k in self.ratios if _target(k)}  # e.g. "<= 5"
        return d

    def markdown(self) -> str:
        """The comparison table and the ratios, as Markdown."""
        lines = [
            "| solver | solve median / p99 [us] | solve err max [deg] | iters | step 100 Hz median / p99 / max [us] "
            "| step 1 kHz median / p99 [us] | track err max [deg] | closure max [m] | limit / rate violations "
            "| far targets at limits | failures |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s in self.solvers:
            lines.append(
                f"| {s.solver} | {s.solve_us.median:.0f} / {s.solve_us.p99:.0f} | {s.solve_err_max_deg:.1e} "
                f"| {s.solve_iterations_median:.0f} | {s.step_100hz_us.median:.0f} / {s.step_100hz_us.p99:.0f} / "
                f"{s.step_100hz_us.max:.0f} | {s.step_1khz_us.median:.0f} / {s.step_1khz_us.p99:.0f} "
                f"| {s.track_err_max_deg:.1e} | {s.closure_max_m:.0e} | {s.limit_violations} / {s.rate_violations} "
                f"| {s.unreachable_at_limits}/{s.unreachable_total} | {s.failures} |"
            )
        b = self.baselines
        lines += [
            "",
            f"Baselines (same process): bare-math IK {b.bare_ik_us:.1f} us, `Platform.inverse` {b.inverse_us:.1f} us; "
            f"numpy batch {b.numpy_batch_us_per_pose * 1e3:.0f} ns/pose, `inverse_batch(knees=False)` "
            f"{b.inverse_batch_us_per_pose * 1e3:.0f} ns/pose; naive mink step "
            + (f"{b.naive_mink_step_us:.0f} us" if b.naive_mink_step_us else "n/a"),
            "",
            "| ratio | measured | target |",
            "|---|---|---|",
        ]
        for name, (val, target) in _ratio_table(self.ratios).items():
            lines.append(f"| {name} | {val:.2f} | {target} |")
        if self.realtime_1khz:
            lines += [
                "",
                "| 1 kHz real-time replay | ticks (incl. parking) | latency p50 / p99 / max [ms] | overruns |",
                "|---|---|---|---|",
            ]
            for name, r in self.realtime_1khz.items():
                lines.append(
                    f"| {name} | {r['ticks']:.0f} | {r['latency_ms_p50']:.2f} / {r['latency_ms_p99']:.2f} / "
                    f"{r['latency_ms_max']:.2f} | {r['overruns']:.0f} |"
                )
        if self.speed:
            lines += [
                "",
                "| issue 27, side by side | smooth step median [us] | jumping step median [us] | jumping / smooth |",
                "|---|---|---|---|",
            ]
            for name, r in self.speed.items():
                if "jump_us" in r:
                    lines.append(
                        f"| {name} | {r['smooth_us']:.0f} | {r['jump_us']:.0f} | {r['jump_us'] / r['smooth_us']:.2f} |"
                    )
            dz = self.speed.get("design")
            if dz:
                lines.append(
                    f"\nDesign sweep: {dz['ms_per_candidate']:.3f} ms per candidate vectorised "
                    f"({dz['candidates']:.0f} candidates), {dz['before_ms_per_candidate']:.1f} ms per candidate "
                    f"one by one (the code before issue 27): {dz['before_ms_per_candidate'] / dz['ms_per_candidate']:.0f}x"
                )
        if self.view_latency:
            lines += [
                "",
                "| live view (closed form, 100 Hz) | ticks | latency p50 / p99 / max [ms] | overruns | frames sent |",
                "|---|---|---|---|---|",
            ]
            for name, v in self.view_latency.items():
                if "error" in v:
                    lines.append(f"| {name} | not measured: {v['error']} | | | |")
                    continue
                lines.append(
                    f"| {name} | {v['ticks']:.0f} | {v['latency_ms_p50']:.2f} / {v['latency_ms_p99']:.2f} / "
                    f"{v['latency_ms_max']:.2f} | {v['overruns']:.0f} | {v.get('frames_sent', 0):.0f} |"
                )
        if self.datagram_latency:
            lines += [
                "",
                "| latency, datagram -> output (one process, 100 Hz) | to | p50 / p99 / max [ms] | datagrams | stamped by |",
                "|---|---|---|---|---|",
            ]
            for name, d in self.datagram_latency.items():
                if "error" in d:
                    lines.append(f"| {name} | not measured: {d['error']} | | | |")
                    continue
                lines.append(
                    f"| {name} | {d['to']} | {d['p50_ms']:.2f} / {d['p99_ms']:.2f} / {d['max_ms']:.2f} | {d['n']} "
                    f"| {d['clock']} |"
                )
        return "\n".join(lines) + "\n"


_TARGETS = {
    "closed_form_step_over_bare_ik": "<= 5",
    "inverse_over_bare_ik": "<= 2",
    "inverse_batch_speed_over_numpy": ">= 1",
    "naive_mink_over_pinocchio_qp_step": ">= 10",
    "pinocchio_qp_step_p99_over_median": "<= 3",
    "mink_step_over_naive_mink": "<= 1.2",
    "closed_form_tick_over_bare_ik": "<= 15",
    "pinocchio_qp_tick_over_closed_form_tick": "<= 2",
    "design_ms_per_candidate": "<= 1",
}


def _target(key: str) -> str:
    if key.endswith("_jump_over_smooth_step"):
        return "<= 2"
    return _TARGETS.get(key, "")


def _ratio_table(r: dict[str, float]) -> dict[str, tuple[float, str]]:
    return {k: (v, _target(k)) for k, v in r.items()}


def machine_info() -> dict[str, object]:
    """Where and when: date, machine, CPUs, system, Python and the versions of the packages measured."""
    import importlib.metadata as md
    import os

    versions: dict[str, str | None] = {}
    for pkg in ("p3dof", "numpy", "pin", "mujoco", "mink", "osqp", "qpsolvers", "scipy"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": _platform.machine(),
        "processor": _platform.processor() or _platform.machine(),
        "cpus": os.cpu_count(),
        "system": f"{_platform.system()} {_platform.release()}",
        "python": sys.version.split()[0],
        "versions": versions,
    }


def run_bench(
    quick: bool = False,
    solvers_: list[str] | None = None,
    n_solve: int | None = None,
    n_step: int | None = None,
    tick_duration: float | None = None,
    progress: Callable[[str], None] | None = None,
    realtime_duration: float | None = None,
    view_duration: float | None = None,
    datagram_duration: float | None = None,
) -> BenchReport:
    """Run the comparison (``quick``: fewer repetitions, under a minute on 2 cores)."""
    from p3dof.solving import load_solvers

    say = progress or (lambda m: None)
    platform = Platform()
    g = platform.geometry
    rng = np.random.default_rng(0)
    names = solvers_ or load_solvers().available()
    n_solve = n_solve or (20 if quick else 100)
    n_step = n_step or (300 if quick else 2000)
    tick_duration = tick_duration or (5.0 if quick else 30.0)
    reps = 300 if quick else 3000
    say("baselines")
    t = Target(0.02, math.radians(5), math.radians(-4))
    bare = np.median(timed(lambda: bare_inverse(g.R, g.r, g.l1, g.l2, t.heave, t.roll, t.pitch, g.home_height), reps))
    inv = np.median(timed(lambda: platform.inverse(t), reps))
    nb = 200_000 if quick else 1_000_000  # the target is stated for 10^6 poses
    h, r_, p_ = (rng.uniform(-a, a, nb) for a in (0.06, 0.3, 0.3))
    npb = np.median(timed(lambda: numpy_inverse(g.R, g.r, g.l1, g.l2, h, r_, p_, g.home_height), 5)) / nb
    # The baseline computes motor angles only; so does inverse_batch(knees=False) (plus reasons, poses).
    ib = np.median(timed(lambda: platform.inverse_batch(h, r_, p_, knees=False), 5)) / nb
    if "mink" in names:  # the same warning filters as the mink backend (set once)
        from solvers.mink_qp import _mink

        _mink()
    naive = naive_mink_step(platform)
    naive_us = None
    if naive is not None and "mink" in names:
        traj = trajectory(60 if quick else 300, 0.01)
        it = iter(traj * 10)
        naive_us = float(np.median(timed(lambda: naive(next(it)), len(traj)))) * 1e6
    runs = []
    for name in names:
        say(f"solver {name}")
        runs.append(run_solver(name, platform, n_solve, n_step, rng))
    say("pipeline ticks")
    ticks = {n: pipeline_tick_us(n, tick_duration) for n in ("closed-form", "pinocchio-qp") if n in names}
    rt_duration = realtime_duration if realtime_duration is not None else (1.0 if quick else 5.0)
    realtime: dict[str, dict[str, float]] = {}
    if rt_duration > 0:
        for n in names:
            say(f"1 kHz real-time replay, {n}")
            realtime[n] = realtime_1khz(n, rt_duration)
    view_d = view_duration if view_duration is not None else (4.0 if quick else 10.0)
    view = {}
    if view_d > 0:
        say("live view: tick latency with and without a browser")
        view = view_latency(view_d)
    dg_d = datagram_duration if datagram_duration is not None else (3.0 if quick else 10.0)
    dgram = {}
    if dg_d > 0:
        say("latency: telemetry datagram -> setpoint frame")
        dgram = datagram_latency(dg_d)
    say("issue 27: jumping vs smooth steps, design sweep")
    n_jump = 200 if quick else 1000
    speed: dict[str, dict[str, float]] = {n: jump_vs_smooth(n, n_jump) for n in names}
    if "closed-form" in names:
        speed["closed-form (before)"] = jump_vs_smooth("closed-form", n_jump, legacy=True)
    speed["design"] = design_speed(1024 if quick else 8192, 8 if quick else 32)
    by = {s.solver: s for s in runs}
    ratios: dict[str, float] = {
        "inverse_over_bare_ik": float(inv / bare),
        "inverse_batch_speed_over_numpy": float(npb / ib),
    }
    if "closed-form" in by:
        ratios["closed_form_step_over_bare_ik"] = by["closed-form"].step_100hz_us.median / (bare * 1e6)
    if "pinocchio-qp" in by:
        q = by["pinocchio-qp"].step_100hz_us
        ratios["pinocchio_qp_step_p99_over_median"] = q.p99 / q.median
        if naive_us:
            ratios["naive_mink_over_pinocchio_qp_step"] = naive_us / q.median
    if "mink" in by and naive_us:
        ratios["mink_step_over_naive_mink"] = by["mink"].step_100hz_us.median / naive_us
    for n in names:
        ratios[f"{n.replace('-', '_')}_jump_over_smooth_step"] = speed[n]["jump_us"] / speed[n]["smooth_us"]
    if "closed-form (before)" in speed:
        ratios["closed_form_jump_step_before_over_after"] = (
            speed["closed-form (before)"]["jump_us"] / speed["closed-form"]["jump_us"]
        )
    ratios["design_ms_per_candidate"] = speed["design"]["ms_per_candidate"]
    ratios["design_before_over_after"] = (
        speed["design"]["before_ms_per_candidate"] / speed["design"]["ms_per_candidate"]
    )
    if "closed-form" in ticks:
        ratios["closed_form_tick_over_bare_ik"] = ticks["closed-form"] / (bare * 1e6)
        if "pinocchio-qp" in ticks:
            ratios["pinocchio_qp_tick_over_closed_form_tick"] = ticks["pinocchio-qp"] / ticks["closed-form"]
    return BenchReport(
        machine=machine_info(),
        quick=quick,
        baselines=Baselines(float(bare * 1e6), float(inv * 1e6), float(npb * 1e6), float(ib * 1e6), naive_us),
        solvers=runs,
        pipeline_tick_us=ticks,
        ratios=ratios,
        realtime_1khz=realtime,
        speed=speed,
        view_latency=view,
        datagram_latency=dgram,
    )


def write_plots(report: BenchReport, out: str | Path) -> list[Path]:
    """step_times.png (histograms per backend, log axis) and tracking.png (error over the trajectory)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    for s in report.solvers:
        a = np.asarray(s.step_times_100hz_us)
        if a.size:
            ax.hist(
                a,
                bins=[float(x) for x in np.logspace(np.log10(max(a.min(), 1.0)), np.log10(a.max() * 1.01), 40)],
                histtype="step",
                lw=1.4,
                label=s.solver,
            )
    ax.set_xscale("log")
    ax.set_xlabel("step time at 100 Hz [us] (log)")
    ax.set_ylabel("steps")
    ax.set_title(f"Solver step times ({report.machine['cpus']} CPUs, {report.machine['date']})", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    p1 = out / "step_times.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    for s in report.solvers:
        ax.semilogy(np.maximum(np.asarray(s.track_err_deg), 1e-12), lw=0.9, label=s.solver)
    ax.set_xlabel("tick (100 Hz, after the start-up transient)")
    ax.set_ylabel("|motor - closed form| max [deg]")
    ax.set_title("Tracking error against the closed form", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    p2 = out / "tracking.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]
