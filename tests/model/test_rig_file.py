"""Your own rig: the rig file, --rig on every command, actuators (microsteps, gear, direction,
offsets) end to end into the emulator, calibration (set-zero, manual jog, level), soft start."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomllib

import p3dof
from p3dof.cli import main
from p3dof.driver import Device, DeviceError
from p3dof.driver import protocol as P
from p3dof.driver.emulated import EmulatedDevice
from p3dof.driver.emulator import Emulator
from p3dof.model.actuators import Actuator, Actuators
from p3dof.model.rig import Rig, RigError, save_offsets, template
from p3dof.runtime.motor import StepperSettings
from p3dof.runtime.sinks import SimulatedMotors

P3DOF = [sys.executable, "-m", "p3dof"]

OTHER = """\
# the rig of the tests: another geometry and drive train
[rig]
name = "test seat"

[geometry]
R_mm = 300
r_mm = 220
l1_mm = 95
l2_mm = 250
motor_limit_deg = 40   # tighter than the paper's

[actuators]
full_steps_per_rev = 200
microsteps = 16
gear_ratio = 2.0
max_speed_deg_s = 120
max_accel_deg_s2 = 1200

[actuators.motor2]
direction = -1
zero_offset_deg = 1.5

[actuators.motor3]
zero_offset_deg = -0.75

[link]
watchdog_ms = 400

[park]
heave_mm = -5
"""


@pytest.fixture
def rig_file(tmp_path) -> Path:
    f = tmp_path / "rig.toml"
    f.write_text(OTHER)
    return f


def test_template_is_valid_and_the_defaults():
    assert p3dof.Rig is Rig
    r = Rig.from_dict(tomllib.loads(template()))
    assert r.geometry == p3dof.TABLE_I and r.solver == "closed-form" and r.park == p3dof.Target()
    assert r.actuators[0].microsteps == 8 and r.limits.position == pytest.approx(math.radians(45))


def test_load_other_rig(rig_file):
    r = Rig.load(rig_file)
    g = r.geometry
    assert (g.R, g.r, g.l1, g.l2) == pytest.approx((0.3, 0.22, 0.095, 0.25))
    assert g.motor_limit == pytest.approx(math.radians(40))
    a2 = r.actuators[1]
    assert a2.direction == -1 and a2.gear_ratio == 2.0 and a2.microsteps == 16
    assert a2.zero_offset == pytest.approx(math.radians(1.5))
    assert r.actuators[0].zero_offset == 0.0 and r.link.watchdog == pytest.approx(0.4)
    assert r.limits.rate == pytest.approx(math.radians(120)) and r.park.heave == pytest.approx(-0.005)


def test_every_problem_is_listed_at_once(tmp_path):
    bad = (
        OTHER.replace("l2_mm = 250", "l2_mm = 20")  # too short to assemble at home
        .replace("R_mm = 300", "R = 0.3")  # wrong units: metres under a name without a unit
        .replace("microsteps = 16", "microsteps = 6")
        .replace("direction = -1", "direction = 2")
        .replace("watchdog_ms = 400", "watchdog_ms = -1")
        .replace("heave_mm = -5", "heave_mm = -400")  # a park pose out of reach
    )
    bad = bad.replace("l1_mm = 95\n", "")  # a missing key a physical rig must state
    f = tmp_path / "bad.toml"
    f.write_text(bad + "\n[nonsense]\nx = 1\n")
    with pytest.raises(RigError) as ei:
        Rig.load(f)
    text = "\n".join(ei.value.problems)
    for key in (
        "geometry.R: unknown key",
        "geometry.l1_mm: missing",
        "geometry.R_mm: missing",
        "geometry.l2_mm",
        "actuators.microsteps",
        "actuators.motor2.direction",
        "link.watchdog_ms",
        "[nonsense]",
    ):
        assert key in text, (key, text)
    # the CLI prints them all and fails
    rc = main(["rig", "check", str(f)])
    assert rc == 1
    f2 = tmp_path / "park.toml"
    f2.write_text(OTHER.replace("heave_mm = -5", "heave_mm = -200"))
    with pytest.raises(RigError, match="park"):
        Rig.load(f2)


def test_rig_init_check_show(tmp_path, capsys, monkeypatch):
    f = tmp_path / "new.toml"
    assert main(["rig", "init", "--out", str(f)]) == 0
    assert "# p3dof rig file" in f.read_text()
    assert main(["rig", "init", "--out", str(f)]) == 1  # no silent overwrite
    capsys.readouterr()
    assert main(["rig", "check", str(f), "--json"]) == 6  # valid, but it cannot hold the payload: one verdict
    d = json.loads(capsys.readouterr().out)
    assert d["valid"] and d["workspace"]["heave_up_mm"] > 60 and len(d["cueing_demand_peak_deg_s"]) == 3
    # Table I on direct drive cannot hold 95 kg (~30 N m per motor); a 10:1 gear can
    assert d["holding_verdict"].startswith("NOT ENOUGH") and min(d["holding_torque_at_home_Nm"]) > 25
    assert not d["can_hold_payload"]
    assert main(["rig", "check", str(f)]) == 6
    first = capsys.readouterr().out.splitlines()[0]
    assert "valid, but its motors CANNOT HOLD the 95 kg payload" in first and "exit 6" in first
    assert (
        "cannot hold a" in f.read_text().splitlines()[1] + f.read_text().splitlines()[2]
    )  # the template says so first
    geared = tmp_path / "geared.toml"
    geared.write_text(f.read_text().replace("gear_ratio = 1.0 ", "gear_ratio = 10.0 ", 1))
    assert main(["rig", "check", str(geared)]) == 0
    assert "N m pull-out torque at 30 rpm (the curve's slowest point): ok" in capsys.readouterr().out
    monkeypatch.setenv("P3DOF_RIG", str(f))
    assert main(["rig", "show"]) == 0
    assert "my seat" in capsys.readouterr().out
    monkeypatch.delenv("P3DOF_RIG")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    (tmp_path / "cfg" / "p3dof").mkdir(parents=True)
    (tmp_path / "cfg" / "p3dof" / "rig.toml").write_text(OTHER)
    assert main(["rig", "show"]) == 0
    assert "test seat" in capsys.readouterr().out  # the per-user default file


def test_geometry_commands_follow_the_rig_and_flags_override(rig_file, capsys):
    assert main(["urdf", "--rig", str(rig_file)]) == 0
    urdf = capsys.readouterr().out
    assert "R=0.3 r=0.22 l1=0.095 l2=0.25" in urdf and "motor_limit=0.698131" in urdf
    assert main(["urdf", "--rig", str(rig_file), "--l2", "260"]) == 0
    assert "l2=0.26" in capsys.readouterr().out
    assert main(["workspace", "--rig", str(rig_file), "--json"]) == 0
    ws = json.loads(capsys.readouterr().out)
    ref = p3dof.model.workspace.extents(p3dof.Platform(Rig.load(rig_file).geometry)).as_human()
    assert ws["heave_up_mm"] == pytest.approx(ref["heave_up_mm"])
    assert main(["ik", "--rig", str(rig_file), "--heave", "100"]) == 2  # its own limits
    assert main(["fk", "--rig", str(rig_file), "--motors", "0", "0", "42"]) == 2  # beyond its 40 deg


def test_actuator_steps_round_trip():
    a = Actuators(
        (
            Actuator(microsteps=16, gear_ratio=2.0),
            Actuator(microsteps=16, gear_ratio=2.0, direction=-1, zero_offset=0.02),
            Actuator(microsteps=16),
        )
    )
    th = np.radians([10.0, -7.5, 33.0])
    steps = a.to_steps(th)
    assert steps[0] == round(2.0 * th[0] / (2 * math.pi / 3200))
    assert steps[1] == round(-2.0 * (th[1] - 0.02) / (2 * math.pi / 3200))
    np.testing.assert_allclose(a.from_steps(steps), th, atol=max(m.crank_step for m in a.motors))
    with pytest.raises(p3dof.InvalidInputError, match="microsteps"):
        Actuators((Actuator(microsteps=8), Actuator(microsteps=16), Actuator(microsteps=8)))


def test_the_rig_drives_the_emulator_with_its_steps(rig_file, tmp_path):
    """demo, run into `p3dof emulate --rig`: the logged steps are the rig's actuator mapping of the
    commanded angles, and the motion stays inside the rig's own +-40 deg."""
    rig = Rig.load(rig_file)
    log = tmp_path / "emu.csv"
    emu = subprocess.Popen(
        [*P3DOF, "emulate", "--tcp", "0", "--rig", str(rig_file), "--log", str(log)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = None
        for _ in range(50):
            line = emu.stdout.readline()
            if "device status" in line:
                url = line.split()[-1]
                break
        assert url and url.startswith("socket://"), url
        out = tmp_path / "run"
        r = subprocess.run(
            [
                *P3DOF,
                "run",
                "--source",
                "sample",
                "--duration",
                "4",
                "--device",
                url,
                "--rig",
                str(rig_file),
                "--out",
                str(out),
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        # counts of messages, not of ticks: a loaded machine sends fewer setpoints (latest wins), never wrong ones
        sent = s["device"]["setpoints_sent"]
        assert s["limit_violations"] == 0 and sent >= 1
        rows = np.loadtxt(out / "motors.csv", delimiter=",", skiprows=1, ndmin=2)
        cmd = rows[:, 4:7]
        assert np.abs(cmd).max() <= math.radians(40) + 1e-12  # the rig's own limit
        expected = {rig.actuators.to_steps_within(c, rig.limits.position) for c in cmd} | {
            (0, 0, 0)
        }  # inside the limit
        # motor 2 is reversed: its steps have the opposite sign of its crank angle
        moving = np.abs(cmd[:, 1]) > math.radians(3)
        assert moving.any()
        sign = np.sign([rig.actuators.to_steps(c)[1] for c in cmd[moving]])
        assert np.all(sign == -np.sign(cmd[moving, 1]))
        # the device was configured from the rig: 16 microsteps, its soft limit and speeds
        r = subprocess.run(
            [*P3DOF, "device", "status", url, "--rig", str(rig_file), "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
    finally:
        emu.terminate()
        emu.wait(timeout=20)
    # the emulator received the rig's step mapping of what the host commanded: every setpoint it
    # accepted (its log, complete once it has closed) is one of the host's commands in steps
    # (before and after it the moves to and from the park pose, which motors.csv does not hold).
    # Counts of ticks are not asserted: a loaded machine sends fewer setpoints (latest wins), never others.
    emu_rows = np.loadtxt(log, delimiter=",", skiprows=1, ndmin=2)
    targets = [tuple(int(v) for v in t) for t in emu_rows[:, 2:5]]
    assert 1 <= len(targets) <= sent
    known = [t in expected for t in targets]
    first = known.index(True)
    end = known.index(False, first) if False in known[first:] else len(known)
    driven = targets[first:end]
    commanded = [rig.actuators.to_steps_within(c, rig.limits.position) for c in cmd]
    it = iter(commanded)
    assert all(t in it for t in driven)  # in the order the host commanded them (a subsequence)
    assert any(t[1] != 0 for t in driven)
    # and the run ended parked: the last setpoint is the park pose in the rig's steps
    park = rig.actuators.to_steps(p3dof.Platform(rig.geometry).inverse(rig.park).motor_angles)
    assert np.abs(np.subtract(targets[-1], park)).max() <= 1, (targets[-1], park)


def test_host_refuses_a_device_running_another_configuration():
    class Stubborn(EmulatedDevice):
        def _dispatch(self, f):
            if f.type == P.MsgType.CONFIGURE:
                return self._ack(f)  # says yes, keeps its own configuration
            return super()._dispatch(f)

    emu = Emulator("tcp")
    emu.device = Stubborn()
    with emu, pytest.raises(DeviceError, match=r"another configuration: .*microsteps 8 \(device\) vs 16"):
        Device(emu.url, actuators=Actuators.uniform(Actuator(microsteps=16))).open()


def test_set_zero_persists_offsets_keeping_comments(rig_file):
    with Emulator("tcp") as emu:
        rig = Rig.load(rig_file)
        with Device.from_rig(rig, emu.url) as dev:
            for _ in range(100):
                dev.send_setpoint([0.05, -0.03, 0.0])
                time.sleep(0.01)
            assert dev.move_to([0.05, -0.03, 0.0], timeout=5)
            dev.manual(True)  # as after levelling by jogging: the device holds (no watchdog)
            before = dev.actuators.from_steps(dev.request_status().positions)
            dev.close(park=False)
        rc = main(["device", "set-zero", emu.url, "--rig", str(rig_file), "--motor", "1", "--yes"])
        assert rc == 0
    text = rig_file.read_text()
    assert "# tighter than the paper's" in text  # comments kept
    new = Rig.load(rig_file)
    assert new.actuators[0].zero_offset == pytest.approx(-before[0], abs=1e-6)
    assert new.actuators[1].zero_offset == pytest.approx(math.radians(1.5))  # untouched
    save_offsets(rig_file, {3: 2.25})
    assert Rig.load(rig_file).actuators[2].zero_offset == pytest.approx(math.radians(2.25))
    with pytest.raises(RigError):
        save_offsets(rig_file, {3: 999.0})


def test_jog_holds_in_manual_mode_then_parks(capsys):
    import threading

    with Emulator("tcp") as emu:
        seen: list[tuple[float, bool, bool, int]] = []
        stop = threading.Event()

        def watch():
            d = emu.device
            while not stop.is_set():
                seen.append((time.monotonic(), d.manual, d.watchdog, d.positions[1]))
                time.sleep(0.01)

        t = threading.Thread(target=watch)
        t.start()
        rc = main(["device", "jog", emu.url, "--motor", "2", "--deg", "10", "--hold", "0.8"])
        stop.set()
        t.join()
        out = capsys.readouterr().out
        assert rc == 0 and "motor 2 at +9.900 deg" in out  # the microstep nearest 10 deg
        held = [s for s in seen if s[1] and s[3] == 44]
        assert held and held[-1][0] - held[0][0] > 0.6  # held in place longer than the 0.5 s watchdog
        assert not any(s[2] for s in seen if s[1])  # ... which manual mode suspended
        assert emu.device.positions == [0, 0, 0] and not emu.device.manual  # leaving parked
        assert not emu.device.enabled and not emu.device.watchdog  # ... and disabled: no alarm left behind
        assert main(["device", "jog", emu.url, "--motor", "1", "--deg", "60"]) == 1  # refused
        assert main(["device", "jog", emu.url, "--motor", "1", "--deg", "60", "--clamp", "--hold", "0"]) == 0
        assert "clamped to +45" in capsys.readouterr().err


def test_level_session_through_a_terminal(rig_file, tmp_path):
    """The interactive levelling session, driven through a real pty: select motor 3, raise it 4 steps
    of 0.5 deg, save, quit."""
    import pty
    import select

    with Emulator("tcp") as emu:
        master, slave = pty.openpty()
        proc = subprocess.Popen(
            [*P3DOF, "device", "level", emu.url, "--rig", str(rig_file)],
            stdin=slave,
            stdout=slave,
            stderr=slave,
            close_fds=True,
        )
        os.close(slave)
        buf = b""

        def read_until(marker: bytes, timeout: float = 20.0) -> None:
            nonlocal buf
            end = time.monotonic() + timeout
            while marker not in buf and time.monotonic() < end:
                r, _, _ = select.select([master], [], [], 0.1)
                if r:
                    try:
                        buf += os.read(master, 4096)
                    except OSError:
                        break
            assert marker in buf, buf.decode(errors="replace")[-2000:]

        read_until(b"keys:")
        for key in (b"3", b"]", b"+", b"+", b"+", b"+"):
            os.write(master, key)
            time.sleep(0.3)
        read_until(b"step 0.5 deg")
        os.write(master, b"s")
        read_until(b"offsets saved")
        os.write(master, b"q")
        proc.wait(timeout=30)
        os.close(master)
        assert proc.returncode == 0
    r = Rig.load(rig_file)
    # motor 3 started at step 0, i.e. at its old offset (-0.75 deg), and was raised 2 deg to +1.25 deg;
    # that position is now its zero: offset -0.75 - 1.25 = -2.0 deg (to a microstep of 0.05625 deg)
    assert math.degrees(r.actuators[2].zero_offset) == pytest.approx(-2.0, abs=0.06)
    assert math.degrees(r.actuators[0].zero_offset) == pytest.approx(0.0, abs=0.06)
    # motors 1 and 2 did not move: they sat at step 0, which the levelled pose now calls 0 too
    assert math.degrees(r.actuators[1].zero_offset) == pytest.approx(0.0, abs=0.06)


def test_device_list_runs(capsys):
    assert main(["device", "list", "--json"]) == 0
    assert isinstance(json.loads(capsys.readouterr().out), list)


def test_soft_start_eases_in_after_a_pause():
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import GameState, ReplaySource, TelemetrySample

    def session():
        out = []
        for i in range(400):
            t = i * 0.01
            state = GameState.PAUSED if 1.0 <= t < 2.0 else GameState.DRIVING
            out.append(TelemetrySample(t, (-9.0, 6.0, 0.0), state=state))  # hard braking in a left turn
        return out

    def run(ramp):
        pipe = Pipeline(ReplaySource(session()), ramp_time=ramp)
        rep = pipe.run_offline(progress=False)
        return rep

    soft, hard = run(2.0), run(0.0)
    i = int(2.0 / 0.01)  # resume
    jump_soft = np.abs(np.diff(soft.target[i - 1 : i + 5], axis=0)).max()
    jump_hard = np.abs(np.diff(hard.target[i - 1 : i + 5], axis=0)).max()
    assert jump_soft < 0.2 * jump_hard, (jump_soft, jump_hard)
    assert soft.summary.limit_violations == 0


def test_emulator_homes_to_its_switches_and_fails_without_one():
    start = (250, -60, 90)
    d = EmulatedDevice(switches=(-210, -210, -210), start=start)
    with Emulator("tcp", device=d) as emu, Device(emu.url) as dev:
        assert dev.has_switches
        assert dev.home(timeout=20)
        assert [emu.device.real_position(n) for n in range(3)] == [0, 0, 0]  # really at the zero
        # seek + back off + re-seek, then to zero: at least the distance to the switch and back
        for n in range(3):
            assert d.home_pulses[n] >= start[n] + 210 + 2 * d.HOME_BACKOFF
        st = dev.request_status()
        assert st.inputs == 0 and st.homing_failed == 0
    d2 = EmulatedDevice(switches=(-210, None, -210), start=(0, 0, 0))
    with Emulator("tcp", device=d2) as emu, Device(emu.url) as dev:
        with pytest.raises(DeviceError, match="motor 2's switch never triggered"):
            dev.home(timeout=20)
        assert not d2.enabled and d2.homing_failed == 2
        dev.close(park=False)


def test_emulator_limit_switch_and_estop_loop():
    d = EmulatedDevice(switches=(-60, -60, -60), estop_input=True)
    with Emulator("tcp", device=d) as emu, Device(emu.url) as dev:
        for _ in range(200):  # drive motor 1 down into its switch (60 microsteps below zero)
            dev.send_setpoint([-0.6, 0.0, 0.0])
            time.sleep(0.01)
            if d.limit_hit:
                break
        assert d.limit_hit and d.switch_triggered(0) and d.positions[0] == -60  # stopped where it opened
        rejected = d.rejected
        dev.send_setpoint([-0.6, 0.0, 0.0])
        assert dev.flush() and dev.request_status().rejected > rejected  # refused until re-homed
        d.open_estop_loop()
        time.sleep(0.05)
        st = dev.request_status()
        assert st.has(P.Flags.ESTOP) and st.estop_input and not st.has(P.Flags.ENABLED)
        with pytest.raises(DeviceError, match="ESTOP_ACTIVE"):
            dev.reset_estop()
        d.open_estop_loop(False)
        dev.reset_estop()
        dev.close(park=False)


def test_emulate_cli_with_switches(capsys):
    import threading

    from p3dof.cli import main as cli

    t = threading.Thread(
        target=cli,
        args=(["emulate", "--tcp", "0", "--duration", "0.3", "--switch-at=-210,none,-210", "--start", "5,5,5"],),
    )
    t.start()
    t.join(timeout=10)
    assert "p3dof device emulator" in capsys.readouterr().out
    assert cli(["emulate", "--switch-at=1,2", "--duration", "0.1"]) == 1


def test_demo_follows_the_rig(rig_file, capsys):
    assert main(["demo", "--rig", str(rig_file), "--duration", "3", "--out", str(rig_file.parent / "d"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["limit_violations"] == 0
    assert max(abs(v) for m in s["motors_deg"].values() for v in m.values()) <= 40.0 + 1e-9
    rows = np.loadtxt(rig_file.parent / "d" / "motors.csv", delimiter=",", skiprows=1)
    rate = np.abs(np.diff(rows[:, 4:7], axis=0)).max() / 0.01
    assert rate <= math.radians(120) * (1 + 1e-12)  # the rig's own speed limit


def test_device_home_cli_with_switches(capsys):
    d = EmulatedDevice(switches=(-210, -210, None), start=(20, 20, 20))
    with Emulator("tcp", device=d) as emu:
        assert main(["device", "home", emu.url, "--timeout", "20"]) == 4
        assert "motor 3's switch never triggered" in capsys.readouterr().err
    d = EmulatedDevice(switches=(-210, -210, -210), start=(20, -20, 0))
    with Emulator("tcp", device=d) as emu:
        assert main(["device", "home", emu.url, "--timeout", "20"]) == 0
        assert "home reached" in capsys.readouterr().out


def test_the_stepper_model_of_a_rig_file_is_its_mounting_and_slowest_motor(tmp_path):
    """The simulated motors of a rig file take motor 1's drive train (steps, microsteps, gear) as
    the Actuator itself, and the slowest motor's speed and acceleration; the built-in rig keeps the
    paper-like model."""
    path = tmp_path / "rig.toml"
    path.write_text(
        template()
        .replace("gear_ratio = 1.0 ", "gear_ratio = 3.0 ")
        .replace(
            "# [actuators.motor2]\n# direction = -1",
            "[actuators.motor2]\nmax_speed_deg_s = 90.0\nmax_accel_deg_s2 = 900.0",
        )
    )
    rig = Rig.load(path)
    st = SimulatedMotors.for_rig(rig).settings
    assert st.actuator is rig.actuators[0] and st == StepperSettings.slowest(rig.actuators)
    assert (st.max_speed, st.max_accel) == (pytest.approx(math.radians(90.0)), pytest.approx(math.radians(900.0)))
    assert st.step_angle == pytest.approx(2 * math.pi / (200 * 8 * 3.0)) == pytest.approx(rig.actuators[0].crank_step)
    assert SimulatedMotors.for_rig(Rig()).settings == StepperSettings()
    assert (StepperSettings().max_speed, StepperSettings().max_accel) == (1.2, 10.0)
