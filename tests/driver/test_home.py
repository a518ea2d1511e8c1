"""One zero on both sides (issue 26 parts 1 and 2), in the emulator: a rig file with zero offsets
parks, homes (with and without switches), eases out of a watchdog and releases a jog at crank 0 as
the rig defines it (protocol v3 SET_HOME: each motor's home in steps), and homing follows the rig's
``[homing]`` table (crank degrees through each motor's microsteps and gear). The same on the
firmware in simavr: tests/firmware/test_firmware.py."""

import json
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dof.cli import main
from p3dof.driver import Device, DeviceError
from p3dof.driver import protocol as P
from p3dof.driver.emulated import EmulatedDevice
from p3dof.driver.emulator import Emulator
from p3dof.model.actuators import Homing
from p3dof.model.rig import Rig, RigError, load_toml, template
from p3dof.model.rigschema import HOMING_KEYS as _HOMING

OFFSETS = (2.025, -1.35, 0.9)  # the rig: offsets in deg


def rig_text(extra="", offsets=OFFSETS, microsteps=8, gear=1.0):
    t = template()
    t = t.replace("microsteps = 8 ", f"microsteps = {microsteps} ").replace("gear_ratio = 1.0", f"gear_ratio = {gear}")
    motors = "".join(f"\n[actuators.motor{n}]\nzero_offset_deg = {o}\n" for n, o in enumerate(offsets, 1))
    return t.replace("# [actuators.motor2]\n# direction = -1\n", motors) + extra


@pytest.fixture
def rig_file(tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text(rig_text())
    return p


def _deg(dev):
    return np.degrees(dev.actuators.from_steps(dev.request_status().positions))


def test_set_home_round_trip_and_validation():
    c = P.HomeConfig((10, -5, 0), (-300, -300, -300), (400, 500, 600), (100, 100, 100), (40, 41, 42), (900, 900, 900))
    assert P.HomeConfig.decode(c.payload()) == c and len(c.payload()) == P.SET_HOME.size == 36
    assert P.frame_bytes(P.MsgType.SET_HOME) == 43
    bad = P.HomeConfig((0, 0, 0), (10, -210, -210))  # motor 1's switch above its home
    assert any("motor 1" in p for p in bad.problems())
    with pytest.raises(P.ProtocolError, match="SET_HOME"):
        bad.payload()
    assert P.HomeConfig(seek_speed=(30000, 1, 1)).problems(25000)  # faster than the step engine
    assert P.HomeConfig(backoff=(40, 40, 1300)).problems()  # backing off farther than a seek may go
    with pytest.raises(P.ProtocolError):
        P.HomeConfig.decode(b"\x00" * 35)


def _rig(offsets=OFFSETS, microsteps=8, gear=1.0, **homing):
    d = load_toml(rig_text(offsets=offsets, microsteps=microsteps, gear=gear))
    d["homing"].update(homing)
    return Rig.from_dict(d)


def test_rig_homing_table_in_crank_degrees():
    assert _rig().homing == Homing()  # the template's values are the defaults
    d = load_toml(rig_text())
    d["actuators"]["motor2"]["direction"] = -1
    flipped = Rig.from_dict(d)  # the default switch sits on the side homing seeks: negative steps
    assert math.degrees(flipped.homing.switch_at[1]) == pytest.approx(47.25)
    assert all(
        s < h
        for s, h in zip(*(Device.from_rig(flipped, "loop://").home_config().__dict__[k] for k in ("switch_at", "home")))
    )
    r = _rig(
        microsteps=16,
        gear=15,
        seek_speed_deg_s=30,
        reseek_speed_deg_s=5,
        backoff_deg=2,
        max_travel_deg=60,
        switch_at_deg=[-50, -51, -52],
    )
    assert math.degrees(r.homing.max_travel) == pytest.approx(60)
    assert math.degrees(r.homing.switch_at[2]) == pytest.approx(-52)
    c = Device.from_rig(r, "loop://").home_config()
    per_deg = 200 * 16 * 15 / 360  # microsteps per crank degree
    assert c.seek_speed == (round(30 * per_deg),) * 3 and c.backoff == (round(2 * per_deg),) * 3
    assert c.max_travel == (round(60 * per_deg),) * 3
    assert c.home == r.actuators.to_steps(np.zeros(3))
    assert c.switch_at == r.actuators.to_steps(np.radians([-50, -51, -52]))
    for bad, what in (
        ({"seek_speed_deg_s": 500}, "seek_speed_deg_s"),  # above the rig's max_speed_deg_s
        ({"max_travel_deg": -1}, "max_travel_deg"),
        ({"max_travel_deg": float("nan")}, "max_travel_deg"),
        ({"switch_at_deg": "low"}, "switch_at_deg"),
        ({"switch_at_deg": [1, 2]}, "switch_at_deg"),
        ({"speed": 3}, "unknown key"),
    ):
        with pytest.raises(RigError, match=what):
            _rig(**bad)


def test_a_switch_on_the_wrong_side_is_a_clear_error():
    """(Only for a device with switches; to one without, the switch position means nothing.)"""
    r = _rig(offsets=(0, 0, 0), switch_at_deg=10)
    emu = Emulator("tcp", device=EmulatedDevice(switches=(-210, -210, -210)))
    with emu, pytest.raises(DeviceError, match=r"switch_at of motor 1.*not below its home"):
        Device.from_rig(r, emu.url).open()


def test_park_home_watchdog_and_jog_release_go_to_crank_zero(rig_file, capsys):
    rig = Rig.load(rig_file)
    home = rig.actuators.to_steps(np.zeros(3))
    assert home == (-9, 6, -4)  # 2.025 / -1.35 / 0.9 deg at 0.225 deg per microstep
    with Emulator("tcp") as emu:
        with Device.from_rig(rig, emu.url) as dev:
            assert dev.hello.protocol == 3 and dev.home_steps == home
            for _ in range(30):
                dev.send_setpoint(np.radians([10, -8, 5]))
                time.sleep(0.01)
            assert dev.park(timeout=10)
            assert np.abs(_deg(dev)).max() <= math.degrees(dev.step_angle)  # crank 0 within one step
            assert emu.device.positions == list(home) and emu.device.homed
            dev.move_to(np.radians([6, 6, 6]), timeout=10)
            assert dev.home(timeout=10)  # no switches: to crank 0
            assert np.abs(_deg(dev)).max() <= math.degrees(dev.step_angle)
            dev.move_to(np.radians([-6, 3, 6]), timeout=10)
            time.sleep(rig.link.watchdog + 0.8)  # silent host: the watchdog eases to crank 0
            s = dev.request_status()
            assert s.has(P.Flags.WATCHDOG) and s.positions == home
        # the CLI: `device park`, `device status` read 0/0/0 within one step
        assert (
            main(["device", "jog", emu.url, "--rig", str(rig_file), "--motor", "2", "--deg", "5", "--hold", "0.2"]) == 0
        )
        assert emu.device.positions == list(home)  # the jog's release parked at crank 0
        assert main(["device", "park", emu.url, "--rig", str(rig_file)]) == 0
        capsys.readouterr()
        assert main(["device", "status", emu.url, "--rig", str(rig_file), "--json"]) == 0
        st = json.loads(capsys.readouterr().out)
        assert max(abs(a) for a in st["positions_deg"]) <= 0.225, st["positions_deg"]


def test_level_then_park_goes_to_the_new_zero(rig_file):
    """Changed offsets (what `device level` / `set-zero` do) are sent again before the park."""
    rig = Rig.load(rig_file)
    with Emulator("tcp") as emu, Device.from_rig(rig, emu.url) as dev:
        dev.set_zero_offsets(np.radians([1.0, 1.0, 1.0]))
        assert dev.park(timeout=10)
        assert emu.device.home_config.home == dev.actuators.to_steps(np.zeros(3)) == (-4, -4, -4)
        assert np.abs(_deg(dev)).max() <= math.degrees(dev.step_angle)


def test_switch_homing_lands_at_crank_zero_and_a_missing_switch_stops_within_the_travel(tmp_path):
    rig = _rig(switch_at_deg=-20.0, max_travel_deg=40.0)
    hc = Device.from_rig(rig, "loop://").home_config()
    # where the switches physically are: where the rig says (-20 deg in the rig's frame = steps)
    start = (30, -25, 12)  # the shafts' real positions at power-up [steps from the rig's frame]
    d = EmulatedDevice(switches=hc.switch_at, start=start)
    with Emulator("tcp", device=d) as emu, Device.from_rig(rig, emu.url) as dev:
        assert dev.home(timeout=30)
        assert [d.real_position(n) for n in range(3)] == list(hc.home)  # really at crank 0
        assert np.abs(_deg(dev)).max() <= math.degrees(dev.step_angle)
    d = EmulatedDevice(switches=(hc.switch_at[0], None, hc.switch_at[2]), start=(0, 0, 0))
    with Emulator("tcp", device=d) as emu:
        dev = Device.from_rig(rig, emu.url)
        dev.open()
        with pytest.raises(DeviceError, match="motor 2's switch never triggered"):
            dev.home(timeout=30)
        travel = round(40.0 / 0.225)
        assert d.home_pulses[1] == travel  # stopped after exactly the configured 40 deg
        dev.close(park=False)


def test_a_v2_device_keeps_its_step_zero_and_the_host_says_so(rig_file, caplog):
    rig = Rig.load(rig_file)
    d = EmulatedDevice(protocol_version=2)
    with Emulator("tcp", device=d) as emu, Device.from_rig(rig, emu.url) as dev:
        assert dev.hello.protocol == 2 and dev.home_steps == (0, 0, 0)
        assert "parks and homes at its step 0" in caplog.text
        assert dev.park(timeout=5) and d.positions == [0, 0, 0]


@settings(max_examples=200)
@given(st.binary(min_size=0, max_size=48))
def test_garbled_set_home_is_refused_never_half_taken(payload):
    d = EmulatedDevice()
    before = d.home_config
    out = P.Parser().feed(d.receive(P.encode_frame(P.MsgType.SET_HOME, 1, payload)))
    (f,) = out
    if f.type == P.MsgType.ACK:
        assert d.home_config == P.HomeConfig.decode(payload) and not d.home_config.problems(d.max_step_rate)
    else:
        assert f.type == P.MsgType.NACK and d.home_config == before


@settings(max_examples=100)
@given(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(sorted(_HOMING)))
def test_any_homing_number_is_taken_or_named(value, key):
    try:
        _rig(**{key: value})
    except RigError as e:
        assert f"homing.{key}" in str(e)
