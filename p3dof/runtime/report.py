"""What a run reports: the recorded rows (:data:`MOTORS_COLUMNS`, :data:`ROW_FIELDS`), the loop's
counters (:class:`Counters`), why it ended (:class:`EndedBy`), the summary (:class:`RunSummary`) and
the recorded arrays with it (:class:`RunReport`).
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from p3dof.telemetry.sample import CSV_COLUMNS

__all__ = [
    "MOTORS_COLUMNS",
    "ROW_FIELDS",
    "Counters",
    "EndedBy",
    "RunReport",
    "RunSummary",
    "tracking_rms_deg",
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


class EndedBy(str, enum.Enum):
    """Why a run ended (:attr:`RunSummary.ended_by`); a ``str`` whose value is the text the summary
    and its JSON show."""

    END_OF_RECORDING = "end of recording"
    """A replay ran out of samples."""
    DURATION = "duration"
    """The requested duration was reached (or none was given and nothing else ended the run)."""
    SIGNAL = "signal"
    """Ctrl-C, SIGTERM or SIGHUP."""
    DEVICE_LOST = "device lost"
    """The device was lost for good."""
    STOPPED = "stopped"
    """:meth:`p3dof.runtime.pipeline.Pipeline.stop` was called."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


@dataclass
class Counters:
    """The control loop's counters (ticks and what happened on them), reset with the pipeline."""

    ticks: int = 0
    """Control ticks run (e-stopped ones included)."""
    active_ticks: int = 0
    """Ticks driven by telemetry."""
    soft_limited: int = 0
    """Ticks whose target was in the soft-limit zone."""
    beyond_edge: int = 0
    """Ticks whose cueing target was beyond the workspace edge (brought inside)."""
    limit_violations: int = 0
    """Commands beyond the position limit (must stay 0)."""
    rate_violations: int = 0
    """Commands beyond the rate limit (must stay 0)."""
    overruns: int = 0
    """Late ticks (real-time runs)."""
    watchdog_trips: int = 0
    """Telemetry losses while it drove the platform."""
    solver_failures: int = 0
    """Solver steps that failed (the previous angles were held)."""
    estop_ticks: int = 0
    """Ticks with the e-stop latched (nothing commanded)."""

    def as_dict(self) -> dict[str, int]:
        """Plain data for JSON (the names above, in that order)."""
        return asdict(self)


_CUT_SHORT = (EndedBy.SIGNAL, EndedBy.DEVICE_LOST, EndedBy.STOPPED)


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
        datagram_latency: From a telemetry datagram's arrival to the setpoint frame written to the
            device (a device sink; to the command handed to the sink otherwise), per datagram that
            reached the output: ``{"to", "clock", "n", "p50_ms", "p99_ms", "max_ms", "clock_steps"}``
            (:meth:`p3dof.latency.LatencyLog.summary`); None for a source without datagrams (a
            replay, shared memory).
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
        ended_by: Why the run ended (:class:`EndedBy`; in JSON its text: ``"end of recording"``,
            ``"duration"``, ``"signal"``, ``"device lost"`` or ``"stopped"``).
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
    ended_by: EndedBy = EndedBy.DURATION
    estop_latched_at_s: float | None = None
    driven_s: float = 0.0

    @property
    def cut_short(self) -> bool:
        """The session did not run as planned: an e-stop latched at the end, a signal, the device lost."""
        return self.estop_latched_at_s is not None or self.ended_by in _CUT_SHORT

    game: str | None = None
    datagram_latency: dict[str, Any] | None = None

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


def tracking_rms_deg(desired: np.ndarray, actual: np.ndarray) -> float:
    """RMS over motors and ticks of desired - actual [deg]."""
    return float(np.degrees(np.sqrt(np.mean(np.square(desired - actual)))))
