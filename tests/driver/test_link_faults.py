"""Faults on the link: a misbehaving device (malformed frames, noise, silence, disconnects), a lossy
line in both directions, a device lost for good, and signals to the commands that run."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from p3dof.driver import Device, DeviceError
from p3dof.driver import protocol as P
from p3dof.driver.emulated import EmulatedDevice
from p3dof.driver.emulator import Emulator, Faults

pytest.importorskip("serial")
P3DOF = [sys.executable, "-m", "p3dof"]


class RogueDevice:
    """A TCP device that answers HELLO/CONFIGURE/ENABLE properly (so the driver connects) and then
    misbehaves as told: ``mode`` picks what it sends instead of good answers."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.good = EmulatedDevice()
        self.srv = socket.socket()
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(4)
        self.srv.settimeout(0.1)
        self.url = f"socket://127.0.0.1:{self.srv.getsockname()[1]}"
        self.connections = 0
        self.stop = threading.Event()
        self.misbehave = threading.Event()
        self.t = threading.Thread(target=self._serve, daemon=True)
        self.t.start()

    def _serve(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.srv.accept()
            except OSError:
                continue
            self.connections += 1
            self.good.parser.reset()
            self.good._expected = None
            conn.settimeout(0.02)
            with conn:
                while not self.stop.is_set():
                    try:
                        data = conn.recv(4096)
                        if not data:
                            break  # the driver closed the connection: accept the next one
                    except TimeoutError:
                        data = b""
                    except OSError:
                        break
                    try:
                        if not self.misbehave.is_set():
                            if data:
                                conn.sendall(self.good.receive(data))
                        elif self.mode == "malformed":
                            for f in P.Parser().feed(data):
                                conn.sendall(P.encode_frame(P.MsgType.ACK, 1, b""))  # empty ACK
                                conn.sendall(P.encode_frame(P.MsgType.NACK, 2, b"\x01"))  # 1-byte NACK
                                conn.sendall(P.encode_frame(0x99, 3, b"??"))  # unknown type
                                conn.sendall(self.good.receive(P.encode_frame(f.type, f.seq, f.payload)))
                        elif self.mode == "noise":
                            conn.sendall(os.urandom(64).replace(b"\xa5", b"\x00"))
                            time.sleep(0.01)
                        elif self.mode == "silence":
                            pass
                        elif self.mode == "hangup":
                            break
                    except OSError:
                        break

    def close(self) -> None:
        self.stop.set()
        self.t.join(timeout=2)
        self.srv.close()


@pytest.fixture
def rogue(request):
    r = RogueDevice(request.param)
    yield r
    r.close()


@pytest.mark.parametrize("rogue", ["malformed"], indirect=True)
def test_malformed_frames_are_counted_and_ignored(rogue):
    with Device(rogue.url, timeout=0.5) as dev:
        rogue.misbehave.set()
        for _ in range(30):
            dev.send_setpoint([0.1, 0.0, -0.1])
            time.sleep(0.01)
        dev.command(P.MsgType.ENABLE)  # still answered (the good answer follows the junk)
        assert dev.park(timeout=5)  # a 1-byte NACK does not make park() raise
        assert dev.stats.malformed >= 3
        assert all(t.is_alive() for t in dev._threads), "the reader thread died"
        assert dev.stats.reconnects == 0  # junk is not a lost link when valid frames come too


@pytest.mark.parametrize("rogue", ["noise", "silence", "hangup"], indirect=True)
def test_no_valid_frame_means_reconnect(rogue):
    dev = Device(rogue.url, timeout=0.3, max_backoff=0.2)
    dev.open()
    try:
        rogue.misbehave.set()
        end = time.monotonic() + 5
        while time.monotonic() < end and dev.stats.reconnects == 0:
            dev.send_setpoint([0.0, 0.0, 0.0])
            time.sleep(0.02)
        assert dev.stats.reconnects >= 1, f"{rogue.mode}: no reconnect (noise must not count as life)"
        assert dev.lost_for() > 0 or dev.wait_connected(0)  # down (or already back for hangup)
        assert all(t.is_alive() for t in dev._threads)
        rogue.misbehave.clear()  # the device comes back: the driver reconnects and handshakes
        assert dev.wait_connected(5)
        assert dev.lost_for() == 0.0
    finally:
        dev.close(park=False)


def test_emulator_refuses_bad_configure_and_lives():
    with Emulator("tcp") as emu, Device(emu.url) as dev:
        for bad in ((0, 8, 200, 1600, 8000, 500), (200, 3, 200, 1600, 8000, 500), (200, 8, 0, 1600, 8000, 500)):
            with pytest.raises(DeviceError, match="BAD_VALUE"):
                dev.command(P.MsgType.CONFIGURE, P.CONFIGURE.pack(*bad))
        assert dev.request_status().has(P.Flags.CONFIGURED)  # the old configuration stands
        dev.send_setpoint([0.05, 0.0, 0.0])


def test_a_repeated_command_is_answered_without_acting_twice():
    d = EmulatedDevice()
    d.receive(P.encode_frame(P.MsgType.HELLO, 1, b"\x01"))
    d.receive(P.Config().encode(2))
    d.receive(P.encode_frame(P.MsgType.ENABLE, 3))
    a = d.receive(P.encode_frame(P.MsgType.HOME, 4))
    b = d.receive(P.encode_frame(P.MsgType.HOME, 4))  # retransmission (its ACK was lost)
    assert P.Parser().feed(a)[0].payload == P.Parser().feed(b)[0].payload  # the same ACK again
    assert d.duplicates == 1 and d.lost == 0
    d.receive(P.encode_setpoint(6, (5, 5, 5)))  # frame 5 lost on the way
    d.receive(P.encode_frame(P.MsgType.DISABLE, 5))  # ... it was a command, retried late
    assert d.lost == 1 and d.enabled is False  # counted once, executed once


def test_device_lost_for_good_ends_the_run_with_exit_4(tmp_path):
    emu = Emulator("tcp")
    emu.start()
    proc = subprocess.Popen(
        [*P3DOF, "run", "--source", "sample", "--device", emu.url, "--device-grace", "0.5", "--duration", "20"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(3.0)
    emu.stop()  # the device is gone and does not come back
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 4, (out, err)
    assert "device lost at t =" in err and "platform state unknown" in err
    assert "Traceback" not in err


def _run_through_lossy_link(tmp_path: Path, seed: int) -> dict:
    faults = Faults(drop=0.002, corrupt=0.002, tx_drop=0.002, tx_corrupt=0.002, seed=seed)
    with Emulator("tcp", faults=faults) as emu:
        r = subprocess.run(
            [*P3DOF, "run", "--source", "sample", "--duration", "1.5", "--device", emu.url, "--json"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, r.stdout + r.stderr
        assert "Traceback" not in r.stderr
        s = json.loads(r.stdout)
        assert emu.bytes_dropped + emu.bytes_corrupted > 0  # the link really was lossy
        assert emu.device.positions == [0, 0, 0] and not emu.device.enabled  # parked and disabled
    return s


@pytest.mark.parametrize("seed", [1, 2])
def test_runs_through_a_lossy_link_in_both_directions(tmp_path, seed):
    s = _run_through_lossy_link(tmp_path, seed)
    assert s["limit_violations"] == 0 and s["device"]["setpoints_sent"] >= 1


@pytest.mark.slow
def test_ten_lossy_runs_in_a_row_into_p3dof_emulate(tmp_path):
    """The done-when of issue 9: `p3dof emulate` flipping bits and dropping bytes both ways, ten
    `p3dof run --device` sessions in a row, every command answered (exit 0, parked)."""
    port = _free_tcp_port()
    log = tmp_path / "emu.log"
    faults = ["--drop", "0.002", "--corrupt", "0.002", "--tx-drop", "0.002", "--tx-corrupt", "0.002", "--seed", "5"]
    emu = subprocess.Popen(
        [*P3DOF, "emulate", "--tcp", str(port), *faults, "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(2.0)
        retries = 0
        for i in range(10):
            r = subprocess.run(
                [
                    *P3DOF,
                    "run",
                    "--source",
                    "sample",
                    "--duration",
                    "2",
                    "--device",
                    f"socket://127.0.0.1:{port}",
                    "--json",
                ],
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert r.returncode == 0 and "Traceback" not in r.stderr, (i, r.stdout[-500:], r.stderr[-2000:])
            s = json.loads(r.stdout)
            assert s["limit_violations"] == 0 and s["device"]["setpoints_sent"] >= 1, s
            retries += s["device"]["retries"]
        print(f"10 runs through a lossy link into p3dof emulate: {retries} command retries in all")
    finally:
        emu.send_signal(signal.SIGTERM)
        out, err = emu.communicate(timeout=20)
    assert emu.returncode == 0 and "CRC errors" in out, err


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


# ------------------------------------------------------------------------------- signals


def _wait_for(path: Path, cond, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"{path} never got ready")


def _forza_sender(port: int, stop: threading.Event) -> None:
    from p3dof.telemetry import forza

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    k = 0
    while not stop.is_set():
        s.sendto(forza.encode_forza(ts_ms=10 * k, accel_xyz=(0.1, 0.2, 0.3)), ("127.0.0.1", port))
        k += 1
        time.sleep(0.01)
    s.close()


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL], ids=["TERM", "HUP", "KILL"])
def test_record_keeps_what_it_got(tmp_path, sig):
    from p3dof.telemetry import read_recording

    port = _free_udp_port()
    out = tmp_path / "lap.csv.gz"
    proc = subprocess.Popen(
        [*P3DOF, "record", "--source", f"forza://127.0.0.1:{port}", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    stop = threading.Event()
    t = threading.Thread(target=_forza_sender, args=(port, stop), daemon=True)
    t.start()
    try:
        _wait_for(out, lambda: out.stat().st_size > 2000)  # a few flushes have happened
        time.sleep(1.2)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        stop.set()
        t.join()
    samples, rejected = read_recording(out)  # a valid gzip even after SIGKILL (gzip members)
    assert len(samples) > 50 and not rejected, (len(samples), rejected)
    ts = np.array([s.t for s in samples])
    assert np.all(np.diff(ts) > 0)
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == 0, err
        assert "Traceback" not in err and "wrote" in err


def test_sigterm_during_a_device_run_parks_disables_and_writes(tmp_path):
    with Emulator("tcp") as emu:
        out = tmp_path / "run"
        proc = subprocess.Popen(
            [*P3DOF, "run", "--source", "sample", "--device", emu.url, "--out", str(out), "--json"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        _wait_for(out / "motors.csv", lambda: emu.device.accepted > 150)
        assert any(emu.device.positions)
        proc.send_signal(signal.SIGTERM)
        o, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        s = json.loads(o)
        assert s["interrupted"] is True and s["limit_violations"] == 0
        assert emu.device.positions == [0, 0, 0] and not emu.device.enabled  # parked, then disabled
        rows = (out / "motors.csv").read_text().splitlines()
        assert rows[0].startswith("t_s,desired1_rad") and len(rows) > 150
        assert (out / "fig8_desired_vs_actual.png").exists()


def test_sigkill_during_run_leaves_a_readable_motors_csv(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([*P3DOF, "run", "--source", "sample", "--out", str(out)], stderr=subprocess.DEVNULL)
    f = out / "motors.csv"
    _wait_for(f, lambda: len(f.read_text().splitlines()) > 150)
    proc.kill()
    proc.wait(timeout=10)
    rows = f.read_text().splitlines()
    assert len(rows) > 150 and len(rows[1].split(",")) == len(rows[0].split(","))
    np.testing.assert_allclose(float(rows[2].split(",")[0]) - float(rows[1].split(",")[0]), 0.01, atol=1e-12)
