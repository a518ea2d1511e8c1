"""The live view's JSON API: what each route of :mod:`p3dof.view.server` answers (``docs/view-api.md``).

* the page and its meshcat script, the status snapshot and the WebSocket stream, behind the read
  guard (the token, for clients not on loopback);
* the control requests (pause, resume, park, e-stop, reset, gains, profile, replay), behind the
  control guard, which applies :mod:`p3dof.view.policy` in this order: Origin (403), the run has
  finished (409), a replay takes only ``/api/replay`` (409), JSON content type (415), the token
  (403; not for an e-stop from loopback), the body (413/400); then the action runs off the event
  loop and a library error is a 400 with its text.

Answers are ``{"ok": true, "controls": ..., ...}`` or ``{"ok": false, "error": "..."}``; every JSON
text goes through :func:`dumps` (non-finite floats become null: browsers cannot parse NaN).
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypeGuard

import numpy as np

from p3dof.exceptions import InvalidInputError, P3dofError
from p3dof.runtime.controls import Controls
from p3dof.runtime.report import ROW_FIELDS
from p3dof.view.assets import meshcat_js, static_dir
from p3dof.view.hub import ViewHub
from p3dof.view.policy import AccessPolicy, BodyRefused, read_json_object

if TYPE_CHECKING:
    from aiohttp import web
    from aiohttp.typedefs import Middleware

    from p3dof.view.replay import RunReplay

__all__ = ["Action", "Handler", "ServedView", "ViewApi", "clean", "dumps", "is_replay"]

Handler = Callable[["web.Request"], Awaitable["web.StreamResponse"]]
"""An aiohttp request handler."""

Action = Callable[[dict[str, object]], "dict[str, object] | None"]
"""A control request's action: the JSON body in, what the answer adds (or None) out."""


class ServedView(Protocol):
    """What the handlers read and change of the server (:class:`p3dof.view.server.ViewServer`)."""

    hub: ViewHub
    controls: Controls
    policy: AccessPolicy
    finished: dict[str, object] | None
    scene_setup: list[bytes]
    clients: set[web.WebSocketResponse]

    def current_status(self) -> dict[str, object]: ...

    def refresh_status(self) -> None: ...

    def hello(self) -> dict[str, object]: ...

    def save_profile(self) -> Path: ...


def is_replay(pipe: object) -> TypeGuard[RunReplay]:
    """A recorded run (:class:`p3dof.view.replay.RunReplay`) in place of a pipeline."""
    from p3dof.view.replay import RunReplay

    return isinstance(pipe, RunReplay)


class ViewApi:
    """The handlers of one server's routes (module docstring); :mod:`p3dof.view.server` routes them."""

    def __init__(self, view: ServedView) -> None:
        self.view = view
        self.policy = view.policy

    # -------------------------------------------------------------------------- guards
    @staticmethod
    def _error(error: str, status: int, **extra: object) -> web.Response:
        from aiohttp import web

        return web.json_response({"ok": False, "error": error, **extra}, status=status)

    def host_guard(self) -> Middleware:
        """The middleware of every request: a foreign ``Host`` gets 421 and nothing else."""
        from aiohttp import web

        policy = self.policy

        @web.middleware
        async def host_guard(request: web.Request, handler: Handler) -> web.StreamResponse:
            host = request.headers.get("Host")
            if not policy.host_allowed(host):
                return self._error(policy.host_refusal(host), 421)
            return await handler(request)

        return host_guard

    def read(self, handler: Handler) -> Handler:
        """``handler`` for clients with the token or on loopback; others get 403."""

        async def wrapped(request: web.Request) -> web.StreamResponse:
            if not self.policy.token_ok(request) and not self.policy.client_loopback(request):
                return self._error("token required (give ?token=... or the X-P3dof-Token header)", 403)
            return await handler(request)

        return wrapped

    def control(self, action: Action, *, estop: bool = False, replay: bool = False) -> Handler:
        """A control request running ``action`` (module docstring); ``estop``: loopback clients need
        no token; ``replay``: the one action a recorded run takes."""
        from aiohttp import web

        view, policy = self.view, self.policy

        async def wrapped(request: web.Request) -> web.StreamResponse:
            if not policy.origin_ok(request):
                return self._error("cross-origin control request refused", 403)
            if view.finished is not None:
                return self._error("the run has finished: nothing to control", 409, finished=True)
            if is_replay(view.hub.pipeline) and not replay:
                return self._error("a replay of a recorded run drives nothing: use /api/replay", 409)
            if request.content_type != "application/json":
                return self._error("control requests must be JSON (Content-Type: application/json)", 415)
            if not policy.token_ok(request) and not (estop and policy.client_loopback(request)):
                return self._error("token required for control requests", 403)
            body = await read_json_object(request)
            if isinstance(body, BodyRefused):
                return self._error(body.error, body.status)
            loop = asyncio.get_running_loop()
            try:
                extra = await loop.run_in_executor(None, action, body)
            except P3dofError as e:
                return self._error(str(e), 400)
            out: dict[str, object] = {"ok": True, "controls": view.controls.as_dict()}
            if extra:
                out.update(extra)
            return web.json_response(out)

        return wrapped

    # ------------------------------------------------------------------------ reading
    async def index(self, request: web.Request) -> web.StreamResponse:
        from aiohttp import web

        return web.FileResponse(static_dir() / "index.html", headers={"Cache-Control": "no-store"})

    async def meshcat_js(self, request: web.Request) -> web.StreamResponse:
        from aiohttp import web

        return web.FileResponse(meshcat_js())

    async def status(self, request: web.Request) -> web.StreamResponse:
        from aiohttp import web

        return web.json_response(self.view.current_status(), dumps=dumps)

    async def stream(self, request: web.Request) -> web.StreamResponse:
        """The WebSocket: ``hello``, the scene (binary meshcat commands), ``scene_ready``, then the
        server's frames; the page sends one thing here, an e-stop (the fastest path)."""
        from aiohttp import WSMsgType, web

        view = self.view
        if not self.policy.origin_ok(request):  # a browser's WebSocket always says where its page came from
            return self._error("cross-origin WebSocket refused: open the view from this server's own page", 403)
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
        await ws.prepare(request)
        await ws.send_str(dumps({"type": "hello", "fields": list(ROW_FIELDS), "info": view.hello()}))
        for cmd in view.scene_setup:
            await ws.send_bytes(cmd)
        await ws.send_str(dumps({"type": "scene_ready"}))
        view.clients.add(ws)
        may_stop = self.policy.token_ok(request) or self.policy.client_loopback(request)
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT and may_stop and _is_estop(msg.data):
                    loop = asyncio.get_running_loop()
                    await loop.run_in_executor(None, view.controls.press_estop)
        finally:
            view.clients.discard(ws)
        return ws

    # ------------------------------------------------------------------------ actions
    def pause(self, body: dict[str, object]) -> None:
        self.view.controls.pause()

    def resume(self, body: dict[str, object]) -> None:
        self.view.controls.resume()

    def park(self, body: dict[str, object]) -> None:
        self.view.controls.park()

    def estop(self, body: dict[str, object]) -> dict[str, object]:
        errors = self.view.controls.press_estop()
        return {"hook_errors": errors} if errors else {}

    def reset(self, body: dict[str, object]) -> None:
        self.view.controls.reset_estop()

    def gains(self, body: dict[str, object]) -> dict[str, object]:
        g = self.view.controls.set_gains(**body)
        return {"gains": g.as_dict()}

    def replay(self, body: dict[str, object]) -> dict[str, object]:
        pipe = self.view.hub.pipeline
        if not is_replay(pipe):
            raise P3dofError("not a replay: nothing to play, pause or seek")
        unknown = set(body) - {"play", "speed", "seek_s"}
        if unknown:
            raise InvalidInputError("replay", sorted(unknown)[0], "unknown; valid: play, speed, seek_s")
        state = pipe.control(**body)
        self.view.refresh_status()  # the next frame tells every page
        return {"replay": state}

    def profile(self, body: dict[str, object]) -> dict[str, object]:
        return {"path": str(self.view.save_profile())}


def _is_estop(text: str) -> bool:
    try:
        m = json.loads(text)
    except ValueError:
        return False
    return isinstance(m, dict) and m.get("type") == "estop"


def _json_default(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def clean(o: object) -> object:
    """JSON-safe: non-finite floats become null (browsers cannot parse NaN)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean(v) for v in o]
    return o


def dumps(o: object) -> str:
    """JSON text of a payload (see :func:`clean`; numpy values as plain numbers and lists)."""
    return json.dumps(clean(o), default=_json_default, allow_nan=False)
