"""Latency from a telemetry datagram's arrival to the setpoint frame written (issue 27 part 5): the
kernel's receive stamps, the run summary, the device link's measurement, the live view's status.
Only causality and bookkeeping are asserted (a latency is never negative, p50 <= p99 <= max, one
figure per datagram that reached the output), never how fast."""

from __future__ import annotations

import math
import platform
import socket
import sys
import time

import pytest

from p3dof.driver.emulator import Emulator
from p3dof.driver.sink import DeviceSink
from p3dof.latency import LatencyLog
from p3dof.runtime.controls import Controls
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import open_source
from p3dof.telemetry.base import enable_arrival_stamps, receive_stamped
from p3dof.telemetry.fake import FakeUdpSender
from p3dof.view.hub import ViewHub
from p3dof.view.policy import parse_view_address
from p3dof.view.server import ViewServer
from tests.games import _free_udp_port

KERNEL_STAMPS = sys.platform == "linux" and platform.machine().lower() in ("x86_64", "aarch64", "armv7l", "riscv64")


def _live_run(sink, duration=2.5, controls=None, observers=()):
    port = _free_udp_port()
    pipe = Pipeline(open_source(f"forza://127.0.0.1:{port}"), sink, rate=100, controls=controls, observers=observers)
    sender = FakeUdpSender("forza", "127.0.0.1", port, rate=60)
    sender.start()
    try:
        return pipe, pipe.run_realtime(duration=duration)
    finally:
        sender.stop()


def _check(d, to):
    assert d is not None and d["to"] == to, d
    assert d["n"] > 20 and d["clock"] == ("kernel" if KERNEL_STAMPS else "read"), d
    assert 0.0 <= d["p50_ms"] <= d["p99_ms"] <= d["max_ms"] and math.isfinite(d["max_ms"]), d


def test_a_datagram_is_stamped_when_it_arrives_not_when_it_is_read():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        stamped = enable_arrival_stamps(rx)
        assert stamped == KERNEL_STAMPS
        before = time.time()
        tx.sendto(b"abc", rx.getsockname())
        time.sleep(0.3)  # it waits in the socket buffer, as between two control ticks
        got = receive_stamped(rx, 64, "test", stamped)
        read = time.time()
    finally:
        rx.close()
        tx.close()
    assert [d for d, _ in got] == [b"abc"]
    arrived = got[0][1]
    assert before - 0.01 <= arrived <= read
    if stamped:  # the kernel's stamp is from the arrival, before the 0.3 s wait
        assert arrived < read - 0.2


def test_udp_to_the_device_reports_datagram_to_frame_written():
    with Emulator("pty") as emu:
        _, rep = _live_run(DeviceSink(emu.url))
    s = rep.summary
    _check(s.datagram_latency, "frame written to the device")
    assert s.datagram_latency["n"] <= s.telemetry["accepted"]  # one figure per datagram at most
    assert s.as_dict()["datagram_latency"] == s.datagram_latency  # in --json and run.json


def test_udp_to_the_stepper_model_reports_to_the_sink_and_a_replay_reports_none():
    _, rep = _live_run(None)
    _check(rep.summary.datagram_latency, "command handed to the sink")
    assert Pipeline(open_source("sample")).run_offline(duration=1.0, progress=False).summary.datagram_latency is None


def test_the_live_view_shows_it():
    ctl, hub = Controls(), ViewHub()
    port = _free_udp_port()
    pipe = Pipeline(open_source(f"forza://127.0.0.1:{port}"), rate=100, controls=ctl, observers=[hub])
    hub.pipeline = pipe
    server = ViewServer(hub, ctl, parse_view_address("127.0.0.1:0"), info={"mode": "live"})
    server.start()
    sender = FakeUdpSender("forza", "127.0.0.1", port, rate=60)
    sender.start()
    try:
        pipe.run_realtime(duration=2.0)
        server.refresh_status()
        st = server.current_status()
    finally:
        sender.stop()
        server.stop()
    _check(st["datagram_latency"], "command handed to the sink")


def test_a_clock_stepped_back_is_counted_not_reported():
    log = LatencyLog("frame written to the device")
    assert log.summary() is None
    log.add(-0.5)
    log.add(math.nan)
    assert log.summary() is None and log.clock_steps == 2
    log.add_since(None)
    for x in (0.001, 0.002, 0.010):
        log.add(x)
    s = log.summary()
    assert s is not None and s["n"] == 3 and s["max_ms"] == pytest.approx(10.0) and s["clock_steps"] == 2


def test_the_command_line_reports_it_in_json_and_run_json(tmp_path):
    import json
    import subprocess

    port = _free_udp_port()
    sender = FakeUdpSender("forza", "127.0.0.1", port, rate=60)
    sender.start()
    try:
        r = subprocess.run(
            [
                *(sys.executable, "-m", "p3dof", "run", "--source", f"forza://127.0.0.1:{port}"),
                *("--duration", "3", "--out", str(tmp_path / "out"), "--json"),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        sender.stop()
    assert r.returncode == 0, r.stderr
    _check(json.loads(r.stdout)["datagram_latency"], "command handed to the sink")
    _check(json.loads((tmp_path / "out" / "run.json").read_text())["datagram_latency"], "command handed to the sink")
