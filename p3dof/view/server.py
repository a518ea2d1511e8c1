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

Security policy (``docs/view-api.md`` states it for users, with the attacks it stops):

* **Host.** Every request, the page included, must name this server in its ``Host`` header: a
  loopback name or address (``localhost``, ``127.0.0.1``, ``[::1]``), the bound address, an IP
  literal when bound to a wildcard address (``0.0.0.0``/``::``: a LAN client types the rig's IP),
  or a name given with ``allowed_hosts`` (``--view-host NAME``). Anything else gets **421** and
  nothing else. This stops DNS rebinding: a page from ``evil.example`` whose name an attacker
  re-points at 127.0.0.1 is same-origin with itself, so the browser lets it talk to this port, but
  its requests still say ``Host: evil.example``.
* **Origin.** A browser's state-changing request (every POST) and the WebSocket upgrade must come
  from this server's own page: an ``Origin`` header, when sent, must be ``http(s)://`` plus the
  request's own (allowed) ``Host``; ``Origin: null`` is refused. Clients that send no ``Origin``
  (curl, scripts) are not browsers and pass to the next rule. Refusals are **403**.
* **Token.** Bound on a non-loopback address, a token is required (generated unless given) for
  every control request and, from clients that are not on loopback, for the status, the stream and
  the page too; compared in constant time (``hmac.compare_digest``). The e-stop is the exception:
  from a loopback client it works without the token (safety beats access control there).
* **Bodies.** A POST must be JSON (``Content-Type: application/json``), at most
  :data:`MAX_BODY_BYTES`, nested at most :data:`MAX_JSON_DEPTH` deep; anything else is a **400**
  (413 for size), never a server error.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import math
import secrets
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.exceptions import InvalidInputError, P3dofError
from p3dof.model.values import Target
from p3dof.runtime.controls import GAIN_RAMP_PER_S, GAIN_RANGES, Controls
from p3dof.runtime.report import ROW_FIELDS
from p3dof.view.hub import ViewHub

log = logging.getLogger("p3dof.view")

MAX_BODY_BYTES = 16 * 1024
"""The largest control request body [bytes] (a gains object is under 100)."""

MAX_JSON_DEPTH = 8
"""The deepest nesting of a control request body (``{"master": 1.2}`` is 1)."""

STATUS_PERIOD_S = 0.2
"""How often the status snapshot is rebuilt and sent with a frame [s] (``/api/status`` serves it)."""

__all__ = ["ViewAddress", "ViewServer", "parse_view_address"]

_FIELDS_INDEX: dict[str, int] = {name: i for i, name in enumerate(ROW_FIELDS)}


@dataclass(frozen=True)
class ViewAddress:
    """Where the view listens: ``host`` (default 127.0.0.1) and ``port`` (0: any free one)."""

    host: str
    port: int

    @property
    def loopback(self) -> bool:
        return _is_loopback(self.host)


def parse_view_address(text: str) -> ViewAddress:
    """``"PORT"``, ``"HOST:PORT"`` or ``"[IPv6]:PORT"`` -> :class:`ViewAddress`.

    Raises:
        InvalidInputError: Not of that form, or a port outside 0..65535.
    """
    s = str(text).strip()
    host, _, port = s.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise InvalidInputError("--view", text, "must be PORT or HOST:PORT (e.g. 8050 or 0.0.0.0:8050)") from None
    if not 0 <= p <= 65535:
        raise InvalidInputError("--view", text, "port must be in 0..65535")
    return ViewAddress(host, p)


def _split_host(header: str) -> str:
    """The host part of a ``Host`` header, lower-case, without port, brackets or a trailing dot."""
    h = header.strip().lower()
    if h.startswith("["):
        h = h[1 : h.find("]")] if "]" in h else h[1:]
    elif h.count(":") == 1:
        h = h.split(":", 1)[0]
    return h.rstrip(".")


def _ip(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(text.split("%")[0])
    except ValueError:
        return None


def json_depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` in JSON text (strings skipped), without parsing it: a
    body nested a million deep is measured, never recursed into."""
    depth = deepest = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _is_loopback(host: str | None) -> bool:
    if host in (None, ""):
        return False
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


def _static_dir() -> Path:
    return Path(str(resources.files("p3dof.view") / "static"))


def _meshcat_js() -> Path:
    """meshcat's viewer script, shipped in the installed ``meshcat`` package (found without
    importing it: its import pulls in ZMQ and tornado)."""
    import importlib.util

    spec = importlib.util.find_spec("meshcat")
    if spec is None or spec.origin is None:
        raise P3dofError("the 3-D view needs the meshcat package: pip install meshcat")
    return Path(spec.origin).resolve().parent / "viewer" / "dist" / "main.min.js"


class ViewServer:
    """The live view of a pipeline (see the module docstring for routes and policy).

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
    """

    def __init__(
        self,
        hub: ViewHub,
        controls: Controls,
        address: ViewAddress | None = None,
        *,
        token: str | None = None,
        allowed_hosts: tuple[str, ...] | list[str] = (),
        platform: Any = None,
        profile_path: str | Path | None = None,
        profile_table: tuple[str, ...] = (),
        info: dict[str, Any] | None = None,
        fps: float = 30.0,
    ) -> None:
        from p3dof.model.kinematics import Platform
        from p3dof.model.workspace import WorkspaceLimiter
        from p3dof.view.scene3d import RigScene

        self.hub = hub
        self.controls = controls
        self.address = address or ViewAddress("127.0.0.1", 0)
        if token is None and not self.address.loopback:
            token = secrets.token_urlsafe(18)
        if token is not None and not (8 <= len(token) <= 256):
            raise InvalidInputError("view token", "...", "must be 8 to 256 characters")
        self.token = token
        names = set()
        for name in allowed_hosts:
            n = _split_host(str(name))
            if not n or any(c in n for c in "/ @?#"):
                raise InvalidInputError("view host", name, "must be a host name or address (e.g. myrig.local)")
            names.add(n)
        bound = _split_host(self.address.host)
        self._bound_ip = _ip(bound)
        if self._bound_ip is None:
            names.add(bound)  # bound by name (e.g. myrig.local:8050): that name is ours
        self.allowed_hosts = frozenset(names | {"localhost"})
        self.platform = platform or Platform()
        self.profile_path = Path(profile_path) if profile_path else Path.cwd() / "p3dof-profile.toml"
        self.profile_table = tuple(profile_table)
        self.info = dict(info or {})
        self.fps = float(fps)
        self.scene = RigScene(self.platform)
        self._limiter = WorkspaceLimiter(self.platform)
        self._axis_range = self._axis_ranges()
        self._clients: set[Any] = set()
        self._lat: deque[float] = deque(maxlen=2000)
        self._last_row: tuple[float, ...] | None = None
        self._status: dict[str, Any] = {}
        self._status_t = -math.inf
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._runner: Any = None
        self._stop: asyncio.Event | None = None
        self._started = threading.Event()
        self._error: BaseException | None = None
        self.url = ""
        self.port = 0
        self.frames_sent = 0
        self.frame_errors = 0
        self.finished: dict[str, Any] | None = None
        """Set by :meth:`finish`: why the run ended, its summary and files (the page shows them)."""
        self._finish_sent: set[Any] = set()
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

    def _usage(self, raw: tuple[float, float, float], target: tuple[float, float, float]) -> dict[str, Any]:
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

    def status(self) -> dict[str, Any]:
        """The JSON snapshot of ``/api/status`` (refreshed by the frame loop)."""
        return self._status

    def finish(self, reason: str, story: list[str], summary: dict[str, Any], files: list[str]) -> None:
        """The run has ended: the page shows "finished" with ``reason``, the ``story`` lines (how it
        went), the ``summary`` (the run's JSON summary) and the ``files`` written; the controls are
        disabled there, and control requests are answered 409 from now on. The server goes on serving
        the page until :meth:`stop` (``--view-linger``)."""
        self.finished = {
            "reason": str(reason),
            "story": [str(x) for x in story],
            "summary": _clean(summary),
            "files": [str(f) for f in files],
        }
        self._status_t = -math.inf  # the next frame carries the final status

    def _make_status(self, row: tuple[float, ...] | None) -> dict[str, Any]:
        pipe = self.hub.pipeline
        st: dict[str, Any] = {"time": time.time(), "info": self.info, "controls": self.controls.as_dict()}
        if self.finished is not None:
            st["finished"] = self.finished
        st["view"] = {
            "clients": len(self._clients),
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
        st["counters"] = counters.as_dict() if hasattr(counters, "as_dict") else dict(counters)
        src = pipe.source
        sample = pipe.latest
        age = row[f["t_s"]] - pipe.last_valid
        st["source"] = {"url": src.url, "description": src.description, **src.stats.as_dict()}
        st["telemetry_state"] = sample.state.name.lower() if sample is not None else "none"
        st["watchdog"] = {
            "timeout_s": pipe.watchdog_timeout,
            "age_s": age if math.isfinite(age) else None,
            "tripped": not math.isfinite(age) or age > pipe.watchdog_timeout,
            "trips": st["counters"].get("watchdog_trips", 0),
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
        if callable(getattr(pipe, "control", None)) and callable(getattr(pipe, "state", None)):
            st["replay"] = pipe.state()  # a recorded run: where it is, playing, speed
        return st

    # ------------------------------------------------------------------------ frames
    def _frame(self) -> dict[str, Any] | None:
        rows = self.hub.take()
        if rows:
            self._last_row = rows[-1]
            li = _FIELDS_INDEX["latency_s"]
            self._lat.extend(r[li] for r in rows if math.isfinite(r[li]))  # (a replay has none)
        row = self._last_row
        msg: dict[str, Any] = {"type": "frame"}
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
                text = _dumps(msg)
            except Exception as e:  # never let a bad frame end the view: count it, say it once
                self.frame_errors += 1
                if self.frame_errors == 1:
                    log.warning("view: a frame could not be built (%s: %s); counting further ones", type(e).__name__, e)
                text = None
            if text is not None and self._clients:
                for ws in list(self._clients):
                    try:
                        await ws.send_str(text)
                    except Exception:
                        self._clients.discard(ws)
                self.frames_sent += 1
            await asyncio.sleep(max(0.0, period - (time.monotonic() - t0)))

    # --------------------------------------------------------------------------- auth
    def _token_ok(self, request: Any) -> bool:
        if self.token is None:
            return True
        got = request.headers.get("X-P3dof-Token") or request.query.get("token") or ""
        auth = request.headers.get("Authorization", "")
        if not got and auth.startswith("Bearer "):
            got = auth[7:]
        return hmac.compare_digest(got.encode(), self.token.encode())

    def _client_loopback(self, request: Any) -> bool:
        return _is_loopback(request.remote)

    def host_allowed(self, header: str | None) -> bool:
        """Is ``header`` (a ``Host`` header) a name this server answers to (module docstring)?"""
        if header is None:
            return True  # HTTP/1.0 without Host: not a browser (browsers always send it)
        name = _split_host(header)
        if name in self.allowed_hosts:
            return True
        ip = _ip(name)
        if ip is None:
            return False  # a name we were not told about: DNS rebinding looks exactly like this
        if ip.is_loopback:
            return True
        bound = self._bound_ip
        if bound is not None and bound.is_unspecified:
            return True  # 0.0.0.0 / :: : any of this machine's addresses, typed as a literal
        return bound is not None and ip == bound

    def _origin_ok(self, request: Any) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:
            return True
        o = str(origin).strip()
        scheme, sep, rest = o.partition("://")
        if not sep or scheme.lower() not in ("http", "https"):
            return False  # "null" (a sandboxed or file:// page), or garbage
        host = request.headers.get("Host")
        return host is not None and rest.rstrip("/").lower() == host.strip().lower() and self.host_allowed(host)

    # ------------------------------------------------------------------------ handlers
    def _app(self) -> Any:
        from aiohttp import WSMsgType, web

        def forbidden(why: str) -> Any:
            return web.json_response({"ok": False, "error": why}, status=403)

        @web.middleware
        async def host_guard(request: Any, handler: Callable[[Any], Awaitable[Any]]) -> Any:
            host = request.headers.get("Host")
            if not self.host_allowed(host):
                names = ", ".join(sorted(self.allowed_hosts | {"127.0.0.1", "[::1]"}))
                return web.json_response(
                    {
                        "ok": False,
                        "error": f"this server does not answer for host {host!r} (it answers for {names}; "
                        "a name given to the view as an allowed host is added)",
                    },
                    status=421,
                )
            return await handler(request)

        def read_guard(handler: Callable[[Any], Awaitable[Any]]) -> Callable[[Any], Awaitable[Any]]:
            async def wrapped(request: Any) -> Any:
                if not self._token_ok(request) and not self._client_loopback(request):
                    return forbidden("token required (give ?token=... or the X-P3dof-Token header)")
                return await handler(request)

            return wrapped

        def control(
            action: Callable[[Any, dict[str, Any]], Any], estop: bool = False
        ) -> Callable[[Any], Awaitable[Any]]:
            async def wrapped(request: Any) -> Any:
                if not self._origin_ok(request):
                    return forbidden("cross-origin control request refused")
                if self.finished is not None:
                    return web.json_response(
                        {"ok": False, "error": "the run has finished: nothing to control", "finished": True}, status=409
                    )
                replay = callable(getattr(self.hub.pipeline, "control", None))
                if replay and action is not do_replay:
                    return web.json_response(
                        {"ok": False, "error": "a replay of a recorded run drives nothing: use /api/replay"}, status=409
                    )
                if request.content_type != "application/json":
                    return web.json_response(
                        {"ok": False, "error": "control requests must be JSON (Content-Type: application/json)"},
                        status=415,
                    )
                if not self._token_ok(request) and not (estop and self._client_loopback(request)):
                    return forbidden("token required for control requests")
                try:
                    text = await request.text() if request.can_read_body else ""
                except web.HTTPRequestEntityTooLarge:
                    return web.json_response(
                        {"ok": False, "error": f"body larger than {MAX_BODY_BYTES} bytes"}, status=413
                    )
                except (ValueError, UnicodeDecodeError):
                    return web.json_response({"ok": False, "error": "body is not UTF-8 text"}, status=400)
                if json_depth(text) > MAX_JSON_DEPTH:
                    return web.json_response(
                        {"ok": False, "error": f"body nested deeper than {MAX_JSON_DEPTH} levels"}, status=400
                    )
                try:
                    body = json.loads(text) if text.strip() else {}
                except (ValueError, RecursionError):
                    return web.json_response({"ok": False, "error": "body is not valid JSON"}, status=400)
                if not isinstance(body, dict):
                    return web.json_response({"ok": False, "error": "body must be a JSON object"}, status=400)
                loop = asyncio.get_running_loop()
                try:
                    extra = await loop.run_in_executor(None, action, request, body)
                except P3dofError as e:
                    return web.json_response({"ok": False, "error": str(e)}, status=400)
                out = {"ok": True, "controls": self.controls.as_dict()}
                if extra:
                    out.update(extra)
                return web.json_response(out)

            return wrapped

        async def index(request: Any) -> Any:
            return web.FileResponse(_static_dir() / "index.html", headers={"Cache-Control": "no-store"})

        async def meshcat_js(request: Any) -> Any:
            return web.FileResponse(_meshcat_js())

        async def api_status(request: Any) -> Any:
            return web.json_response(self._status or self._make_status(self._last_row), dumps=_dumps)

        async def api_stream(request: Any) -> Any:
            if not self._origin_ok(request):  # a browser's WebSocket always says where its page came from
                return forbidden("cross-origin WebSocket refused: open the view from this server's own page")
            ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
            await ws.prepare(request)
            await ws.send_str(_dumps({"type": "hello", "fields": list(_FIELDS_INDEX), "info": self._hello()}))
            for cmd in self.scene_setup:
                await ws.send_bytes(cmd)
            await ws.send_str(_dumps({"type": "scene_ready"}))
            self._clients.add(ws)
            may_stop = self._token_ok(request) or self._client_loopback(request)
            try:
                async for msg in ws:  # the page sends one thing here: an e-stop (the fastest path)
                    if msg.type == WSMsgType.TEXT and may_stop and _is_estop(msg.data):
                        loop = asyncio.get_running_loop()
                        await loop.run_in_executor(None, self.controls.press_estop)
            finally:
                self._clients.discard(ws)
            return ws

        def do_pause(request: Any, body: dict[str, Any]) -> None:
            self.controls.pause()

        def do_resume(request: Any, body: dict[str, Any]) -> None:
            self.controls.resume()

        def do_park(request: Any, body: dict[str, Any]) -> None:
            self.controls.park()

        def do_estop(request: Any, body: dict[str, Any]) -> dict[str, Any]:
            errors = self.controls.press_estop()
            return {"hook_errors": errors} if errors else {}

        def do_reset(request: Any, body: dict[str, Any]) -> None:
            self.controls.reset_estop()

        def do_gains(request: Any, body: dict[str, Any]) -> dict[str, Any]:
            g = self.controls.set_gains(**body)
            return {"gains": g.as_dict()}

        def do_replay(request: Any, body: dict[str, Any]) -> dict[str, Any]:
            pipe = self.hub.pipeline
            if not callable(getattr(pipe, "control", None)):
                raise P3dofError("not a replay: nothing to play, pause or seek")
            unknown = set(body) - {"play", "speed", "seek_s"}
            if unknown:
                raise InvalidInputError("replay", sorted(unknown)[0], "unknown; valid: play, speed, seek_s")
            assert pipe is not None
            state = pipe.control(**body)
            self._status_t = -math.inf  # the next frame tells every page
            return {"replay": state}

        def do_profile(request: Any, body: dict[str, Any]) -> dict[str, Any]:
            return {"path": str(self.save_profile())}

        app = web.Application(middlewares=[host_guard], client_max_size=MAX_BODY_BYTES)
        app.router.add_get("/", read_guard(index))
        app.router.add_get("/static/meshcat/main.min.js", read_guard(meshcat_js))
        app.router.add_static("/static/", _static_dir(), show_index=False)
        app.router.add_get("/api/status", read_guard(api_status))
        app.router.add_get("/api/stream", read_guard(api_stream))
        for name, fn in (
            ("pause", do_pause),
            ("resume", do_resume),
            ("park", do_park),
            ("reset", do_reset),
            ("gains", do_gains),
            ("profile", do_profile),
            ("replay", do_replay),
        ):
            app.router.add_post(f"/api/{name}", control(fn))
        app.router.add_post("/api/estop", control(do_estop, estop=True))
        return app

    def _hello(self) -> dict[str, Any]:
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
        if pipe is None or getattr(pipe, "profile", None) is None:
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
        for ws in list(self._clients):
            await ws.close()
        await runner.cleanup()

    def stop(self) -> None:
        """Stop serving (closes the browsers' streams)."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5.0)


def _is_estop(text: str) -> bool:
    try:
        m = json.loads(text)
    except ValueError:
        return False
    return isinstance(m, dict) and m.get("type") == "estop"


def _axis_frac(v: float, lo: float, hi: float) -> float:
    """Signed share of the reach along one axis (``lo`` < 0 < ``hi``)."""
    return v / hi if v >= 0 else -v / lo if lo < 0 else math.inf


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _clean(o: Any) -> Any:
    """JSON-safe: non-finite floats become null (browsers cannot parse NaN)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def _dumps(o: Any) -> str:
    return json.dumps(_clean(o), default=_json_default, allow_nan=False)
