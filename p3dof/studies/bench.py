"""``p3dof bench``: the solver comparison users read to pick a backend, with in-process baselines.

Every available backend does the same work: random reachable targets (``solve``), a driving-like
trajectory stepped at 100 Hz and at 1 kHz (``step``), a step input, and targets far out of reach. Per
backend: error against the closed form (max, p99), closure residual, limit and rate violations
(must be 0), iterations, time per ``solve`` and per ``step`` (median, p99, max). Baselines run in the
same process, so the ratios compare like with like on this machine: a bare ``math`` transcription of
the closed-form IK, a plain numpy transcription of the batch IK, and a naive mink step (``solve_ik``
rebuilt on every call with a plate task and the closure equality task). Times are wall clock after a
warm-up; nothing here is asserted (the tests only check that the report is complete).
"""

from __future__ import annotations

import contextlib
import math
import platform as _platform
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.exceptions import P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import Target

__all__ = [
    "Baselines",
    "BenchReport",
    "SolverRun",
    "Spread",
    "bare_inverse",
    "numpy_inverse",
    "run_bench",
    "write_plots",
]


@dataclass(frozen=True)
class Spread:
    """Median, 99th percentile and maximum of a set of times [us]."""

    median: float
    p99: float
    max: float

    @classmethod
    def of(cls, seconds: list[float] | np.ndarray) -> Spread:
        a = np.asarray(seconds, float) * 1e6
        if a.size == 0:
            return cls(math.nan, math.nan, math.nan)
        return cls(float(np.median(a)), float(np.percentile(a, 99)), float(a.max()))


@dataclass
class SolverRun:
    """One backend's figures."""

    solver: str
    solve_us: Spread
    solve_err_max_deg: float
    solve_err_p99_deg: float
    solve_iterations_median: float
    step_100hz_us: Spread
    step_1khz_us: Spread
    track_err_max_deg: float
    closure_max_m: float
    limit_violations: int
    rate_violations: int
    unreachable_at_limits: int
    unreachable_total: int
    step_input_ticks_to_settle: int
    failures: int = 0
    step_times_100hz_us: list[float] = field(default_factory=list, repr=False)
    track_err_deg: list[float] = field(default_factory=list, repr=False)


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

    machine: dict[str, Any]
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
    view_latency: dict[str, dict[str, Any]] = field(default_factory=dict)
    """The live view's cost to the control loop: the closed form at 100 Hz on the wall clock
    ``without view``, ``view, no client`` and ``view + browser`` (headless Chromium on the page;
    where Chromium is missing, a WebSocket client reading the stream instead, and said so)."""

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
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
            for name, r in self.view_latency.items():
                if "error" in r:
                    lines.append(f"| {name} | not measured: {r['error']} | | | |")
                    continue
                lines.append(
                    f"| {name} | {r['ticks']:.0f} | {r['latency_ms_p50']:.2f} / {r['latency_ms_p99']:.2f} / "
                    f"{r['latency_ms_max']:.2f} | {r['overruns']:.0f} | {r.get('frames_sent', 0):.0f} |"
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


# ------------------------------------------------------------------------------ baselines
def bare_inverse(
    R: float, r: float, l1: float, l2: float, heave: float, roll: float, pitch: float, h0: float
) -> tuple[float, float, float]:
    """The closed-form IK (home branch, motor angles only) as a bare ``math`` transcription: the
    baseline of the ratios (no validation, no limits, no result object)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    az = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
    q = []
    sa = sb = 0.0
    for a in az:
        ux, uy = math.cos(a), math.sin(a)
        cx, cy = r * ux, r * uy
        qx, qy, qz = cx * cp + cy * sr * sp, cy * cr, -cx * sp + cy * sr * cp
        sa += ux * qx + uy * qy
        sb += -uy * qx + ux * qy
        q.append((ux, uy, qx, qy, qz))
    yaw = math.atan2(-sb, sa)
    cw, sw = math.cos(yaw), math.sin(yaw)
    x = y = 0.0
    Q = []
    for ux, uy, qx, qy, qz in q:
        Qx, Qy = cw * qx - sw * qy, sw * qx + cw * qy
        t = -uy * Qx + ux * Qy
        x += -uy * t
        y += ux * t
        Q.append((ux, uy, Qx, Qy, qz))
    x *= -2.0 / 3.0
    y *= -2.0 / 3.0
    z = heave + h0
    out = []
    for ux, uy, Qx, Qy, qz in Q:
        din = R - (ux * (x + Qx) + uy * (y + Qy))
        cz = z + qz
        D = math.hypot(din, cz)
        out.append(math.atan2(cz, din) - math.acos((D * D + l1 * l1 - l2 * l2) / (2.0 * l1 * D)))
    return out[0], out[1], out[2]


def numpy_inverse(
    R: float, r: float, l1: float, l2: float, h: np.ndarray, ro: np.ndarray, pi: np.ndarray, h0: float
) -> np.ndarray:
    """The batch closed-form IK (motor angles only) as a plain numpy transcription (the baseline)."""
    az = np.array([0.0, 2.0 * np.pi / 3.0, 4.0 * np.pi / 3.0])
    ux, uy = np.cos(az), np.sin(az)
    cx, cy = r * ux, r * uy
    cr, sr, cp, sp = np.cos(ro)[:, None], np.sin(ro)[:, None], np.cos(pi)[:, None], np.sin(pi)[:, None]
    qx, qy, qz = cx * cp + cy * sr * sp, cy * cr, -cx * sp + cy * sr * cp
    yaw = np.arctan2(-(-uy * qx + ux * qy).sum(1), (ux * qx + uy * qy).sum(1))[:, None]
    Qx, Qy = np.cos(yaw) * qx - np.sin(yaw) * qy, np.sin(yaw) * qx + np.cos(yaw) * qy
    t = -uy * Qx + ux * Qy
    x = -(2.0 / 3.0) * (-uy * t).sum(1, keepdims=True)
    y = -(2.0 / 3.0) * (ux * t).sum(1, keepdims=True)
    din = R - (ux * (x + Qx) + uy * (y + Qy))
    cz = (h[:, None] + h0) + qz
    D = np.hypot(din, cz)
    with np.errstate(invalid="ignore"):
        return np.asarray(np.arctan2(cz, din) - np.arccos((D * D + l1 * l1 - l2 * l2) / (2.0 * l1 * D)))


def _time(f: Callable[[], object], n: int) -> list[float]:
    for _ in range(max(3, n // 20)):
        f()  # warm-up
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return out


def _naive_mink_step(platform: Platform) -> Callable[[Target], None] | None:
    try:
        import mink
        import mujoco  # noqa: F401
    except ImportError:
        return None
    from p3dof.engines.mujoco import MujocoModel

    mjm = MujocoModel.from_geometry(platform.geometry)
    model = mjm.model
    cfg = mink.Configuration(model)
    cfg.update(mjm.home_configuration())
    closure = mink.EqualityConstraintTask(model, cost=1.0)

    def step(t: Target) -> None:
        task = mink.FrameTask("plate", "body", position_cost=1.0, orientation_cost=1.0)
        pose = platform.inverse(t).pose
        task.set_target(mink.SE3.from_matrix(pose.homogeneous()))
        v = mink.solve_ik(cfg, [task], 0.01, "osqp", damping=1e-10, constraints=[closure])
        cfg.integrate_inplace(v, 0.01)

    return step


# ------------------------------------------------------------------------------- the bench
def _trajectory(n: int, dt: float) -> list[Target]:
    return [
        Target(
            0.025 * math.sin(1.3 * k * dt),
            math.radians(7) * math.sin(0.9 * k * dt + 1),
            math.radians(6) * math.sin(0.7 * k * dt),
        )
        for k in range(n)
    ]


def _run_solver(name: str, platform: Platform, n_solve: int, n_step: int, rng: np.random.Generator) -> SolverRun:
    from p3dof.solving import load_solvers

    solvers = load_solvers()
    s = solvers.create(name, platform)
    lim, rate = s.limit, s.max_rate
    # solve: random reachable targets from home
    goals: list[tuple[Target, np.ndarray]] = []
    while len(goals) < n_solve:
        t = Target(*rng.uniform([-0.05, -0.25, -0.25], [0.05, 0.25, 0.25]))
        b = platform.inverse_batch(t.heave, t.roll, t.pitch)
        if b.reachable[0]:
            goals.append((t, b.motor_angles[0]))
    st, errs, iters = [], [], []
    failures = 0
    for t, ref in goals:
        s.reset()
        t0 = time.perf_counter()
        try:
            r = s.solve(t)
        except P3dofError:  # a backend failure is a figure of the comparison, not the end of it
            failures += 1
            continue
        st.append(time.perf_counter() - t0)
        errs.append(float(np.degrees(np.max(np.abs(r.motor_angles - ref)))))
        iters.append(r.iterations)
    # step: the trajectory at 100 Hz and 1 kHz, limits checked independently on every tick
    lv = rv = 0
    clo = 0.0
    times: dict[float, list[float]] = {}
    track: list[float] = []
    for dt in (0.01, 0.001):
        s.reset()
        prev = s.motor_angles
        times[dt] = []
        for k, t in enumerate(_trajectory(n_step, dt)):
            t0 = time.perf_counter()
            try:
                r = s.step(t, dt)
            except P3dofError:
                failures += 1
                continue
            times[dt].append(time.perf_counter() - t0)
            m = r.motor_angles
            lv += int(np.any(np.abs(m) > lim))
            rv += int(np.any(np.abs(m - prev) > rate * dt))
            prev = m
            clo = max(clo, r.closure_residual)
            if dt == 0.01 and k > 50:
                ref = platform.inverse(t).motor_angles
                track.append(float(np.degrees(np.max(np.abs(m - ref)))))
    # a step input: ticks until within 0.01 deg of the target's motor angles
    s.reset()
    goal = Target(0.03, math.radians(5), math.radians(-4))
    ref = platform.inverse(goal).motor_angles
    settle = -1
    for k in range(2000):
        try:
            r = s.step(goal, 0.01)
        except P3dofError:
            failures += 1
            continue
        if np.max(np.abs(r.motor_angles - ref)) < math.radians(0.01):
            settle = k + 1
            break
    # far out of reach: does it end on the limits (and never beyond)?
    at_limits = 0
    far = [Target(0.5, 0.0, 0.0), Target(-0.5, 0.0, 0.0), Target(0.0, 1.0, 0.0), Target(0.0, 0.0, -1.0)]
    for t in far:
        s.reset()
        try:
            m = s.solve(t).motor_angles
        except P3dofError:
            failures += 1
            continue
        lv += int(np.any(np.abs(m) > lim))
        at_limits += int(np.any(np.abs(np.abs(m) - lim) < 1e-9))
    return SolverRun(
        solver=name,
        solve_us=Spread.of(st),
        solve_err_max_deg=max(errs) if errs else math.nan,
        solve_err_p99_deg=float(np.percentile(errs, 99)) if errs else math.nan,
        solve_iterations_median=float(np.median(iters)) if iters else math.nan,
        failures=failures,
        step_100hz_us=Spread.of(times[0.01]),
        step_1khz_us=Spread.of(times[0.001]),
        track_err_max_deg=max(track) if track else math.nan,
        closure_max_m=clo,
        limit_violations=lv,
        rate_violations=rv,
        unreachable_at_limits=at_limits,
        unreachable_total=len(far),
        step_input_ticks_to_settle=settle,
        step_times_100hz_us=[x * 1e6 for x in times[0.01]],
        track_err_deg=track,
    )


def _jumping(n: int, seed: int = 1) -> list[Target]:
    """A new target every 10 ms tick within +-20 mm / +-4.6 deg (issue 27): the rate limit binds."""
    rng = np.random.default_rng(seed)
    hi = np.array([0.02, math.radians(4.6), math.radians(4.6)])
    return [Target(*rng.uniform(-hi, hi)) for _ in range(n)]


def _jump_vs_smooth(name: str, n: int, legacy: bool = False) -> dict[str, float]:
    """Median step [us] on the smooth trajectory and on jumping targets at 120 deg/s, interleaved
    tick by tick (two solvers, one per stream), so machine load hits both alike. ``legacy``: the
    closed form through the generic safety layer with the numpy Newton FK (the route before issue 27)."""
    from p3dof.solving import load_solvers

    solvers = load_solvers()
    rate = math.radians(120.0)
    pair = []
    for _ in range(2):
        p = Platform()
        if legacy:
            p.forward = p._forward_reference  # type: ignore[method-assign]
        pair.append(solvers.create(name, p, max_rate=rate))
    a, b = pair
    step_b = (lambda t, dt: solvers.Solver.step(b, t, dt)) if legacy else b.step
    ta, tb = [], []
    for k, (s_, j_) in enumerate(zip(_trajectory(n, 0.01), _jumping(n))):
        t0 = time.perf_counter()
        with contextlib.suppress(P3dofError):
            a.step(s_, 0.01)
        t1 = time.perf_counter()
        with contextlib.suppress(P3dofError):
            step_b(j_, 0.01)
        t2 = time.perf_counter()
        if k >= 10:  # warm-up
            ta.append(t1 - t0)
            tb.append(t2 - t1)
    return {"smooth_us": float(np.median(ta)) * 1e6, "jump_us": float(np.median(tb)) * 1e6}


def _design_speed(n_vec: int, n_before: int) -> dict[str, float]:
    """ms per candidate of the vectorised design evaluation and of the per-candidate code."""
    from p3dof.model.geometry import TABLE_I
    from p3dof.sizing.design import Bounds, _geometry, evaluate_candidate, evaluate_candidates

    lo, hi = Bounds.around(TABLE_I, 0.2).lo_hi()
    x = lo + np.random.default_rng(0).random((n_vec, 5)) * (hi - lo)
    evaluate_candidates(x[:64])  # warm-up
    t0 = time.perf_counter()
    evaluate_candidates(x)
    vec = (time.perf_counter() - t0) / n_vec
    t0 = time.perf_counter()
    for xi in x[:n_before]:
        g = _geometry(xi)
        if g is not None:
            evaluate_candidate(g)
    before = (time.perf_counter() - t0) / n_before
    return {"candidates": float(n_vec), "ms_per_candidate": vec * 1e3, "before_ms_per_candidate": before * 1e3}


def _pipeline_tick_us(solver: str, duration: float) -> float:
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import open_source

    rep = Pipeline(open_source("sample"), solver=solver).run_offline(duration=duration, progress=False)
    return rep.summary.latency_ms_p50 * 1e3


def _realtime_1khz(solver: str, duration: float) -> dict[str, float]:
    """The sample replayed on the wall clock at 1 kHz (no device): what ``p3dof run --rate 1000``
    reports in its summary."""
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import open_source

    rep = Pipeline(open_source("sample"), solver=solver, rate=1000.0, record=False).run_realtime(duration=duration)
    s = rep.summary
    return {
        "duration_s": duration,
        "ticks": float(s.samples),
        "latency_ms_p50": s.latency_ms_p50,
        "latency_ms_p99": s.latency_ms_p99,
        "latency_ms_max": s.latency_ms_max,
        "overruns": float(s.overruns),
    }


def _view_latency(duration: float) -> dict[str, dict[str, Any]]:
    """Tick latency of a 100 Hz closed-form run of the sample without the view, with the view and
    no client, and with a browser on the page (see :attr:`BenchReport.view_latency`)."""
    from p3dof.runtime.controls import Controls
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import open_source
    from p3dof.view.hub import ViewHub
    from p3dof.view.server import ViewServer

    def figures(rep: Any, extra: dict[str, Any]) -> dict[str, Any]:
        s = rep.summary
        return {
            "ticks": float(s.samples),
            "latency_ms_p50": s.latency_ms_p50,
            "latency_ms_p99": s.latency_ms_p99,
            "latency_ms_max": s.latency_ms_max,
            "overruns": float(s.overruns),
            **extra,
        }

    out: dict[str, dict[str, Any]] = {}
    rep = Pipeline(open_source("sample"), record=False).run_realtime(duration=duration)
    out["without view"] = figures(rep, {})
    for mode in ("view, no client", "view + browser"):
        ctl, hub = Controls(), ViewHub()
        pipe = Pipeline(open_source("sample"), record=False, controls=ctl, observers=[hub])
        hub.pipeline = pipe
        server = ViewServer(hub, ctl, info={"mode": "live", "source": "sample", "solver": "closed-form"})
        client: Any = None
        try:
            server.start()
            label = mode
            if mode == "view + browser":
                client, kind = _attach_client(server.url)
                label = mode if kind == "chromium" else "view + WebSocket client (no Chromium here)"
            rep = pipe.run_realtime(duration=duration)
            out[label] = figures(rep, {"frames_sent": float(server.frames_sent), "client": mode != "view, no client"})
        except Exception as e:  # a missing browser or a busy port: say so in the table, never fail the bench
            out[mode] = {"error": f"{type(e).__name__}: {e}"}
        finally:
            if client is not None:
                client()
            server.stop()
    return out


def _attach_client(url: str) -> tuple[Callable[[], None], str]:
    """Open ``url`` in headless Chromium (selenium + chromium-driver) if available, else read its
    stream with a WebSocket client thread. Returns (close function, "chromium" | "websocket")."""
    import shutil

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if chromium and driver:
        try:
            from selenium import webdriver
            from selenium.webdriver.chrome.options import Options
            from selenium.webdriver.chrome.service import Service

            from p3dof.view.scene import CHROMIUM_HEADLESS_FLAGS

            o = Options()
            for a in (*CHROMIUM_HEADLESS_FLAGS, "--window-size=1400,1000"):
                o.add_argument(a)
            o.binary_location = chromium
            d = webdriver.Chrome(service=Service(driver), options=o)
            d.get(url)
            return d.quit, "chromium"
        except ImportError:
            pass
    import asyncio
    import contextlib
    import threading

    import aiohttp

    stop = threading.Event()

    async def read() -> None:
        async with aiohttp.ClientSession() as s, s.ws_connect(url.split("?")[0].rstrip("/") + "/api/stream") as ws:
            while not stop.is_set():
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(ws.receive(), 0.5)

    th = threading.Thread(target=lambda: asyncio.run(read()), daemon=True)
    th.start()

    def close() -> None:
        stop.set()
        th.join(timeout=5)

    return close, "websocket"


def machine_info() -> dict[str, Any]:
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
    bare = np.median(_time(lambda: bare_inverse(g.R, g.r, g.l1, g.l2, t.heave, t.roll, t.pitch, g.home_height), reps))
    inv = np.median(_time(lambda: platform.inverse(t), reps))
    nb = 200_000 if quick else 1_000_000  # the target is stated for 10^6 poses
    h, r_, p_ = (rng.uniform(-a, a, nb) for a in (0.06, 0.3, 0.3))
    npb = np.median(_time(lambda: numpy_inverse(g.R, g.r, g.l1, g.l2, h, r_, p_, g.home_height), 5)) / nb
    # The baseline computes motor angles only; so does inverse_batch(knees=False) (plus reasons, poses).
    ib = np.median(_time(lambda: platform.inverse_batch(h, r_, p_, knees=False), 5)) / nb
    if "mink" in names:  # the same warning filters as the mink backend (set once)
        from solvers.mink_qp import _mink

        _mink()
    naive = _naive_mink_step(platform)
    naive_us = None
    if naive is not None and "mink" in names:
        traj = _trajectory(60 if quick else 300, 0.01)
        it = iter(traj * 10)
        naive_us = float(np.median(_time(lambda: naive(next(it)), len(traj)))) * 1e6
    runs = []
    for name in names:
        say(f"solver {name}")
        runs.append(_run_solver(name, platform, n_solve, n_step, rng))
    say("pipeline ticks")
    ticks = {n: _pipeline_tick_us(n, tick_duration) for n in ("closed-form", "pinocchio-qp") if n in names}
    rt_duration = realtime_duration if realtime_duration is not None else (1.0 if quick else 5.0)
    realtime: dict[str, dict[str, float]] = {}
    if rt_duration > 0:
        for n in names:
            say(f"1 kHz real-time replay, {n}")
            realtime[n] = _realtime_1khz(n, rt_duration)
    view_d = view_duration if view_duration is not None else (4.0 if quick else 10.0)
    view = {}
    if view_d > 0:
        say("live view: tick latency with and without a browser")
        view = _view_latency(view_d)
    say("issue 27: jumping vs smooth steps, design sweep")
    n_jump = 200 if quick else 1000
    speed: dict[str, dict[str, float]] = {n: _jump_vs_smooth(n, n_jump) for n in names}
    if "closed-form" in names:
        speed["closed-form (before)"] = _jump_vs_smooth("closed-form", n_jump, legacy=True)
    speed["design"] = _design_speed(1024 if quick else 8192, 8 if quick else 32)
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
