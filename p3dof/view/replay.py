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
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidInputError
from ..kinematics import Platform
from ..limits import MotorLimits
from ..values import Target
from .hub import ViewHub
from .scene3d import RigScene

__all__ = ["RunReplay", "read_motors_csv", "write_replay_html"]


def read_motors_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``motors.csv`` (see :data:`p3dof.pipeline.MOTORS_COLUMNS`) as arrays.

    Raises:
        InvalidInputError: Missing, unreadable, no header of that form, or no numeric rows.
    """
    from ..pipeline import MOTORS_COLUMNS

    p = Path(path)
    if p.is_dir():
        p = p / "motors.csv"
    opener: Any = gzip.open if p.suffix == ".gz" else open
    try:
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
        if len(vals) == len(MOTORS_COLUMNS) and all(math.isfinite(v) for v in vals):
            data.append(vals)
        else:
            bad += 1
    if not data:
        raise InvalidInputError("recording", str(p), "has no valid rows")
    a = np.array(data)
    return {name: a[:, i] for i, name in enumerate(MOTORS_COLUMNS)} | {"_rejected": np.array([bad])}


class _ReplayStats:
    def __init__(self, n: int, rejected: int) -> None:
        self.received = n + rejected
        self.accepted = n
        self.rejected = {"malformed": rejected} if rejected else {}

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "accepted": self.accepted, "rejected": self.rejected}


class RunReplay:
    """A recorded run (``motors.csv``) played into a :class:`~p3dof.view.hub.ViewHub` on the wall
    clock, looking to the view like the pipeline that made it (same attribute names: ``limits``,
    ``counters``, ``source``, ``sink``, ...). Telemetry is not in ``motors.csv``: those plots stay
    empty; the cue before the soft limit is not either: it shows the limited one.

    Args:
        path: The run directory (or its ``motors.csv``).
        platform: The rig's kinematics (default Table I).
        speed: Replay speed (1 = real time).
        loop: Start again at the end.
    """

    def __init__(
        self, path: str | Path, platform: Platform | None = None, speed: float = 1.0, loop: bool = True
    ) -> None:
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and 0.01 <= speed <= 100):
            raise InvalidInputError("--speed", speed, "must be in [0.01, 100]")
        self.cols = read_motors_csv(path)
        self.path = Path(path)
        self.platform = platform or Platform()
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

    def rows(self) -> list[tuple[float, ...]]:
        """The recording as observer rows (:data:`p3dof.pipeline.ROW_FIELDS`)."""
        c = self.cols
        nan = math.nan
        out = []
        for i in range(len(c["t_s"])):
            tgt = (c["target_heave_m"][i], c["target_roll_rad"][i], c["target_pitch_rad"][i])
            out.append(
                (
                    c["t_s"][i],
                    *(c[f"desired{n}_rad"][i] for n in (1, 2, 3)),
                    *(c[f"commanded{n}_rad"][i] for n in (1, 2, 3)),
                    *(c[f"actual{n}_rad"][i] for n in (1, 2, 3)),
                    *tgt,
                    *tgt,
                    *(nan,) * 6,
                    c["telemetry_active"][i],
                    nan,
                )
            )
        return out

    def play(self, hub: ViewHub, duration: float | None = None) -> int:
        """Feed ``hub`` on the wall clock until the end (or ``duration`` [s] of wall time, or
        :meth:`stop`); returns the rows played."""
        rows = self.rows()
        t0_rec = rows[0][0]
        wall0 = time.monotonic()
        played = 0
        while not self._stop.is_set():
            start = time.monotonic()
            for r in rows:
                due = start + (r[0] - t0_rec) / self.speed
                while not self._stop.is_set():
                    now = time.monotonic()
                    if duration is not None and now - wall0 >= duration:
                        return played
                    if now >= due:
                        break
                    time.sleep(min(0.05, due - now))
                if self._stop.is_set():
                    return played
                self.last_valid = r[0]
                self.counters["ticks"] += 1
                hub(self, r)
                played += 1
            if not self.loop:
                break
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

    from .server import _meshcat_js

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
    js = _meshcat_js().read_text()
    duration = float(t[-1] - t[0])
    html = _REPLAY_TEMPLATE.format(
        title=_html_escape(title),
        duration=f"{duration:.1f}",
        frames=len(idx),
        fps=f"{fps:g}",
        meshcat=js.replace("</script", "<\\/script"),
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
<style>body{{margin:0;font:13px system-ui,sans-serif}}#meshcat-pane{{width:100vw;height:100vh;overflow:hidden}}
#note{{position:absolute;left:8px;bottom:8px;background:#fffc;padding:4px 8px;border-radius:4px}}</style></head>
<body><div id="meshcat-pane"></div>
<div id="note"><b>{title}</b> &middot; {duration} s, {frames} frames at {fps} fps &middot; rig at the actual motor
angles, green ghost: target pose &middot; play / pause / scrub: Open Controls &rarr; Animations</div>
<script>{meshcat}</script>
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
</script></body></html>
"""
