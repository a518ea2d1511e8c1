"""The measurements of ``p3dof bench``, one function each (:mod:`p3dof.studies.bench` runs them
and reports): the in-process baselines (a bare ``math`` and a plain numpy transcription of the
closed-form IK, a naive mink step), one backend's figures (:func:`run_solver`), jumping vs smooth
steps and the design sweep (issue 27), pipeline ticks offline and on the wall clock at 1 kHz, and
the live view's cost to the control loop. Times are wall clock after a warm-up; nothing is asserted.
"""

from __future__ import annotations

import contextlib
import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from p3dof.exceptions import P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import Target

__all__ = [
    "ClientKind",
    "SolverRun",
    "Spread",
    "ViewCase",
    "attach_client",
    "bare_inverse",
    "datagram_latency",
    "design_speed",
    "jump_vs_smooth",
    "jumping",
    "naive_mink_step",
    "numpy_inverse",
    "pipeline_tick_us",
    "realtime_1khz",
    "run_solver",
    "timed",
    "trajectory",
    "view_latency",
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


class ViewCase(str, enum.Enum):
    """The runs of :func:`view_latency` (their values label the bench's table)."""

    WITHOUT = "without view"
    NO_CLIENT = "view, no client"
    BROWSER = "view + browser"


class ClientKind(str, enum.Enum):
    """What :func:`attach_client` put on the page."""

    CHROMIUM = "chromium"
    """Headless Chromium (selenium + chromium-driver)."""
    WEBSOCKET = "websocket"
    """A WebSocket client reading the stream (no Chromium here)."""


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


def timed(f: Callable[[], object], n: int) -> list[float]:
    for _ in range(max(3, n // 20)):
        f()  # warm-up
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return out


def naive_mink_step(platform: Platform) -> Callable[[Target], None] | None:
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


# ------------------------------------------------------------------------- the backends
def trajectory(n: int, dt: float) -> list[Target]:
    return [
        Target(
            0.025 * math.sin(1.3 * k * dt),
            math.radians(7) * math.sin(0.9 * k * dt + 1),
            math.radians(6) * math.sin(0.7 * k * dt),
        )
        for k in range(n)
    ]


def run_solver(name: str, platform: Platform, n_solve: int, n_step: int, rng: np.random.Generator) -> SolverRun:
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
        for k, t in enumerate(trajectory(n_step, dt)):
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


def jumping(n: int, seed: int = 1) -> list[Target]:
    """A new target every 10 ms tick within +-20 mm / +-4.6 deg (issue 27): the rate limit binds."""
    rng = np.random.default_rng(seed)
    hi = np.array([0.02, math.radians(4.6), math.radians(4.6)])
    return [Target(*rng.uniform(-hi, hi)) for _ in range(n)]


def jump_vs_smooth(name: str, n: int, legacy: bool = False) -> dict[str, float]:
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
    for k, (s_, j_) in enumerate(zip(trajectory(n, 0.01), jumping(n))):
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


def design_speed(n_vec: int, n_before: int) -> dict[str, float]:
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


def pipeline_tick_us(solver: str, duration: float) -> float:
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import open_source

    rep = Pipeline(open_source("sample"), solver=solver).run_offline(duration=duration, progress=False)
    return rep.summary.latency_ms_p50 * 1e3


def realtime_1khz(solver: str, duration: float) -> dict[str, float]:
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


def view_latency(duration: float) -> dict[str, dict[str, float | str]]:
    """Tick latency of a 100 Hz closed-form run of the sample without the view, with the view and
    no client, and with a browser on the page (see :attr:`BenchReport.view_latency`)."""
    from p3dof.runtime.controls import Controls
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.report import RunReport
    from p3dof.telemetry import open_source
    from p3dof.view.hub import ViewHub
    from p3dof.view.server import ViewServer

    def figures(rep: RunReport, extra: dict[str, float | str]) -> dict[str, float | str]:
        s = rep.summary
        return {
            "ticks": float(s.samples),
            "latency_ms_p50": s.latency_ms_p50,
            "latency_ms_p99": s.latency_ms_p99,
            "latency_ms_max": s.latency_ms_max,
            "overruns": float(s.overruns),
            **extra,
        }

    out: dict[str, dict[str, float | str]] = {}
    rep = Pipeline(open_source("sample"), record=False).run_realtime(duration=duration)
    out[ViewCase.WITHOUT.value] = figures(rep, {})
    for mode in (ViewCase.NO_CLIENT, ViewCase.BROWSER):
        ctl, hub = Controls(), ViewHub()
        pipe = Pipeline(open_source("sample"), record=False, controls=ctl, observers=[hub])
        hub.pipeline = pipe
        server = ViewServer(hub, ctl, info={"mode": "live", "source": "sample", "solver": "closed-form"})
        client: Callable[[], None] | None = None
        try:
            server.start()
            label = mode.value
            if mode is ViewCase.BROWSER:
                client, kind = attach_client(server.url)
                label = mode.value if kind is ClientKind.CHROMIUM else "view + WebSocket client (no Chromium here)"
            rep = pipe.run_realtime(duration=duration)
            out[label] = figures(
                rep, {"frames_sent": float(server.frames_sent), "client": mode is not ViewCase.NO_CLIENT}
            )
        except Exception as e:  # a missing browser or a busy port: say so in the table, never fail the bench
            out[mode.value] = {"error": f"{type(e).__name__}: {e}"}
        finally:
            if client is not None:
                client()
            server.stop()
    return out


def attach_client(url: str) -> tuple[Callable[[], None], ClientKind]:
    """Open ``url`` in headless Chromium (selenium + chromium-driver) if available, else read its
    stream with a WebSocket client thread. Returns (close function, which client it is)."""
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
            return d.quit, ClientKind.CHROMIUM
        except ImportError:
            pass
    import asyncio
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

    return close, ClientKind.WEBSOCKET


def datagram_latency(duration: float) -> dict[str, dict[str, object]]:
    """From a telemetry datagram's arrival to the setpoint frame written, in one process: a fake
    Forza sender at 60 Hz on loopback into the UDP source, the pipeline at 100 Hz (closed form), and
    (a) the device sink, to the emulated controller over a pty (the frame written to the port by
    the link's writer thread), (b) the simulated motors (the command handed to the sink). Per case
    :meth:`p3dof.latency.LatencyLog.summary`, or ``{"error": why}``."""
    import socket

    from p3dof.driver.emulator import Emulator
    from p3dof.driver.sink import DeviceSink
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import SimulatedMotors, Sink
    from p3dof.telemetry import open_source
    from p3dof.telemetry.fake import FakeUdpSender

    def one(sink: Sink) -> dict[str, object]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        pipe = Pipeline(open_source(f"forza://127.0.0.1:{port}"), sink, rate=100.0, record=False)
        sender = FakeUdpSender("forza", "127.0.0.1", port, rate=60.0)
        sender.start()
        try:
            rep = pipe.run_realtime(duration=duration)
        finally:
            sender.stop()
        return rep.summary.datagram_latency or {"error": "no datagram reached the output"}

    out: dict[str, dict[str, object]] = {}
    try:
        with Emulator("pty") as emu:
            out["UDP -> device (emulator, pty)"] = one(DeviceSink(emu.url))
    except (P3dofError, OSError) as e:  # no pty here (Windows): said, not a crash
        out["UDP -> device (emulator, pty)"] = {"error": str(e)}
    out["UDP -> simulated motors"] = one(SimulatedMotors())
    return out
