"""The rig explorer's widgets (``notebooks/rig_explorer.ipynb``): sliders, the 3-D rig, the workspace.

:class:`RigExplorer` puts a rig's geometry (R, r, l1, l2, the motor limit) and a pose (heave, roll,
pitch) on ipywidgets sliders. Every change regenerates what depends on it — the URDF and its
meshcat scene for a new geometry (:class:`p3dof.view.scene3d.RigScene`), the workspace panel
(against the paper's Table I), and for every change the closed-form IK of the pose, drawn in 3-D
with the target as a transparent ghost plate, with the motor and knee angles, the parasitic x, y, yaw
and, for an unreachable pose, which leg fails and why. Each update says how long it took.
:class:`MotionExplorer` runs a recording through the pipeline with a profile and a master gain.

All the computing is in :mod:`p3dof.view.explorer`, the drawing in :mod:`p3dof.view.explorer_pages`;
this module only wires widgets to them. The widgets work without a browser (a kernel can set a
slider and read the numbers back: the tests do).
"""

from __future__ import annotations

import html
import math
import time
import uuid
from pathlib import Path
from typing import Any

from p3dof.exceptions import GeometryError, InvalidInputError, P3dofError
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.model.values import IKSolution, Target
from p3dof.view.explorer import MotionResult, WorkspaceSummary, pose_report, run_motion, workspace_summary
from p3dof.view.explorer_pages import WorkspacePanel, motion_figure, png, scene_message, viewer_html
from p3dof.view.scene3d import RigScene

__all__ = ["GEOMETRY_SLIDERS", "POSE_SLIDERS", "MotionExplorer", "RigExplorer"]

GEOMETRY_SLIDERS: dict[str, tuple[str, float, float, float]] = {
    # name: (label, min, max, step) in mm / deg
    "R": ("R [mm]", 120.0, 500.0, 0.01),
    "r": ("r [mm]", 80.0, 450.0, 0.01),
    "l1": ("l1 [mm]", 30.0, 200.0, 0.01),
    "l2": ("l2 [mm]", 80.0, 500.0, 0.01),
    "motor_limit": ("motor limit [deg]", 5.0, 90.0, 0.1),
}
"""The geometry sliders (human units; the geometry validates itself, see :class:`PlatformGeometry`).
The steps are the rig file's resolution (0.01 mm): the browser's slider snaps a value to its step and
sends the snapped value back, so a coarser step would move Table I's 281.33 mm on its own."""

POSE_SLIDERS: dict[str, tuple[str, float, float, float]] = {
    "heave": ("heave [mm]", -100.0, 100.0, 0.5),
    "roll": ("roll [deg]", -35.0, 35.0, 0.25),
    "pitch": ("pitch [deg]", -35.0, 35.0, 0.25),
}
"""The pose sliders (heave [mm], roll + right side down, pitch + nose down [deg])."""

_REFERENCE: dict[PlatformGeometry, WorkspaceSummary] = {}


def _widgets() -> Any:
    try:
        import ipywidgets
    except ImportError as e:  # pragma: no cover - ipywidgets is in the notebooks extra
        raise ImportError("the rig explorer needs ipywidgets: pip install 'p3dof[notebooks]'") from e
    return ipywidgets


def _pre(lines: list[str], color: str = "") -> str:
    style = f' style="color:{color}"' if color else ""
    return f"<pre{style}>" + html.escape("\n".join(lines)) + "</pre>"


def _human(g: PlatformGeometry) -> dict[str, float]:
    return {
        "R": g.R * 1e3,
        "r": g.r * 1e3,
        "l1": g.l1 * 1e3,
        "l2": g.l2 * 1e3,
        "motor_limit": math.degrees(g.motor_limit),
    }


class RigExplorer:
    """Geometry and pose on sliders, the rig in 3-D, its numbers and its workspace.

    Args:
        geometry: The starting geometry (default the paper's Table I), within the sliders' ranges
            (:data:`GEOMETRY_SLIDERS`; :class:`p3dof.InvalidInputError` otherwise).
        height: Height of the 3-D view [px].
        viewer: False leaves the 3-D view out (its frames are still computed and sent): for
            timing or scripting an explorer that is not shown, without meshcat's 0.9 MB page.

    Attributes:
        sliders: The geometry and pose sliders by name (``R``, ``r``, ``l1``, ``l2``,
            ``motor_limit``, ``heave``, ``roll``, ``pitch``; mm and degrees).
        geometry, platform: The rig shown (the last valid geometry).
        report: The :class:`~p3dof.view.explorer.PoseReport` of the pose shown.
        workspace: The :class:`~p3dof.view.explorer.WorkspaceSummary` of the rig shown;
            ``reference``: Table I's.
        numbers, workspace_text, figure, status: The output widgets (HTML, HTML, PNG image, HTML).
        viewer: The 3-D view (an HTML widget holding meshcat's viewer, empty with ``viewer=False``); ``channel``,
            ``channel_setup``: the hidden widgets that carry its frames and scene.
        timings: The last update's parts [ms] (``ik``, ``scene``, ``workspace``, ``figure``,
            ``total``).
        widget: The whole explorer (display it, or the explorer itself, as a cell's last line).
    """

    def __init__(self, geometry: PlatformGeometry | None = None, height: int = 420, viewer: bool = True) -> None:
        W = _widgets()
        self._W = W
        self.geometry = geometry or TABLE_I
        self.platform = Platform(self.geometry)
        self.sliders: dict[str, Any] = {}
        start = {**_human(self.geometry), "heave": 0.0, "roll": 0.0, "pitch": 0.0}
        for name, (label, lo, hi, _step) in GEOMETRY_SLIDERS.items():
            if not lo <= start[name] <= hi:  # a slider would clip it without a word
                raise InvalidInputError(f"geometry.{name}", start[name], f"{label} must be in [{lo:g}, {hi:g}] here")
        style = {"description_width": "120px"}
        layout = W.Layout(width="360px")
        for name, (label, lo, hi, step) in {**GEOMETRY_SLIDERS, **POSE_SLIDERS}.items():
            self.sliders[name] = W.FloatSlider(
                value=start[name], min=lo, max=hi, step=step, description=label, readout_format=".2f",
                continuous_update=True, style=style, layout=layout,
            )  # fmt: skip
        for name in GEOMETRY_SLIDERS:
            self.sliders[name].observe(lambda _change: self.update(geometry_changed=True), names="value")
        for name in POSE_SLIDERS:
            self.sliders[name].observe(lambda _change: self.update(), names="value")
        self.numbers = W.HTML()
        self.workspace_text = W.HTML()
        self.figure = W.Image(format="png", layout=W.Layout(width="840px"))
        self.status = W.HTML()
        self.save_path = W.Text(value="my_rig.toml", description="rig file", style=style, layout=layout)
        self.save_button = W.Button(description="save as rig file", icon="save")
        self.save_button.on_click(lambda _b: self.save())
        self.saved = W.HTML()
        self.channel_id = f"p3dof-explorer-{uuid.uuid4().hex[:12]}"
        self.channel = W.HTML(layout=W.Layout(display="none"))
        self.channel_setup = W.HTML(layout=W.Layout(display="none"))
        self.timings: dict[str, float] = {}
        self._frame_seq = 0
        self._geometry_seq = 0
        self._previous: IKSolution | None = None
        self.reference = self._reference()
        self.scene = RigScene(self.platform)
        self.workspace = self.reference if self.geometry == TABLE_I else workspace_summary(self.platform)
        self.panel = WorkspacePanel(self.reference)
        self.panel.draw(self.workspace)
        self.report = pose_report(self.platform, Target())
        setup = scene_message(0, [], self.scene.setup_commands())
        frame = self._frame_message()
        self.channel_setup.value = self._channel_html(setup, "-setup")
        self.channel.value = self._channel_html(frame, "")
        self.viewer = W.HTML(viewer_html({**frame, "setup": setup["setup"]}, self.channel_id, height) if viewer else "")
        self.update()
        controls = W.VBox(
            [
                W.HTML("<b>geometry</b>"),
                *(self.sliders[n] for n in GEOMETRY_SLIDERS),
                W.HTML("<b>pose</b>"),
                *(self.sliders[n] for n in POSE_SLIDERS),
                W.HBox([self.save_path, self.save_button]),
                self.saved,
            ]
        )
        right = W.VBox(
            [self.viewer, self.channel, self.channel_setup], layout=W.Layout(flex="1 1 auto", min_width="420px")
        )
        self.widget = W.VBox(
            [
                W.HBox([controls, right]),
                self.status,
                W.HBox([self.numbers, self.workspace_text]),
                self.figure,
            ]
        )

    # ----------------------------------------------------------------------------- reading
    def _reference(self) -> WorkspaceSummary:
        if TABLE_I not in _REFERENCE:
            _REFERENCE[TABLE_I] = workspace_summary(Platform(TABLE_I))
        return _REFERENCE[TABLE_I]

    def slider_geometry(self) -> PlatformGeometry:
        """The geometry the sliders set (SI).

        Raises:
            GeometryError: The sliders describe a linkage that cannot assemble (for instance a rod
                shorter than ``|R - l1 - r|``).
        """
        # to 1e-6 mm / deg: a browser's slider may send its snapped value back with float noise
        s = {n: round(float(self.sliders[n].value), 6) for n in GEOMETRY_SLIDERS}
        return PlatformGeometry(
            R=s["R"] / 1e3,
            r=s["r"] / 1e3,
            l1=s["l1"] / 1e3,
            l2=s["l2"] / 1e3,
            motor_limit=math.radians(s["motor_limit"]),
        )

    def slider_target(self) -> Target:
        """The pose the sliders set (SI: m, rad)."""
        s = {n: round(float(self.sliders[n].value), 6) for n in POSE_SLIDERS}
        return Target(s["heave"] / 1e3, math.radians(s["roll"]), math.radians(s["pitch"]))

    # ------------------------------------------------------------------------------ update
    def _channel_html(self, message: dict[str, Any], suffix: str) -> str:
        from p3dof.view.explorer_pages import channel_html

        return channel_html(self.channel_id + suffix, message)

    def _frame_message(self) -> dict[str, Any]:
        frame = self.scene.transforms(self.report.solution.motor_angles, ghost_pose=self.report.ghost)
        msg = scene_message(self._frame_seq, frame)
        msg["geometry"] = self._geometry_seq
        return msg

    def update(self, geometry_changed: bool = False) -> None:
        """Recompute and redraw after a slider moved (called by the sliders; call it after setting
        several sliders with ``hold_sync`` or to redraw). A geometry that cannot assemble is said in
        the status line and the last valid one stays."""
        t0 = time.perf_counter()
        tm: dict[str, float] = {}
        if geometry_changed:
            try:
                g = self.slider_geometry()
            except GeometryError as e:
                self.status.value = _pre([f"geometry not changed: {e}"], "#b00")
                return
            if g != self.geometry:
                t = time.perf_counter()
                self.geometry, self.platform = g, Platform(g)
                self.scene = RigScene(self.platform)  # the URDF regenerated for this geometry
                self._geometry_seq += 1
                self._previous = None
                setup = scene_message(self._geometry_seq, [], self.scene.setup_commands())
                self.channel_setup.value = self._channel_html(setup, "-setup")
                tm["scene_setup"] = (time.perf_counter() - t) * 1e3
                t = time.perf_counter()
                self.workspace = workspace_summary(self.platform)
                tm["workspace"] = (time.perf_counter() - t) * 1e3
                t = time.perf_counter()
                self.panel.draw(self.workspace)
                tm["figure_redraw"] = (time.perf_counter() - t) * 1e3
                self.workspace_text.value = _pre(
                    ["pure-axis reach from home (this rig vs Table I):", *self.workspace.lines(self.reference)]
                )
        elif not self.workspace_text.value:
            self.workspace_text.value = _pre(
                ["pure-axis reach from home (this rig vs Table I):", *self.workspace.lines(self.reference)]
            )
        t = time.perf_counter()
        try:
            self.report = pose_report(self.platform, self.slider_target(), self._previous)
        except P3dofError as e:  # never for a valid geometry; said, not raised into the widget
            self.status.value = _pre([f"pose not solved: {e}"], "#b00")
            return
        self._previous = self.report.solution if self.report.reachable else None
        tm["ik"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        self._frame_seq += 1
        self.channel.value = self._channel_html(self._frame_message(), "")
        tm["scene"] = (time.perf_counter() - t) * 1e3
        self.numbers.value = _pre(self.report.lines(), "" if self.report.reachable else "#b00")
        t = time.perf_counter()
        self.figure.value = self.panel.png(self.report.target)
        tm["figure"] = (time.perf_counter() - t) * 1e3
        tm["total"] = (time.perf_counter() - t0) * 1e3
        self.timings = tm
        parts = ", ".join(f"{k} {v:.1f}" for k, v in tm.items() if k != "total")
        self.status.value = _pre([f"update {tm['total']:.0f} ms ({parts} ms)"], "#555")

    # ---------------------------------------------------------------------------- save
    def save(self, path: str | Path | None = None, name: str = "rig explorer") -> Path | None:
        """Write the geometry as a rig file (the commented template, :func:`p3dof.sizing.design.rig_text`)
        to ``path`` (default the file box) and check it loads; the outcome is said under the button.
        Returns the path, or None if it could not be written."""
        from p3dof.model.rig import Rig, RigError
        from p3dof.sizing.design import rig_text

        p = Path(path if path is not None else self.save_path.value).expanduser()
        try:
            if not str(p) or p.is_dir():
                raise OSError(f"{p} is a directory, not a file name")
            p.write_text(rig_text(self.geometry, name, "written by p3dof's rig explorer"))
            rig = Rig.load(p)
        except (OSError, RigError) as e:
            self.saved.value = _pre([f"not saved: {e}"], "#b00")
            return None
        self.saved.value = _pre([f"saved {p} ({rig.describe()[1]})"])
        return p

    def state(self) -> dict[str, Any]:
        """The explorer's numbers as plain data (SI): geometry, the pose report, the pure-axis
        ranges, the last timings."""
        return {
            "geometry": self.geometry.as_dict(),
            "report": self.report.as_dict(),
            "extents": self.workspace.extents.as_human(),
            "timings_ms": dict(self.timings),
            "frame_seq": self._frame_seq,
            "geometry_seq": self._geometry_seq,
        }

    def _repr_mimebundle_(self, **kwargs: Any) -> Any:
        return self.widget._repr_mimebundle_(**kwargs)


class MotionExplorer:
    """A recording, a profile and a master gain, run through the pipeline: cue, motors and score.

    Args:
        rig: The explorer whose geometry to use (default Table I).
        source: ``"sample"`` (the bundled 50 s session) or a recording's path.
        profile: ``"default"``, ``"mpc"`` or a profile file.
        gain: The master gain.
        duration: Session time to run [s] (0: the whole recording).
        run: Run once now (the notebook shows the bundled session at once).

    Attributes:
        result: The last :class:`~p3dof.view.explorer.MotionResult` (None before the first run
            or after a failed one).
    """

    def __init__(
        self,
        rig: RigExplorer | None = None,
        source: str = "sample",
        profile: str = "default",
        gain: float = 1.0,
        duration: float = 0.0,
        run: bool = True,
    ) -> None:
        from p3dof.runtime.controls import GAIN_RANGES

        W = _widgets()
        self.rig = rig
        style = {"description_width": "120px"}
        layout = W.Layout(width="420px")
        self.source = W.Combobox(
            value=source, options=["sample"], description="recording", placeholder="sample, or a .csv/.csv.gz path",
            ensure_option=False, style=style, layout=layout,
        )  # fmt: skip
        self.profile = W.Combobox(
            value=profile, options=["default", "mpc"], description="profile", placeholder="default, mpc or a .toml",
            ensure_option=False, style=style, layout=layout,
        )  # fmt: skip
        lo, hi = GAIN_RANGES["master"]
        self.gain = W.FloatSlider(
            value=gain, min=lo, max=hi, step=0.05, description="master gain", style=style, layout=layout
        )
        self.duration = W.BoundedFloatText(
            value=duration, min=0.0, max=86400.0, step=5.0, description="duration [s]", style=style, layout=layout
        )
        self.button = W.Button(description="run", icon="play")
        self.button.on_click(lambda _b: self.run())
        self.figure = W.Image(format="png", layout=W.Layout(width="840px"))
        self.text = W.HTML()
        self.status = W.HTML(_pre(["(runs take a few seconds: press run after a change)"], "#555"))
        self.result: MotionResult | None = None
        self.widget = W.VBox(
            [
                W.HBox([W.VBox([self.source, self.profile]), W.VBox([self.gain, self.duration])]),
                W.HBox([self.button, self.status]),
                self.figure,
                self.text,
            ]
        )
        if run:
            self.run()

    def run(self) -> MotionResult | None:
        """Run with the widgets' settings and redraw; a bad recording, profile or gain is said in
        the status line (the last figure stays)."""
        geometry = self.rig.geometry if self.rig is not None else TABLE_I
        dur = float(self.duration.value)
        self.status.value = _pre(["running ..."], "#555")
        try:
            res = run_motion(
                str(self.source.value).strip() or "sample",
                str(self.profile.value).strip() or "default",
                float(self.gain.value),
                geometry,
                dur if dur > 0 else None,
            )
        except (P3dofError, OSError) as e:
            self.status.value = _pre([f"not run: {e}"], "#b00")
            self.result = None
            return None
        t = time.perf_counter()
        self.figure.value = png(motion_figure(res))
        fig_ms = (time.perf_counter() - t) * 1e3
        self.text.value = _pre(res.lines())
        self.result = res
        self.status.value = _pre(
            [f"score {res.quality.score:+.3f}; run and assessment {res.seconds:.1f} s, figure {fig_ms:.0f} ms"], "#555"
        )
        return res

    def _repr_mimebundle_(self, **kwargs: Any) -> Any:
        return self.widget._repr_mimebundle_(**kwargs)
