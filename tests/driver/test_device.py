"""Driver against the emulator over a real pty and over socket:// on loopback."""

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from p3dof.driver import Device, DeviceError, DeviceRefusedError, ProtocolMismatchError, Refusal
from p3dof.driver import protocol as P
from p3dof.driver.emulated import EmulatedDevice
from p3dof.driver.emulator import Emulator, Faults, Transport
from p3dof.exceptions import InvalidInputError
from p3dof.model.limits import MotorLimits

pytest.importorskip("serial")


def _stream(dev, n=60, dt=0.01, amp=15.0):
    sent = []
    for i in range(n):
        a = np.radians([amp * math.sin(i / 15), 0.5 * amp, -0.5 * amp]) * min(1.0, i / 20)
        sent.append(dev.send_setpoint(a))
        time.sleep(dt)
    return np.array(sent)


def _wait(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("mode", ["pty", "tcp"])
def test_stream_setpoints_positions_follow(mode, tmp_path):
    log = tmp_path / "emu.csv"
    with Emulator(mode, log=str(log)) as emu:
        if mode == "pty":
            assert emu.url.startswith("/dev/pts/") and os.path.exists(emu.url)
        else:
            assert emu.url.startswith("socket://127.0.0.1:")
        with Device(emu.url) as dev:
            assert dev.hello.protocol == P.PROTOCOL_VERSION and dev.hello.n_motors == 3
            sent = _stream(dev)
            last = sent[-1]
            assert _wait(lambda: dev.request_status() and np.allclose(dev.positions, last, atol=1e-9))
            assert dev.flush()
            s = dev.request_status()
            assert s.has(P.Flags.ENABLED) and s.has(P.Flags.CONFIGURED)
            assert s.accepted == dev.stats.setpoints_sent and s.rejected == 0 and s.lost == 0
        # closing parked the platform and disabled it
        assert emu.device.positions == [0, 0, 0] and not emu.device.enabled
    rows = log.read_text().splitlines()
    assert rows[0].startswith("t_s,seq,target1_steps") and len(rows) - 1 >= dev.stats.setpoints_sent


def test_version_mismatch_is_refused():
    with Emulator("tcp", protocol_version=99) as emu:
        dev = Device(emu.url)
        with pytest.raises(ProtocolMismatchError, match=r"v3.*v99"):
            dev.open()


def test_safety_layer_clamps_limits_and_rate():
    with Emulator("tcp") as emu, Device(emu.url, limits=MotorLimits(rate=1.0)) as dev:
        start = time.monotonic()
        q = dev.send_setpoint([2.0, -2.0, 0.0])  # way beyond +-45 deg and a huge jump
        assert np.all(np.abs(q) <= math.pi / 4 + 1e-12)
        # even the first setpoint is rate-limited from the position the device reported
        assert np.max(np.abs(q)) <= 1.0 * 0.1 + dev.step_angle
        assert dev.stats.clamped_limit >= 1
        prev, prev_start = q, start
        for _ in range(20):
            start = time.monotonic()
            q = dev.send_setpoint([0.7, -0.7, 0.7])
            end = time.monotonic()
            # the layer's own clock read lies inside each call: the interval it allowed is at most
            # from the previous call's start to this one's end (a busy machine cannot fail this)
            assert np.all(np.abs(q - prev) <= 1.0 * min(end - prev_start, 0.1) + 2 * dev.step_angle)
            prev, prev_start = q, start
            time.sleep(0.01)
        assert dev.stats.clamped_rate >= 10
        with pytest.raises(DeviceError, match="finite"):
            dev.send_setpoint([float("nan"), 0, 0])
        # the device's own soft limit backs the host's
        assert emu.device.config.soft_limit_steps == int(math.pi / 4 / dev.step_angle + 1e-9)


def test_estop_stops_at_once_and_blocks_setpoints():
    with Emulator("tcp") as emu, Device(emu.url, limits=MotorLimits(rate=3.0)) as dev:
        for _ in range(30):
            dev.send_setpoint([0.7, 0.7, 0.7])
            time.sleep(0.01)
        dev.estop()
        frozen = list(emu.device.positions)
        time.sleep(0.2)
        assert emu.device.positions == frozen  # not a step more
        assert emu.device.estop and not emu.device.enabled
        assert any(frozen)  # it was moving
        with pytest.raises(DeviceError, match="e-stop"):
            dev.send_setpoint([0, 0, 0])
        # the device refuses setpoints too while e-stopped
        assert dev.request_status().has(P.Flags.ESTOP)
        dev.reset_estop()
        assert not dev.request_status().has(P.Flags.ESTOP)


def test_disconnect_and_reconnect():
    with Emulator("tcp", faults=Faults(disconnect_after=40)) as emu, Device(emu.url, timeout=0.3) as dev:
        _stream(dev, n=30)
        assert _wait(lambda: emu.disconnects == 1, 3)
        assert _wait(lambda: dev.stats.reconnects >= 1 and dev.wait_connected(0.1), 5)
        _stream(dev, n=30)
        assert _wait(lambda: dev.request_status() is not None and dev.status.accepted > 0)
        assert emu.device.enabled
    assert dev.stats.reconnects >= 1


@pytest.mark.parametrize("faults", [Faults(drop=0.01, seed=1), Faults(corrupt=0.01, seed=2), Faults(delay=0.002)])
def test_fault_injection_every_lost_frame_is_counted(faults):
    with Emulator("tcp") as emu:
        dev = Device(emu.url, timeout=2.0)
        dev.open()  # on a clean link, then the faults start
        emu.faults.drop, emu.faults.corrupt, emu.faults.delay = faults.drop, faults.corrupt, faults.delay
        emu._rng.seed(faults.seed)
        _stream(dev, n=200, dt=0.005)
        time.sleep(0.2)
        emu.faults.drop = emu.faults.corrupt = 0.0  # let the books settle on a clean link
        dev.request_status()
        dev._shutdown()  # no more frames from the host (its writer also sends status requests)
        time.sleep(0.2)  # let the emulator handle what is in flight
        d = emu.device
        sent = dev.stats.frames_sent
    # every frame the host put on the wire was either handled by the device or counted as lost
    # (the device sees the gap in the sequence numbers); CRC/framing errors show why
    assert d.frames_ok + d.lost == sent
    if faults.drop or faults.corrupt:
        assert d.lost > 0 and d.parser.crc_errors + d.parser.framing_errors + d.parser.length_errors > 0
    assert d.accepted + d.rejected <= dev.stats.setpoints_sent <= d.accepted + d.rejected + d.lost


def test_watchdog_on_the_device_eases_home():
    with Emulator("tcp") as emu:
        dev = Device(emu.url, config=P.Config(watchdog_ms=200))
        dev.open()
        _stream(dev, n=30)
        assert any(emu.device.positions)
        assert _wait(lambda: emu.device.watchdog and emu.device.positions == [0, 0, 0], 5)
        assert dev.request_status().has(P.Flags.WATCHDOG)
        dev.close(park=False)


def test_no_watchdog_alarm_while_resting_at_zero():
    with Emulator("tcp") as emu:
        dev = Device(emu.url, config=P.Config(watchdog_ms=100))
        dev.open()
        time.sleep(0.5)  # enabled, at zero, no setpoints: nothing to ease home
        assert not dev.request_status().has(P.Flags.WATCHDOG)
        dev.close(park=False)


def test_emulated_device_logic_without_transport():
    d = EmulatedDevice()
    rx = P.Parser()
    out = rx.feed(d.receive(P.encode_setpoint(1, [10, 10, 10])))
    assert out[0].type == P.MsgType.NACK and P.NACK.unpack(out[0].payload)[2] == P.Refusal.NOT_ENABLED
    rx.feed(d.receive(P.encode_frame(P.MsgType.ENABLE, 2)))
    out = rx.feed(d.receive(P.encode_setpoint(3, [9999, 0, 0])))
    assert P.NACK.unpack(out[0].payload)[2] == P.Refusal.OUT_OF_LIMITS
    out = rx.feed(d.receive(P.encode_frame(0x55, 4)))
    assert P.NACK.unpack(out[0].payload)[2] == P.Refusal.UNKNOWN_TYPE
    assert d.rejected == 2 and d.lost == 0


def test_cli_emulator_device_commands_and_run(tmp_path):
    log = tmp_path / "emu.csv"
    emu = subprocess.Popen(
        [sys.executable, "-m", "p3dof", "emulate", "--tcp", "0", "--log", str(log), "--duration", "60"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        lines = [emu.stdout.readline() for _ in range(2)]
        url = lines[1].split()[-1]
        assert url.startswith("socket://127.0.0.1:")
        r = subprocess.run(
            [sys.executable, "-m", "p3dof", "device", "status", url, "--json"],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["protocol"] == P.PROTOCOL_VERSION
        r = subprocess.run(
            [sys.executable, "-m", "p3dof", "device", "jog", url, "--motor", "2", "--deg", "10"],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert r.returncode == 0, r.stderr
        reached = float(r.stdout.split("motor 2 at ")[1].split()[0])
        step = 0.225  # one 1/8 microstep of a 1.8 deg motor
        assert reached == pytest.approx(round(10.0 / step) * step, abs=1e-3), r.stdout  # exactly on the step
        for action in ("home", "park"):
            r = subprocess.run(
                [sys.executable, "-m", "p3dof", "device", action, url], capture_output=True, text=True, timeout=30
            )
            assert r.returncode == 0, r.stdout + r.stderr
        r = subprocess.run(
            [sys.executable, "-m", "p3dof", "run", "--source", "sample", "--device", url, "--duration", "3", "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        dev = s["device"]
        why = json.dumps(s, indent=1)
        assert dev["device_rejected"] == 0 and dev["device_lost"] == 0 and dev["device_crc_errors"] == 0, why
        assert s["limit_violations"] == 0 and s["rate_violations"] == 0, why
        assert s["tracking_rms_deg"] < 2.0, why  # the emulated positions follow the commands
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    rows = log.read_text().splitlines()
    assert len(rows) > 250, len(rows)


def test_request_status_answers_this_request_not_an_earlier_periodic_one():
    # Periodic STATUS_REQUESTs every millisecond: a reply to one of them is usually on its way when
    # request_status() asks; the status it returns must still count every setpoint written before.
    with Emulator("tcp") as emu, Device(emu.url, status_interval=0.001) as dev:
        for k in range(30):
            dev.send_setpoint(np.radians([0.5 * (k % 5), 0.0, 0.0]))
            assert dev.flush()
            s = dev.request_status()
            assert s is not None and s.accepted == dev.stats.setpoints_sent, k


class _OldFirmware(EmulatedDevice):
    """A device from before CONFIG_REQUEST: it refuses it as an unknown type."""

    def _dispatch(self, f):
        if f.type == P.MsgType.CONFIG_REQUEST:
            return self._nack(f, P.Refusal.UNKNOWN_TYPE)
        return super()._dispatch(f)


def test_a_refusal_is_an_error_with_its_reason_and_command(caplog):
    """A NACK raises DeviceRefusedError: the refused command and the protocol's reason as values;
    the host recognises firmware without CONFIG_REQUEST by the reason, not by the message."""
    with Emulator("tcp", device=_OldFirmware()) as emu, Device(emu.url) as dev:
        assert dev.device_config is None  # nothing to compare with, and it streams all the same
        assert any("cannot report its configuration" in r.getMessage() for r in caplog.records)
        with pytest.raises(DeviceRefusedError) as ei:  # a switch above its home
            dev.command(P.MsgType.SET_HOME, P.SET_HOME.pack(0, 0, 0, 5, -9, -9, *([100] * 12)))
        e = ei.value
        assert isinstance(e, DeviceError) and e.url == emu.url
        assert e.command is P.MsgType.SET_HOME and e.reason is Refusal.BAD_VALUE
        assert str(e) == f"{emu.url}: device refused SET_HOME: BAD_VALUE"
        assert dev.move_to(np.radians([2.0, -2.0, 1.0]), timeout=5)


def test_configuration_is_given_at_construction():
    """The watchdog, limits and actuators are constructor arguments; the configuration follows them."""
    dev = Device("loop://", watchdog=0.3, limits=MotorLimits(math.radians(30), math.pi))
    assert dev.cfg.watchdog_ms == 300 and dev.cfg.soft_limit_steps == 133  # 30 deg at 1.8 deg / 8
    assert Device("loop://", watchdog=0).cfg.watchdog_ms == 0 and Device("loop://").cfg.watchdog_ms == 500
    for bad in (-0.1, 66.0, float("nan"), "1", True):
        with pytest.raises(InvalidInputError, match="watchdog"):
            Device("loop://", watchdog=bad)
    with pytest.raises(AttributeError):
        dev.cfg = P.Config()
    with pytest.raises(AttributeError):
        dev.limits = MotorLimits()
    dev.set_zero_offsets(np.radians([1.0, -1.0, 0.5]))
    assert np.allclose(np.degrees([m.zero_offset for m in dev.actuators.motors]), [1.0, -1.0, 0.5])
    for bad in ([0.0, 0.0], [0.0, float("nan"), 0.0]):
        with pytest.raises(InvalidInputError, match="zero offsets"):
            dev.set_zero_offsets(bad)


def test_emulator_transport_is_an_enum():
    with Emulator(Transport.TCP) as emu:
        assert emu.mode is Transport.TCP and emu.url.startswith("socket://")
    emu = Emulator("tcp")  # its value does too
    assert emu.mode is Transport.TCP
    emu.stop()
    with pytest.raises(ValueError, match="mode must be 'pty' or 'tcp'"):
        Emulator("serial")


def test_a_second_host_session_is_not_a_retransmission_nor_a_loss():
    """Two hosts in turn on one device (no reset between them, as over TCP or with DTR off): the
    second's HELLO may carry the same SEQ as the first's last command; it starts its own books, so
    nothing is answered from the cache nor counted lost. A status-only session does not configure."""
    with Emulator("tcp") as emu:
        for _ in range(3):
            d = Device(emu.url, configure=False, enable=False)
            d.open()
            st = d.request_status()
            d.close(park=False)
            assert st is not None
            with pytest.raises(DeviceError, match="status only"):
                d.send_setpoint([0.0, 0.0, 0.0])
        assert emu.device.lost == 0 and not emu.device.configured
