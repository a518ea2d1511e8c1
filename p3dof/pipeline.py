"""Source -> cueing -> solver step -> gain k / limits -> sink, in real time or offline.

Real time: ticks on the monotonic clock at ``rate`` Hz, scheduled drift-free (tick k is due at
``t0 + k / rate``; a late tick is counted as an overrun and the schedule skips ahead rather than
bunching ticks). Offline: as fast as possible over a replay, with a progress line.

Safety, independent of the solver: every command is clamped to the motor limits and to
``max_rate * dt`` from the previous command. A watchdog sends the platform home (within the rate
limits) when no valid telemetry arrived for ``watchdog_timeout`` seconds or the game is not in the
DRIVING state. Ctrl-C parks the platform before returning.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cueing import MotionCueing, Profile, WorkspaceLimiter, load_profile
from .kinematics import Platform, Target
from .motor import StepperBank, StepperSettings
from .telemetry.sample import GameState, TelemetrySample
from .telemetry.sources import Source

__all__ = ["CsvSink", "Pipeline", "RunReport", "SimulatedMotors", "Sink"]


class Sink:
    """Where motor commands go. ``write`` returns the actual angles if it knows them."""

    name = "sink"

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def write(self, t: float, commanded: np.ndarray, dt: float) -> np.ndarray | None:
        raise NotImplementedError


class SimulatedMotors(Sink):
    """The stepper model (:mod:`p3dof.motor`) standing in for the hardware."""

    name = "simulated"

    def __init__(self, settings: StepperSettings | None = None) -> None:
        self.bank = StepperBank(settings)

    def write(self, t, commanded, dt):
        return self.bank.update(commanded, dt)


class CsvSink(Sink):
    """Writes ``t_s, motor1_rad, motor2_rad, motor3_rad`` rows to a file."""

    name = "csv"

    def __init__(self, path) -> None:
        self.path = Path(path)
        self._f = None

    def open(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._w = csv.writer(self._f)
        self._w.writerow(["t_s", "motor1_rad", "motor2_rad", "motor3_rad"])

    def close(self) -> None:
        if self._f:
            self._f.close()
            self._f = None

    def write(self, t, commanded, dt):
        self._w.writerow([f"{t:.6f}", *(f"{x:.9f}" for x in commanded)])
        return None


@dataclass
class RunReport:
    """What a run did: recorded arrays (SI) and statistics."""

    t: np.ndarray
    desired: np.ndarray
    commanded: np.ndarray
    actual: np.ndarray
    target: np.ndarray  # (N, 3) heave [m], roll, pitch [rad] after limiting
    raw_target: np.ndarray  # before limiting
    telemetry: np.ndarray  # (N, 6) ax, ay, az, wx, wy, wz of the sample in use
    active: np.ndarray  # (N,) bool: telemetry driving the platform (False: watchdog / parking)
    stats: dict = field(default_factory=dict)


class Pipeline:
    """Telemetry to motors.

    Args:
        source: A :class:`~p3dof.telemetry.sources.Source`.
        sink: Where commands go (default: simulated motors).
        solver: Solver name (``solvers.available()``), default ``"closed-form"``.
        profile: Cueing profile (default: the bundled one).
        platform: Geometry/kinematics (default Table I).
        rate: Control rate [Hz] (100-1000 sensible).
        watchdog_timeout: No valid telemetry for this long [s] -> ease home.
        max_rate: Motor step-rate limit [rad/s] (default: the solver's default).
        record: Keep arrays for plots / CSV (disable for endless live runs).
    """

    def __init__(
        self,
        source: Source,
        sink: Sink | None = None,
        *,
        solver: str = "closed-form",
        profile: Profile | None = None,
        platform: Platform | None = None,
        rate: float = 100.0,
        watchdog_timeout: float = 0.5,
        max_rate: float | None = None,
        record: bool = True,
    ) -> None:
        import solvers

        if not (math.isfinite(rate) and 1.0 <= rate <= 5000.0):
            raise ValueError(f"rate must be in [1, 5000] Hz, got {rate!r}")
        self.source = source
        self.sink = sink if sink is not None else SimulatedMotors()
        self.platform = platform or Platform()
        self.profile = profile or load_profile()
        self.cueing = MotionCueing(self.profile)
        p = self.profile.platform
        self.limiter = WorkspaceLimiter(self.platform, p.soft_knee, p.soft_margin)
        opts = {} if max_rate is None else {"max_rate": max_rate}
        self.solver = solvers.create(solver, self.platform, **opts)
        self.solver_name = solver
        self.max_rate = self.solver.max_rate
        self.limit = self.platform.geometry.motor_limit
        self.k = p.motor_gain_k
        self.rate = float(rate)
        self.dt = 1.0 / self.rate
        self.watchdog_timeout = watchdog_timeout
        self.record = record
        self._rows: list = []
        self._reset_state()

    def _reset_state(self) -> None:
        self.latest: TelemetrySample | None = None
        self.last_valid = -math.inf
        self.commanded = np.zeros(3)
        self.actual = np.zeros(3)
        self.counters = {
            "ticks": 0,
            "active_ticks": 0,
            "saturated": 0,
            "limit_violations": 0,
            "rate_violations": 0,
            "overruns": 0,
            "watchdog_trips": 0,
        }
        self._lat: list[float] = []
        self._was_active = False

    # ---------------------------------------------------------------------- one tick
    def tick(self, now: float) -> None:
        t0 = time.perf_counter()
        for s in self.source.poll(now):
            self.latest = s
            self.last_valid = now
        s = self.latest
        active = s is not None and now - self.last_valid <= self.watchdog_timeout and s.state == GameState.DRIVING
        if active:
            raw = self.cueing.update(s, self.dt)
            target, sat = self.limiter(raw)
            self.counters["saturated"] += int(sat)
            self.counters["active_ticks"] += 1
        else:
            if self._was_active:
                self.counters["watchdog_trips"] += 1
            self.cueing.reset()
            raw = target = Target()
        self._was_active = active
        self._command(target, now)
        self._lat.append(time.perf_counter() - t0)
        if self.record:
            tel = (s.accel + s.angular_velocity) if s is not None else (0.0,) * 6
            self._rows.append(
                (now, *self._desired, *self.commanded, *self.actual, *target.as_array(), *raw.as_array(), *tel, active)
            )

    def _command(self, target: Target, now: float) -> None:
        res = self.solver.step(target, self.dt)
        desired = res.motor_angles
        self._desired = desired
        cmd = desired + self.k * (desired - self.actual)
        prev = self.commanded
        step = self.max_rate * self.dt
        cmd = np.clip(np.clip(cmd, prev - step, prev + step), -self.limit, self.limit)
        # independent check of what leaves the pipeline
        self.counters["limit_violations"] += int(np.any(np.abs(cmd) > self.limit + 1e-12))
        self.counters["rate_violations"] += int(np.any(np.abs(cmd - prev) > step * (1 + 1e-9) + 1e-15))
        self.commanded = cmd
        act = self.sink.write(now, cmd, self.dt)
        self.actual = cmd.copy() if act is None else np.asarray(act, float)
        self.counters["ticks"] += 1

    # ------------------------------------------------------------------------- runs
    def run_offline(self, duration: float | None = None, progress: bool = True) -> RunReport:
        """As fast as possible over a replay source (session time is simulated)."""
        if not self.source.replay:
            raise ValueError("offline mode needs a replay source (sample or file://); use run_realtime")
        total = self.source.duration if duration is None else duration
        n = math.floor(total * self.rate + 1e-9) + 1
        wall0 = time.perf_counter()
        self.source.open()
        self.sink.open()
        try:
            for k in range(n):
                self.tick(k * self.dt)
                if progress and (k % max(1, n // 20) == 0 or k == n - 1):
                    _progress(k + 1, n)
        finally:
            self.sink.close()
            self.source.close()
        if progress:
            print(file=sys.stderr)
        return self._report(time.perf_counter() - wall0, n * self.dt)

    def run_realtime(self, duration: float | None = None, park_timeout: float = 10.0) -> RunReport:
        """On the monotonic clock; Ctrl-C (KeyboardInterrupt) parks the platform and returns."""
        self.source.open()
        self.sink.open()
        wall0 = time.monotonic()
        k = 0
        interrupted = False
        try:
            while duration is None or k * self.dt <= duration:
                due = wall0 + k * self.dt
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                elif now - due > self.dt:
                    self.counters["overruns"] += 1
                    k = math.floor((now - wall0) / self.dt)  # skip ahead, do not bunch ticks
                self.tick(k * self.dt)
                k += 1
        except KeyboardInterrupt:
            interrupted = True
        finally:
            try:
                self.park(k, wall0, park_timeout)
            finally:
                self.sink.close()
                self.source.close()
        rep = self._report(time.monotonic() - wall0, k * self.dt)
        rep.stats["interrupted"] = interrupted
        return rep

    def park(self, k: int = 0, wall0: float | None = None, timeout: float = 10.0, realtime: bool = True) -> bool:
        """Ease the platform home within the rate limits; True when the motors are home."""
        wall0 = time.monotonic() if wall0 is None else wall0
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if realtime:
                due = wall0 + k * self.dt
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
            self._command(Target(), k * self.dt)
            k += 1
            if np.max(np.abs(self.commanded)) < 1e-9 and np.max(np.abs(self.actual)) < 1e-3:
                return True
        return False

    def _report(self, wall: float, sim_time: float) -> RunReport:
        cols = np.array([r[:-1] for r in self._rows], float).reshape(-1, 22)
        active = np.array([r[-1] for r in self._rows], bool)
        lat = np.array(self._lat) if self._lat else np.zeros(1)
        st = self.source.stats
        c = self.counters
        desired = cols[:, 1:4]
        summary = {
            "solver": self.solver_name,
            "source": self.source.url,
            "sink": self.sink.name,
            "rate_hz": self.rate,
            "samples": c["ticks"],
            "active_samples": c["active_ticks"],
            "telemetry": st.as_dict(),
            "samples_rejected": st.rejected_total,
            "samples_saturated": c["saturated"],
            "limit_violations": c["limit_violations"],
            "rate_violations": c["rate_violations"],
            "watchdog_trips": c["watchdog_trips"],
            "overruns": c["overruns"],
            "latency_ms_p50": float(np.percentile(lat, 50) * 1e3),
            "latency_ms_p99": float(np.percentile(lat, 99) * 1e3),
            "sim_time_s": sim_time,
            "wall_time_s": wall,
            "real_time_factor": sim_time / wall if wall > 0 else math.inf,
            "motor_gain_k": self.k,
        }
        if len(cols):
            summary["motors_deg"] = {
                f"motor{n + 1}": {
                    "min": float(np.degrees(desired[:, n].min())),
                    "max": float(np.degrees(desired[:, n].max())),
                }
                for n in range(3)
            }
            err = np.degrees(cols[:, 1:4] - cols[:, 7:10])
            summary["tracking_rms_deg"] = float(np.sqrt(np.mean(err**2)))
        return RunReport(
            t=cols[:, 0],
            desired=desired,
            commanded=cols[:, 4:7],
            actual=cols[:, 7:10],
            target=cols[:, 10:13],
            raw_target=cols[:, 13:16],
            telemetry=cols[:, 16:22],
            active=active,
            stats=summary,
        )


def _progress(i: int, n: int) -> None:
    w = 30
    f = i / n
    sys.stderr.write(f"\r[{'#' * int(f * w):<{w}}] {f * 100:5.1f}% ({i}/{n} ticks)")
    sys.stderr.flush()


def gain_study(
    report: RunReport,
    ks=(0.0, 0.5, 1.0, 2.0),
    settings: StepperSettings | None = None,
    limit: float = math.pi / 4,
    max_rate: float = math.pi,
) -> dict[str, float]:
    """RMS tracking error [deg] of the stepper model for several gains k on the same desired run."""
    out = {}
    dts = np.diff(report.t, prepend=report.t[0])
    for k in ks:
        bank = StepperBank(settings)
        prev = np.zeros(3)
        act = np.zeros(3)
        errs = []
        for d, dt in zip(report.desired, dts):
            dt = dt if dt > 0 else 1e-3
            cmd = d + k * (d - act)
            step = max_rate * dt
            cmd = np.clip(np.clip(cmd, prev - step, prev + step), -limit, limit)
            act = bank.update(cmd, dt)
            prev = cmd
            errs.append(d - act)
        out[f"{k:g}"] = float(np.degrees(np.sqrt(np.mean(np.square(errs)))))
    return out


def write_outputs(report: RunReport, out_dir: str | Path, limit: float, k: float) -> list[Path]:
    """motors.csv, fig7_motor_angles.png, fig8_desired_vs_actual.png, cueing.png."""
    from . import viz

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "motors.csv"
    header = ["t_s"]
    for kind in ("desired", "commanded", "actual"):
        header += [f"{kind}{n}_rad" for n in (1, 2, 3)]
    header += ["target_heave_m", "target_roll_rad", "target_pitch_rad", "telemetry_active"]
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for i in range(len(report.t)):
            w.writerow(
                [f"{report.t[i]:.4f}"]
                + [f"{x:.8f}" for x in (*report.desired[i], *report.commanded[i], *report.actual[i])]
                + [f"{x:.8f}" for x in report.target[i]]
                + [int(report.active[i])]
            )
    return [
        csv_path,
        viz.plot_motor_angles(report, out / "fig7_motor_angles.png", limit),
        viz.plot_desired_vs_actual(report, out / "fig8_desired_vs_actual.png", k),
        viz.plot_cueing(report, out / "cueing.png"),
    ]
