"""Missed-step prediction (p3dof.sizing.torque) on constructed cases, the fixes it proposes, the rig's
[motor] / [payload] tables, and `p3dof size` as a user runs it."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

import p3dof
from p3dof.model.actuators import Actuator, Actuators
from p3dof.model.motorlib import MotorSpec
from p3dof.model.rig import Rig
from p3dof.sizing.dynamics import PlatformDynamics
from p3dof.sizing.gearing import MARGIN_OK
from p3dof.sizing.torque import assess_torque

T = np.arange(0.0, 2.0, 0.01)


@pytest.fixture(scope="module")
def dyn():
    return PlatformDynamics(payload_kg=60.0)


def _flat(torque):
    return MotorSpec(curve_rpm=(0.0, 1000.0), curve_torque=(torque, torque), holding_torque=torque)


def test_a_demand_just_below_the_curve_holds_and_just_above_misses_steps(dyn):
    theta = np.zeros((len(T), 3))  # holding still at home: the demand is the holding torque
    hold = float(np.abs(dyn.holding_torques(np.zeros(3))).max())
    below = assess_torque(T, theta, motor=_flat(hold * 1.02), dynamics=dyn)
    assert below.verdict == "marginal" and all(not m.missed_events for m in below.motors)
    assert below.motors[0].margin == pytest.approx(1 - 1 / 1.02, abs=1e-3)
    above = assess_torque(T, theta, motor=_flat(hold * 0.98), dynamics=dyn)
    assert above.verdict == "will miss steps"
    assert all(m.missed_s == pytest.approx(2.0, abs=0.02) and len(m.missed_events) == 1 for m in above.motors)
    roomy = assess_torque(T, theta, motor=_flat(hold * 2.0), dynamics=dyn)
    assert roomy.verdict == "OK" and roomy.fixes == []


def test_speed_matters_the_pullout_curve_falls(dyn):
    """The same motion, slow then fast: only the fast part overloads a motor whose torque falls
    with speed."""
    t = np.arange(0.0, 4.0, 0.005)
    w = np.where(t < 2.0, 0.3, 1.2)  # crank rate [rad/s] -> shaft rpm 2.9 then 11.5 at 1:1
    phase = np.cumsum(w) * 0.005
    theta = np.stack([0.25 * np.sin(phase / 0.25)] * 3, 1)  # heave up and down, faster after 2 s
    hold = float(np.abs(dyn.holding_torques(np.zeros(3))).max())
    motor = MotorSpec(curve_rpm=(0.0, 6.0, 8.0), curve_torque=(3 * hold, 3 * hold, 0.0), holding_torque=3 * hold)
    rep = assess_torque(t, theta, motor=motor, dynamics=dyn)
    m = rep.motors[0]
    assert m.verdict == "will miss steps" and m.peak_rpm > 8.0
    assert all(a >= 2.0 - 0.1 for a, _ in m.missed_events)  # nothing missed while slow
    assert m.margin_rpm > 6.0


def test_the_gearbox_fix_it_proposes_works(dyn):
    theta = np.zeros((len(T), 3))
    rep = assess_torque(T, theta, motor=MotorSpec(), dynamics=PlatformDynamics())  # 95 kg, 1:1, 12 N m
    assert rep.verdict == "will miss steps"
    ratio = float(re.search(r"a ([\d.]+):1 gearbox", rep.fixes[0]).group(1))
    geared = Actuators.uniform(Actuator(gear_ratio=ratio))
    fixed = assess_torque(T, theta, actuators=geared, motor=MotorSpec(), dynamics=PlatformDynamics())
    assert fixed.verdict == "OK" and min(m.margin for m in fixed.motors) >= MARGIN_OK
    smaller = [k for k in (1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0) if k < ratio]
    if smaller:  # and it is the smallest that does
        less = assess_torque(
            T, theta, actuators=Actuators.uniform(Actuator(gear_ratio=smaller[-1])), dynamics=PlatformDynamics()
        )
        assert less.verdict != "OK"
    assert any("lower cueing gains will not do" in f for f in rep.fixes)  # holding still is the load


def test_rig_motor_and_payload_tables():
    r = Rig.from_dict(
        {
            "geometry": {"R_mm": 281.33, "r_mm": 230, "l1_mm": 90, "l2_mm": 241.63, "motor_limit_deg": 45},
            "actuators": {"full_steps_per_rev": 200, "microsteps": 8},
            "motor": {
                "name": "big",
                "holding_torque_Nm": 30.0,
                "pullout_rpm": [0, 100, 400],
                "pullout_Nm": [25, 20, 5],
            },
            "payload": {"mass_kg": 70, "com_height_m": 0.25},
        }
    )
    assert r.motor.name == "big" and r.motor.pullout([50])[0] == pytest.approx(22.5)
    assert r.payload.mass_kg == 70 and r.payload.com_height_m == 0.25
    scaled = Rig.from_dict({**_base(), "motor": {"holding_torque_Nm": 24.0}})
    # a holding torque without a curve: the generic shape, explicitly flagged (the reports warn)
    assert scaled.motor.generic and scaled.motor.curve_torque[0] == pytest.approx(0.85 * 24.0)
    assert scaled.motor.curve_torque == MotorSpec.generic_for(24.0).curve_torque
    assert not MotorSpec().generic and not r.motor.generic  # the default is the datasheet's
    for bad, match in (
        ({"motor": {"pullout_rpm": [0, 100]}}, "both pullout_rpm and pullout_Nm"),
        ({"motor": {"pullout_rpm": [0, 100], "pullout_Nm": [5]}}, "same length"),
        ({"motor": {"pullout_rpm": [100, 0], "pullout_Nm": [5, 4]}}, "increasing"),
        ({"payload": {"mass_kg": -1}}, "payload.mass_kg"),
        ({"motor": {"torque": 3}}, "torque"),
    ):
        with pytest.raises(p3dof.RigError, match=match):
            Rig.from_dict({**_base(), **bad})


def _base():
    return {
        "geometry": {"R_mm": 281.33, "r_mm": 230, "l1_mm": 90, "l2_mm": 241.63, "motor_limit_deg": 45},
        "actuators": {"full_steps_per_rev": 200, "microsteps": 8},
    }


def test_p3dof_size_on_the_bundled_session(tmp_path):
    out = tmp_path / "size"
    cmd = [sys.executable, "-m", "p3dof", "size", "sample", "--duration", "8", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "WILL MISS STEPS" in r.stdout and "fix: a " in r.stdout and "gearbox" in r.stdout
    assert (out / "torque.png").stat().st_size > 20_000
    d = json.loads((out / "size.json").read_text())
    assert d["verdict"] == "will miss steps" and len(d["motors"]) == 3 and d["payload_kg"] == 95
    light = subprocess.run([*cmd[:-2], "--payload-kg", "5", "--json"], capture_output=True, text=True, timeout=300)
    assert json.loads(light.stdout)["verdict"] == "OK"  # an empty seat: the motors have room
    for bad, match in (
        (["--payload-kg", "-1"], "must be in"),
        (["--com-height-m", "nan"], "not a finite number"),
        (["--out", "/proc/nope"], "cannot create"),
    ):
        b = subprocess.run([*cmd[:5], *bad], capture_output=True, text=True, timeout=120)
        assert b.returncode != 0 and match in b.stderr and "Traceback" not in b.stderr
    b = subprocess.run([sys.executable, "-m", "p3dof", "size", "forza://:5300"], capture_output=True, text=True)
    assert b.returncode != 0 and "must be a recording" in b.stderr


def test_when_the_motion_overloads_the_motor_lower_gains_are_proposed():
    """An empty seat shaken hard: the static share is small, so the report proposes lower cueing
    gains (and a gearbox), and the gain it names does bring the margin to OK."""
    from p3dof.sizing.torque import _scaled_ok

    dyn = PlatformDynamics(payload_kg=0.0)  # an empty seat
    t = np.arange(0.0, 2.0, 0.005)
    theta = np.stack([0.3 * np.sin(2 * np.pi * 5.0 * t)] * 3, 1)  # heave shaken at 5 Hz
    probe = assess_torque(t, theta, motor=_flat(1000.0), dynamics=dyn)
    peak = max(m.peak_Nm for m in probe.motors)
    static = max(m.static_Nm for m in probe.motors)
    assert static < 0.5 * peak  # the motion, not the weight
    rep = assess_torque(t, theta, motor=_flat(0.8 * peak), dynamics=dyn)
    assert rep.verdict != "OK"
    gains = [f for f in rep.fixes if "cueing gains at" in f]
    assert gains, rep.fixes
    s = float(re.search(r"at ~(\d+)%", gains[0]).group(1)) / 100
    st = np.array([m.static_Nm for m in rep.motors])
    assert _scaled_ok(rep.demand, rep.available, st, s) and not _scaled_ok(rep.demand, rep.available, st, 1.0)


def test_run_out_reports_the_torque_of_a_live_session(tmp_path):
    """`p3dof run --out` on the wall clock (a recording replayed live) ends with the torque report
    and writes torque.png, like demo and assess."""
    from p3dof.telemetry.replay import SAMPLE_PATH, read_recording, write_recording

    rec = tmp_path / "lap.csv"
    write_recording(rec, read_recording(SAMPLE_PATH)[0][:250])  # 2.5 s
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "run", "--source", f"file://{rec}", "--out", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["torque"]["payload_kg"] == 95 and len(d["torque"]["motors"]) == 3
    assert (out / "torque.png").stat().st_size > 20_000 and str(out / "torque.png") in d["files"]
