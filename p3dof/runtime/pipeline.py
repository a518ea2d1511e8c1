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
from typing import TYPE_CHECKING

import numpy as np

from p3dof.cueing import Profile, create_cueing, load_profile
from p3dof.exceptions import DeviceLostError, InvalidInputError, P3dofError
from p3dof.latency import LatencyLog
from p3dof.model.kinematics import Platform
from p3dof.model.limits import MotorLimits
from p3dof.model.values import Target
from p3dof.model.workspace import WorkspaceLimiter
from p3dof.outputs import CsvStream
from p3dof.runtime.controls import Controls, Gains
from p3dof.runtime.realtime import sleep_until
from p3dof.runtime.report import Counters, EndedBy, RunReport, RunSummary, tracking_rms_deg
from p3dof.runtime.sinks import SimulatedMotors, Sink
from p3dof.telemetry.base import Source
from p3dof.telemetry.sample import GameState, TelemetrySample

if TYPE_CHECKING:
    from tqdm import tqdm

log = logging.getLogger("p3dof.runtime.pipeline")


Observer = Callable[["Pipeline", tuple[float, ...]], None]
"""Called after every tick with the pipeline and the tick's row (:data:`p3dof.runtime.report.ROW_FIELDS`)."""

__all__ = ["Observer", "Pipeline", "command_law"]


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
        parked = self.platform.inverse(park if park is not None else Target(), saturate=True)  # solved once
        self._park_angles = parked.motor_angles
        self.park_pose = parked.target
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
        self.counters = Counters()
        self.device_lost_at: float | None = None
        self._lat: list[float] = []
        self._to_sink = LatencyLog("command handed to the sink")
        self._arrival: float | None = None  # when this tick's newest datagram arrived (None: no new one)
        self._started = -math.inf  # wall clock [s, time.time()] when the loop started ticking
        self._was_active = False
        self.events: list[tuple[float, str]] = []
        """(session time [s], what) of every change of the motion's state (:attr:`RunSummary.events`)."""
        self._flags = (False, False, False, False)  # estop, parked, paused, telemetry live (last tick)

    # ---------------------------------------------------------------------- one tick
    def tick(self, now: float) -> None:
        """One control tick at session time ``now`` [s]."""
        t0 = time.perf_counter()
        self._arrival = None
        for sample in self.source.poll(now):
            self.latest = sample
            self.last_valid = now
            self._arrival = self.source.arrival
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
        if not active or (self._arrival is not None and self._arrival < self._started):
            # the park pose is not the datagram's motion; a datagram that waited for the loop to
            # start measures the start-up, not the loop: no latency of either
            self._arrival = None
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
            self.counters.soft_limited += int(sat)
            self.counters.beyond_edge += int(self.limiter.beyond_edge)
            self.counters.active_ticks += 1
        else:
            if self._was_active and not live:
                self.counters.watchdog_trips += 1
            self.cueing.reset()
            self._level = 0.0
            raw = target = self.park_pose
        self._was_active = active
        if estop:
            self.counters.estop_ticks += 1  # latched: nothing is commanded, the motors hold
            self.counters.ticks += 1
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
                    if not new and self.counters.active_ticks == 0:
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
            self.counters.solver_failures += 1
            if self.counters.solver_failures <= 3 or self.counters.solver_failures % 1000 == 0:
                log.warning("t=%.3f s: solver step failed (%s); holding", now, e)
        prev = self.commanded
        cmd = command_law(self._desired, self.actual, prev, self.k, self.limits, self.dt, self._cmd_v)
        self._cmd_v = (cmd - prev) / self.dt
        # independent check of what leaves the pipeline
        self.counters.limit_violations += int(np.any(np.abs(cmd) > self.limits.position))
        self.counters.rate_violations += int(np.any(np.abs(cmd - prev) > self.limits.step(self.dt)))
        self.commanded = cmd
        self.sink.arrival, self._arrival = self._arrival, None  # one datagram, one latency (parking: none)
        act = self.sink.write(now, cmd, self.dt)
        if self.sink.frame_latency is None:
            self._to_sink.add_since(self.sink.arrival)
        self.actual = cmd.copy() if act is None else np.asarray(act, float)
        self.counters.ticks += 1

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
            self.events.append((self.counters.ticks * self.dt, "signal"))
        finally:
            if bar is not None:
                bar.close()
            self.sink.close()
            self.source.close()
        rep = self._report(time.perf_counter() - wall0, self.counters.ticks * self.dt)
        rep.summary.interrupted = interrupted
        rep.summary.ended_by = (
            EndedBy.SIGNAL if interrupted else (EndedBy.DURATION if duration is not None else EndedBy.END_OF_RECORDING)
        )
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
        self._started = time.time()
        k = 0
        interrupted = False
        ended_by = EndedBy.DURATION
        try:
            while (duration is None or k * self.dt <= duration) and not self._stop_requested.is_set():
                if (
                    self.source.replay
                    and self.source.exhausted
                    and k * self.dt > self.source.duration + self.replay_tail
                ):
                    ended_by = EndedBy.END_OF_RECORDING
                    break  # a recording played on the wall clock (file://, ibt://) ends after its last sample
                due = wall0 + k * self.dt
                now = sleep_until(due)
                if now - due > self.dt:
                    self.counters.overruns += 1
                    k = math.floor((now - wall0) / self.dt)  # skip ahead, do not bunch ticks
                self.tick(k * self.dt)
                self._wait_notice(k)
                k += 1
        except KeyboardInterrupt:
            interrupted = True
            ended_by = EndedBy.SIGNAL
            self.events.append((k * self.dt, "signal"))
        except DeviceLostError as e:  # nothing more can be commanded; the state of the rig is unknown
            self.device_lost_at = k * self.dt
            ended_by = EndedBy.DEVICE_LOST
            self.events.append((self.device_lost_at, "device lost"))
            log.error("device lost at t = %.2f s: %s", self.device_lost_at, e)
        finally:
            try:
                if self.device_lost_at is None and not (self.controls is not None and self.controls.estop):
                    self.park(k, wall0, park_timeout)
            finally:
                self.sink.close()
                self.source.close()
        if self._stop_requested.is_set() and ended_by == EndedBy.DURATION:
            ended_by = EndedBy.STOPPED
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
        st = self.source.stats
        if st.accepted == 0 and t >= self._next_notice:
            if st.received:  # datagrams come, none is usable: say why, not "nothing"
                why = ", ".join(f"{k} {v}" for k, v in st.rejected.items()) or "none accepted"
                self.notice(
                    f"waiting for {self.source.description} ... ({t:.0f} s: {st.received} received, none usable: {why})"
                )
            else:
                self.notice(f"waiting for {self.source.description} ... ({t:.0f} s, nothing received yet)")
            self._next_notice = t + self.notice_interval

    def park(self, k: int = 0, wall0: float | None = None, timeout: float = 10.0, realtime: bool = True) -> bool:
        """Ease the platform to the park pose within the rate and acceleration limits; True when the
        motors are there."""
        wall0 = time.monotonic() if wall0 is None else wall0
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if realtime:
                sleep_until(wall0 + k * self.dt)
            self._command(self.park_pose, k * self.dt)
            k += 1
            home = self._park_angles
            if np.max(np.abs(self.commanded - home)) < 1e-9 and np.max(np.abs(self.actual - home)) < 1e-3:
                self._cmd_v = np.zeros(3)
                return True
        return False

    def datagram_latency(self) -> dict[str, object] | None:
        """From a telemetry datagram's arrival to the setpoint frame written to the device (the
        device sink's own measurement) or, for other sinks, to the command handed to the sink:
        :meth:`p3dof.latency.LatencyLog.summary` so far (None: no datagram has reached the output)."""
        log = self.sink.frame_latency if self.sink.frame_latency is not None else self._to_sink
        return log.summary(clock=self.source.arrival_clock)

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
            samples=c.ticks,
            active_samples=c.active_ticks,
            telemetry=st.as_dict(),
            samples_rejected=st.rejected_total,
            cueing=self.cueing.timing(),
            soft_limit_ticks=c.soft_limited,
            beyond_edge_ticks=c.beyond_edge,
            limit_violations=c.limit_violations,
            rate_violations=c.rate_violations,
            watchdog_trips=c.watchdog_trips,
            overruns=c.overruns,
            latency_ms_p50=float(np.percentile(lat, 50) * 1e3),
            latency_ms_p99=float(np.percentile(lat, 99) * 1e3),
            latency_ms_max=float(lat.max() * 1e3),
            sim_time_s=sim_time,
            wall_time_s=wall,
            real_time_factor=sim_time / wall if wall > 0 else math.inf,
            motor_gain_k=self.k,
            device=self.sink.stats(),
            solver_failures=c.solver_failures,
            device_lost_at_s=self.device_lost_at,
            events=[{"t_s": round(t, 6), "event": e} for t, e in self.events],
            estop_latched_at_s=self._latched_estop_at(),
            driven_s=c.active_ticks * self.dt,
            game=getattr(self.source, "game", None) if not self.source.replay else None,
            datagram_latency=self.datagram_latency(),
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


def _progress_bar(n: int) -> tqdm:
    """A tqdm bar on stderr in control ticks (tqdm handles non-TTY output)."""
    from tqdm import tqdm

    return tqdm(total=n, unit="tick", file=sys.stderr, leave=False, mininterval=0.2, desc="replay")
