"""The live view serves only its own page: the Host and Origin policy (DNS rebinding, foreign pages),
over real HTTP and a real WebSocket on this machine, and in Chromium; bounded request bodies."""

from __future__ import annotations

import asyncio
import json
import shutil

import pytest

from p3dof.runtime.controls import Controls
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import open_source
from p3dof.view.hub import ViewHub
from p3dof.view.policy import MAX_JSON_DEPTH, json_depth, parse_view_address
from p3dof.view.server import ViewServer

aiohttp = pytest.importorskip("aiohttp")


@pytest.fixture(scope="module")
def view():
    """A real view server beside a pipeline that is not running."""
    ctl, hub = Controls(), ViewHub()
    hub.pipeline = Pipeline(open_source("sample"), controls=ctl, observers=[hub])
    srv = ViewServer(hub, ctl, allowed_hosts=["myrig.local"])
    srv.start()
    yield srv, ctl
    srv.stop()


async def _request(method, url, **kw):
    async with aiohttp.ClientSession() as s, s.request(method, url, **kw) as r:
        text = await r.text()
        try:
            return r.status, json.loads(text)
        except ValueError:
            return r.status, text


def _http(method, url, **kw):
    return asyncio.run(_request(method, url, **kw))


def _ws(url, headers):
    """Open the stream with these headers: ('ok', first message type) or ('refused', HTTP status)."""

    async def go():
        async with aiohttp.ClientSession() as s:
            try:
                async with s.ws_connect(url, headers=headers) as ws:
                    m = await ws.receive(timeout=10)
                    return "ok", json.loads(m.data)["type"]
            except aiohttp.WSServerHandshakeError as e:
                return "refused", e.status

    return asyncio.run(go())


ROUTES = [("GET", "/"), ("GET", "/api/status"), ("GET", "/static/index.html"), ("POST", "/api/gains")]
FOREIGN = ["evil.example", "evil.example.", "127.0.0.1.evil.example", "localhost.evil.example", "myrig.local.evil"]


@pytest.mark.parametrize(("method", "path"), ROUTES)
@pytest.mark.parametrize("name", FOREIGN)
def test_a_foreign_host_gets_421_on_every_route(view, method, path, name):
    srv, ctl = view
    before = ctl.gains.as_dict()
    host = f"{name}:{srv.port}"
    code, body = _http(
        method,
        f"http://127.0.0.1:{srv.port}{path}",
        headers={"Host": host, "Origin": f"http://{host}", "Content-Type": "application/json"},
        data=json.dumps({"master": 1.5}) if method == "POST" else None,
    )
    assert code == 421, (code, body)
    assert "does not answer for host" in body["error"]
    assert ctl.gains.as_dict() == before  # the DNS-rebinding request of the issue changed nothing


@pytest.mark.parametrize("name", ["127.0.0.1", "localhost", "[::1]", "127.0.0.2", "LOCALHOST", "myrig.local"])
def test_own_names_are_served(view, name):
    srv, _ = view
    code, _ = _http("GET", f"http://127.0.0.1:{srv.port}/api/status", headers={"Host": f"{name}:{srv.port}"})
    assert code == 200


def test_the_dns_rebinding_request_of_the_issue_is_refused(view):
    srv, ctl = view
    p = srv.port
    code, body = _http(
        "POST",
        f"http://127.0.0.1:{p}/api/gains",
        headers={"Host": f"evil.example:{p}", "Origin": f"http://evil.example:{p}"},
        json={"master": 1.5},
    )
    assert code == 421 and "evil.example" in body["error"] and ctl.gains.master == 1.0
    code, _ = _http("POST", f"http://127.0.0.1:{p}/api/gains", json={"master": 1.2})  # its own client
    assert code == 200 and ctl.gains.master == 1.2
    ctl.set_gains(master=1.0)


@pytest.mark.parametrize(
    "origin", ["http://evil.example:{p}", "null", "http://127.0.0.1:1", "file://", "http://127.0.0.1:{p}.evil", "x"]
)
def test_state_changing_requests_need_our_origin(view, origin):
    srv, ctl = view
    o = origin.format(p=srv.port)
    for path in ("estop", "gains", "pause", "reset"):
        code, body = _http(
            "POST", f"http://127.0.0.1:{srv.port}/api/{path}", json={"master": 1.5}, headers={"Origin": o}
        )
        assert code == 403 and "cross-origin" in body["error"], (path, code, body)
    assert not ctl.estop and not ctl.paused and ctl.gains.master == 1.0


def test_the_stream_checks_origin_and_host(view):
    srv, _ = view
    url = f"http://127.0.0.1:{srv.port}/api/stream"
    p = srv.port
    assert _ws(url, {"Origin": f"http://127.0.0.1:{p}"}) == ("ok", "hello")  # the page's own
    assert _ws(url, {}) == ("ok", "hello")  # not a browser: no Origin
    assert _ws(url, {"Origin": f"http://localhost:{p}", "Host": f"localhost:{p}"}) == ("ok", "hello")
    assert _ws(url, {"Origin": "http://evil.example"}) == ("refused", 403)  # any page could read the stream
    assert _ws(url, {"Origin": "null"}) == ("refused", 403)
    assert _ws(url, {"Origin": f"http://evil.example:{p}", "Host": f"evil.example:{p}"}) == ("refused", 421)


def test_a_wildcard_bind_answers_to_ip_literals_not_to_names():
    ctl, hub = Controls(), ViewHub()
    srv = ViewServer(hub, ctl, parse_view_address("0.0.0.0:0"))
    srv.start()
    try:
        tok = {"X-P3dof-Token": srv.token}
        base = f"http://127.0.0.1:{srv.port}/api/status"
        assert _http("GET", base, headers={"Host": f"192.168.1.50:{srv.port}", **tok})[0] == 200
        assert _http("GET", base, headers={"Host": f"rig.example:{srv.port}", **tok})[0] == 421
    finally:
        srv.stop()
    srv = ViewServer(hub, ctl, parse_view_address("127.0.0.1:0"))
    srv.start()
    try:  # bound to loopback: another machine's address in Host is not ours
        code, _ = _http("GET", f"http://127.0.0.1:{srv.port}/", headers={"Host": f"192.168.1.50:{srv.port}"})
        assert code == 421
    finally:
        srv.stop()


@pytest.mark.parametrize("bad", ["", "a/b", "user@host", "x y", "?", "#"])
def test_view_host_names_are_validated(bad):
    with pytest.raises(ValueError, match="view_host"):
        ViewServer(ViewHub(), Controls(), allowed_hosts=[bad])


def test_bodies_are_bounded_in_size_and_depth(view):
    srv, ctl = view
    url = f"http://127.0.0.1:{srv.port}/api/gains"
    h = {"Content-Type": "application/json"}
    deep = '{"master": ' + "[" * 5000 + "]" * 5000 + "}"
    code, body = _http("POST", url, data=deep, headers=h)
    assert code == 400 and "nested deeper" in body["error"]
    code, body = _http("POST", url, data=" " * 100_000, headers=h)
    assert code == 413
    code, body = _http("POST", url, data='{"master": 1' + "0" * 400 + "}", headers=h)
    assert code == 400 and "digits" in body["error"]
    code, body = _http("POST", url, data='{"master": 1e999}', headers=h)
    assert code == 400
    code, body = _http("POST", url, data=b"\xff\xfe{}", headers=h)
    assert code == 400
    assert ctl.gains.master == 1.0


def test_json_depth_counts_outside_strings():
    assert json_depth('{"a": [1, {"b": 2}]}') == 3
    assert json_depth('{"a": "[[[[[[[[[[[[[[[[["}') == 1
    assert json_depth(r'{"a": "\"[[[[[[[[[[[[["}') == 1
    assert json_depth("[" * 10**5) == 10**5  # measured without recursion
    assert json_depth('{"master": 1}') <= MAX_JSON_DEPTH


# ------------------------------------------------------------------------------ Chromium
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


@pytest.fixture(scope="module")
def rebinding_browser():
    """Chromium in which ``evil.example`` resolves to 127.0.0.1: the end state of a DNS-rebinding attack."""
    if CHROMIUM is None or DRIVER is None:
        pytest.skip("needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    from p3dof.view.scene import CHROMIUM_HEADLESS_FLAGS

    o = Options()
    for a in (*CHROMIUM_HEADLESS_FLAGS, "--host-resolver-rules=MAP evil.example 127.0.0.1"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    d = webdriver.Chrome(service=Service(DRIVER), options=o)
    d.set_script_timeout(20)
    yield d
    d.quit()


_ATTACK = """
const done = arguments[arguments.length - 1];
const out = {};
fetch('/api/gains', {method: 'POST', headers: {'Content-Type': 'application/json'}, body: '{"master": 1.5}'})
  .then(r => { out.gains = r.status; return fetch('/api/estop', {method: 'POST',
      headers: {'Content-Type': 'application/json'}, body: '{}'}); })
  .then(r => { out.estop = r.status; return fetch('/api/status'); })
  .then(r => { out.status = r.status;
    const ws = new WebSocket('ws://' + location.host + '/api/stream');
    ws.onmessage = () => { out.ws = 'open'; ws.close(); done(out); };
    ws.onerror = () => { out.ws = 'refused'; done(out); };
  })
  .catch(e => { out.error = String(e); done(out); });
"""


def test_in_chromium_a_rebound_page_can_neither_read_nor_drive_the_rig(view, rebinding_browser):
    srv, ctl = view
    b = rebinding_browser
    b.get(f"http://evil.example:{srv.port}/")  # the page itself: 421
    assert "does not answer for host" in b.page_source
    got = b.execute_async_script(_ATTACK)  # scripts of that origin, same-origin to the browser
    assert got == {"gains": 421, "estop": 421, "status": 421, "ws": "refused"}, got
    assert ctl.gains.master == 1.0 and not ctl.estop
    # the same script from the view's own page works: the policy refuses only foreign hosts
    b.get(f"http://127.0.0.1:{srv.port}/")
    got = b.execute_async_script(_ATTACK)
    assert got == {"gains": 200, "estop": 200, "status": 200, "ws": "open"}, got
    assert ctl.gains.master == 1.5 and ctl.estop
    ctl.reset_estop()
    ctl.set_gains(master=1.0)
    b.get("about:blank")


@pytest.mark.parametrize("name", ["*", "*.local", "-rig", "rig-", "a b", "x" * 64, "rig..lan", "rig/x"])
def test_view_host_must_name_a_host_wildcards_are_refused(name):
    from p3dof.exceptions import InvalidInputError
    from p3dof.view.policy import AccessPolicy, parse_view_address

    with pytest.raises(InvalidInputError, match="view_host") as e:
        AccessPolicy(parse_view_address("127.0.0.1:0"), allowed_hosts=[name])
    assert ("wildcards" in str(e.value)) == ("*" in name)
    for ok in ("myrig.local", "MyRig", "rig-1.lan", "192.168.1.5", "[::1]"):
        assert AccessPolicy(parse_view_address("127.0.0.1:0"), allowed_hosts=[ok]).allowed_hosts


def test_the_command_line_names_the_flag_of_a_refused_value():
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--duration", "1", "--view", "127.0.0.1:0", "--view-host", "*"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1 and r.stderr.startswith("p3dof: error: --view-host *: no wildcards"), r.stderr
    assert "Traceback" not in r.stderr
