"""The rig explorer's model: a pose's report, the workspace's figures, a motion run.

Everything :mod:`p3dof.view.jupyter` (the notebook's widgets) shows is computed here, without
Jupyter, so it is tested on its own; :mod:`p3dof.view.explorer_pages` draws it:

* :func:`pose_report` — the closed-form IK of one target: motor and knee angles, the parasitic x, y,
  yaw, and per leg whether it reaches and why not (:class:`LegProblem`: the rod cannot span the
  distance to C_n, or the crank would pass the motor limit, with the angle it would need);
* :func:`workspace_summary` — the pure-axis ranges (:func:`p3dof.model.workspace.extents`), the edge
  of the reachable roll/pitch region at a few heaves and the heave range under pure roll and pitch,
  all in one vectorised search over the closed form (:class:`~p3dof.view.explorer_pages.WorkspacePanel`
  draws it);
* :func:`run_motion` — a recording through the whole pipeline offline with a profile and a master
  gain, and the perception score (:func:`p3dof.cueing.perception.assess_report`;
  :func:`~p3dof.view.explorer_pages.motion_figure` plots it).
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from p3dof.exceptions import InvalidInputError, UnreachableError
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import LIMIT_TOLERANCE, Platform
from p3dof.model.values import IKSolution, Pose, Target
from p3dof.model.workspace import Extents, extents, ray_edge

if TYPE_CHECKING:
    from p3dof.cueing.perception import CueingQuality
    from p3dof.runtime.report import RunReport
    from p3dof.telemetry import TelemetrySample

__all__ = [
    "LegProblem",
    "LegState",
    "MotionResult",
    "PoseReport",
    "WorkspaceSummary",
    "pose_report",
    "run_motion",
    "workspace_summary",
]


# ------------------------------------------------------------------------------------ one pose
class LegProblem(str, enum.Enum):
    """Why a leg does not reach a target (falsy when it does)."""

    NONE = ""
    """It reaches."""
    ROD = "rod"
    """The crank and rod cannot span the distance from A_n to C_n."""
    MOTOR_LIMIT = "motor_limit"
    """The crank would pass the motor limit."""


@dataclass(frozen=True)
class LegState:
    """How one leg meets a target (home branch).

    Attributes:
        leg: 1..3 (1 = the front motor).
        reach_ratio: ``(D² + l1² - l2²) / (2 l1 D)`` with D the distance from A_n to C_n in the leg
            plane: beyond ±1 the crank and rod cannot span it.
        motor_angle: The crank angle the leg needs [rad] (NaN when the rod cannot reach).
        problem: Why it does not reach (:attr:`LegProblem.NONE`: it does).
    """

    leg: int
    reach_ratio: float
    motor_angle: float
    problem: LegProblem

    def describe(self, limit: float) -> str:
        """One line for people (degrees), ``limit`` the motor limit [rad]."""
        if self.problem is LegProblem.ROD:
            return (
                f"leg {self.leg}: the rod cannot reach C_{self.leg} (reach ratio {abs(self.reach_ratio):.3f} > 1: "
                f"crank l1 + rod l2 cannot span the distance)"
            )
        if self.problem is LegProblem.MOTOR_LIMIT:
            return (
                f"leg {self.leg}: motor limit — needs {math.degrees(self.motor_angle):+.1f} deg, "
                f"limit ±{math.degrees(limit):.1f} deg"
            )
        return f"leg {self.leg}: reaches (motor {math.degrees(self.motor_angle):+.2f} deg)"


@dataclass(frozen=True)
class PoseReport:
    """The closed-form IK of one target, for the explorer.

    Attributes:
        target: What was asked for.
        reachable: The target itself is reachable.
        solution: Its IK solution, or (unreachable) the farthest reachable pose on the straight path
            from home to it (``solution.saturated``) — what the rig is drawn at.
        legs: Per leg, how it meets the *target*.
        ghost: The plate pose of the target (parasitic x, y, yaw from the plate's leg-plane
            constraints, which hold whether or not the legs reach) — the ghost in the 3-D view.
        limit: The motor limit [rad].
    """

    target: Target
    reachable: bool
    solution: IKSolution
    legs: tuple[LegState, LegState, LegState]
    ghost: Pose
    limit: float

    @property
    def problems(self) -> list[str]:
        """One line per leg that does not reach (empty when the target is reachable)."""
        return [s.describe(self.limit) for s in self.legs if s.problem is not LegProblem.NONE]

    def lines(self) -> list[str]:
        """The report in human units: what the notebook prints after every slider move."""
        s = self.solution
        p = s.pose
        deg = np.degrees
        out = [f"target {self.target}"]
        if self.reachable:
            out.append("reachable")
        else:
            out.append("UNREACHABLE — " + "; ".join(self.problems))
            out.append(f"drawn at the nearest reachable pose on the way from home: {s.target}")
        out += [
            "motor angles [deg]  " + "  ".join(f"{v:+7.2f}" for v in deg(s.motor_angles)),
            "knee angles  [deg]  " + "  ".join(f"{v:+7.2f}" for v in deg(s.knee_angles)),
            f"parasitic x {p.x * 1e3:+.2f} mm, y {p.y * 1e3:+.2f} mm, yaw {math.degrees(p.yaw):+.3f} deg",
        ]
        return out

    def as_dict(self) -> dict[str, object]:
        """Plain data (SI) for tests and JSON."""
        p = self.solution.pose
        return {
            "target": self.target.as_array().tolist(),
            "reachable": self.reachable,
            "motor_angles": self.solution.motor_angles.tolist(),
            "knee_angles": self.solution.knee_angles.tolist(),
            "parasitic": {"x": p.x, "y": p.y, "yaw": p.yaw},
            "problems": self.problems,
            "saturated": self.solution.saturated,
        }


def pose_report(platform: Platform, target: Target, previous: IKSolution | None = None) -> PoseReport:
    """The explorer's report of ``target`` on ``platform`` (see :class:`PoseReport`).

    Every leg is judged, not only the first that fails (as :class:`p3dof.UnreachableError` says): the
    closed form's two steps (:meth:`p3dof.model.batch.BatchClosedForm.plate`, then ``legs``) are
    run once on the target and read per leg, with the same tests as :meth:`Platform.inverse_batch`.

    Raises:
        InvalidInputError: A field of ``target`` is not finite (a :class:`Target` cannot hold one).
    """
    g = platform.geometry
    with np.errstate(invalid="ignore", over="ignore"):
        x, y, z, yaw, Cx, Cy, Cz = platform._batch.plate(target.heave, target.roll, target.pitch)
        ratio, t1, _ = platform._batch.legs(Cx, Cy, Cz)
    t1 = np.angle(np.exp(1j * t1[:, 0]))  # wrapped to (-pi, pi]
    legs = []
    for n in range(3):
        rho = float(ratio[n, 0])
        if not abs(rho) <= 1.0:
            legs.append(LegState(n + 1, rho, math.nan, LegProblem.ROD))
        elif abs(t1[n]) > g.motor_limit + LIMIT_TOLERANCE:
            legs.append(LegState(n + 1, rho, float(t1[n]), LegProblem.MOTOR_LIMIT))
        else:
            legs.append(LegState(n + 1, rho, float(t1[n]), LegProblem.NONE))
    reachable = all(s.problem is LegProblem.NONE for s in legs)
    try:
        sol = platform.inverse(target, previous=previous if reachable else None, saturate=True)
    except UnreachableError:  # a branch switch the warm start cannot follow: from home
        sol = platform.inverse(target, saturate=True)
    ghost = Pose(
        x=float(x[0]), y=float(y[0]), z=float(z[0]), roll=target.roll, pitch=target.pitch, yaw=float(yaw[0]),
        heave=target.heave,
    )  # fmt: skip
    return PoseReport(target, reachable and not sol.saturated, sol, (legs[0], legs[1], legs[2]), ghost, g.motor_limit)


# ------------------------------------------------------------------------------- the workspace
@dataclass(frozen=True)
class WorkspaceSummary:
    """What the workspace panel shows of one rig (SI: m, rad).

    Attributes:
        geometry: The rig.
        extents: Pure-axis reach from home (heave up/down, roll, pitch both ways).
        heaves: The heaves of the tilt-region edges [m].
        edges: Per heave, (roll, pitch) of the edge of the reachable tilt region, closed.
        roll, pitch: The heave range under pure roll / pitch: (tilt, lower, upper) [rad, m, m].
        seconds: How long it took to compute [s].
    """

    geometry: PlatformGeometry
    extents: Extents
    heaves: tuple[float, ...]
    edges: list[tuple[np.ndarray, np.ndarray]]
    roll: tuple[np.ndarray, np.ndarray, np.ndarray]
    pitch: tuple[np.ndarray, np.ndarray, np.ndarray]
    seconds: float = 0.0

    def lines(self, reference: WorkspaceSummary | None = None) -> list[str]:
        """The pure-axis ranges in mm / deg, with the reference's beside them if given."""
        names = {
            "heave_up_mm": "heave up [mm]",
            "heave_down_mm": "heave down [mm]",
            "roll_deg": "roll ± [deg]",
            "pitch_nose_down_deg": "pitch nose down [deg]",
            "pitch_nose_up_deg": "pitch nose up [deg]",
        }
        ref = reference.extents.as_human() if reference is not None else {}
        out = []
        for k, v in self.extents.as_human().items():
            line = f"{names[k]:>22}: {v:+8.2f}"
            if k in ref:
                line += f"   (Table I {ref[k]:+8.2f})"
            out.append(line)
        return out


def workspace_summary(
    platform: Platform,
    heaves: tuple[float, ...] = (-0.03, 0.0, 0.03),
    rays: int = 120,
    tilts: int = 41,
    coarse: int = 32,
    iterations: int = 24,
) -> WorkspaceSummary:
    """The workspace panel's figures for one rig, in one vectorised search.

    The same edges as :func:`p3dof.model.workspace.tilt_boundary` (``rays`` directions per heave, up to
    60 deg) and :func:`p3dof.model.workspace.heave_range_vs_tilt` (``tilts`` pure roll and pitch angles
    within ±25 deg, heave up to ±0.5 m), but every ray in one :func:`p3dof.model.workspace.ray_edge` call,
    each direction scaled so all share one length, resolved to ``2**-iterations`` of it (1e-7 rad,
    0.06 µm: far below a pixel) instead of 2**-40; plus :func:`p3dof.model.workspace.extents`.
    """
    t0 = time.perf_counter()
    ext = extents(platform)
    th = np.linspace(0.0, 2 * math.pi, rays, endpoint=False)
    tilt = np.radians(np.linspace(-25.0, 25.0, tilts))
    max_tilt, max_heave = math.radians(60.0), 0.5
    bases, dirs = [], []
    for h in heaves:
        bases.append(np.tile([h, 0.0, 0.0], (rays, 1)))
        dirs.append(np.stack([np.zeros(rays), max_tilt * np.cos(th), max_tilt * np.sin(th)], axis=1))
    tilt_bases = []
    for col in (1, 2):  # pure roll, pure pitch
        b = np.zeros((tilts, 3))
        b[:, col] = tilt
        tilt_bases.append(b)
        for sign in (1.0, -1.0):
            bases.append(b)
            dirs.append(np.tile([sign * max_heave, 0.0, 0.0], (tilts, 1)))
    d = ray_edge(platform, np.concatenate(bases), np.concatenate(dirs), 1.0, coarse, iterations)
    k = len(heaves) * rays
    edges = []
    for i in range(len(heaves)):
        r = d[i * rays : (i + 1) * rays] * max_tilt
        roll, pitch = r * np.cos(th), r * np.sin(th)
        edges.append((np.r_[roll, roll[:1]], np.r_[pitch, pitch[:1]]))
    ranges = []
    for j, b in enumerate(tilt_bases):
        up = d[k + 2 * j * tilts : k + (2 * j + 1) * tilts] * max_heave
        down = d[k + (2 * j + 1) * tilts : k + (2 * j + 2) * tilts] * max_heave
        inside = platform.reachable(b[:, 0], b[:, 1], b[:, 2])
        ranges.append((tilt, np.where(inside, -down, np.nan), np.where(inside, up, np.nan)))
    return WorkspaceSummary(
        platform.geometry, ext, tuple(heaves), edges, ranges[0], ranges[1], time.perf_counter() - t0
    )


# ------------------------------------------------------------------------------------- motion
@dataclass
class MotionResult:
    """A recording run offline through the pipeline.

    Attributes:
        source: The recording's URL; profile: the profile's name; gain: the master gain.
        report: The :class:`~p3dof.runtime.report.RunReport`.
        quality: The :class:`~p3dof.cueing.perception.CueingQuality` (its ``score`` is the perception score).
        geometry: The rig.
        seconds: Wall time of the run and the assessment [s].
    """

    source: str
    profile: str
    gain: float
    report: RunReport
    quality: CueingQuality
    geometry: PlatformGeometry
    seconds: float = 0.0
    extra: dict[str, object] = field(default_factory=dict)

    def lines(self) -> list[str]:
        """Score, per-channel figures and the run's counters, for people."""
        s = self.report.summary
        head = (
            f"{self.source} with profile {self.profile}, master gain {self.gain:.2f}: "
            f"perception score {self.quality.score:+.3f}"
        )
        tail = (
            f"{s.samples} ticks, soft limit {s.soft_limit_ticks} ticks, beyond the edge {s.beyond_edge_ticks} ticks, "
            f"limit violations {s.limit_violations}"
        )
        return [head, *self.quality.lines(), tail]


_RECORDINGS: dict[str, list[TelemetrySample]] = {}


def _samples(url: str) -> list[TelemetrySample]:
    from p3dof.telemetry import ReplaySource

    if url not in _RECORDINGS:
        _RECORDINGS.clear()  # one recording kept: a long one is large
        _RECORDINGS[url] = ReplaySource.from_url(url).samples
    return _RECORDINGS[url]


def run_motion(
    source: str = "sample",
    profile: str | Path | None = None,
    gain: float = 1.0,
    geometry: PlatformGeometry | None = None,
    duration: float | None = None,
) -> MotionResult:
    """Run a recording offline through cueing, soft limit, closed-form IK and the simulated motors.

    Args:
        source: ``"sample"`` (the bundled session), ``file://PATH`` or a path to a recording.
        profile: ``None``/``"default"`` (the bundled classical profile), ``"mpc"``, or a TOML file.
        gain: The master gain (the live view's ``master``: every channel of the cue) in
            :data:`p3dof.runtime.controls.GAIN_RANGES`.
        geometry: The rig (default Table I); its motor limit is the command limit.
        duration: Session time to run [s] (default the whole recording).

    Raises:
        InvalidInputError: A gain or duration out of range, an unreadable profile.
        TelemetryError: A missing or unreadable recording.
    """
    from p3dof.cueing import assess_report, load_profile
    from p3dof.model.limits import MotorLimits
    from p3dof.runtime.controls import GAIN_RANGES
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import ReplaySource

    lo, hi = GAIN_RANGES["master"]
    if not (isinstance(gain, (int, float)) and math.isfinite(gain) and lo <= gain <= hi):
        raise InvalidInputError("gain", gain, f"must be in [{lo:g}, {hi:g}]")
    if duration is not None and not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise InvalidInputError("duration", duration, "must be a positive number of seconds")
    url = source if source == "sample" or "://" in source else f"file://{Path(source).expanduser()}"
    name = "default" if profile in (None, "default") else str(profile)
    prof = load_profile(None if name == "default" else name)
    t0 = time.perf_counter()
    g = geometry or TABLE_I
    platform = Platform(g)
    pipe = Pipeline(
        ReplaySource(_samples(url), url), profile=prof, platform=platform, limits=MotorLimits.from_geometry(g)
    )
    pipe.cueing.live = (float(gain), 1.0, 1.0, 1.0)
    rep = pipe.run_offline(duration=duration, progress=False)
    q = assess_report(rep, platform)
    return MotionResult(url, name, float(gain), rep, q, g, time.perf_counter() - t0)
