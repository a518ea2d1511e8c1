"""The motor library (datasheet curves, `p3dof motors`, `rig init --motor`), the truthful sizing
(beyond the datasheet curve, the best ratio when none is OK, servo RMS, the position signal of a
live run) and the fix that `size` finds: applied to the rig file, `size` says OK."""

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from p3dof.exceptions import InvalidInputError
from p3dof.model import motorlib
from p3dof.model.actuators import Actuator, Actuators
from p3dof.model.motorlib import MOTOR_34HS59, MotorKind, MotorSpec
from p3dof.model.rig import Rig, load_toml, template
from p3dof.sizing.dynamics import PlatformDynamics
from p3dof.sizing.gearing import MARGIN_OK, Fix
from p3dof.sizing.report import PositionSignal
from p3dof.sizing.torque import assess_run, assess_torque, position_signal

ROOT = Path(__file__).resolve().parents[2]
GEARED = ROOT / "examples" / "rig-geared-34hs59.toml"

# /work/shared/reference/motors.md: the maker's chart read to about +/-0.05 N m
CHART_RPM = [30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 360, 420, 450]
CHART_48 = [9.37, 8.5, 7.37, 6.02, 4.85, 4.26, 3.71, 3.11, 2.83, 2.53, 2.16, 1.85, 1.75]
CHART_60 = [9.11, 8.53, 8.14, 6.98, 6.00, 5.23, 4.66, 4.26, 3.69, 3.30, 2.81, 2.43, 2.14]


def _p3dof(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "p3dof", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def dyn():
    return PlatformDynamics()  # Table I, 95 kg


# ------------------------------------------------------------------------------ the library


@pytest.mark.parametrize("name", ["34HS59-5004S", "34HS59-5004D"])
@pytest.mark.parametrize(("volts", "chart"), [(48, CHART_48), (60, CHART_60)])
def test_the_34hs59_curves_are_the_makers_chart(name, volts, chart):
    m = motorlib.motor(name, volts)
    np.testing.assert_allclose(m.curve_rpm, CHART_RPM)
    np.testing.assert_allclose(m.curve_torque, chart, atol=0.05)
    assert m.holding_torque == 13.0 and m.rotor_inertia == pytest.approx(3.6e-4) and m.supply_v == volts
    assert "sorennohr/hod_ur" in m.source and "DM860T" in m.driver and not m.generic
    # the default motor is the paper's 34HS59-5004D on this curve at 48 V
    if name == "34HS59-5004D" and volts == 48:
        d = MotorSpec()
        assert (d.curve_rpm, d.curve_torque, d.holding_torque) == (m.curve_rpm, m.curve_torque, m.holding_torque)


def test_the_dynamics_docstring_names_modules_that_exist():
    import importlib
    import re

    import p3dof.sizing.dynamics

    doc = p3dof.sizing.dynamics.__doc__
    assert "motor_torque" not in doc and "forward dynamics with its own equality constraints, driven" not in doc
    for mod in re.findall(r":mod:`([\w.]+)`", doc):
        importlib.import_module(mod)


def test_every_library_motor_cites_its_source_and_servos_have_a_continuous_curve():
    lib = motorlib.library()
    assert {"34HS59-5004S", "34HS59-5004D"} <= set(lib) and any(m.kind == "servo" for m in lib.values())
    for m in lib.values():
        assert m.source and m.curves and m.rotor_inertia > 0
        for c in m.curves:
            spec = motorlib.motor(m.name, c.supply_v)
            if m.kind == "servo":
                assert spec.continuous(np.array([0.0]))[0] == pytest.approx(m.rated_torque)
                assert spec.pullout([0.0])[0] == pytest.approx(m.peak_torque)
    with pytest.raises(Exception, match="curves at 48 V, 60 V only") as volts:
        motorlib.motor("34HS59-5004S", 55)
    with pytest.raises(Exception, match="not in the library") as name:
        motorlib.motor("NEMA-99")
    # library errors name the value (the CLI adds its flag), not a command-line option
    assert (volts.value.field, name.value.field) == ("supply_v", "motor")


def test_one_motor_description_with_its_kind():
    """The datasheet (MotorSpec) is one class: the URDF's limit, the torque report and the library
    all take it; its kind is a MotorKind, its value accepted and printed as the rig file spells it."""
    from p3dof.model.description import generate_urdf

    assert MotorSpec() == MOTOR_34HS59 and MOTOR_34HS59.kind is MotorKind.STEPPER
    servo = MotorSpec(kind="servo", curve_rpm=(0.0, 3000.0), curve_torque=(9.0, 3.0), holding_torque=3.0)
    assert servo.kind is MotorKind.SERVO and f"{servo.kind}" == "servo" and servo.curve_name == "peak"
    with pytest.raises(InvalidInputError, match="stepper, servo, dc") as e:
        MotorSpec(kind="hydraulic")
    assert e.value.field == "kind"
    assert motorlib.get("SGMSH-10A").kind is MotorKind.SERVO
    assert f'effort="{MOTOR_34HS59.holding_torque:g}"' in generate_urdf()


def test_p3dof_motors_and_rig_init_with_a_motor(tmp_path, capsys):
    from p3dof.cli import main

    assert main(["motors", "--json"]) == 0
    lib = {m["name"]: m for m in json.loads(capsys.readouterr().out)}
    assert lib["34HS59-5004S"]["curves"][1]["supply_v"] == 60 and "hod_ur" in lib["34HS59-5004S"]["source"]
    assert main(["motors"]) == 0
    text = capsys.readouterr().out
    assert "not in the library" in text and "AASD-15A" in text
    out = tmp_path / "rig.toml"
    assert main(["rig", "init", "--motor", "34HS59-5004S", "--supply-v", "60", "--out", str(out)]) == 0
    body = out.read_text()
    assert "# Source: StepperOnline 34HS59-5004S" in body and "60 V on a DM860T" in body
    rig = Rig.load(out)
    np.testing.assert_allclose(rig.motor.curve_torque, CHART_60)
    assert rig.motor.supply_v == 60
    servo = Rig.from_dict(load_toml(template("SGMSH-10A")))
    assert servo.motor.kind == "servo" and servo.motor.continuous_torque == (3.18, 3.18)
    for bad, match in ((["--motor", "nope"], "not in the library"), (["--supply-v", "55"], "48 V, 60 V only")):
        capsys.readouterr()
        assert main(["rig", "init", *bad]) != 0
        err = capsys.readouterr().err
        assert match in err and "Traceback" not in err


# ---------------------------------------------------------------------- truthful verdicts


def test_beyond_the_datasheet_curve_is_said_and_counted_as_no_torque():
    """A light seat moved fast through a 30:1 gear: the shaft leaves the chart (450 rpm); the report
    says so instead of taking a torque it does not know."""
    light = PlatformDynamics(payload_kg=5.0)
    t = np.arange(0.0, 2.0, 0.005)
    theta = np.stack([0.3 * np.sin(2 * np.pi * 1.0 * t)] * 3, 1)  # 1.9 rad/s peak: 540 rpm at 30:1
    rep = assess_torque(t, theta, actuators=Actuators.uniform(Actuator(gear_ratio=30.0)), dynamics=light)
    m = rep.motors[0]
    assert m.peak_rpm > MotorSpec().top_rpm and m.beyond_s > 0 and m.verdict == "will miss steps"
    assert any("beyond the datasheet curve" in ln for ln in rep.lines())
    assert rep.available[np.argmax(rep.rpm[:, 0]), 0] == 0.0


def test_when_no_ratio_is_enough_the_best_one_and_its_margin_are_named(dyn):
    """95 kg shaken hard on the real 48 V curve: no ratio keeps 30 % at every tick within the curve;
    the report names the best ratio and its margin rather than "no gearbox is enough"."""
    t = np.arange(0.0, 2.0, 0.005)
    theta = np.stack([0.3 * np.sin(2 * np.pi * 0.8 * t)] * 3, 1)
    rep = assess_torque(t, theta, dynamics=dyn, speed_limit=1.6)
    assert rep.verdict == "will miss steps"
    assert rep.fixes[0].startswith("no gearbox keeps 30% margin") and "the best is" in rep.fixes[0]
    assert any(f.startswith("refused:") and "beyond the datasheet curve" in f for f in rep.fixes)


def test_a_servo_is_judged_on_peak_torque_and_on_rms_against_its_rated_torque(dyn):
    theta = np.zeros((200, 3))
    t = np.arange(200) * 0.01
    hold = float(np.abs(dyn.holding_torques(np.zeros(3))).max())
    servo = MotorSpec(
        name="servo",
        kind="servo",
        holding_torque=hold * 0.8,
        curve_rpm=(0.0, 3000.0),
        curve_torque=(hold * 3, hold * 3),
        continuous_rpm=(0.0, 3000.0),
        continuous_torque=(hold * 0.8, hold * 0.8),
    )
    rep = assess_torque(t, theta, motor=servo, dynamics=dyn)  # within the peak, above the rated torque
    m = rep.motors[0]
    assert m.rms_load == pytest.approx(1 / 0.8, rel=1e-3) and m.verdict == "overload"
    assert any("will overheat" in ln for ln in rep.lines())
    cool = MotorSpec(**{**servo.__dict__, "continuous_torque": (hold * 2, hold * 2), "holding_torque": hold * 2})
    assert assess_torque(t, theta, motor=cool, dynamics=dyn).verdict == "OK"


def test_the_step_rate_is_part_of_the_verdict(dyn):
    light = PlatformDynamics(payload_kg=0.0)
    t = np.arange(0.0, 2.0, 0.01)
    theta = np.stack([0.2 * np.sin(2 * np.pi * 0.5 * t)] * 3, 1)  # 0.63 rad/s: 320 microsteps/s at 1/16
    act = Actuators.uniform(Actuator(microsteps=16))
    slow = assess_torque(t, theta, actuators=act, dynamics=light, max_step_rate=200)
    assert slow.verdict == "too fast for the controller" and "the controller's reported rate" in " ".join(slow.lines())
    assert assess_torque(t, theta, actuators=act, dynamics=light, max_step_rate=20000).verdict == "OK"


def test_a_20_hz_status_stair_is_not_differentiated(dyn):
    """The live run's reported positions: frozen between STATUS replies, then a jump. The torque
    comes from the commanded angles and the report says why; judging the stair itself would give
    several times the torque."""
    t = np.arange(0.0, 4.0, 0.01)
    cmd = np.stack([0.4 * np.sin(2 * np.pi * 0.6 * t + k) for k in (0.0, 2.1, 4.2)], 1)  # 1.5 rad/s peak
    stair = cmd[(np.arange(len(t)) // 5) * 5]  # 20 Hz updates of a 100 Hz run
    stair[150:176] = stair[150]  # a 0.26 s gap, then a jump
    theta, used, note = position_signal(t, stair, cmd, speed_limit=np.pi)
    assert used == "commanded" and theta is cmd and "stair" in note and "longest gap 0.2" in note
    assert position_signal(t, cmd, cmd, np.pi)[1] == "actual"
    rig = Rig()
    run = SimpleNamespace(t=t, actual=stair, commanded=cmd, active=np.ones(len(t), bool))
    auto = assess_run(run, rig)
    raw = assess_run(run, rig, signal="actual")
    assert auto.signal == "commanded" and "position signal:" in auto.lines()[1]
    assert auto.signal is PositionSignal.COMMANDED and raw.signal is PositionSignal.ACTUAL
    with pytest.raises(InvalidInputError, match="auto, actual, commanded") as e:
        assess_run(run, rig, signal="stair")
    assert e.value.field == "signal"
    assert max(m.peak_Nm for m in raw.motors) > 1.5 * max(m.peak_Nm for m in auto.motors)
    smooth = assess_torque(t, cmd, dynamics=dyn)
    assert max(m.peak_Nm for m in auto.motors) == pytest.approx(max(m.peak_Nm for m in smooth.motors), rel=1e-6)


def test_a_fix_is_written_into_a_rig_file_keeping_it_valid(tmp_path):
    path = tmp_path / "rig.toml"
    per_motor = "[actuators.motor2]\ngear_ratio = 2.0\ndirection = -1"
    path.write_text(template("34HS59-5004S", 48).replace("# [actuators.motor2]\n# direction = -1", per_motor))
    fix = Fix(15.0, 4, 36.0, 0.4, 1200.0, 1333.0, 90.0, True)
    fix.apply(path, tmp_path / "fixed.toml")
    rig = Rig.load(tmp_path / "fixed.toml")
    assert all(m.gear_ratio == 15 and m.microsteps == 4 for m in rig.actuators.motors)
    assert rig.actuators[1].direction == -1 and rig.limits.rate == pytest.approx(np.radians(36))
    assert load_toml(fix.snippet())["actuators"] == {"gear_ratio": 15, "microsteps": 4, "max_speed_deg_s": 36}
    assert "# Source: StepperOnline" in (tmp_path / "fixed.toml").read_text()  # comments kept


# ---------------------------------------------------------------- what to buy, end to end


def test_size_finds_a_fix_that_applied_says_ok_within_the_step_rate(tmp_path):
    """`rig init --motor 34HS59-5004S --supply-v 48`, `size` (8 s of the bundled session, 95 kg):
    the fix it prints, written into the rig file, makes `size` say OK within the controller's
    step rate (the rig's 1333 microsteps/s)."""
    rig = tmp_path / "rig.toml"
    assert _p3dof("rig", "init", "--motor", "34HS59-5004S", "--supply-v", "48", "--out", str(rig)).returncode == 0
    fixed = tmp_path / "fixed.toml"
    r = _p3dof("size", "sample", "--duration", "8", "--rig", str(rig), "--write-fix", str(fixed), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["verdict"] == "will miss steps" and d["fix"]["verified"], d["fixes"]
    assert d["fix"]["step_rate"] <= d["max_step_rate"] == 1333
    again = json.loads(_p3dof("size", "sample", "--duration", "8", "--rig", str(fixed), "--json").stdout)
    assert again["verdict"] == "OK" and min(m["margin"] for m in again["motors"]) >= MARGIN_OK
    assert max(m["peak_step_rate"] for m in again["motors"]) <= 1333
    assert again["gear_ratios"] == [d["fix"]["gear_ratio"]] * 3 and again["microsteps"] == d["fix"]["microsteps"]
    b = _p3dof("size", "sample", "--duration", "2", "--rig", str(fixed), "--write-fix", str(tmp_path / "x.toml"))
    assert b.returncode != 0 and "no verified fix to write" in b.stderr and "Traceback" not in b.stderr


def test_the_geared_example_rig_is_ok_on_the_first_seconds():
    r = _p3dof("size", "sample", "--duration", "8", "--rig", str(GEARED), "--json", "--no-fix-search")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["verdict"] == "OK"


@pytest.mark.slow
def test_the_geared_example_rig_is_ok_on_the_whole_bundled_session():
    """The rig file for the end-to-end run: the library motor, the ratio and microsteps `size`
    recommends; OK for the whole bundled session with 95 kg."""
    r = _p3dof("size", "sample", "--rig", str(GEARED), "--json", "--no-fix-search")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["verdict"] == "OK" and d["payload_kg"] == 95 and d["motor"] == "34HS59-5004S"
    assert max(m["peak_step_rate"] for m in d["motors"]) <= d["max_step_rate"]


def test_a_live_run_into_the_emulator_judges_the_commanded_angles(tmp_path):
    """`p3dof run --device` (the emulator, the geared rig): the device's 20 Hz STATUS positions are
    a stair; the torque report says so and judges the commanded angles: a few N m, not hundreds."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "p3dof", "emulate", "--tcp", "0", "--rig", str(GEARED)],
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
        r = _p3dof(
            "run",
            "--source",
            "sample",
            "--duration",
            "4",
            "--device",
            url,
            "--rig",
            str(GEARED),
            "--out",
            str(tmp_path / "run"),
            "--json",
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        t = json.loads(r.stdout)["torque"]
        assert t["position_signal"] == "commanded" and "stair" in t["position_signal_note"]
        assert max(m["peak_Nm"] for m in t["motors"]) < 10.0  # the geared rig's ~4-5 N m, not a stair's hundreds
    finally:
        emu.terminate()
        emu.wait(timeout=10)
