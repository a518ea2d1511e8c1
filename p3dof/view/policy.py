"""Who the live view answers: its address, and the Host, Origin, token and body rules of every request.

``docs/view-api.md`` states the policy for users, with the attacks it stops:

* **Host.** Every request, the page included, must name the server in its ``Host`` header: a
  loopback name or address (``localhost``, ``127.0.0.1``, ``[::1]``), the bound address, an IP
  literal when bound to a wildcard address (``0.0.0.0``/``::``: a LAN client types the rig's IP),
  or a name given with ``allowed_hosts``. Anything else gets **421** and nothing else. This stops
  DNS rebinding: a page from ``evil.example`` whose name an attacker re-points at 127.0.0.1 is
  same-origin with itself, so the browser lets it talk to this port, but its requests still say
  ``Host: evil.example``.
* **Origin.** A browser's state-changing request (every POST) and the WebSocket upgrade must come
  from the server's own page: an ``Origin`` header, when sent, must be ``http(s)://`` plus the
  request's own (allowed) ``Host``; ``Origin: null`` is refused. Clients that send no ``Origin``
  (curl, scripts) are not browsers and pass to the next rule. Refusals are **403**.
* **Token.** Bound on a non-loopback address, a token is required (generated unless given) for
  every control request and, from clients that are not on loopback, for the status, the stream and
  the page too; compared in constant time (``hmac.compare_digest``). The e-stop is the exception:
  from a loopback client it works without the token (safety beats access control there).
* **Bodies.** A POST must be JSON (``Content-Type: application/json``), at most
  :data:`MAX_BODY_BYTES`, nested at most :data:`MAX_JSON_DEPTH` deep; anything else is a **400**
  (413 for size), never a server error.

:class:`AccessPolicy` decides each rule for one request; :mod:`p3dof.view.api` applies them in
that order and :mod:`p3dof.view.server` routes the requests.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import re
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from p3dof.exceptions import InvalidInputError

if TYPE_CHECKING:
    from aiohttp import web

__all__ = [
    "MAX_BODY_BYTES",
    "MAX_JSON_DEPTH",
    "AccessPolicy",
    "BodyRefused",
    "ViewAddress",
    "json_depth",
    "parse_view_address",
    "read_json_object",
]

MAX_BODY_BYTES = 16 * 1024
"""The largest control request body [bytes] (a gains object is under 100)."""

MAX_JSON_DEPTH = 8
"""The deepest nesting of a control request body (``{"master": 1.2}`` is 1)."""


@dataclass(frozen=True)
class ViewAddress:
    """Where the view listens: ``host`` (default 127.0.0.1) and ``port`` (0: any free one)."""

    host: str
    port: int

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)


def parse_view_address(text: str) -> ViewAddress:
    """``"PORT"``, ``"HOST:PORT"`` or ``"[IPv6]:PORT"`` -> :class:`ViewAddress`.

    Raises:
        InvalidInputError: Not of that form, or a port outside 0..65535 (field ``view_address``).
    """
    s = str(text).strip()
    host, _, port = s.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise InvalidInputError("view_address", text, "must be PORT or HOST:PORT (e.g. 8050 or 0.0.0.0:8050)") from None
    if not 0 <= p <= 65535:
        raise InvalidInputError("view_address", text, "port must be in 0..65535")
    return ViewAddress(host, p)


_HOST_NAME = re.compile(r"(?=.{1,253}\Z)(?!-)[A-Za-z0-9-]{1,63}(?<!-)(\.(?!-)[A-Za-z0-9-]{1,63}(?<!-))*\.?")
"""A DNS host name (RFC 1123: dot-separated labels of letters, digits and inner hyphens)."""


def split_host(header: str) -> str:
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


def is_loopback(host: str | None) -> bool:
    """Is ``host`` (a name or an address) this machine's loopback?"""
    if host is None or host == "":
        return False
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%")[0]).is_loopback
    except ValueError:
        return False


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


class AccessPolicy:
    """The Host, Origin and token rules of one server (module docstring).

    Args:
        address: Where the server is bound.
        token: Required token; default: generated when ``address`` is not loopback, none otherwise.
        allowed_hosts: Further names the page may be reached under (e.g. the rig PC's name on the LAN).

    Raises:
        InvalidInputError: A token not of 8 to 256 characters (field ``view_token``), or an allowed
            host that is not a host name or address (field ``view_host``).
    """

    def __init__(self, address: ViewAddress, token: str | None = None, allowed_hosts: Iterable[str] = ()) -> None:
        if token is None and not address.loopback:
            token = secrets.token_urlsafe(18)
        if token is not None and not (8 <= len(token) <= 256):
            raise InvalidInputError("view_token", "...", "must be 8 to 256 characters")
        self.token = token
        names = set()
        for name in allowed_hosts:
            n = split_host(str(name))
            if "*" in n:
                raise InvalidInputError(
                    "view_host", name, "no wildcards: name each host the page is opened by (e.g. myrig.local)"
                )
            if not (_ip(n) is not None or _HOST_NAME.fullmatch(n)):
                raise InvalidInputError("view_host", name, "must be a host name or address (e.g. myrig.local)")
            names.add(n)
        bound = split_host(address.host)
        self._bound_ip = _ip(bound)
        if self._bound_ip is None:
            names.add(bound)  # bound by name (e.g. myrig.local:8050): that name is ours
        self.allowed_hosts = frozenset(names | {"localhost"})

    def host_allowed(self, header: str | None) -> bool:
        """Is ``header`` (a ``Host`` header) a name this server answers to?"""
        if header is None:
            return True  # HTTP/1.0 without Host: not a browser (browsers always send it)
        name = split_host(header)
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

    def host_refusal(self, header: str | None) -> str:
        """What a request for a foreign ``Host`` is told (with the 421)."""
        names = ", ".join(sorted(self.allowed_hosts | {"127.0.0.1", "[::1]"}))
        return (
            f"this server does not answer for host {header!r} (it answers for {names}; "
            "a name given to the view as an allowed host is added)"
        )

    def token_ok(self, request: web.BaseRequest) -> bool:
        """The request carries the token (``X-P3dof-Token``, ``?token=`` or a bearer token), or none is needed."""
        if self.token is None:
            return True
        got = request.headers.get("X-P3dof-Token") or request.query.get("token") or ""
        auth = request.headers.get("Authorization", "")
        if not got and auth.startswith("Bearer "):
            got = auth[7:]
        return hmac.compare_digest(got.encode(), self.token.encode())

    @staticmethod
    def client_loopback(request: web.BaseRequest) -> bool:
        """The request comes from this machine."""
        return is_loopback(request.remote)

    def origin_ok(self, request: web.BaseRequest) -> bool:
        """No ``Origin`` (not a browser), or ``http(s)://`` plus the request's own allowed ``Host``."""
        origin = request.headers.get("Origin")
        if origin is None:
            return True
        o = str(origin).strip()
        scheme, sep, rest = o.partition("://")
        if not sep or scheme.lower() not in ("http", "https"):
            return False  # "null" (a sandboxed or file:// page), or garbage
        host = request.headers.get("Host")
        return host is not None and rest.rstrip("/").lower() == host.strip().lower() and self.host_allowed(host)


@dataclass(frozen=True)
class BodyRefused:
    """Why a control request's body is refused: the HTTP ``status`` and the ``error`` text."""

    status: int
    error: str


async def read_json_object(request: web.Request) -> dict[str, object] | BodyRefused:
    """The request's body as a JSON object (an empty body is ``{}``), or why it is refused: larger
    than :data:`MAX_BODY_BYTES` (413), not UTF-8, nested deeper than :data:`MAX_JSON_DEPTH`, not
    JSON, not an object (400). The ``Content-Type`` is checked before (415)."""
    from aiohttp import web

    try:
        text = await request.text() if request.can_read_body else ""
    except web.HTTPRequestEntityTooLarge:
        return BodyRefused(413, f"body larger than {MAX_BODY_BYTES} bytes")
    except (ValueError, UnicodeDecodeError):
        return BodyRefused(400, "body is not UTF-8 text")
    if json_depth(text) > MAX_JSON_DEPTH:
        return BodyRefused(400, f"body nested deeper than {MAX_JSON_DEPTH} levels")
    try:
        body = json.loads(text) if text.strip() else {}
    except (ValueError, RecursionError):
        return BodyRefused(400, "body is not valid JSON")
    if not isinstance(body, dict):
        return BodyRefused(400, "body must be a JSON object")
    return body
