"""The rig explorer's logic: a pose's report, the workspace panel, the 3-D viewer page, a motion run.

Everything :mod:`p3dof.view.jupyter` (the notebook's widgets) shows is computed here, without
Jupyter, so it is tested on its own:

* :func:`pose_report` — the closed-form IK of one target: motor and knee angles, the parasitic x, y,
  yaw, and per leg whether it reaches and why not (the rod cannot span the distance to C_n, or the
  crank would pass the motor limit, with the angle it would need);
* :func:`workspace_summary` / :class:`WorkspacePanel` — the pure-axis ranges
  (:func:`p3dof.model.workspace.extents`), the edge of the reachable roll/pitch region at a few heaves and
  the heave range under pure roll and pitch, all in one vectorised search over the closed form; the
  panel draws one rig against another (the paper's Table I) and marks the current pose;
* :func:`viewer_html` — meshcat's own viewer (``main.min.js`` from the installed ``meshcat``
  package, inlined: nothing is fetched from a CDN or a server) in an ``<iframe srcdoc>``, fed the
  rig's scene (:class:`p3dof.view.scene3d.RigScene`). Later frames reach it through a *channel*: an
  element of the page the iframe sits in (:func:`channel_html`), which the viewer's script polls
  once per animation frame and applies when its ``data-seq`` changes — so a slider moves the rig
  without reloading the viewer (and its camera);
* :func:`run_motion` / :func:`motion_figure` — a recording through the whole pipeline offline with
  a profile and a master gain, and the perception score (:func:`p3dof.cueing.perception.assess_report`).

meshcat's own Jupyter cell (``Visualizer.jupyter_cell``) is an iframe on its ZMQ/tornado server
(``meshcat/servers/zmqserver.py`` serves ``viewer/dist`` under ``/static/``), which needs that
server process and a browser on the kernel's machine; its ``render_static`` inlines ``main.min.js``
the same way as here but cannot be updated. See ``docs/notebooks.md``.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.exceptions import InvalidInputError, P3dofError, UnreachableError
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import LIMIT_TOLERANCE, Platform
from p3dof.model.values import IKSolution, Pose, Target
from p3dof.model.workspace import Extents, extents, ray_edge

__all__ = [
    "LegState",
    "MotionResult",
    "PoseReport",
    "WorkspacePanel",
    "WorkspaceSummary",
    "channel_html",
    "motion_figure",
    "png",
    "pose_report",
    "run_motion",
    "scene_message",
    "viewer_html",
    "workspace_summary",
]


# ------------------------------------------------------------------------------------ one pose
@dataclass(frozen=True)
class LegState:
    """How one leg meets a target (home branch).

    Attributes:
        leg: 1..3 (1 = the front motor).
        reach_ratio: ``(D² + l1² - l2²) / (2 l1 D)`` with D the distance from A_n to C_n in the leg
            plane: beyond ±1 the crank and rod cannot span it.
        motor_angle: The crank angle the leg needs [rad] (NaN when the rod cannot reach).
        problem: ``""`` (reaches), ``"rod"`` or ``"motor_limit"``.
    """

    leg: int
    reach_ratio: float
    motor_angle: float
    problem: str

    def describe(self, limit: float) -> str:
        """One line for people (degrees), ``limit`` the motor limit [rad]."""
        if self.problem == "rod":
            return (
                f"leg {self.leg}: the rod cannot reach C_{self.leg} (reach ratio {abs(self.reach_ratio):.3f} > 1: "
                f"crank l1 + rod l2 cannot span the distance)"
            )
        if self.problem == "motor_limit":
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
        return [s.describe(self.limit) for s in self.legs if s.problem]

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

    def as_dict(self) -> dict[str, Any]:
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
            legs.append(LegState(n + 1, rho, math.nan, "rod"))
        elif abs(t1[n]) > g.motor_limit + LIMIT_TOLERANCE:
            legs.append(LegState(n + 1, rho, float(t1[n]), "motor_limit"))
        else:
            legs.append(LegState(n + 1, rho, float(t1[n]), ""))
    reachable = not any(s.problem for s in legs)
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


class WorkspacePanel:
    """The workspace panel, drawn off-screen (Agg) once per geometry and re-marked per pose.

    Left, the edge of the reachable roll/pitch region at each heave, the reference's (Table I)
    dashed in grey; right, the reachable heave under pure roll and pitch, the reference's as grey
    lines. The pose is a red cross on both (roll/pitch; roll/heave). A pose change redraws only the
    crosses over the saved figure, a geometry change only this rig's curves, title and legends over
    the saved rest (matplotlib's blitting; the whole figure when the axis limits, kept on a coarse
    grid, change).

    Args:
        reference: The rig to compare with (None: none).
        dpi: Resolution of :meth:`png`.
    """

    def __init__(self, reference: WorkspaceSummary | None = None, dpi: int = 72) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.reference = reference
        self.figure = Figure(figsize=(11.5, 4.2), dpi=dpi)
        self.canvas: Any = FigureCanvasAgg(self.figure)
        self.figure.subplots_adjust(left=0.06, right=0.99, bottom=0.12, top=0.92, wspace=0.18)
        self.ax1, self.ax2 = self.figure.subplots(1, 2)
        self._marks: list[Any] = []
        self._background: Any = None
        self._static: Any = None
        self._limits: tuple[float, float, float] | None = None
        self.current: WorkspaceSummary | None = None

    def _build(self, current: WorkspaceSummary) -> None:
        ax1, ax2, ref = self.ax1, self.ax2, self.reference
        colors = ("tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:cyan")
        if ref is not None:
            for i, (r, p) in enumerate(ref.edges):
                ax1.plot(
                    np.degrees(r), np.degrees(p), color="0.55", ls="--", lw=0.9, label="Table I" if i == 0 else None
                )
        self._edges = [
            ax1.plot([], [], color=colors[i % 5], lw=1.5, label=f"heave {h * 1e3:+.0f} mm")[0]
            for i, h in enumerate(current.heaves)
        ]
        ax1.axhline(0, color="0.8", lw=0.6)
        ax1.axvline(0, color="0.8", lw=0.6)
        ax1.set_xlabel("roll [deg]  (+ right side down)")
        ax1.set_ylabel("pitch [deg]  (+ nose down)")
        ax1.set_aspect("equal", adjustable="box")
        ax1.grid(alpha=0.3)
        self._legends = [ax1.legend(fontsize=7, loc="upper right")]
        self._title = ax1.set_title(" ", fontsize=10)
        self._fills = []
        for axis, color, rdata, ls in (
            ("roll", "tab:red", ref.roll if ref else None, "--"),
            ("pitch", "tab:brown", ref.pitch if ref else None, ":"),
        ):
            t = np.degrees(current.roll[0])
            self._fills.append(ax2.fill_between(t, 0 * t, 0 * t, color=color, alpha=0.25, label=f"pure {axis}"))
            if rdata is not None:
                rt, rlo, rhi = rdata
                ax2.plot(np.degrees(rt), rlo * 1e3, color="0.45", lw=0.8, ls=ls)
                ax2.plot(np.degrees(rt), rhi * 1e3, color="0.45", lw=0.8, ls=ls, label=f"Table I, {axis}")
        ax2.set_xlabel("tilt [deg]  (roll: + right side down; pitch: + nose down)")
        ax2.set_ylabel("reachable heave [mm]")
        ax2.set_title("heave range under pure roll / pitch (cross: the pose, at its roll)", fontsize=10)
        ax2.grid(alpha=0.3)
        self._legends.append(ax2.legend(fontsize=7, loc="lower center", ncol=2))
        # what a geometry changes is drawn over a saved background of the rest (axes, ticks, grid,
        # Table I): text is most of a render, and the ticks only change with the axis limits
        for a in (*self._edges, *self._fills, *self._legends, self._title):
            a.set_animated(True)
        self._marks = [
            ax1.plot([np.nan], [np.nan], "r+", ms=14, mew=2, animated=True)[0],
            ax2.plot([np.nan], [np.nan], "r+", ms=14, mew=2, animated=True)[0],
        ]

    def draw(self, current: WorkspaceSummary) -> None:
        """Redraw the figure for the rig ``current`` (the artists are made once, then their data
        change: a geometry change costs one render, not a new figure)."""
        if not self._marks:
            self._build(current)
        ref = self.reference
        for line, (r, p) in zip(self._edges, current.edges):
            line.set_data(np.degrees(r), np.degrees(p))
        for fill, (t, lo, hi) in zip(self._fills, (current.roll, current.pitch)):
            fill.set_data(np.degrees(t), lo * 1e3, hi * 1e3)
        both = [current] + ([ref] if ref is not None else [])
        m = max(float(np.nanmax(np.abs(np.degrees(e)))) for w in both for rp in w.edges for e in rp)
        # limits on a coarse grid: the tick labels repeat from one geometry to the next, and
        # matplotlib's text-layout cache saves most of a render
        m = 5.0 * math.ceil(1.05 * max(m, 1.0) / 5.0)
        ys = np.concatenate([np.r_[w.roll[1], w.roll[2], w.pitch[1], w.pitch[2]] for w in both]) * 1e3
        y0, y1 = (float(np.nanmin(ys)), float(np.nanmax(ys))) if np.isfinite(ys).any() else (-1.0, 1.0)
        limits = (m, 20.0 * math.floor(y0 / 20.0 - 0.25), 20.0 * math.ceil(y1 / 20.0 + 0.25))
        if limits != self._limits:  # new ticks: render the background again
            self.ax1.set_xlim(-m, m)
            self.ax1.set_ylim(-m, m)
            self.ax2.set_ylim(limits[1], limits[2])
            self.ax2.set_xlim(-25.0, 25.0)
            self.canvas.draw()
            self._static = self.canvas.copy_from_bbox(self.figure.bbox)
            self._limits = limits
        self._title.set_text(f"reachable tilt (motors ±{math.degrees(current.geometry.motor_limit):.1f} deg)")
        self.canvas.restore_region(self._static)
        for a in (*self._edges, self._title, self._legends[0]):
            self.ax1.draw_artist(a)
        for a in (*self._fills, self._legends[1]):
            self.ax2.draw_artist(a)
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)
        self.current = current

    def png(self, pose: Target | None = None) -> bytes:
        """The figure with ``pose`` marked, as PNG bytes.

        Raises:
            P3dofError: :meth:`draw` was not called yet.
        """
        from PIL import Image

        if self._background is None:
            raise P3dofError("WorkspacePanel.png before draw")
        self.canvas.restore_region(self._background)
        if pose is not None:
            self._marks[0].set_data([math.degrees(pose.roll)], [math.degrees(pose.pitch)])
            self._marks[1].set_data([math.degrees(pose.roll)], [pose.heave * 1e3])
            self.ax1.draw_artist(self._marks[0])
            self.ax2.draw_artist(self._marks[1])
        w, h = self.canvas.get_width_height()
        buf = io.BytesIO()
        Image.frombuffer("RGBA", (w, h), self.canvas.buffer_rgba(), "raw", "RGBA", 0, 1).save(
            buf, format="png", compress_level=1
        )
        return buf.getvalue()


def png(fig: Any, dpi: int = 80) -> bytes:
    """A figure as PNG bytes (Agg, off-screen)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


# ------------------------------------------------------------------------------ the 3-D viewer
_VIEWER_SCRIPT = """
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var state = {viewer: viewer, frames: 0, seq: null, geometry: null, channel: %(channel)s, error: null};
window.p3dofExplorer = state;
function bytes(b64) {
  var s = atob(b64), u = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
  return u;
}
function setup(msg) {
  msg.setup.forEach(function (c) { viewer.handle_command_bytearray(bytes(c)); });
  state.geometry = msg.seq;
}
function frame(msg) {
  msg.frame.forEach(function (pm) {
    viewer.handle_command({type: "set_transform", path: pm[0], matrix: new Float32Array(pm[1])});
  });
  state.seq = msg.seq;
  state.frames += 1;
}
var initial = %(initial)s;
setup({seq: initial.geometry, setup: initial.setup});
frame(initial);
function poll() {
  try {
    var doc = window.parent.document;
    var el = doc.getElementById(state.channel);
    if (el && el.getAttribute("data-seq") !== String(state.seq)) {
      var msg = JSON.parse(el.textContent);
      if (msg.geometry !== state.geometry) {
        var s = doc.getElementById(state.channel + "-setup");
        var sm = s ? JSON.parse(s.textContent) : null;
        if (sm && sm.seq === msg.geometry) setup(sm);
      }
      if (msg.geometry === state.geometry) frame(msg);  // else: its scene has not arrived yet
    }
  } catch (e) { state.error = String(e); }
  window.requestAnimationFrame(poll);
}
window.requestAnimationFrame(poll);
"""


def _meshcat_js() -> str:
    from p3dof.view.server import _meshcat_js as path

    p = path()
    try:
        return p.read_text(encoding="utf-8")
    except OSError:
        raise P3dofError(f"meshcat's viewer script is missing ({p}): reinstall meshcat") from None


def scene_message(seq: int, frame: list[list[Any]], setup: list[bytes] | None = None) -> dict[str, Any]:
    """What the channel carries: a sequence number, the per-visual transforms and, after the geometry
    changed, the msgpack-packed meshcat commands that rebuild the scene (base64)."""
    msg: dict[str, Any] = {"seq": seq, "frame": frame}
    if setup is not None:
        msg["setup"] = [base64.b64encode(c).decode("ascii") for c in setup]
    return msg


def viewer_html(initial: dict[str, Any], channel: str, height: int = 420) -> str:
    """meshcat's viewer in an ``<iframe srcdoc>`` (its script inlined from the installed package).

    It shows ``initial`` (a frame :func:`scene_message` with ``geometry``, its scene's sequence
    number, and that scene's ``setup``), then follows the page around it: the element with id
    ``channel`` holds the latest frame (``seq``, ``geometry``, ``frame``), the one with id
    ``channel + "-setup"`` the latest scene (``seq``, ``setup``); see :func:`channel_html`. A frame
    whose scene has not arrived yet waits for it. ``window.p3dofExplorer`` in the iframe holds the
    viewer and its counters (``frames``, ``seq``, ``geometry``, ``error``)."""
    script = _VIEWER_SCRIPT % {"channel": json.dumps(channel), "initial": json.dumps(initial)}
    doc = (
        "<!DOCTYPE html><html><head><meta charset=utf-8><title>p3dof rig</title>"
        "<style>body{margin:0} #meshcat-pane{width:100vw;height:100vh;overflow:hidden}</style></head>"
        '<body><div id="meshcat-pane"></div><script>'
        + _meshcat_js().replace("</script", "<\\/script")
        + "</script><script>"
        + script
        + "</script></body></html>"
    )
    return (
        f'<iframe class="p3dof-rig-viewer" data-channel="{html.escape(channel)}" srcdoc="{html.escape(doc)}" '
        f'style="width:100%;height:{int(height)}px;border:1px solid #ddd"></iframe>'
    )


def channel_html(channel: str, message: dict[str, Any]) -> str:
    """The channel element: hidden, its text the JSON message, its ``data-seq`` the message's."""
    return (
        f'<div id="{html.escape(channel)}" data-seq="{int(message["seq"])}" style="display:none">'
        f"{html.escape(json.dumps(message))}</div>"
    )


# ------------------------------------------------------------------------------------- motion
@dataclass
class MotionResult:
    """A recording run offline through the pipeline.

    Attributes:
        source: The recording's URL; profile: the profile's name; gain: the master gain.
        report: The :class:`~p3dof.runtime.pipeline.RunReport`.
        quality: The :class:`~p3dof.cueing.perception.CueingQuality` (its ``score`` is the perception score).
        geometry: The rig.
        seconds: Wall time of the run and the assessment [s].
    """

    source: str
    profile: str
    gain: float
    report: Any
    quality: Any
    geometry: PlatformGeometry
    seconds: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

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


_RECORDINGS: dict[str, list[Any]] = {}


def _samples(url: str) -> list[Any]:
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
    from p3dof.cueing.perception import assess_report
    from p3dof.cueing.washout import load_profile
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


def motion_figure(res: MotionResult) -> Any:
    """Cue and motors over time, four panels: heave, then roll and pitch, after the soft limit (the
    cue before it in grey), the commanded motor angles with the limit, and the perceived
    longitudinal and lateral specific force in the car and on the seat (what the score compares).
    A matplotlib ``Figure`` (not registered with pyplot)."""
    from matplotlib.figure import Figure

    rep = res.report
    t = rep.t
    fig = Figure(figsize=(10.5, 8.5), dpi=80, layout="constrained")
    ax = fig.subplots(4, 1, sharex=True)
    ax[0].plot(t, rep.raw_target[:, 0] * 1e3, color="0.6", lw=0.7, label="cueing (before the soft limit)")
    ax[0].plot(t, rep.target[:, 0] * 1e3, color="tab:purple", lw=1.0, label="heave")
    ax[0].set_ylabel("heave [mm]")
    ax[0].set_title(
        f"{res.source} — profile {res.profile}, master gain {res.gain:.2f}: perception score {res.quality.score:+.3f}",
        fontsize=10,
    )
    for col, name, c in ((1, "roll (+ right side down)", "tab:red"), (2, "pitch (+ nose down)", "tab:brown")):
        ax[1].plot(t, np.degrees(rep.raw_target[:, col]), color="0.6", lw=0.7)
        ax[1].plot(t, np.degrees(rep.target[:, col]), color=c, lw=1.0, label=name)
    ax[1].set_ylabel("tilt [deg]")
    lim = math.degrees(res.geometry.motor_limit)
    for n, c in enumerate(("tab:blue", "tab:orange", "tab:green")):
        ax[2].plot(t, np.degrees(rep.commanded[:, n]), color=c, lw=0.9, label=f"motor {n + 1}")
    for sign in (-1, 1):
        ax[2].axhline(sign * lim, color="k", lw=0.7, ls="--")
    ax[2].set_ylabel("motor angle [deg]")
    car, seat = res.quality.extra["car"], res.quality.extra["seat"]
    for ch, c in (("longitudinal", "tab:blue"), ("lateral", "tab:red")):
        ax[3].plot(t, car[ch], color=c, lw=0.6, alpha=0.5, label=f"{ch}: car (perceived)")
        ax[3].plot(t, seat[ch], color=c, lw=1.1, label=f"{ch}: seat (perceived)")
    ax[3].set_ylabel("specific force [m/s²]")
    ax[3].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=4, loc="upper right")
    return fig
