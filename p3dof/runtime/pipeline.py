"""Source -> cueing -> solver step -> gain k / limits -> sink, in real time or offline.

Real time: ticks on the monotonic clock at ``rate`` Hz, scheduled drift-free (tick k is due at
``t0 + k / rate``; a late tick is counted as an overrun and the schedule skips ahead rather than
bunching ticks). Offline: as fast as possible over a replay, with a progress bar.

Safety, independent of the solver: every command goes through :func:`command_law` — the gain k on
the tracking error, then :meth:`p3dof.model.limits.MotorLimits.clamp` (motor limits and ``rate * dt`` from
the previous command). A watchdog sends the platform home (within the rate limits) when no valid
telemetry arrived for ``watchdog_timeout`` seconds or the game is not in the DRIVING state. Ctrl-C
parks the platform before returning.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from p3dof.cueing.mpc import create_cueing
from p3dof.cueing.washout import Profile, load_profile
from p3dof.exceptions import DeviceLostError, InvalidInputError, P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.limits import MotorLimits
from p3dof.model.values import Target
from p3dof.model.workspace import WorkspaceLimiter
from p3dof.outputs import CsvStream
from p3dof.runtime.controls import Controls, Gains
from p3dof.runtime.motor import StepperBank, StepperSettings
from p3dof.runtime.sinks import SimulatedMotors, Sink
from p3dof.telemetry.base import Source
from p3dof.telemetry.sample import CSV_COLUMNS, GameState, TelemetrySample

log = logging.getLogger("p3dof.runtime.pipeline")


def realtime_priority(cpu: int | None = None) -> list[str]:
    """Pin this process to one CPU and raise its scheduling priority, as far as the OS allows
    (``run --realtime``; off by default). Returns what was done, one line each; what the OS refuses
    is said, never raised (SCHED_FIFO needs root or CAP_SYS_NICE on Linux)."""
    import os

    done: list[str] = []
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        want = cpus[-1] if cpu is None else cpu
        try:
            os.sched_setaffinity(0, {want})
            done.append(f"pinned to CPU {want}")
        except OSError as e:
            done.append(f"could not pin to CPU {want}: {e.strerror}")
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            done.append("SCHED_FIFO priority 50")
            return done
        except OSError as e:
            done.append(f"no SCHED_FIFO ({e.strerror}; needs root or CAP_SYS_NICE)")
    try:
        os.nice(-10)
        done.append("nice -10")
    except (OSError, AttributeError) as e:
        done.append(f"priority unchanged ({getattr(e, 'strerror', e)})")
    return done


Observer = Callable[["Pipeline", tuple[float, ...]], None]
"""Called after every tick with the pipeline and the tick's row (:data:`ROW_FIELDS`)."""

__all__ = [
    "MOTORS_COLUMNS",
    "ROW_FIELDS",
    "GainPoint",
    "Pipeline",
    "RunReport",
    "RunSummary",
    "command_law",
    "gain_study",
]

# one recorded row per tick, by name: (column, width)
_COLUMNS: tuple[tuple[str, int], ...] = (
    ("t", 1),
    ("desired", 3),
    ("commanded", 3),
    ("actual", 3),
    ("target", 3),
    ("raw_target", 3),
    ("telemetry", 6),
    ("active", 1),
)
_WIDTH = sum(w for _, w in _COLUMNS)


MOTORS_COLUMNS = (
    "t_s",
    *(f"{kind}{n}_rad" for kind in ("desired", "commanded", "actual") for n in (1, 2, 3)),
    "target_heave_m",
    "target_roll_rad",
    "target_pitch_rad",
    "telemetry_active",
)
"""Columns of ``motors.csv`` (one row per control tick, SI units)."""

ROW_FIELDS: tuple[str, ...] = (
    *MOTORS_COLUMNS[:13],  # t, desired, commanded, actual, target
    *(f"raw_target_{dof}" for dof in ("heave_m", "roll_rad", "pitch_rad")),
    *CSV_COLUMNS[1:7],  # the telemetry sample's accelerations and rates
    "active",
    "latency_s",
)
"""What an observer's row holds, in order (one row per tick; ``target`` after the soft limit,
``raw_target`` before it; ``active``: 1.0 when telemetry drives the platform)."""


def command_law(
    desired: np.ndarray,
    actual: np.ndarray,
    previous: np.ndarray,
    k: float,
    limits: MotorLimits,
    dt: float,
    velocity: np.ndarray | None = None,
) -> np.ndarray:
    """The command sent to the motors: desired angles plus ``k`` times the tracking error (the paper's
    gain), clamped to the limits, to ``rate * dt`` from the previous command [rad] and, with the
    previous command ``velocity`` [rad/s], to the acceleration limit."""
    return limits.clamp(desired + k * (desired - actual), previous, dt, velocity, braking=True).angles


def _smoothstep(x: float) -> float:
    """0 -> 1 with zero slope at both ends (C1): the soft start's blend."""
    x = min(1.0, max(0.0, x))
    return x * x * (3.0 - 2.0 * x)


@dataclass
class RunSummary:
    """What a run did, for people (``p3dof demo``/``run`` print it) and scripts (``--json``).

    Attributes:
        solver, source, sink: What ran.
        rate_hz: Control rate [Hz].
        samples: Control ticks; active_samples: of which driven by telemetry.
        telemetry: Source counters (received, accepted, rejected by reason, restarts).
        samples_rejected: Telemetry samples rejected.
        soft_limit_ticks: Ticks whose target was in the soft-limit zone (beyond the knee of the way to
            the workspace edge: compressed, never outside).
        beyond_edge_ticks: Ticks whose cueing target was beyond the workspace edge itself (the soft
            limit brought it inside): the cueing asked for more than the rig has.
        limit_violations, rate_violations: Commands beyond a limit (must be 0).
        solver_failures: Solver steps that failed (the previous angles were held).
        device_lost_at_s: Session time the device was lost for good (the run ended there), or None.
        watchdog_trips, overruns: Telemetry losses; late ticks.
        latency_ms_p50, latency_ms_p99, latency_ms_max: Tick latency [ms].
        sim_time_s, wall_time_s, real_time_factor: Session time, wall time and their ratio.
        motor_gain_k: The gain k.
        motors_deg: Per motor min/max desired angle [deg].
        tracking_rms_deg: RMS of desired - actual [deg].
        gain_k_rms_deg: RMS tracking error of the stepper model for other gains (offline runs).
        device: Device counters (device runs).
        files: Files written.
        interrupted: The run was stopped by Ctrl-C / a signal.
        cueing: The cueing's own counters (MPC: solves, fallbacks, solve time p50/p99 [ms]).
        perception: The cueing-quality report (:meth:`p3dof.cueing.perception.CueingQuality.as_dict`),
            when one was made (``demo``, ``run --out``, ``assess``).
        torque: The motor-torque report (:meth:`p3dof.sizing.report.TorqueReport.as_dict`), likewise.
        events: What happened to the motion, in order: ``{"t_s": session time, "event": what}`` for
            e-stops and their resets, pauses and resumes, parks, telemetry lost and back, the device
            lost, a signal.
        ended_by: Why the run ended: ``"end of recording"``, ``"duration"``, ``"signal"`` (Ctrl-C,
            SIGTERM, SIGHUP), ``"device lost"`` or ``"stopped"`` (:meth:`Pipeline.stop`).
        estop_latched_at_s: Session time of the e-stop that was still latched at the end, or None.
        driven_s: Session time the telemetry actually drove the seat [s] (active ticks).
        game: The game that sent the telemetry, where a source names it (``--source auto``: the
            one it found), else None.
    """

    solver: str
    source: str
    sink: str
    rate_hz: float
    samples: int
    active_samples: int
    telemetry: dict[str, Any]
    samples_rejected: int
    soft_limit_ticks: int
    beyond_edge_ticks: int
    limit_violations: int
    rate_violations: int
    watchdog_trips: int
    overruns: int
    latency_ms_p50: float
    latency_ms_p99: float
    latency_ms_max: float
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float
    motor_gain_k: float
    motors_deg: dict[str, dict[str, float]] = field(default_factory=dict)
    tracking_rms_deg: float | None = None
    gain_k_rms_deg: dict[str, float] = field(default_factory=dict)
    device: dict[str, Any] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    interrupted: bool = False
    solver_failures: int = 0
    device_lost_at_s: float | None = None
    perception: dict[str, Any] | None = None
    cueing: dict[str, Any] = field(default_factory=dict)
    torque: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    ended_by: str = "duration"
    estop_latched_at_s: float | None = None
    driven_s: float = 0.0

    @property
    def cut_short(self) -> bool:
        """The session did not run as planned: an e-stop latched at the end, a signal, the device lost."""
        return self.estop_latched_at_s is not None or self.ended_by in ("signal", "device lost", "stopped")

    game: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)


@dataclass
class RunReport:
    """What a run did: recorded arrays (SI units, one row per control tick) and the summary.

    Attributes:
        t: (N,) session time [s].
        desired: (N, 3) solver output [rad].
        commanded: (N, 3) after the gain k and the limits [rad].
        actual: (N, 3) reported by the sink (or = commanded) [rad].
        target: (N, 3) heave [m], roll, pitch [rad] after the soft limit.
        raw_target: (N, 3) before it.
        telemetry: (N, 6) ax, ay, az [m/s^2], wx, wy, wz [rad/s] of the sample in use.
        active: (N,) bool: telemetry driving the platform (False: watchdog / parking).
        summary: :class:`RunSummary`.
    """

    t: np.ndarray
    desired: np.ndarray
    commanded: np.ndarray
    actual: np.ndarray
    target: np.ndarray
    raw_target: np.ndarray
    telemetry: np.ndarray
    active: np.ndarray
    summary: RunSummary

    @classmethod
    def from_rows(cls, rows: list[tuple[float, ...]], summary: RunSummary) -> RunReport:
        data = np.array(rows, float).reshape(-1, _WIDTH)
        cols: dict[str, np.ndarray] = {}
        i = 0
        for name, w in _COLUMNS:
            cols[name] = data[:, i] if w == 1 else data[:, i : i + w]
            i += w
        cols["active"] = cols["active"].astype(bool)
        return cls(summary=summary, **cols)


class Pipeline:
    """Telemetry to motors.

    Args:
        source: A :class:`~p3dof.telemetry.base.Source`.
        sink: Where commands go (default: simulated motors).
        solver: Solver name (``solvers.available()``), default ``"closed-form"``.
        profile: Cueing profile (default: the bundled one).
        platform: Geometry/kinematics (default Table I).
        rate: Control rate [Hz] (1-5000).
        watchdog_timeout: No valid telemetry for this long [s] -> ease home.
        notice: Called with a line of text every ``notice_interval`` s while a live source has
            delivered nothing (the CLI prints it); ``None`` logs nothing.
        stream: If given, every tick's row (:data:`MOTORS_COLUMNS`) is written to it as the run goes
            (``motors.csv``: a crash or SIGKILL loses about a second at most).
        limits: Motor limits for the solver, this pipeline and the sink (default: from the geometry
            and the motor figures).
        max_rate: Shortcut: replaces ``limits.rate`` [rad/s].
        record: Keep arrays for plots / CSV (disable for endless live runs).
        park: The pose the platform rests at when no telemetry drives it and parks at (default home).
        ramp_time: On every start and resume (after a pause or telemetry loss) the target eases from
            the park pose to the live cue over this long [s] (smoothstep; 0 disables); a pause eases
            it out over the same time.
        controls: Live controls (:class:`p3dof.runtime.controls.Controls`: pause, park, e-stop,
            gains), read once per tick; their e-stop reaches the sink at once.
        observers: Called after every tick with ``(pipeline, row)`` (``row``: the tick's values in
            the order of :data:`ROW_FIELDS`); they must return quickly (the web view appends to a
            bounded queue, the terminal status line prints a few times a second).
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
        limits: MotorLimits | None = None,
        max_rate: float | None = None,
        record: bool = True,
        park: Target | None = None,
        ramp_time: float = 2.0,
        notice: Callable[[str], None] | None = None,
        notice_interval: float = 3.0,
        stream: CsvStream | None = None,
        controls: Controls | None = None,
        observers: Sequence[Observer] = (),
    ) -> None:
        from p3dof.solving import load_solvers

        solvers = load_solvers()

        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and 1.0 <= rate <= 5000.0):
            raise InvalidInputError("rate", rate, "must be in [1, 5000] Hz")
        if not (
            isinstance(watchdog_timeout, (int, float)) and math.isfinite(watchdog_timeout) and watchdog_timeout > 0
        ):
            raise InvalidInputError("watchdog_timeout", watchdog_timeout, "must be a positive number of seconds")
        self.source = source
        self.sink = sink if sink is not None else SimulatedMotors()
        self.platform = platform or Platform()
        self.set_profile(profile or load_profile(), 1.0 / rate)
        lim = limits if limits is not None else MotorLimits.from_geometry(self.platform.geometry)
        if max_rate is not None:
            lim = lim.with_(rate=max_rate)
        self.limits = lim
        # the solver keeps position and rate; the acceleration limit acts on the commands below, where
        # the target is known to brake towards (a differential step cannot know where motion ends)
        self.solver = solvers.create(solver, self.platform, limits=lim.with_(accel=None))
        self.solver_name = solver
        self.rate = float(rate)
        self.dt = 1.0 / self.rate
        self.watchdog_timeout = float(watchdog_timeout)
        self.record = record
        if not (isinstance(ramp_time, (int, float)) and math.isfinite(ramp_time) and 0.0 <= ramp_time <= 60.0):
            raise InvalidInputError("ramp_time", ramp_time, "must be in [0, 60] s")
        self.ramp_time = float(ramp_time)
        self.park_pose = park if park is not None else Target()
        self._park_angles = self.platform.inverse(self.park_pose, saturate=True).motor_angles
        self.park_pose = self.platform.inverse(self.park_pose, saturate=True).target
        self.notice = notice
        self.notice_interval = notice_interval
        self.stream = stream
        self._next_notice = notice_interval
        self._rows: list[tuple[float, ...]] = []
        self._stop_requested = threading.Event()
        self.controls = controls
        self.observers = list(observers)
        if controls is not None:
            controls.on_estop(self._estop_hook, self._estop_reset_hook)
        self._reset_state()

    def set_profile(self, profile: Profile, dt: float | None = None) -> None:
        """Use ``profile`` from the next tick on: a new cueing and soft limit (and the gain k); the
        live gains carry over. Called from the control loop only (``--source auto`` applies the
        detected game's profile from inside the source's poll, before the first sample is cued).
        """
        dt = self.dt if dt is None else dt
        self.profile = profile
        self.cueing = create_cueing(profile, self.platform, dt)
        p = profile.platform
        self.limiter = WorkspaceLimiter(self.platform, p.soft_knee, p.soft_margin)
        self.k = p.motor_gain_k
        gains = getattr(self, "_gains", None)
        if gains is not None:
            self.cueing.live = gains.as_tuple()

    @property
    def limit(self) -> float:
        """Motor position limit [rad]."""
        return self.limits.position

    @property
    def max_rate(self) -> float:
        """Motor rate limit [rad/s]."""
        return self.limits.rate

    def _reset_state(self) -> None:
        self.latest: TelemetrySample | None = None
        self.last_valid = -math.inf
        self.commanded = np.zeros(3)
        self.actual = np.zeros(3)
        self._cmd_v = np.zeros(3)
        self._level = 0.0  # 0: park pose .. 1: full cue (the soft start / pause ramp)
        self._gains = Gains()
        self._resync = False
        self._desired = np.zeros(3)
        self.counters = {
            "ticks": 0,
            "active_ticks": 0,
            "soft_limited": 0,
            "beyond_edge": 0,
            "limit_violations": 0,
            "rate_violations": 0,
            "overruns": 0,
            "watchdog_trips": 0,
            "solver_failures": 0,
            "estop_ticks": 0,
        }
        self.device_lost_at: float | None = None
        self._lat: list[float] = []
        self._was_active = False
        self.events: list[tuple[float, str]] = []
        """(session time [s], what) of every change of the motion's state (:attr:`RunSummary.events`)."""
        self._flags = (False, False, False, False)  # estop, parked, paused, telemetry live (last tick)

    # ---------------------------------------------------------------------- one tick
    def tick(self, now: float) -> None:
        """One control tick at session time ``now`` [s]."""
        t0 = time.perf_counter()
        for sample in self.source.poll(now):
            self.latest = sample
            self.last_valid = now
        s = self.latest
        live = s is not None and now - self.last_valid <= self.watchdog_timeout and s.state == GameState.DRIVING
        ctl = self.controls
        paused = estop = parked = False
        if self._resync:
            self._resync_to_actual()
        if ctl is not None:
            estop, parked, paused = ctl.estop, ctl.parked, ctl.paused
            if self._gains != ctl.gains:
                self._gains = self._gains.towards(ctl.gains, self.dt)
                self.cueing.live = self._gains.as_tuple()
        active = live and not parked and not estop and not (paused and self._level <= 0.0)
        flags = (estop, parked, paused, live)
        if flags != self._flags:
            self._note_changes(now, flags)
        if active:
            assert s is not None
            if not self._was_active:
                self._level = 0.0  # (re)start: ease in from the park pose, never a jump
            raw = self.cueing.update(s, self.dt)
            a = _smoothstep(self._level)
            step = self.dt / self.ramp_time if self.ramp_time > 0 else 1.0
            self._level = max(0.0, self._level - step) if paused else min(1.0, self._level + step)
            if a < 1.0:
                pk = self.park_pose
                raw = Target(*(p + a * (c - p) for p, c in zip(pk.as_array(), raw.as_array())))
            target, sat = self.limiter(raw)
            self.counters["soft_limited"] += int(sat)
            self.counters["beyond_edge"] += int(self.limiter.beyond_edge)
            self.counters["active_ticks"] += 1
        else:
            if self._was_active and not live:
                self.counters["watchdog_trips"] += 1
            self.cueing.reset()
            self._level = 0.0
            raw = target = self.park_pose
        self._was_active = active
        if estop:
            self.counters["estop_ticks"] += 1  # latched: nothing is commanded, the motors hold
            self.counters["ticks"] += 1
        else:
            self._command(target, now)
        lat = time.perf_counter() - t0
        self._lat.append(lat)
        if self.stream is None and not self.record and not self.observers:
            return
        ta = target.as_array()
        if self.stream is not None:
            self.stream.write((now, *self._desired, *self.commanded, *self.actual, *ta, int(active)))
        if self.record or self.observers:
            tel = (*s.accel, *s.angular_velocity) if s is not None else (0.0,) * 6
            row = (now, *self._desired, *self.commanded, *self.actual, *ta, *raw.as_array(), *tel, float(active))
            if self.record:
                self._rows.append(row)
            if self.observers:
                observed = (*row, lat)
                for ob in self.observers:
                    ob(self, observed)

    _EVENT_NAMES = (
        ("e-stop", "e-stop reset"),
        ("park", "unpark"),
        ("pause", "resume"),
        ("telemetry", "no live telemetry"),
    )

    def _note_changes(self, now: float, flags: tuple[bool, bool, bool, bool]) -> None:
        for (on, off), new, old in zip(self._EVENT_NAMES, flags, self._flags):
            if new != old:
                if on == "telemetry":
                    if not new and self.counters["active_ticks"] == 0:
                        continue  # never had telemetry: not "lost"
                    text = "telemetry driving" if new else off
                else:
                    text = on if new else off
                self.events.append((now, text))
        del self.events[:-1000]  # bounded: a live run can last hours
        self._flags = flags

    def _estop_hook(self) -> None:
        """E-stop pressed (any thread): the sink stops at once; the loop stops commanding."""
        self.sink.estop()

    def _estop_reset_hook(self) -> None:
        """E-stop cleared (any thread): the sink is re-armed; the control loop continues from where
        the motors are at its next tick (it alone touches the solver and the command state)."""
        self.sink.reset_estop()
        self._resync = True

    def _resync_to_actual(self) -> None:
        self._resync = False
        self.commanded = np.array(self.actual, float)
        self._cmd_v = np.zeros(3)
        self.solver.reset(np.clip(self.commanded, -self.limits.position, self.limits.position))
        self._desired = self.solver.motor_angles

    @property
    def live_gains(self) -> Gains:
        """The live gains in use (they follow the requested ones with a ramp)."""
        return self._gains

    def _command(self, target: Target, now: float) -> None:
        try:
            self._desired = self.solver.step(target, self.dt).motor_angles
        except P3dofError as e:  # a failed step keeps the last desired angles; the next one works
            self.counters["solver_failures"] += 1
            if self.counters["solver_failures"] <= 3 or self.counters["solver_failures"] % 1000 == 0:
                log.warning("t=%.3f s: solver step failed (%s); holding", now, e)
        prev = self.commanded
        cmd = command_law(self._desired, self.actual, prev, self.k, self.limits, self.dt, self._cmd_v)
        self._cmd_v = (cmd - prev) / self.dt
        # independent check of what leaves the pipeline
        self.counters["limit_violations"] += int(np.any(np.abs(cmd) > self.limits.position))
        self.counters["rate_violations"] += int(np.any(np.abs(cmd - prev) > self.limits.step(self.dt)))
        self.commanded = cmd
        act = self.sink.write(now, cmd, self.dt)
        self.actual = cmd.copy() if act is None else np.asarray(act, float)
        self.counters["ticks"] += 1

    # ------------------------------------------------------------------------- runs
    def run_offline(self, duration: float | None = None, progress: bool = True) -> RunReport:
        """As fast as possible over a replay source (session time is simulated)."""
        if not self.source.replay:
            raise InvalidInputError("source", self.source.url, "offline mode needs a replay source (sample or file://)")
        total = self.source.duration if duration is None else duration
        n = math.floor(total * self.rate + 1e-9) + 1
        wall0 = time.perf_counter()
        bar = _progress_bar(n) if progress else None
        interrupted = False
        try:
            self.source.open()
            self.sink.open(self.limits)
            for k in range(n):
                self.tick(k * self.dt)
                if bar is not None:
                    bar.update(1)
        except KeyboardInterrupt:  # Ctrl-C / SIGTERM: stop, report what ran
            interrupted = True
            self.events.append((self.counters["ticks"] * self.dt, "signal"))
        finally:
            if bar is not None:
                bar.close()
            self.sink.close()
            self.source.close()
        rep = self._report(time.perf_counter() - wall0, self.counters["ticks"] * self.dt)
        rep.summary.interrupted = interrupted
        rep.summary.ended_by = "signal" if interrupted else ("duration" if duration is not None else "end of recording")
        return rep

    replay_tail = 1.0
    """Seconds a wall-clock run of a recording goes on after its last sample (then it parks)."""

    def run_realtime(self, duration: float | None = None, park_timeout: float = 10.0) -> RunReport:
        """On the monotonic clock; Ctrl-C (KeyboardInterrupt) parks the platform and returns.

        Raises:
            P3dofError: The source or the sink cannot be opened (both are closed again).
        """
        try:
            self.source.open()
            self.sink.open(self.limits)
        except BaseException:
            self.sink.close()
            self.source.close()
            raise
        wall0 = time.monotonic()
        k = 0
        interrupted = False
        ended_by = "duration"
        try:
            while (duration is None or k * self.dt <= duration) and not self._stop_requested.is_set():
                if (
                    self.source.replay
                    and self.source.exhausted
                    and k * self.dt > self.source.duration + self.replay_tail
                ):
                    ended_by = "end of recording"
                    break  # a recording played on the wall clock (file://, ibt://) ends after its last sample
                due = wall0 + k * self.dt
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
                elif now - due > self.dt:
                    self.counters["overruns"] += 1
                    k = math.floor((now - wall0) / self.dt)  # skip ahead, do not bunch ticks
                self.tick(k * self.dt)
                self._wait_notice(k)
                k += 1
        except KeyboardInterrupt:
            interrupted = True
            ended_by = "signal"
            self.events.append((k * self.dt, "signal"))
        except DeviceLostError as e:  # nothing more can be commanded; the state of the rig is unknown
            self.device_lost_at = k * self.dt
            ended_by = "device lost"
            self.events.append((self.device_lost_at, "device lost"))
            log.error("device lost at t = %.2f s: %s", self.device_lost_at, e)
        finally:
            try:
                if self.device_lost_at is None and not (self.controls is not None and self.controls.estop):
                    self.park(k, wall0, park_timeout)
            finally:
                self.sink.close()
                self.source.close()
        if self._stop_requested.is_set() and ended_by == "duration":
            ended_by = "stopped"
        rep = self._report(time.monotonic() - wall0, k * self.dt)
        rep.summary.interrupted = interrupted
        rep.summary.ended_by = ended_by
        return rep

    def stop(self) -> None:
        """Ask a running :meth:`run_realtime` (on another thread) to end: it parks (unless the
        e-stop is latched) and returns its report, as after Ctrl-C."""
        self._stop_requested.set()

    def _wait_notice(self, k: int) -> None:
        """Say so every ``notice_interval`` s while a live source has delivered nothing."""
        if self.source.replay or self.notice is None:
            return
        t = k * self.dt
        if self.source.stats.accepted == 0 and t >= self._next_notice:
            self.notice(f"waiting for {self.source.description} ... ({t:.0f} s, nothing received yet)")
            self._next_notice = t + self.notice_interval

    def park(self, k: int = 0, wall0: float | None = None, timeout: float = 10.0, realtime: bool = True) -> bool:
        """Ease the platform to the park pose within the rate and acceleration limits; True when the
        motors are there."""
        wall0 = time.monotonic() if wall0 is None else wall0
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if realtime:
                due = wall0 + k * self.dt
                now = time.monotonic()
                if now < due:
                    time.sleep(due - now)
            self._command(self.park_pose, k * self.dt)
            k += 1
            home = self._park_angles
            if np.max(np.abs(self.commanded - home)) < 1e-9 and np.max(np.abs(self.actual - home)) < 1e-3:
                self._cmd_v = np.zeros(3)
                return True
        return False

    def _latched_estop_at(self) -> float | None:
        """When the e-stop that is still latched was pressed (None: not latched at the end)."""
        if not (self.controls is not None and self.controls.estop):
            return None
        presses = [t for t, e in self.events if e == "e-stop"]
        return presses[-1] if presses else 0.0

    def _report(self, wall: float, sim_time: float) -> RunReport:
        lat = np.array(self._lat) if self._lat else np.zeros(1)
        st = self.source.stats
        c = self.counters
        summary = RunSummary(
            solver=self.solver_name,
            source=self.source.url,
            sink=self.sink.name,
            rate_hz=self.rate,
            samples=c["ticks"],
            active_samples=c["active_ticks"],
            telemetry=st.as_dict(),
            samples_rejected=st.rejected_total,
            cueing=self.cueing.timing() if hasattr(self.cueing, "timing") else {},
            soft_limit_ticks=c["soft_limited"],
            beyond_edge_ticks=c["beyond_edge"],
            limit_violations=c["limit_violations"],
            rate_violations=c["rate_violations"],
            watchdog_trips=c["watchdog_trips"],
            overruns=c["overruns"],
            latency_ms_p50=float(np.percentile(lat, 50) * 1e3),
            latency_ms_p99=float(np.percentile(lat, 99) * 1e3),
            latency_ms_max=float(lat.max() * 1e3),
            sim_time_s=sim_time,
            wall_time_s=wall,
            real_time_factor=sim_time / wall if wall > 0 else math.inf,
            motor_gain_k=self.k,
            device=self.sink.stats(),
            solver_failures=c["solver_failures"],
            device_lost_at_s=self.device_lost_at,
            events=[{"t_s": round(t, 6), "event": e} for t, e in self.events],
            estop_latched_at_s=self._latched_estop_at(),
            driven_s=c["active_ticks"] * self.dt,
            game=getattr(self.source, "game", None) if not self.source.replay else None,
        )
        rep = RunReport.from_rows(self._rows, summary)
        if len(rep.t):
            summary.motors_deg = {
                f"motor{n + 1}": {
                    "min": float(np.degrees(rep.desired[:, n].min())),
                    "max": float(np.degrees(rep.desired[:, n].max())),
                }
                for n in range(3)
            }
            summary.tracking_rms_deg = tracking_rms_deg(rep.desired, rep.actual)
        return rep


def tracking_rms_deg(desired: np.ndarray, actual: np.ndarray) -> float:
    """RMS over motors and ticks of desired - actual [deg]."""
    return float(np.degrees(np.sqrt(np.mean(np.square(desired - actual)))))


def _progress_bar(n: int) -> Any:
    """A tqdm bar on stderr in control ticks (tqdm handles non-TTY output)."""
    from tqdm import tqdm

    return tqdm(total=n, unit="tick", file=sys.stderr, leave=False, mininterval=0.2, desc="replay")


@dataclass(frozen=True)
class GainPoint:
    """RMS tracking error of the stepper model [deg] with gain ``k``."""

    k: float
    rms_deg: float


def gain_study(
    report: RunReport,
    limits: MotorLimits,
    ks: tuple[float, ...] = (0.0, 0.5, 1.0, 2.0),
    settings: StepperSettings | None = None,
) -> list[GainPoint]:
    """RMS tracking error [deg] of the stepper model for several gains k on the same desired run.

    The same :func:`command_law` and tick period (``1 / rate``) as the pipeline, so for the run's
    own k (and a simulated sink with the same ``settings``) the figure equals the run summary's
    ``tracking_rms_deg``.
    """
    out = []
    dt = 1.0 / report.summary.rate_hz
    for k in ks:
        bank = StepperBank(settings)
        prev = np.zeros(3)
        act = np.zeros(3)
        acts = np.empty_like(report.desired)
        vel = np.zeros(3)
        for i, d in enumerate(report.desired):
            cmd = command_law(d, act, prev, k, limits, dt, vel)
            vel = (cmd - prev) / dt
            prev = cmd
            act = bank.update(prev, dt)
            acts[i] = act
        out.append(GainPoint(float(k), tracking_rms_deg(report.desired, acts) if len(acts) else 0.0))
    return out
