"""What the rig explorer shows: the workspace panel, the 3-D viewer page, the motion figure.

:mod:`p3dof.view.explorer` computes the figures; this module draws them (off-screen, Agg) and
builds the viewer's HTML, for :mod:`p3dof.view.jupyter`'s widgets:

* :class:`WorkspacePanel` — a :class:`~p3dof.view.explorer.WorkspaceSummary` drawn against another
  rig's (the paper's Table I), the current pose marked;
* :func:`viewer_html` — meshcat's own viewer (``main.min.js`` from the installed ``meshcat``
  package, inlined: nothing is fetched from a CDN or a server) in an ``<iframe srcdoc>``, fed the
  rig's scene (:class:`p3dof.view.scene3d.RigScene`). Later frames reach it through a *channel*: an
  element of the page the iframe sits in (:func:`channel_html`), which the viewer's script polls
  once per animation frame and applies when its ``data-seq`` changes — so a slider moves the rig
  without reloading the viewer (and its camera);
* :func:`motion_figure` — a :class:`~p3dof.view.explorer.MotionResult` over time.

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
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from p3dof.exceptions import P3dofError
from p3dof.model.values import Target
from p3dof.view.assets import meshcat_js_text
from p3dof.view.explorer import MotionResult, WorkspaceSummary

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Frame", "WorkspacePanel", "channel_html", "motion_figure", "png", "scene_message", "viewer_html"]

Frame = list[list[object]]
"""Per visual of the scene, ``[path, matrix]``: its meshcat path and its 4x4 transform, column-major (16 floats)."""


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
        self.canvas: Any = FigureCanvasAgg(self.figure)  # matplotlib's Agg calls are untyped
        self.figure.subplots_adjust(left=0.06, right=0.99, bottom=0.12, top=0.92, wspace=0.18)
        self.ax1, self.ax2 = self.figure.subplots(1, 2)
        self._marks: list[Any] = []  # Line2D
        self._background: object = None
        self._static: object = None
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


def png(fig: Figure, dpi: int = 80) -> bytes:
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


def scene_message(seq: int, frame: Frame, setup: list[bytes] | None = None) -> dict[str, object]:
    """What the channel carries: a sequence number, the per-visual transforms and, after the geometry
    changed, the msgpack-packed meshcat commands that rebuild the scene (base64)."""
    msg: dict[str, object] = {"seq": seq, "frame": frame}
    if setup is not None:
        msg["setup"] = [base64.b64encode(c).decode("ascii") for c in setup]
    return msg


def viewer_html(initial: dict[str, object], channel: str, height: int = 420) -> str:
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
        + meshcat_js_text().replace("</script", "<\\/script")
        + "</script><script>"
        + script
        + "</script></body></html>"
    )
    return (
        f'<iframe class="p3dof-rig-viewer" data-channel="{html.escape(channel)}" srcdoc="{html.escape(doc)}" '
        f'style="width:100%;height:{int(height)}px;border:1px solid #ddd"></iframe>'
    )


def channel_html(channel: str, message: dict[str, object]) -> str:
    """The channel element: hidden, its text the JSON message, its ``data-seq`` the message's."""
    return (
        f'<div id="{html.escape(channel)}" data-seq="{int(cast(int, message["seq"]))}" style="display:none">'
        f"{html.escape(json.dumps(message))}</div>"
    )


# ------------------------------------------------------------------------------------- motion


def motion_figure(res: MotionResult) -> Figure:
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
