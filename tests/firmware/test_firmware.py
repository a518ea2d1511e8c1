"""The real firmware, compiled for the ATmega328P, running on simavr, driven by the host driver
over the pty simavr bridges UART0 to."""

import itertools
import math
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from p3dof.driver import Device, DeviceError
from p3dof.driver import protocol as P
from p3dof.driver.emulated import MAX_STEP_RATE

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "firmware"
PTY = "/tmp/simavr-uart0"

missing = [t for t in ("avr-gcc", "avr-size", "make") if shutil.which(t) is None]
if not Path("/usr/share/arduino/Arduino.mk").exists():
    missing.append("arduino-mk")
if not Path("/usr/include/simavr/sim_avr.h").exists():
    missing.append("libsimavr-dev")
pytestmark = pytest.mark.skipif(
    bool(missing), reason=f"firmware toolchain missing ({', '.join(missing)}); .ci/run installs it"
)


def _build(out, flags=""):
    r = subprocess.run(
        ["make", "-C", str(FW), f"OBJDIR={out}/build", f"EXTRA_FLAGS={flags}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return out / "build" / "p3dof_controller.elf"


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    out = tmp_path_factory.mktemp("fw")
    r = subprocess.run(["make", "-C", str(FW), f"OBJDIR={out}/build"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    elf = out / "build" / "p3dof_controller.elf"
    sim = out / "p3dof_sim"
    r = subprocess.run(
        [
            "gcc",
            "-O2",
            "-I/usr/include/simavr",
            "-o",
            str(sim),
            str(FW / "sim" / "harness.c"),
            "-lsimavrparts",
            "-lsimavr",
            "-lpthread",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    return elf, sim, out


@pytest.fixture
def firmware(build):
    elf, sim, out = build
    log = out / f"steps-{time.monotonic_ns()}.log"
    proc = subprocess.Popen([str(sim), str(elf), str(log)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    end = time.monotonic() + 10
    while time.monotonic() < end and not os.path.exists(PTY):
        time.sleep(0.05)
    assert os.path.exists(PTY), "simavr did not create its pty"
    yield PTY, log, proc
    proc.terminate()
    proc.wait(timeout=10)


def _counts(log):
    last = [ln for ln in log.read_text().strip().splitlines() if not ln.startswith("#")][-1].split()
    return [int(x) for x in last[1:]]


def test_fits_the_atmega328p(build):
    elf, _, _ = build
    r = subprocess.run(["avr-size", "--format=avr", "--mcu=atmega328p", str(elf)], capture_output=True, text=True)
    flash = int(re.search(r"Program:\s+(\d+)", r.stdout).group(1))
    ram = int(re.search(r"Data:\s+(\d+)", r.stdout).group(1))
    assert flash < 32256 - 2048 and ram < 1024, r.stdout  # room for the bootloader and the stack


def test_handshake_stream_and_step_pulses(firmware):
    url, log, _ = firmware
    with Device(url, reset_wait=0) as dev:
        assert dev.hello.protocol == P.PROTOCOL_VERSION and dev.hello.firmware == (0, 3, 0)
        assert dev.max_step_rate == MAX_STEP_RATE == 25_000  # config.h: STEP_TICK_HZ / 2; the emulator the same
        for i in range(190):  # the last 40 hold the final target (the device watchdog wants a stream)
            dev.send_setpoint(np.radians([20 * math.sin(min(i, 150) / 30), 12, -8]) * min(1.0, i / 40))
            time.sleep(0.01)
        assert dev.flush()
        s = dev.request_status()
        assert s.accepted == dev.stats.setpoints_sent and s.rejected == 0 and s.lost == 0 and s.crc_errors == 0
        assert s.positions == s.targets and s.has(P.Flags.ENABLED) and s.has(P.Flags.CONFIGURED)
        assert abs(s.positions[1] - round(math.radians(12) / dev.step_angle)) <= 1
        time.sleep(0.1)
        # the STEP/DIR pulses the chip emitted add up to the positions it reports
        assert _counts(log) == list(s.positions)
    time.sleep(0.1)
    assert _counts(log) == [0, 0, 0]  # close() parked it


def test_soft_limit_estop_and_garbage(firmware):
    url, log, _ = firmware
    with Device(url, reset_wait=0) as dev:
        dev._send(P.MsgType.SETPOINT, P.SETPOINT.pack(999, 0, 0))  # bypassing the host's clamp
        s = dev.request_status()
        assert s.rejected == 1 and s.has(P.Flags.LIMIT_HIT) and s.positions == (0, 0, 0)
        dev._port.write(b"\xa5\x5a\x06\x02\x07garbage-bytes\x00\xff" * 3)  # garbled frames
        s = dev.request_status()
        assert s.crc_errors + s.framing_errors > 0
        for _ in range(40):
            dev.send_setpoint([0.6, 0.6, 0.6])
            time.sleep(0.01)
        dev.estop()
        frozen = dev.request_status().positions
        time.sleep(0.3)
        s = dev.request_status()
        assert s.positions == frozen and any(frozen) and s.has(P.Flags.ESTOP) and not s.has(P.Flags.ENABLED)
        assert _counts(log) == list(frozen)
        dev.reset_estop()
        assert dev.park(timeout=10)


def test_firmware_watchdog_eases_home(firmware):
    url, log, _ = firmware
    dev = Device(url, reset_wait=0, config=P.Config(watchdog_ms=300))
    dev.open()
    for _ in range(30):
        dev.send_setpoint([-0.3, 0.3, 0.2])
        time.sleep(0.01)
    assert any(dev.request_status().positions)
    end = time.monotonic() + 5
    while time.monotonic() < end and dev.request_status().positions != (0, 0, 0):
        time.sleep(0.05)
    s = dev.request_status()
    assert s.positions == (0, 0, 0) and s.has(P.Flags.WATCHDOG)
    time.sleep(0.1)
    assert _counts(log) == [0, 0, 0]  # the pulses took the shafts back to 0 too
    dev.close(park=False)


def test_firmware_validates_configure_and_answers_repeats_once(firmware):
    url, _, _ = firmware
    import threading

    from p3dof.driver import DeviceError

    with Device(url, reset_wait=0) as dev:
        with pytest.raises(DeviceError, match="BAD_VALUE"):
            dev.command(P.MsgType.CONFIGURE, P.CONFIGURE.pack(0, 8, 200, 1600, 8000, 500))  # 0 steps/rev
        with pytest.raises(DeviceError, match="BAD_VALUE"):
            dev.command(P.MsgType.CONFIGURE, P.CONFIGURE.pack(200, 3, 200, 1600, 8000, 500))  # 3 microsteps
        before = dev.request_status()
        first, second = threading.Event(), threading.Event()
        seq = dev._send(P.MsgType.ENABLE, waiter=first)
        assert first.wait(2)
        dev._send(P.MsgType.ENABLE, waiter=second, seq=seq)  # the same frame again: a retransmission
        assert second.wait(2)  # answered again
        after = dev.request_status()
        assert after.lost == before.lost == 0  # a repeat is not a gap in the SEQ books
        assert P.Capability.RETRANSMIT & dev.hello.capabilities
        top = dev.max_step_rate
        with pytest.raises(DeviceError, match="BAD_VALUE"):  # more than the step engine gives
            dev.command(P.MsgType.CONFIGURE, P.CONFIGURE.pack(200, 8, 200, top + 1, 8000, 500))
        dev.command(P.MsgType.CONFIGURE, P.CONFIGURE.pack(200, 8, 200, top, 8000, 500))  # the maximum is fine
        _, got = P.decode_config(dev.command(P.MsgType.CONFIG_REQUEST).payload)
        assert got.max_speed == top
        dev.command(P.MsgType.HELLO, P.HELLO.pack(1))  # a v1 host gets the v1 reply, without the rate
        assert dev.hello.protocol == 1 and dev.max_step_rate is None


def test_three_motors_at_20000_microsteps_per_s_while_status_and_setpoints_stream(firmware):
    """All three motors at 20 000 microsteps/s at once (the step log's 20 ms windows of simulated
    time), every pulse accounted for, STATUS answered during the move, and not one byte lost of a
    500 Hz setpoint stream."""
    from p3dof.model.actuators import Actuator, Actuators

    url, log, _ = firmware
    rate = 20_000
    act = Actuators.uniform(Actuator(full_steps_per_rev=200, microsteps=16, gear_ratio=10.0))  # 4000 = 45 deg
    with Device(url, reset_wait=0, actuators=act, config=P.Config(200, 16, 1, rate, 4_000_000, 0)) as dev:
        assert dev.max_step_rate >= rate and dev.cfg.soft_limit_steps == 4000
        sent, moving = 0, []
        for target in ((3900, -3900, 3900), (-3900, 3900, -3900), (0, 0, 0)):
            end = time.monotonic() + 20
            while time.monotonic() < end:
                for _ in range(10):  # setpoints at ~500 Hz (the same target, bypassing the host's rate clamp)
                    dev._send(P.MsgType.SETPOINT, P.SETPOINT.pack(*target))
                    sent += 1
                    time.sleep(0.002)
                s = dev.request_status()
                if s.positions == target:
                    break
                moving.append(s.positions)
            assert s.positions == target, (s.positions, target)
        s = dev.request_status()
        # every setpoint arrived and was accepted; a stray byte hunted over at the sync (the simulated
        # link under a loaded host) is counted, not a lost frame
        assert (s.accepted, s.lost, s.crc_errors, s.rejected) == (sent, 0, 0, 0), s
        print(f"framing: {s.framing_errors} bytes skipped while hunting for a sync")
        # STATUS was answered while the motors were under way
        assert sum(1 for p in moving if 0 < abs(p[0]) < 3900) >= 3
        time.sleep(0.1)
        assert _counts(log) == [0, 0, 0]  # every pulse accounted for
    rows = [[float(x) for x in ln.split()] for ln in log.read_text().splitlines() if not ln.startswith("#")]
    per_window = [
        [abs(b[m] - a[m]) for m in (1, 2, 3)] for a, b in itertools.pairwise(rows) if abs(b[0] - a[0] - 0.02) < 1e-6
    ]
    full = [w for w in per_window if min(w) >= rate * 0.02 - 1]  # all three at full speed in the same 20 ms
    assert len(full) >= 6, max(per_window)  # three moves of 7800 steps: ~0.39 s at full speed each
    assert max(max(w) for w in per_window) <= rate * 0.02 + 1  # never faster than configured


# ------------------------------------------------- homing switches and the hardware e-stop

SWITCH_AT = -210  # config.h: where each switch trips, microsteps from the zero


@pytest.fixture(scope="module")
def switch_build(build, tmp_path_factory):
    _, sim, _ = build
    return _build(tmp_path_factory.mktemp("fw-switches"), "-DP3DOF_SWITCHES=1 -DP3DOF_ESTOP_INPUT=1"), sim


def _start_sim(sim, elf, log, *args):
    if os.path.exists(PTY):
        os.unlink(PTY)
    proc = subprocess.Popen([str(sim), str(elf), str(log), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    end = time.monotonic() + 10
    while time.monotonic() < end and not os.path.exists(PTY):
        time.sleep(0.05)
    assert os.path.exists(PTY), "simavr did not create its pty"
    return proc


def _stop_sim(proc):
    proc.terminate()
    proc.wait(timeout=10)


def test_homing_to_switches_counts_the_pulses(switch_build, tmp_path):
    elf, sim = switch_build
    log = tmp_path / "steps.log"
    start = (300, -100, 50)  # where the shafts really are at power-up (the device counts from 0 there)
    proc = _start_sim(
        sim, elf, log, "--start", ",".join(map(str, start)), "--switch-at", f"{SWITCH_AT},{SWITCH_AT},{SWITCH_AT}"
    )
    try:
        with Device(PTY, reset_wait=0) as dev:
            assert dev.has_switches and P.Capability.ESTOP_INPUT & dev.hello.capabilities
            assert dev.home(timeout=30)
            s = dev.request_status()
            assert s.positions == (0, 0, 0) and s.homing_failed == 0 and not s.has(P.Flags.HOMING)
            time.sleep(0.1)
            # the shafts really are at the zero: start + net pulses == 0 for every motor
            assert [a + b for a, b in zip(start, _counts(log))] == [0, 0, 0], _counts(log)
    finally:
        _stop_sim(proc)


def test_homing_fails_when_a_switch_never_triggers(switch_build, tmp_path):
    from p3dof.driver import DeviceError

    elf, sim = switch_build
    proc = _start_sim(
        sim, elf, tmp_path / "steps.log", "--start", "100,100,100", "--switch-at", f"{SWITCH_AT},none,{SWITCH_AT}"
    )
    try:
        dev = Device(PTY, reset_wait=0)
        dev.open()
        with pytest.raises(DeviceError, match="motor 2's switch never triggered"):
            dev.home(timeout=30)
        s = dev.request_status()
        assert s.homing_failed == 2 and not s.has(P.Flags.ENABLED)  # the drivers went limp
        assert "HOMING_FAILED(motor 2)" in dev.report().flags
        dev.close(park=False)
    finally:
        _stop_sim(proc)


def test_estop_pin_stops_the_pulses_within_a_tick(switch_build, tmp_path):
    import signal

    elf, sim = switch_build
    log = tmp_path / "steps.log"
    proc = _start_sim(sim, elf, log)
    try:
        dev = Device(PTY, reset_wait=0)
        dev.open()
        for i in range(60):
            dev.send_setpoint(np.radians([0.5 * i, -0.4 * i, 0.3 * i]))
            time.sleep(0.01)
        assert any(_counts(log))
        proc.send_signal(signal.SIGUSR1)  # the e-stop loop opens
        time.sleep(0.5)
        s = dev.request_status()
        assert s.has(P.Flags.ESTOP) and not s.has(P.Flags.ENABLED) and s.estop_input
        lines = log.read_text().splitlines()
        mark = next(i for i, ln in enumerate(lines) if ln.startswith("# estop 1"))
        fields = lines[mark].split()
        at_open = [int(x) for x in fields[-3:]]
        after = [ln.split() for ln in lines[mark + 1 :] if not ln.startswith("#")]
        settled = {tuple(int(x) for x in a[1:]) for a in after}
        assert len(settled) == 1, settled  # no pulse in any later log line
        final = list(next(iter(settled)))
        # at most one pulse per motor after the loop opened: the planner stops within one 0.5 ms tick
        assert all(abs(a - b) <= 1 for a, b in zip(final, at_open)), (final, at_open)
        assert final == list(s.positions)  # the device stopped where it says
        with pytest.raises(Exception, match="ESTOP_ACTIVE"):
            dev.reset_estop()  # refused while the loop is open
        proc.send_signal(signal.SIGUSR2)
        time.sleep(0.1)
        dev.reset_estop()
        assert dev.park(timeout=10)
        dev.close(park=False)
    finally:
        _stop_sim(proc)


# ------------------------------------------- one zero on both sides (protocol v3 SET_HOME)


def _rig_with_offsets(**homing):
    """The template rig (8 microsteps, no gear: 0.225 deg per microstep) with zero offsets
    2.025 / -1.35 / 0.9 deg: crank 0 is at steps -9 / 6 / -4."""
    from p3dof.model.rig import Rig, load_toml, template

    d = load_toml(template())
    d["actuators"].update({f"motor{n}": {"zero_offset_deg": o} for n, o in zip((1, 2, 3), (2.025, -1.35, 0.9))})
    d["homing"].update(homing)
    return Rig.from_dict(d)


def _sim_at(sim, elf, tmp_path, *args):
    pty = str(tmp_path / "uart0")
    log = tmp_path / "steps.log"
    proc = subprocess.Popen([str(sim), str(elf), str(log), "--pty", pty, *args], stdout=subprocess.DEVNULL)
    end = time.monotonic() + 10
    while time.monotonic() < end and not os.path.exists(pty):
        time.sleep(0.05)
    assert os.path.exists(pty), "simavr did not create its pty"
    return proc, pty, log


def test_firmware_parks_homes_and_eases_to_the_rigs_crank_zero(build, tmp_path):
    """A rig file with zero offsets: park, HOME (no switches) and the watchdog's ease end at crank 0
    as the rig defines it, on the device's count and on the pulses it emitted."""
    elf, sim, _ = build
    rig = _rig_with_offsets()
    home = rig.actuators.to_steps(np.zeros(3))
    assert home == (-9, 6, -4)
    proc, pty, log = _sim_at(sim, elf, tmp_path)
    try:
        dev = Device.from_rig(rig, pty, reset_wait=0, watchdog=0.3)  # a short watchdog
        dev.open()
        assert dev.hello.protocol == 3 and dev.home_steps == home
        for _ in range(30):
            dev.send_setpoint(np.radians([10, -8, 5]))
            time.sleep(0.01)
        assert dev.park(timeout=10)
        s = dev.request_status()
        assert s.positions == home and s.has(P.Flags.HOMED)
        assert np.abs(np.degrees(dev.positions)).max() <= 0.225  # `device status` reads 0/0/0 within one step
        time.sleep(0.1)
        assert _counts(log) == list(home)  # the pulses took the shafts there
        assert dev.move_to(np.radians([4, 4, -4]), timeout=10)
        assert dev.home(timeout=10) and dev.request_status().positions == home  # HOME without switches
        assert dev.move_to(np.radians([-3, 3, 3]), timeout=10)
        end = time.monotonic() + 5  # silent host: the watchdog eases to crank 0
        while time.monotonic() < end and dev.request_status().positions != home:
            time.sleep(0.05)
        s = dev.request_status()
        assert s.positions == home and s.has(P.Flags.WATCHDOG)
        with pytest.raises(Exception, match="BAD_VALUE"):  # a switch above its home is refused
            dev.command(P.MsgType.SET_HOME, P.SET_HOME.pack(0, 0, 0, 5, -9, -9, *([100] * 12)))
        dev.close(park=False)
    finally:
        _stop_sim(proc)


def test_firmware_homes_to_switches_at_the_rigs_crank_zero_within_its_travel(switch_build, tmp_path):
    """With switches: the switch position (crank degrees from the rig) and the seek figures come
    from the rig's [homing]; homing ends at crank 0; a missing switch stops after exactly the
    configured travel."""
    elf, sim = switch_build
    rig = _rig_with_offsets(switch_at_deg=-20.0, max_travel_deg=40.0, seek_speed_deg_s=45.0)
    hc = Device.from_rig(rig, "loop://").home_config()
    start = (30, -25, 12)  # where the shafts really are at power-up (the device counts from 0 there)
    sw = ",".join(map(str, hc.switch_at))  # the switches really are where the rig says
    proc, pty, log = _sim_at(sim, elf, tmp_path, "--start", ",".join(map(str, start)), "--switch-at", sw)
    try:
        with Device.from_rig(rig, pty, reset_wait=0) as dev:
            assert dev.has_switches and dev.home(timeout=30)
            s = dev.request_status()
            assert s.positions == hc.home and s.homing_failed == 0
            time.sleep(0.1)
            assert [a + b for a, b in zip(start, _counts(log))] == list(hc.home)  # really at crank 0
    finally:
        _stop_sim(proc)
    missing = f"{hc.switch_at[0]},none,{hc.switch_at[2]}"
    proc, pty, log = _sim_at(sim, elf, tmp_path, "--switch-at", missing)
    try:
        dev = Device.from_rig(rig, pty, reset_wait=0)
        dev.open()
        with pytest.raises(DeviceError, match="motor 2's switch never triggered"):
            dev.home(timeout=30)
        time.sleep(0.1)
        travel = hc.max_travel[1]
        assert travel == round(40 / 0.225)
        # 40 deg, not a step more (the steps still queued when the planner counted the last are dropped)
        assert -travel <= _counts(log)[1] <= -travel + 5, (_counts(log), travel)
        dev.close(park=False)
    finally:
        _stop_sim(proc)


def test_device_park_then_status_read_crank_zero_on_the_firmware(build, tmp_path, capsys):
    """The issue's check through the CLI: a rig file with offsets 2.025 / -1.35 / 0.9 deg,
    `device jog` (released: parks), `device park`, then `device status` reads 0/0/0 within one step."""
    import json

    from p3dof.cli import main
    from p3dof.model.rig import template

    elf, sim, _ = build
    rig = tmp_path / "rig.toml"
    motors = "".join(f"\n[actuators.motor{n}]\nzero_offset_deg = {o}\n" for n, o in zip((1, 2, 3), (2.025, -1.35, 0.9)))
    rig.write_text(template().replace("# [actuators.motor2]\n# direction = -1\n", motors))
    proc, pty, log = _sim_at(sim, elf, tmp_path)
    try:
        assert main(["device", "jog", pty, "--rig", str(rig), "--motor", "1", "--deg", "6", "--hold", "0.2"]) == 0
        assert main(["device", "park", pty, "--rig", str(rig)]) == 0
        capsys.readouterr()
        assert main(["device", "status", pty, "--rig", str(rig), "--json"]) == 0
        st = json.loads(capsys.readouterr().out)
        assert max(abs(a) for a in st["positions_deg"]) <= 0.225, st
        time.sleep(0.1)
        assert _counts(log) == [-9, 6, -4]  # the pulses: crank 0 of each motor
    finally:
        _stop_sim(proc)
