"""What the driver feels: vestibular models and a cueing-quality report (car vs seat).

Motion-cueing research judges a cueing by comparing what a driver would *perceive* in the car with
what they perceive on the seat. The vestibular models and thresholds here are the ones Telban &
Cardullo use (R. J. Telban, F. M. Cardullo, "Motion Cueing Algorithm Development: Human-Centered
Linear and Nonlinear Approaches", NASA CR-2005-213747, 2005, after Young & Meiry 1968 and Reid &
Nahon 1985):

* otoliths (specific force f [m/s^2] -> perceived specific force), per axis:
  ``OTO(s) = K (tau_a s + 1) / ((tau_L s + 1)(tau_S s + 1))`` with K = 0.4, tau_a = 13.2 s,
  tau_L = 5.33 s, tau_S = 0.66 s (Young & Meiry's ``1.5 (s + 0.076) / ((s + 0.19)(s + 1.5))``);
* semicircular canals (angular velocity [rad/s] -> perceived angular velocity), per axis:
  ``SCC(s) = tau_a tau_1 s^2 / ((tau_a s + 1)(tau_1 s + 1)(tau_2 s + 1))`` with tau_1 = 5.9 s,
  tau_2 = 0.005 s and the adaptation tau_a = 80 s (unity gain between ~0.03 and ~30 rad/s);
* thresholds: specific force 0.17 m/s^2 (longitudinal, lateral), 0.28 m/s^2 (vertical); angular
  velocity 3.0 deg/s (roll), 3.6 deg/s (pitch).

The car's specific force is its acceleration minus gravity, in car axes (a level road assumed:
f = (ax, ay, az + g)); its rates are the telemetry's. The seat's is that of the plate in its
*achieved* pose (forward kinematics of the actual motor angles, parasitic motion included): the
plate acceleration (second differences of the position) minus gravity, turned into the plate frame,
so tilt coordination is felt as specific force as it should be; its rates come from consecutive
rotations (the motor angles are first averaged over 50 ms, :data:`SMOOTH_S`, so a stepper's
microstep staircase does not read as rate spikes). Both go through the same models; per channel (longitudinal, lateral and vertical specific
force, roll and pitch rate) the report gives the Pearson correlation, the delay (the lag of the
cross-correlation peak, seat behind the car positive), the RMS error, the false-cue time (the seat's
perceived signal beyond the threshold with the sign opposite to the car's) and the workspace used
per DOF; a single ``score`` ranks cueings: the mean over the channels with motion of the correlation
times the share of the car's perceived motion the seat reproduces (seat RMS / car RMS, at most 1),
minus the false-cue fraction, in [-2, 1] (a well-shaped but faint cue scores low, as it feels).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from p3dof.cueing.filters import TransferFunction
from p3dof.exceptions import P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import STANDARD_GRAVITY
from p3dof.model.workspace import extents
from p3dof.signals import SMOOTH_S, smooth

__all__ = [
    "CHANNELS",
    "OTOLITH",
    "SCC",
    "THRESHOLDS",
    "ChannelQuality",
    "CueingQuality",
    "RunRecord",
    "RunRecordSummary",
    "assess",
    "assess_report",
    "canal",
    "otolith",
    "perceived",
    "plot_perception",
]

OTOLITH = {"K": 0.4, "tau_a": 13.2, "tau_L": 5.33, "tau_S": 0.66}
"""Otolith model parameters (Telban & Cardullo 2005) [-, s, s, s]."""
SCC = {"tau_1": 5.9, "tau_2": 0.005, "tau_a": 80.0}
"""Semicircular-canal model parameters (Telban & Cardullo 2005) [s]."""
CHANNELS = ("longitudinal", "lateral", "vertical", "roll_rate", "pitch_rate")
THRESHOLDS = {
    "longitudinal": 0.17,
    "lateral": 0.17,
    "vertical": 0.28,
    "roll_rate": math.radians(3.0),
    "pitch_rate": math.radians(3.6),
}
"""Perception thresholds per channel [m/s^2 or rad/s] (Telban & Cardullo 2005, after Reid & Nahon)."""
UNITS = {"longitudinal": "m/s^2", "lateral": "m/s^2", "vertical": "m/s^2", "roll_rate": "rad/s", "pitch_rate": "rad/s"}


def _run(tf: TransferFunction, x: np.ndarray, dt: float) -> np.ndarray:
    tf.reset()
    return np.array([tf(float(v), dt) for v in x])


def otolith(f: np.ndarray, dt: float) -> np.ndarray:
    """Perceived specific force of a specific-force signal ``f`` (N,) [m/s^2] sampled every ``dt``
    [s], starting from rest at ``f[0]`` (the model's steady state for that input)."""
    p = OTOLITH
    tf = TransferFunction([p["K"] * p["tau_a"], p["K"]], [p["tau_L"] * p["tau_S"], p["tau_L"] + p["tau_S"], 1.0])
    f = np.asarray(f, float)
    if not len(f):
        return np.array(f, float)
    f0 = float(f[0])  # start in steady state: a driver at rest already feels gravity (gain K)
    out: np.ndarray = _run(tf, f - f0, dt) + p["K"] * f0
    return out


def canal(w: np.ndarray, dt: float) -> np.ndarray:
    """Perceived angular velocity of an angular-velocity signal ``w`` (N,) [rad/s]."""
    p = SCC
    t1, t2, ta = p["tau_1"], p["tau_2"], p["tau_a"]
    den = np.polymul(np.polymul([ta, 1.0], [t1, 1.0]), [t2, 1.0])
    tf = TransferFunction([ta * t1, 0.0, 0.0], list(den))
    return _run(tf, np.asarray(w, float), dt)


def perceived(signals: dict[str, np.ndarray], dt: float) -> dict[str, np.ndarray]:
    """The five channels through the matching model (otoliths for the forces, canals for rates)."""
    return {c: (otolith if c in ("longitudinal", "lateral", "vertical") else canal)(signals[c], dt) for c in CHANNELS}


def car_signals(telemetry: np.ndarray) -> dict[str, np.ndarray]:
    """The car's specific force and rates from ``telemetry`` (N, 6): ax, ay, az, wx, wy, wz."""
    tel = np.asarray(telemetry, float)
    return {
        "longitudinal": tel[:, 0],
        "lateral": tel[:, 1],
        "vertical": tel[:, 2] + STANDARD_GRAVITY,
        "roll_rate": tel[:, 3],
        "pitch_rate": tel[:, 4],
    }


def seat_signals(positions: np.ndarray, rotations: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    """The seat's specific force (plate frame) and rates from its poses: ``positions`` (N, 3) [m]
    and ``rotations`` (N, 3, 3) plate -> base, sampled every ``dt``."""
    p = np.asarray(positions, float)
    R = np.asarray(rotations, float)
    n = len(p)
    acc = np.zeros_like(p)
    if n >= 3:
        acc[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
        acc[0], acc[-1] = acc[1], acc[-2]
    f_world = acc + np.array([0.0, 0.0, STANDARD_GRAVITY])
    f = np.einsum("nji,nj->ni", R, f_world)  # R^T f
    w = np.zeros((n, 3))
    if n >= 2:
        dR = np.einsum("nji,njk->nik", R[:-1], R[1:])  # R_k^T R_k+1
        W = (dR - np.transpose(dR, (0, 2, 1))) / (2 * dt)
        w[:-1] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
        w[-1] = w[-2]
    return {
        "longitudinal": f[:, 0],
        "lateral": f[:, 1],
        "vertical": f[:, 2],
        "roll_rate": w[:, 0],
        "pitch_rate": w[:, 1],
    }


@dataclass
class ChannelQuality:
    """One channel's figures (car vs seat, both perceived).

    Attributes:
        correlation: Pearson r (None when either signal has no variation).
        delay_s: Lag of the cross-correlation peak within +/-2 s [s] (seat behind the car: > 0).
        rms_error: RMS of the difference [the channel's unit].
        false_cue_s: Time the seat's perceived signal is beyond the threshold with the opposite
            sign to the car's [s]; false_cue_fraction: the same over the assessed time.
        car_rms, seat_rms: RMS of each perceived signal.
    """

    correlation: float | None
    delay_s: float | None
    rms_error: float
    false_cue_s: float
    false_cue_fraction: float
    car_rms: float
    seat_rms: float
    unit: str


@dataclass
class CueingQuality:
    """The report: per channel, workspace use per DOF and the score.

    Attributes:
        channels: :class:`ChannelQuality` per name in :data:`CHANNELS`.
        workspace: Per DOF (heave, roll, pitch): ``max`` and ``rms`` of the target over the
            reachable extent in that direction (1 = the edge).
        score: Mean over the channels with a defined correlation of
            (r * min(1, seat RMS / car RMS) - false-cue fraction).
        duration_s: Time assessed [s]; soft_limit_s / beyond_edge_s: time in the soft-limit zone,
            and time the cueing asked for more than the workspace (compressed inside) [s].
        partial: Why only part of the session was scored (the run was cut: e-stop, signal, device
            lost), or None; the score then covers the driven span only (``span_s``).
        span_s: (start, end) session time scored [s].
    """

    channels: dict[str, ChannelQuality]
    workspace: dict[str, dict[str, float]]
    score: float
    duration_s: float
    soft_limit_s: float = 0.0
    beyond_edge_s: float = 0.0
    model: str = "Telban & Cardullo 2005 otolith / semicircular-canal models"
    partial: str | None = None
    span_s: tuple[float, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("extra")
        return d

    def lines(self) -> list[str]:
        """The report as text lines (units labelled, degrees for the rates)."""
        out = [f"cueing quality ({self.model}; score {self.score:+.3f}, higher is better)"]
        if self.partial:
            a, b = self.span_s or (0.0, self.duration_s)
            out.append(f"  PARTIAL: scored over the driven {a:.1f} .. {b:.1f} s only ({self.partial})")
        out.append("  channel        corr    delay      RMS error        false cue    car RMS    seat RMS")
        for name, q in self.channels.items():
            deg = q.unit == "rad/s"
            k = math.degrees(1.0) if deg else 1.0
            unit = "deg/s" if deg else "m/s^2"
            r = f"{q.correlation:+.2f}" if q.correlation is not None else "  -  "
            d = f"{q.delay_s * 1e3:+5.0f} ms" if q.delay_s is not None else "   -    "
            out.append(
                f"  {name:<13} {r:>6}  {d}  {q.rms_error * k:7.3f} {unit:<6}  {q.false_cue_s:5.1f} s ({q.false_cue_fraction:4.0%})"
                f"  {q.car_rms * k:7.3f}  {q.seat_rms * k:8.3f}"
            )
        ws = ", ".join(f"{k} {v['max']:.0%} (rms {v['rms']:.0%})" for k, v in self.workspace.items())
        out.append(f"  workspace used (max, of the reach in that direction): {ws}")
        out.append(
            f"  time in the soft-limit zone: {self.soft_limit_s:.1f} s of {self.duration_s:.1f} s; "
            f"cueing beyond the workspace edge (compressed inside): {self.beyond_edge_s:.1f} s"
        )
        return out


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    sa, sb = float(np.std(a)), float(np.std(b))
    if sa < 1e-9 or sb < 1e-9:
        return None
    return float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb))


def _delay(car: np.ndarray, seat: np.ndarray, dt: float, max_lag_s: float = 2.0) -> float | None:
    a, b = car - car.mean(), seat - seat.mean()
    if np.std(a) < 1e-9 or np.std(b) < 1e-9:
        return None
    m = min(round(max_lag_s / dt), len(a) - 1)
    best, best_lag = -math.inf, 0
    for lag in range(-m, m + 1):  # seat[k + lag] against car[k]
        x = a[max(0, -lag) : len(a) - max(0, lag)]
        y = b[max(0, lag) : len(b) - max(0, -lag)]
        c = float(np.dot(x, y)) / max(1, len(x))
        if c > best:
            best, best_lag = c, lag
    return best_lag * dt


def channel_quality(car: np.ndarray, seat: np.ndarray, threshold: float, dt: float, unit: str) -> ChannelQuality:
    """The figures of one channel from the two perceived signals."""
    false = (np.abs(seat) > threshold) & (seat * car < 0)
    n = max(1, len(car))
    return ChannelQuality(
        correlation=_pearson(car, seat),
        delay_s=_delay(car, seat, dt),
        rms_error=float(np.sqrt(np.mean((car - seat) ** 2))) if len(car) else 0.0,
        false_cue_s=float(false.sum() * dt),
        false_cue_fraction=float(false.sum() / n),
        car_rms=float(np.sqrt(np.mean(car**2))) if len(car) else 0.0,
        seat_rms=float(np.sqrt(np.mean(seat**2))) if len(seat) else 0.0,
        unit=unit,
    )


class RunRecordSummary(Protocol):
    """What :func:`assess_report` reads of a run's summary (:class:`~p3dof.runtime.pipeline.RunSummary`)."""

    @property
    def soft_limit_ticks(self) -> int: ...
    @property
    def beyond_edge_ticks(self) -> int: ...
    @property
    def ended_by(self) -> str: ...
    @property
    def estop_latched_at_s(self) -> float | None: ...


class RunRecord(Protocol):
    """What :func:`assess_report` reads of a run (:class:`~p3dof.runtime.pipeline.RunReport`, a layer
    above: its arrays, one row per control tick, and its summary)."""

    @property
    def t(self) -> np.ndarray: ...
    @property
    def telemetry(self) -> np.ndarray: ...
    @property
    def actual(self) -> np.ndarray: ...
    @property
    def target(self) -> np.ndarray: ...
    @property
    def active(self) -> np.ndarray: ...
    @property
    def summary(self) -> RunRecordSummary: ...


def assess(
    t: np.ndarray,
    telemetry: np.ndarray,
    actual: np.ndarray,
    target: np.ndarray,
    platform: Platform,
    active: np.ndarray | None = None,
    soft_limit_ticks: int = 0,
    beyond_edge_ticks: int = 0,
) -> CueingQuality:
    """The quality report of a run: its time ``t`` (N,) [s], ``telemetry`` (N, 6), the ``actual``
    motor angles (N, 3) [rad], the ``target`` (N, 3) heave [m], roll, pitch [rad] and the platform.

    The vertical specific force is assessed around its mean (the 1 g offset is perceived the same
    in the car and on the seat). Ticks where telemetry did not drive the platform (``active``
    False) count in the filters' history but not in the figures.
    """
    t = np.asarray(t, float)
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 0.01
    pos = np.zeros((n, 3))
    rot = np.repeat(np.eye(3)[None], n, axis=0)
    prev = None
    for i, m in enumerate(smooth(np.asarray(actual, float), SMOOTH_S, dt)):
        try:
            fk = platform.forward(m, previous=prev) if prev is not None else platform.forward(m)
        except P3dofError:  # an assembly that does not close (never for a valid run): hold the last
            if i:
                pos[i], rot[i] = pos[i - 1], rot[i - 1]
            continue
        prev = fk
        pos[i], rot[i] = fk.pose.position, fk.pose.rotation
    car = perceived(car_signals(telemetry), dt)
    seat = perceived(seat_signals(pos, rot, dt), dt)
    mask = np.ones(n, bool) if active is None else np.asarray(active, bool)
    if not mask.any():
        mask = np.ones(n, bool)
    channels = {}
    for c in CHANNELS:
        a, b = car[c][mask], seat[c][mask]
        if c == "vertical":
            a, b = a - a.mean(), b - b.mean()
        channels[c] = channel_quality(a, b, THRESHOLDS[c], dt, UNITS[c])
    ext = extents(platform)
    tg = np.asarray(target, float)[mask] if n else np.zeros((0, 3))

    def use(x: np.ndarray, pos_reach: float, neg_reach: float) -> dict[str, float]:
        if not len(x):
            return {"max": 0.0, "rms": 0.0}
        frac = np.where(x >= 0, x / max(pos_reach, 1e-12), -x / max(abs(neg_reach), 1e-12))
        return {"max": float(frac.max()), "rms": float(np.sqrt(np.mean(frac**2)))}

    workspace = {
        "heave": use(tg[:, 0], ext.heave_up, ext.heave_down),
        "roll": use(tg[:, 1], ext.roll, ext.roll),
        "pitch": use(tg[:, 2], ext.pitch_nose_down, ext.pitch_nose_up),
    }
    scored = [
        q.correlation * min(1.0, q.seat_rms / q.car_rms) - q.false_cue_fraction
        for q in channels.values()
        if q.correlation is not None and q.car_rms > 0
    ]
    q = CueingQuality(
        channels=channels,
        workspace=workspace,
        score=float(np.mean(scored)) if scored else 0.0,
        duration_s=float(mask.sum() * dt),
        soft_limit_s=soft_limit_ticks * dt,
        beyond_edge_s=beyond_edge_ticks * dt,
    )
    q.extra = {"t": t, "car": car, "seat": seat}
    return q


def assess_report(report: RunRecord, platform: Platform) -> CueingQuality:
    """:func:`assess` of a :class:`~p3dof.runtime.report.RunReport` (its arrays and soft-limit counters),
    over the driven span only: from the first to the last tick the telemetry drove the seat. A run
    that was cut (an e-stop latched at the end, a signal, the device lost; ``summary.cut_short``) is
    marked :attr:`CueingQuality.partial`: the seat standing still after an e-stop is not scored as
    cueing, and the score says it covers part of the session."""
    s = report.summary
    act = np.asarray(report.active, bool)
    idx = np.flatnonzero(act)
    sl = slice(int(idx[0]), int(idx[-1]) + 1) if len(idx) else slice(None)
    q = assess(
        report.t[sl],
        report.telemetry[sl],
        report.actual[sl],
        report.target[sl],
        platform,
        act[sl],
        s.soft_limit_ticks,
        s.beyond_edge_ticks,
    )
    if len(report.t):
        t = report.t[sl]
        q.span_s = (float(t[0]), float(t[-1]))
    if getattr(s, "cut_short", False):
        why = (
            f"e-stop at {s.estop_latched_at_s:.1f} s"
            if s.estop_latched_at_s is not None
            else {"signal": "stopped by a signal", "device lost": "device lost", "stopped": "stopped"}.get(
                s.ended_by, s.ended_by
            )
        )
        q.partial = f"the run was cut: {why}"
    return q


def plot_perception(q: CueingQuality, path: str | Path, title: str = "") -> Path:
    """``perception.png``: car vs seat perceived signal per channel over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, car, seat = q.extra["t"], q.extra["car"], q.extra["seat"]
    fig, axes = plt.subplots(len(CHANNELS), 1, figsize=(11, 10), sharex=True)
    for ax, c in zip(axes, CHANNELS):
        k, unit = (math.degrees(1.0), "deg/s") if UNITS[c] == "rad/s" else (1.0, "m/s²")
        off = float(np.mean(car[c])) if c == "vertical" else 0.0
        so = float(np.mean(seat[c])) if c == "vertical" else 0.0
        ax.plot(t, (car[c] - off) * k, lw=1.0, label="car (perceived)")
        ax.plot(t, (seat[c] - so) * k, lw=1.0, label="seat (perceived)")
        ax.axhline(THRESHOLDS[c] * k, color="0.6", lw=0.6, ls=":")
        ax.axhline(-THRESHOLDS[c] * k, color="0.6", lw=0.6, ls=":")
        ch = q.channels[c]
        r = f"r = {ch.correlation:+.2f}" if ch.correlation is not None else "r = -"
        name = c.replace("_", " ") + (" (around its mean)" if c == "vertical" else "")
        ax.set_ylabel(f"{name}\n[{unit}]", fontsize=8)
        ax.set_title(f"{name}: {r}, false cue {ch.false_cue_s:.1f} s", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title or f"perceived motion, car vs seat (score {q.score:+.3f}; dotted: perception thresholds)")
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
