"""Replays: a recorded run in the live view (``p3dof view DIR``) and a self-contained
``replay.html`` (``demo --out`` / ``run --out``).

``replay.html`` is one file that works offline: meshcat's viewer script (from the installed
``meshcat`` package) inlined, the rig's URDF visuals and a meshcat animation of the session (the rig
at the actual motor angles, the target plate as a green ghost) as base64 msgpack commands. The
viewer's own controls (Open Controls -> Animations) play, pause and scrub the timeline.
"""

from __future__ import annotations

import base64
import csv
import gzip
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from p3dof.exceptions import InvalidInputError
from p3dof.model.kinematics import Platform
from p3dof.model.limits import MotorLimits
from p3dof.model.values import Target
from p3dof.view.scene3d import RigScene

if TYPE_CHECKING:
    from p3dof.model.rig import Rig
    from p3dof.runtime.report import RunReport

__all__ = [
    "CUE_COLUMNS",
    "RunReplay",
    "read_cue_csv",
    "read_motors_csv",
    "read_run_json",
    "write_replay_html",
    "write_run_record",
]

CUE_COLUMNS = (
    "t_s",
    "ax_mps2",
    "ay_mps2",
    "az_mps2",
    "wx_radps",
    "wy_radps",
    "wz_radps",
    "raw_target_heave_m",
    "raw_target_roll_rad",
    "raw_target_pitch_rad",
)
"""Columns of ``cue.csv``, written beside ``motors.csv`` by ``run --out`` / ``demo --out``: per control
tick, the telemetry sample in use (car acceleration without gravity [m/s^2], rates [rad/s]) and the
cue before the soft limit (SI). A replay fills the acceleration and raw-cue panels from it."""


def write_run_record(
    out: str | Path, report: RunReport, rig: Rig, platform: Platform, info: dict[str, object]
) -> list[Path]:
    """What a replay needs beside ``motors.csv``: ``cue.csv`` (:data:`CUE_COLUMNS`), ``run.json`` (the
    geometry the run used, SI, the rig file, source, solver, rate: authoritative even when command-line
    flags overrode the rig file; the latency from a datagram to its frame) and ``rig.toml`` (a copy of the rig file, when there was one)."""
    import json

    out = Path(out)
    files: list[Path] = []
    if len(report.t):
        path = out / "cue.csv"
        data = np.column_stack([report.t, report.telemetry, report.raw_target])
        try:
            with open(path, "w", newline="") as f:
                f.write(",".join(CUE_COLUMNS) + "\n")
                for row in data:
                    f.write(",".join(repr(float(v)) for v in row) + "\n")
        except OSError as e:
            raise InvalidInputError("run record", str(path), f"cannot write it: {e.strerror or e}") from None
        files.append(path)
    g = platform.geometry
    record = {
        "p3dof_run": 1,
        "geometry_m_rad": {"R": g.R, "r": g.r, "l1": g.l1, "l2": g.l2, "motor_limit": g.motor_limit},
        "rig_file": str(rig.path) if rig.path is not None else None,
        "rig_name": rig.name,
        **{k: v for k, v in info.items() if isinstance(v, (str, int, float, bool)) or v is None},
        "datagram_latency": report.summary.datagram_latency,  # None for a replay or shared memory
    }
    try:
        (out / "run.json").write_text(json.dumps(record, indent=2) + "\n")
        files.append(out / "run.json")
        if rig.path is not None and Path(rig.path).is_file():
            from p3dof.files import read_text_capped

            (out / "rig.toml").write_text(read_text_capped(rig.path))
            files.append(out / "rig.toml")
    except OSError as e:
        raise InvalidInputError("run record", str(out), f"cannot write it: {e.strerror or e}") from None
    return files


def read_run_json(directory: str | Path) -> dict[str, Any] | None:
    """``run.json`` of a run directory (None if there is none; :class:`InvalidInputError` if broken)."""
    import json

    p = Path(directory)
    p = p / "run.json" if p.is_dir() else p.parent / "run.json"
    if not p.is_file():
        return None
    from p3dof.files import read_text_capped
    from p3dof.model.values import as_finite_number

    try:
        d = json.loads(read_text_capped(p))
    except (OSError, ValueError) as e:
        raise InvalidInputError("recording", str(p), f"not a p3dof run.json: {e}") from None
    g = d.get("geometry_m_rad") if isinstance(d, dict) else None
    if not isinstance(g, dict):
        raise InvalidInputError("recording", str(p), "not a p3dof run.json (no geometry_m_rad table)")
    for k in ("R", "r", "l1", "l2", "motor_limit"):
        if as_finite_number(g.get(k)) is None:
            raise InvalidInputError("recording", str(p), f"geometry_m_rad.{k}: must be a number, got {g.get(k)!r}")
    out: dict[str, Any] = d
    return out


def read_cue_csv(directory: str | Path, t: np.ndarray) -> np.ndarray | None:
    """``cue.csv`` of a run directory aligned to the ``motors.csv`` times ``t`` (N, 9: ax, ay, az, wx,
    wy, wz, raw heave, roll, pitch), or None when there is none (an older run)."""
    p = Path(directory)
    p = p / "cue.csv" if p.is_dir() else p.parent / "cue.csv"
    if not p.is_file():
        return None
    if p.stat().st_size > 1 << 30:
        raise InvalidInputError("recording", str(p), "larger than 1 GiB: not a p3dof cue.csv")
    try:
        with open(p, newline="") as f:
            rows = [r for r in csv.reader(f) if r]
    except (OSError, UnicodeDecodeError) as e:
        raise InvalidInputError("recording", str(p), f"cannot read it: {e}") from None
    if not rows or [c.strip() for c in rows[0]] != list(CUE_COLUMNS):
        raise InvalidInputError("recording", str(p), "not a p3dof cue.csv (its header differs)")
    vals = []
    for r in rows[1:]:
        try:
            v = [float(x) for x in r]
        except ValueError:
            continue
        if len(v) == len(CUE_COLUMNS) and all(abs(x) <= _PLAUSIBLE for x in v):  # NaN fails too
            vals.append(v)
    if not vals:
        return None
    a = np.array(vals)
    idx = np.clip(np.searchsorted(a[:, 0], t - 1e-9), 0, len(a) - 1)
    return np.asarray(a[idx, 1:])


_PLAUSIBLE = 1e6
"""The largest magnitude a recorded value may have (a run's angles are a radian or two, its times
hours of seconds): a row beyond it is a damaged row, counted and skipped, not drawn (1e308 would
overflow the figures' arithmetic)."""


def read_motors_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``motors.csv`` (see :data:`p3dof.runtime.report.MOTORS_COLUMNS`) as arrays.

    Raises:
        InvalidInputError: Missing, unreadable, no header of that form, or no numeric rows.
    """
    from p3dof.files import require_regular_file
    from p3dof.runtime.report import MOTORS_COLUMNS

    p = Path(path)
    if p.is_dir():
        p = p / "motors.csv"
    opener: Any = gzip.open if p.suffix == ".gz" else open
    try:
        require_regular_file(p)  # not a device or a FIFO that never ends
        with opener(p, "rt", newline="") as f:
            rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    except OSError as e:
        raise InvalidInputError("recording", str(p), f"cannot read it: {e.strerror or e}") from None
    except (UnicodeDecodeError, gzip.BadGzipFile) as e:
        raise InvalidInputError("recording", str(p), f"not a text CSV: {e}") from None
    if not rows or [c.strip() for c in rows[0]] != list(MOTORS_COLUMNS):
        raise InvalidInputError("recording", str(p), "not a p3dof motors.csv (its header differs)")
    data = []
    bad = 0
    for r in rows[1:]:
        try:
            vals = [float(x) for x in r]
        except ValueError:
            bad += 1
            continue
        if len(vals) == len(MOTORS_COLUMNS) and all(abs(v) <= _PLAUSIBLE for v in vals):  # NaN fails too
            data.append(vals)
        else:
            bad += 1
    if len(data) < 2:
        raise InvalidInputError("recording", str(p), f"has {len(data)} valid row(s): a replay needs 2 or more")
    a = np.array(data)
    if not np.all(np.diff(a[:, 0]) > 0):
        raise InvalidInputError(
            "recording", str(p), "its times (t_s) do not increase row by row: not a run's motors.csv"
        )
    return {name: a[:, i] for i, name in enumerate(MOTORS_COLUMNS)} | {"_rejected": np.array([bad])}


class _ReplayStats:
    def __init__(self, n: int, rejected: int) -> None:
        self.received = n + rejected
        self.accepted = n
        self.rejected = {"malformed": rejected} if rejected else {}

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "accepted": self.accepted, "rejected": self.rejected}


class RunReplay:
    """A recorded run played into a :class:`~p3dof.view.hub.ViewHub` on the wall clock, looking to the
    view like the pipeline that made it (same attribute names: ``limits``, ``counters``, ``source``,
    ``sink``, ...), with play / pause, speed and seek (:meth:`control`, the page's replay bar).

    What it reads from the run directory: ``motors.csv`` (always), ``cue.csv`` (the telemetry and the
    cue before the soft limit: the acceleration and raw-cue panels; runs before it existed show the
    limited cue there) and ``run.json`` (the geometry the run used: :attr:`geometry`).

    Args:
        path: The run directory (or its ``motors.csv``).
        platform: The rig's kinematics (default: ``run.json``'s geometry, else Table I).
        speed: Replay speed (1 = real time).
        loop: Start again at the end.
    """

    WINDOW_S = 20.0
    """History sent after a seek [s] (the page's plot window)."""

    def __init__(
        self, path: str | Path, platform: Platform | None = None, speed: float = 1.0, loop: bool = True
    ) -> None:
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and 0.01 <= speed <= 100):
            raise InvalidInputError("speed", speed, "must be in [0.01, 100]")
        self.cols = read_motors_csv(path)
        self.path = Path(path)
        self.run_info = read_run_json(path)
        self.geometry = None
        if self.run_info is not None:
            from p3dof.exceptions import GeometryError
            from p3dof.model.geometry import PlatformGeometry

            g = self.run_info["geometry_m_rad"]
            try:
                self.geometry = PlatformGeometry(
                    R=float(g["R"]),
                    r=float(g["r"]),
                    l1=float(g["l1"]),
                    l2=float(g["l2"]),
                    motor_limit=float(g["motor_limit"]),
                )
            except GeometryError as e:
                raise InvalidInputError("recording", str(path), f"run.json has a bad geometry: {e}") from None
        self.platform = platform or (Platform(self.geometry) if self.geometry is not None else Platform())
        self.cue = read_cue_csv(path, self.cols["t_s"])
        self.limits = MotorLimits.from_geometry(self.platform.geometry)
        self.speed = float(speed)
        self.loop = loop
        n = len(self.cols["t_s"])
        self.counters = {"ticks": 0, "rows": n}
        self.solver_name = "recorded"
        self.rate = float(1.0 / np.median(np.diff(self.cols["t_s"]))) if n > 1 else 0.0
        self.watchdog_timeout = math.inf
        self.latest = None
        self.last_valid = -math.inf
        self.source = _ReplaySource(str(self.path), _ReplayStats(n, int(self.cols["_rejected"][0])))
        self.sink = _ReplaySink()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._rows = self.rows()
        self.t0 = float(self._rows[0][0])
        self.t1 = float(self._rows[-1][0])
        self.playing = True
        self._cursor = 0  # next row to play
        self._seek_to: float | None = None

    def rows(self) -> list[tuple[float, ...]]:
        """The recording as observer rows (:data:`p3dof.runtime.report.ROW_FIELDS`)."""
        c = self.cols
        nan = math.nan
        cue = self.cue
        out = []
        for i in range(len(c["t_s"])):
            tgt = (c["target_heave_m"][i], c["target_roll_rad"][i], c["target_pitch_rad"][i])
            raw = tuple(cue[i, 6:9]) if cue is not None else tgt
            tel = tuple(cue[i, 0:6]) if cue is not None else (nan,) * 6
            out.append(
                (
                    c["t_s"][i],
                    *(c[f"desired{n}_rad"][i] for n in (1, 2, 3)),
                    *(c[f"commanded{n}_rad"][i] for n in (1, 2, 3)),
                    *(c[f"actual{n}_rad"][i] for n in (1, 2, 3)),
                    *tgt,
                    *raw,
                    *tel,
                    c["telemetry_active"][i],
                    nan,
                )
            )
        return out

    # ------------------------------------------------------------------ the replay bar
    def control(self, play: object = None, speed: object = None, seek_s: object = None) -> dict[str, Any]:
        """Play / pause, change the speed, seek to a session time [s] (clamped to the run); returns
        :meth:`state`.

        Raises:
            InvalidInputError: A value of the wrong type or out of range.
        """
        from p3dof.model.values import as_finite_number

        with self._lock:
            if play is not None:
                if not isinstance(play, bool):
                    raise InvalidInputError("replay.play", play, "must be true or false")
                self.playing = play
            if speed is not None:
                v = as_finite_number(speed)
                if v is None or not 0.01 <= v <= 100:
                    raise InvalidInputError("replay.speed", speed, "must be a number in [0.01, 100]")
                self.speed = v
            if seek_s is not None:
                v = as_finite_number(seek_s)
                if v is None:
                    raise InvalidInputError("replay.seek_s", seek_s, "must be a session time [s]")
                self._seek_to = min(self.t1, max(self.t0, v))
        st = self.state()
        if self._seek_to is not None:  # the seek happens at the player's next turn: say where it goes
            st["t_s"] = self._seek_to
        return st

    def state(self) -> dict[str, Any]:
        """Where the replay is: session time [s], span, playing, speed."""
        i = min(self._cursor, len(self._rows) - 1)
        t = self._rows[max(0, i - 1)][0] if self._cursor else self.t0
        return {"t_s": float(t), "t0_s": self.t0, "t1_s": self.t1, "playing": self.playing, "speed": self.speed}

    def play(self, hub: Callable[[RunReplay, tuple[float, ...]], None], duration: float | None = None) -> int:
        """Feed ``hub`` on the wall clock until the end (or ``duration`` [s] of wall time, or
        :meth:`stop`), following :meth:`control`; returns the rows played."""
        rows = self._rows
        times = np.array([r[0] for r in rows])
        wall0 = time.monotonic()
        played = 0
        anchor_wall, anchor_t = time.monotonic(), self.t0  # session time anchor_t is shown at anchor_wall
        while not self._stop.is_set():
            now = time.monotonic()
            if duration is not None and now - wall0 >= duration:
                return played
            with self._lock:
                seek, self._seek_to = self._seek_to, None
                playing, speed = self.playing, self.speed
            if seek is not None:  # the window before it at once (the plots), then on from there
                i1 = int(np.searchsorted(times, seek, side="right"))
                i0 = int(np.searchsorted(times, seek - self.WINDOW_S))
                step = max(1, (i1 - i0) // 1000)  # within the hub's bound whatever the rate
                for r in rows[i0:i1][::-1][::step][::-1]:  # (the newest row always in)
                    hub(self, r)
                self._cursor = i1
                anchor_wall, anchor_t = now, seek
                if i1:
                    self.last_valid = rows[i1 - 1][0]
                continue
            if not playing:
                anchor_wall, anchor_t = now, (rows[self._cursor - 1][0] if self._cursor else self.t0)
                time.sleep(0.02)
                continue
            if self._cursor >= len(rows):
                if not self.loop:
                    break
                self._cursor = 0
                anchor_wall, anchor_t = now, self.t0
                continue
            t_now = anchor_t + (now - anchor_wall) * speed
            while self._cursor < len(rows) and rows[self._cursor][0] <= t_now:
                r = rows[self._cursor]
                self.last_valid = r[0]
                self.counters["ticks"] += 1
                hub(self, r)
                played += 1
                self._cursor += 1
            with self._lock:  # a speed change keeps the place: re-anchor at the new speed
                if self.speed != speed:
                    anchor_wall, anchor_t = time.monotonic(), t_now
            time.sleep(0.005)
        return played

    def stop(self) -> None:
        self._stop.set()


class _ReplaySource:
    def __init__(self, url: str, stats: _ReplayStats) -> None:
        self.url = url
        self.description = f"recording {url}"
        self.stats = stats


class _ReplaySink:
    name = "recorded"

    def stats(self) -> dict[str, Any]:
        return {}


def write_replay_html(
    path: str | Path,
    t: np.ndarray,
    actual: np.ndarray,
    target: np.ndarray,
    platform: Platform | None = None,
    fps: float = 20.0,
    title: str = "p3dof replay",
) -> Path:
    """A self-contained HTML animation of a run: the rig at ``actual`` (N, 3) [rad], the target plate
    ``target`` (N, 3) heave [m], roll, pitch [rad] as a ghost, sampled at ``fps`` over ``t`` (N,) [s].

    Raises:
        InvalidInputError: Empty or mismatched arrays, or the file cannot be written.
    """
    import umsgpack
    from scipy.spatial.transform import Rotation

    from p3dof.view.assets import meshcat_js

    t = np.asarray(t, float)
    actual = np.asarray(actual, float)
    target = np.asarray(target, float)
    if t.ndim != 1 or len(t) == 0 or actual.shape != (len(t), 3) or target.shape != (len(t), 3):
        raise InvalidInputError("replay", t.shape, "needs t (N,), actual (N, 3) and target (N, 3) with N > 0")
    scene = RigScene(platform)
    times = np.arange(t[0], t[-1] + 1e-9, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, times), 0, len(t) - 1)
    tracks: dict[str, tuple[list[Any], list[Any]]] = {}
    for frame, i in enumerate(idx):
        for pth, m in scene.transforms(actual[i], Target(*target[i])):
            T = np.array(m, float).reshape(4, 4).T
            pos, quat = tracks.setdefault(pth, ([], []))
            pos.append({"time": frame, "value": [round(float(x), 5) for x in T[:3, 3]]})
            q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x, y, z, w: three.js order
            quat.append({"time": frame, "value": [round(float(x), 6) for x in q]})
    anim = {
        "type": "set_animation",
        "path": "",
        "animations": [
            {
                "path": pth,
                "clip": {
                    "fps": fps,
                    "name": "default",
                    "tracks": [
                        {"name": ".position", "type": "vector3", "keys": pos},
                        {"name": ".quaternion", "type": "quaternion", "keys": quat},
                    ],
                },
            }
            for pth, (pos, quat) in tracks.items()
        ],
        "options": {"play": True, "repetitions": 1000},
    }
    cmds = [*scene.setup_commands(), umsgpack.packb(anim)]
    b64 = [base64.b64encode(c).decode() for c in cmds]
    js = meshcat_js().read_text()
    duration = float(t[-1] - t[0])
    import json

    from p3dof.view.assets import static_dir

    vendor = static_dir() / "vendor"
    deg = 180.0 / math.pi
    series = {  # the plots' data at the animation's frames (session time, mm, deg)
        "t": [round(float(t[i] - t[0]), 4) for i in idx],
        "m": [[round(float(actual[i, n] * deg), 3) for i in idx] for n in range(3)],
        "heave": [round(float(target[i, 0] * 1e3), 3) for i in idx],
        "roll": [round(float(target[i, 1] * deg), 3) for i in idx],
        "pitch": [round(float(target[i, 2] * deg), 3) for i in idx],
        "t0": float(t[0]),
    }
    html = _REPLAY_TEMPLATE.format(
        title=_html_escape(title),
        duration=f"{duration:.1f}",
        frames=len(idx),
        fps=f"{fps:g}",
        meshcat=js.replace("</script", "<\\/script"),
        uplot=(vendor / "uPlot.iife.min.js").read_text().replace("</script", "<\\/script"),
        uplot_css=(vendor / "uPlot.min.css").read_text(),
        series=json.dumps(series),
        commands="[" + ",".join(f'"{s}"' for s in b64) + "]",
    )
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html)
    except OSError as e:
        raise InvalidInputError("replay", str(out), f"cannot write it: {e.strerror or e}") from None
    return out


def _html_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_REPLAY_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>{uplot_css}
body{{margin:0;font:13px system-ui,sans-serif;background:#f4f5f7}}
#meshcat-pane{{position:relative;width:100vw;height:56vh;overflow:hidden}}
#bar{{display:flex;gap:8px;align-items:center;padding:6px 12px;background:#fff;border-bottom:1px solid #ccd2dd}}
#bar input[type=range]{{flex:1}} #bar b{{margin-right:6px}}
#plots{{display:grid;grid-template-columns:1fr 1fr;gap:6px;padding:6px}}
#plots>div{{background:#fff;border:1px solid #ccd2dd;border-radius:4px}}
#note{{padding:4px 12px;color:#56607a}}</style></head>
<body><div id="meshcat-pane"></div>
<div id="bar"><b>{title}</b> <span>replay</span>
<button id="rp-play">Pause</button>
<label>speed <select id="rp-speed"><option value="0.25">0.25&times;</option><option value="0.5">0.5&times;</option>
<option value="1" selected>1&times;</option><option value="2">2&times;</option><option value="4">4&times;</option></select></label>
<input id="rp-scrub" type="range" min="0" max="{duration}" step="0.01" value="0" aria-label="session time">
<span id="rp-time">0.0 / {duration} s</span></div>
<div id="plots"><div id="plot-motors"></div><div id="plot-cue"></div></div>
<div id="note">{duration} s, {frames} frames at {fps} fps &middot; rig at the actual motor angles, green ghost:
the target pose &middot; the plots' cursor follows the animation; space plays / pauses</div>
<script>{meshcat}</script>
<script>{uplot}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
window.p3dofReplay = viewer;
{{
  const cmds = {commands};
  for (const s of cmds) {{
    const bin = atob(s), a = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) a[i] = bin.charCodeAt(i);
    viewer.handle_command_bytearray(a);
  }}
}}
(function () {{
  const S = {series};
  const an = viewer.animator, scrub = document.getElementById("rp-scrub"), play = document.getElementById("rp-play");
  const label = document.getElementById("rp-time"), dur = Number(scrub.max);
  const tick = v => String(Math.round(v * 1000) / 1000);
  function plot(id, title, unit, data, names, colors) {{
    const el = document.getElementById(id);
    const line = (n, k) => ({{ label: n, stroke: colors[k], width: 1.5, points: {{ show: false }} }});
    const series = [{{ label: "t [s]" }}].concat(names.map(line));
    return new uPlot({{ title, width: Math.max(300, el.clientWidth - 6), height: 220, series, legend: {{ live: false }},
      scales: {{ x: {{ time: false }} }}, cursor: {{ drag: {{ x: false, y: false }} }},
      axes: [{{ label: "session time [s]", space: 50 }}, {{ label: `[${{unit}}]`, size: 58, space: 16, values: (u, v) => v.map(tick) }}] }},
      [S.t].concat(data), el);
  }}
  const plots = [
    plot("plot-motors", "Motor angles, actual [deg]", "deg", S.m, ["m1", "m2", "m3"], ["#d62728", "#2ca02c", "#1f77b4"]),
    plot("plot-cue", "Target: heave [mm], roll / pitch [deg]", "mm, deg", [S.heave, S.roll, S.pitch],
      ["heave [mm]", "roll [deg]", "pitch [deg]"], ["#2d6cdf", "#9467bd", "#8c564b"]),
  ];
  const state = {{ playing: true, scrubbing: false }};
  window.p3dofReplayUi = state;
  function toggle() {{
    if (state.playing) {{ an.pause(); state.playing = false; play.textContent = "Play"; }}
    else {{ an.play(); state.playing = true; play.textContent = "Pause"; }}
  }}
  play.addEventListener("click", toggle);
  document.addEventListener("keydown", ev => {{ if (ev.key === " ") {{ ev.preventDefault(); toggle(); }} }});
  document.getElementById("rp-speed").addEventListener("change", ev => {{ an.mixer.timeScale = Number(ev.target.value); }});
  scrub.addEventListener("input", () => {{ state.scrubbing = true; an.seek(Number(scrub.value)); }});
  scrub.addEventListener("change", () => {{ state.scrubbing = false; an.seek(Number(scrub.value)); }});
  function sync() {{
    requestAnimationFrame(sync);
    const acts = an.actions || [];
    const t = acts.length ? acts[0].time : 0;  // the clip's own time: what the 3-D view shows
    state.t = t;
    if (!state.scrubbing) scrub.value = t;
    label.textContent = `${{t.toFixed(1)}} / ${{dur.toFixed(1)}} s`;
    for (const u of plots) u.setCursor({{ left: u.valToPos(t, "x"), top: 10 }});
  }}
  requestAnimationFrame(sync);
}})();
</script></body></html>
"""
