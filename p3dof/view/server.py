"""The web view's server (aiohttp, on its own thread and event loop).

Routes (documented for scripts in ``docs/view-api.md``):

* ``GET /`` — the dashboard; ``GET /static/...`` — its assets (shipped in the package: uPlot with
  its licence; meshcat's viewer from the installed ``meshcat`` package): nothing from a CDN;
* ``GET /api/status`` — one JSON snapshot (pose, motors, counters, flags, gains, controls);
* ``GET /api/stream`` — WebSocket: a ``hello`` message (field names, rig info), the 3-D scene as
  binary meshcat commands, then a ``frame`` message at :attr:`ViewServer.fps` (the tick rows since
  the last frame, the rig's transforms, workspace usage, status);
* ``POST /api/pause``, ``/api/resume``, ``/api/park``, ``/api/estop``, ``/api/reset`` (clears the
  e-stop), ``/api/gains`` (JSON ``{"master": .., "heave": .., "tilt": .., "rotation": ..}``),
  ``/api/profile`` (writes the cueing profile with the live gains folded in).

Who may ask what (the Host, Origin, token and body rules) is :mod:`p3dof.view.policy`; what each
route answers is :mod:`p3dof.view.api`. This module owns the state: the status snapshot, the frames,
the browsers' streams, the thread and its event loop.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from p3dof.exceptions import P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import Target
from p3dof.runtime.controls import GAIN_RAMP_PER_S, GAIN_RANGES, Controls
from p3dof.runtime.pipeline import Pipeline
from p3dof.runtime.report import ROW_FIELDS
from p3dof.view.api import clean, dumps, is_replay
from p3dof.view.assets import static_dir
from p3dof.view.hub import ViewHub
from p3dof.view.policy import MAX_BODY_BYTES, AccessPolicy, ViewAddress

if TYPE_CHECKING:
    from aiohttp import web

log = logging.getLogger("p3dof.view")

STATUS_PERIOD_S = 0.2
"""How often the status snapshot is rebuilt and sent with a frame [s] (``/api/status`` serves it)."""

__all__ = ["ViewServer"]

_FIELDS_INDEX: dict[str, int] = {name: i for i, name in enumerate(ROW_FIELDS)}


class ViewServer:
    """The live view of a pipeline (the module docstring lists its routes; :mod:`p3dof.view.policy`
    says who may ask, :mod:`p3dof.view.api` what each answers).

    Args:
        hub: The pipeline's :class:`~p3dof.view.hub.ViewHub` observer.
        controls: The pipeline's :class:`~p3dof.runtime.controls.Controls`.
        address: Where to listen.
        token: Required token; default: generated when ``address`` is not loopback, none otherwise.
        allowed_hosts: Further names the page may be reached under (the ``Host`` check; e.g. the
            rig PC's name on the LAN). Loopback names, the bound address and, on a wildcard
            address, IP literals are always allowed.
        platform: The rig's kinematics (3-D view, workspace usage); default Table I.
        profile_path: Where "save to profile" writes (default ``./p3dof-profile.toml``).
        profile_table: With ``profile_path`` a rig file: the path of its inline profile table, e.g.
            ``("cueing", "profile")``.
        info: Static facts shown on the page (source, solver, rate, ...).
        fps: Frames per second sent to the browsers.

    Raises:
        InvalidInputError: A token not of 8 to 256 characters, or an allowed host that is not a host
            name or address (:class:`~p3dof.view.policy.AccessPolicy`).
    """

    def __init__(
        self,
        hub: ViewHub,
        controls: Controls,
        address: ViewAddress | None = None,
        *,
        token: str | None = None,
        allowed_hosts: tuple[str, ...] | list[str] = (),
        platform: Platform | None = None,
        profile_path: str | Path | None = None,
        profile_table: tuple[str, ...] = (),
        info: dict[str, object] | None = None,
        fps: float = 30.0,
    ) -> None:
        from p3dof.model.workspace import WorkspaceLimiter
        from p3dof.view.scene3d import RigScene

        self.hub = hub
        self.controls = controls
        self.address = address or ViewAddress("127.0.0.1", 0)
        self.policy = AccessPolicy(self.address, token, allowed_hosts)
        """The Host, Origin and token rules (:class:`~p3dof.view.policy.AccessPolicy`)."""
        self.token = self.policy.token
        self.allowed_hosts = self.policy.allowed_hosts
        self.platform = platform or Platform()
        self.profile_path = Path(profile_path) if profile_path else Path.cwd() / "p3dof-profile.toml"
        self.profile_table = tuple(profile_table)
        self.info = dict(info or {})
        self.fps = float(fps)
        self.scene = RigScene(self.platform)
        self._limiter = WorkspaceLimiter(self.platform)
        self._axis_range = self._axis_ranges()
        self.clients: set[web.WebSocketResponse] = set()
        """The browsers' open streams."""
        self._lat: deque[float] = deque(maxlen=2000)
        self._last_row: tuple[float, ...] | None = None
        self._status: dict[str, object] = {}
        self._status_t = -math.inf
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: web.AppRunner | None = None
        self._stop: asyncio.Event | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self.url = ""
        self.port = 0
        self.frames_sent = 0
        self.frame_errors = 0
        self.finished: dict[str, object] | None = None
        """Set by :meth:`finish`: why the run ended, its summary and files (the page shows them)."""
        self.scene_setup = self.scene.setup_commands()

    # ------------------------------------------------------------------ derived figures
    def _axis_ranges(self) -> dict[str, tuple[float, float]]:
        """Reach along each pure axis from home (negative, positive) in SI units."""
        out = {}
        for i, dof in enumerate(("heave", "roll", "pitch")):
            rng = []
            for sign in (-1.0, 1.0):
                d = np.zeros(3)
                d[i] = sign
                rng.append(sign * self._limiter.edge_distance(d) * float(self._limiter.SCALE[i]))
            out[dof] = (rng[0], rng[1])
        return out

    def _usage(self, raw: tuple[float, float, float], target: tuple[float, float, float]) -> dict[str, object]:
        """Workspace usage: per DOF the fraction of the reach along that axis (before and after the
        soft limit; > 1 before it: the overflow the soft limit absorbs) and the fraction of the way
        to the edge along the target's own ray."""
        per = {}
        for i, dof in enumerate(("heave", "roll", "pitch")):
            lo, hi = self._axis_range[dof]
            per[dof] = {"raw": _axis_frac(raw[i], lo, hi), "limited": _axis_frac(target[i], lo, hi)}
        try:
            ray = self._limiter.edge_fraction(Target(*raw))
        except P3dofError:
            ray = math.inf
        return {"per_dof": per, "edge_fraction_raw": ray if math.isfinite(ray) else None}

    def status(self) -> dict[str, object]:
        """The JSON snapshot of ``/api/status`` (refreshed by the frame loop)."""
        return self._status

    def current_status(self) -> dict[str, object]:
        """:meth:`status`, or one made now before the frame loop's first."""
        return self._status or self._make_status(self._last_row)

    def refresh_status(self) -> None:
        """The next frame carries a fresh status snapshot (to every page)."""
        self._status_t = -math.inf

    def finish(self, reason: str, story: list[str], summary: dict[str, object], files: list[str]) -> None:
        """The run has ended: the page shows "finished" with ``reason``, the ``story`` lines (how it
        went), the ``summary`` (the run's JSON summary) and the ``files`` written; the controls are
        disabled there, and control requests are answered 409 from now on. The server goes on serving
        the page until :meth:`stop` (the CLI's linger)."""
        self.finished = {
            "reason": str(reason),
            "story": [str(x) for x in story],
            "summary": clean(summary),
            "files": [str(f) for f in files],
        }
        self.refresh_status()  # the next frame carries the final status

    def _make_status(self, row: tuple[float, ...] | None) -> dict[str, object]:
        pipe = self.hub.pipeline
        st: dict[str, object] = {"time": time.time(), "info": self.info, "controls": self.controls.as_dict()}
        if self.finished is not None:
            st["finished"] = self.finished
        st["view"] = {
            "clients": len(self.clients),
            "frames_sent": self.frames_sent,
            "frame_errors": self.frame_errors,
            "rows_dropped": self.hub.dropped,
        }
        lat = np.array(self._lat) if self._lat else None
        if lat is not None:
            st["latency_ms"] = {
                "p50": float(np.percentile(lat, 50) * 1e3),
                "p99": float(np.percentile(lat, 99) * 1e3),
                "max": float(lat.max() * 1e3),
            }
        if pipe is None or row is None:
            st["running"] = False
            return st
        st["running"] = True
        latency = getattr(pipe, "datagram_latency", None)  # a pipeline's; a recorded run has none
        st["datagram_latency"] = latency() if callable(latency) else None
        f = _FIELDS_INDEX
        st["t_s"] = row[f["t_s"]]
        st["motors_rad"] = {k: [row[f[f"{k}{n}_rad"]] for n in (1, 2, 3)] for k in ("desired", "commanded", "actual")}
        st["target"] = {d: row[f[f"target_{d}"]] for d in ("heave_m", "roll_rad", "pitch_rad")}
        st["raw_target"] = {d: row[f[f"raw_target_{d}"]] for d in ("heave_m", "roll_rad", "pitch_rad")}
        p = self.scene.last_pose
        if p is not None:
            st["pose"] = {
                "x_m": p.x, "y_m": p.y, "z_m": p.z, "heave_m": p.heave,
                "roll_rad": p.roll, "pitch_rad": p.pitch, "yaw_rad": p.yaw,
            }  # fmt: skip
        lim = pipe.limits
        st["limits"] = {"position_rad": lim.position, "rate_radps": lim.rate, "accel_radps2": lim.accel}
        counters = pipe.counters  # a pipeline's Counters, or a recorded run's dict
        counts: dict[str, int] = counters.as_dict() if hasattr(counters, "as_dict") else dict(counters)
        st["counters"] = counts
        src = pipe.source
        sample = pipe.latest
        age = row[f["t_s"]] - pipe.last_valid
        st["source"] = {"url": src.url, "description": src.description, **src.stats.as_dict()}
        st["telemetry_state"] = sample.state.name.lower() if sample is not None else "none"
        st["watchdog"] = {
            "timeout_s": pipe.watchdog_timeout,
            "age_s": age if math.isfinite(age) else None,
            "tripped": not math.isfinite(age) or age > pipe.watchdog_timeout,
            "trips": counts.get("watchdog_trips", 0),
        }
        st["active"] = bool(row[f["active"]])
        gains = getattr(pipe, "live_gains", None)  # a recorded run has none
        st["gains_in_use"] = gains.as_dict() if gains is not None else None
        try:
            st["device"] = pipe.sink.stats()
        except Exception as e:  # a sink's counters must never stop the view
            st["device"] = {"error": f"{type(e).__name__}: {e}"}
        st["sink"] = pipe.sink.name
        st["solver"] = pipe.solver_name
        st["rate_hz"] = pipe.rate
        st.update(self.hub.extra_status())
        if is_replay(pipe):
            st["replay"] = pipe.state()  # a recorded run: where it is, playing, speed
        return st

    # ------------------------------------------------------------------------ frames
    def _frame(self) -> dict[str, object] | None:
        rows = self.hub.take()
        if rows:
            self._last_row = rows[-1]
            li = _FIELDS_INDEX["latency_s"]
            self._lat.extend(r[li] for r in rows if math.isfinite(r[li]))  # (a replay has none)
        row = self._last_row
        msg: dict[str, object] = {"type": "frame"}
        if self.finished is not None:
            msg["finished"] = self.finished
        now = time.monotonic()
        if now - self._status_t >= STATUS_PERIOD_S:  # the page shows it a few times a second
            self._status, self._status_t = self._make_status(row), now
            msg["status"] = self._status
        if rows:
            # at most ~40 rows per frame to the browser (1.2 kHz); a burst (a replay's seek: the plot
            # window at once) up to ~800, so the plots show the history, not 40 points of it
            step = max(1, len(rows) // 40) if len(rows) <= 400 else max(1, len(rows) // 800)
            msg["rows"] = [[round(v, 6) for v in r] for r in rows[::step]]
        if row is not None:
            f = _FIELDS_INDEX
            actual = np.array([row[f[f"actual{n}_rad"]] for n in (1, 2, 3)])
            tgt = tuple(row[f[f"target_{d}"]] for d in ("heave_m", "roll_rad", "pitch_rad"))
            raw = tuple(row[f[f"raw_target_{d}"]] for d in ("heave_m", "roll_rad", "pitch_rad"))
            try:
                msg["scene"] = self.scene.transforms(actual, Target(*tgt))
            except P3dofError as e:
                msg["scene_error"] = str(e)
            msg["usage"] = self._usage(raw, tgt)  # type: ignore[arg-type]
        return msg

    async def _frames(self) -> None:
        assert self._stop is not None
        period = 1.0 / self.fps
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                msg = self._frame()
                text = dumps(msg)
            except Exception as e:  # never let a bad frame end the view: count it, say it once
                self.frame_errors += 1
                if self.frame_errors == 1:
                    log.warning("view: a frame could not be built (%s: %s); counting further ones", type(e).__name__, e)
                text = None
            if text is not None and self.clients:
                for ws in list(self.clients):
                    try:
                        await ws.send_str(text)
                    except Exception:
                        self.clients.discard(ws)
                self.frames_sent += 1
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))

    # ------------------------------------------------------------------------ routes
    def _app(self) -> web.Application:
        """The routes (module docstring), each answered by :class:`~p3dof.view.api.ViewApi`."""
        from aiohttp import web

        from p3dof.view.api import ViewApi

        api = ViewApi(self)
        app = web.Application(middlewares=[api.host_guard()], client_max_size=MAX_BODY_BYTES)
        app.router.add_get("/", api.read(api.index))
        app.router.add_get("/static/meshcat/main.min.js", api.read(api.meshcat_js))
        app.router.add_static("/static/", static_dir(), show_index=False)
        app.router.add_get("/api/status", api.read(api.status))
        app.router.add_get("/api/stream", api.read(api.stream))
        for name, action in (
            ("pause", api.pause),
            ("resume", api.resume),
            ("park", api.park),
            ("reset", api.reset),
            ("gains", api.gains),
            ("profile", api.profile),
        ):
            app.router.add_post(f"/api/{name}", api.control(action))
        app.router.add_post("/api/replay", api.control(api.replay, replay=True))
        app.router.add_post("/api/estop", api.control(api.estop, estop=True))
        return app

    def hello(self) -> dict[str, object]:
        """The facts the ``hello`` message gives a new page (info, limits, gain ranges, reach)."""
        pipe = self.hub.pipeline
        lim = pipe.limits if pipe is not None else None
        return {
            **self.info,
            "finished": self.finished,
            "token_required": self.token is not None,
            "gain_ranges": GAIN_RANGES,
            "gain_ramp_per_s": GAIN_RAMP_PER_S,
            "limit_rad": lim.position if lim is not None else self.platform.geometry.motor_limit,
            "axis_range": self._axis_range,
            "fps": self.fps,
        }

    def save_profile(self) -> Path:
        """Write the run's cueing profile with the live gains folded in (comments kept)."""
        from p3dof.cueing import save_profile

        pipe = self.hub.pipeline
        if not isinstance(pipe, Pipeline) or pipe.profile is None:
            raise P3dofError("no cueing profile here (nothing is running, or this is a recorded run)")
        g = self.controls.gains
        return save_profile(
            self.profile_path, pipe.profile, g.master, g.heave, g.tilt, g.rotation, table=self.profile_table
        )

    # ------------------------------------------------------------------------ lifecycle
    def start(self, timeout: float = 10.0) -> str:
        """Start serving on a background thread; returns the URL (with the token, if any).

        Raises:
            P3dofError: The address cannot be bound (in use, not this machine's, no permission).
        """
        self._thread = threading.Thread(target=self._serve, name="p3dof-view", daemon=True)
        self._thread.start()
        if not self._started.wait(timeout):
            raise P3dofError("the view server did not start in time")
        if self._error is not None:
            e = self._error
            raise P3dofError(f"cannot serve the view on {self.address.host}:{self.address.port}: {e}") from e
        return self.url

    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main())
        except BaseException as e:  # reported to start(); never raised on this thread
            self._error = e
            self._started.set()
        finally:
            loop.close()

    async def _main(self) -> None:
        from aiohttp import web

        self._stop = asyncio.Event()
        runner = web.AppRunner(self._app(), access_log=None, handle_signals=False)
        await runner.setup()
        self._runner = runner
        site = web.TCPSite(runner, self.address.host, self.address.port)
        try:
            await site.start()
        except OSError:
            await runner.cleanup()
            raise
        addr = runner.addresses[0]
        self.port = int(addr[1])
        host = self.address.host
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{self.port}/" + (f"?token={self.token}" if self.token else "")
        frames = asyncio.ensure_future(self._frames())
        self._started.set()
        await self._stop.wait()
        frames.cancel()
        for ws in list(self.clients):
            await ws.close()
        await runner.cleanup()

    def stop(self) -> None:
        """Stop serving (closes the browsers' streams)."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def _axis_frac(v: float, lo: float, hi: float) -> float:
    """Signed share of the reach along one axis (``lo`` < 0 < ``hi``)."""
    return v / hi if v >= 0 else -v / lo if lo < 0 else math.inf
