"""Jogging to a limit (issue 26, part 3): a target at a limit that is not a whole number of steps
goes to the nearest step inside it, ``--clamp`` says by how much, and reaching means "within one
step" — against the emulator over TCP and over a pty (``p3dof emulate --pty --rig``)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dof.cli import main
from p3dof.driver import Device
from p3dof.driver.emulated import EmulatedDevice
from p3dof.driver.emulator import Emulator
from p3dof.model.actuators import Actuator, Actuators
from p3dof.model.rig import Rig

RIG40 = """\
# a +-40 deg rig with the paper's drive train: 0.225 deg steps, 40 deg = 177.8 steps
[rig]
name = "forty"

[geometry]
R_mm = 281.33
r_mm = 230
l1_mm = 90
l2_mm = 241.63
motor_limit_deg = 40

[actuators]
full_steps_per_rev = 200
microsteps = 8

[actuators.motor2]
direction = -1
zero_offset_deg = 0.1   # off the step grid as well
"""


@pytest.fixture
def rig40(tmp_path: Path) -> Path:
    f = tmp_path / "forty.toml"
    f.write_text(RIG40)
    return f


def test_steps_within_round_inwards_at_the_limit():
    a = Actuator()  # 0.225 deg steps
    lim = math.radians(40)
    assert a.to_steps(lim) == 178 and a.to_steps_within(lim, lim) == 177
    assert a.to_steps_within(-lim, lim) == -177
    assert a.to_steps_within(math.radians(10), lim) == a.to_steps(math.radians(10)) == 44  # inside: unchanged
    assert a.to_steps_within(math.radians(90), lim) == 177  # beyond: clamped first
    r = Actuator(direction=-1, zero_offset=math.radians(0.1))
    s = r.to_steps_within(lim, lim)
    assert r.from_steps(s) <= lim and lim - r.from_steps(s) < r.crank_step
    acts = Actuators((a, r, a))
    q = acts.quantise_within([lim, lim, -lim], lim)
    assert max(abs(q)) <= lim


@settings(max_examples=300, deadline=None)
@given(
    theta=st.floats(-2.0, 2.0),
    limit=st.floats(0.05, 1.5),
    offset=st.floats(-0.2, 0.2),
    direction=st.sampled_from((1, -1)),
    gear=st.floats(0.5, 20.0),
    ms=st.sampled_from((1, 8, 128)),
)
def test_steps_within_never_leave_the_limit(theta, limit, offset, direction, gear, ms):
    a = Actuator(microsteps=ms, gear_ratio=gear, direction=direction, zero_offset=offset)
    if a.crank_step > limit:
        return
    s = a.to_steps_within(theta, limit)
    got = a.from_steps(s)
    assert abs(got) <= limit + 1e-12
    assert abs(got - max(-limit, min(limit, theta))) <= a.crank_step * (1 + 1e-9)  # the nearest inside


def _at(out: str, motor: int) -> float:
    """The angle [deg] in "motor N at +X deg" (reached: within one step of the target)."""
    return float(out.split(f"motor {motor} at ")[1].split()[0])


def _emulator(rig_path: Path, kind: str = "tcp") -> Emulator:
    cfg = Device.from_rig(Rig.load(rig_path), "rig").cfg
    return Emulator(kind, device=EmulatedDevice(config=cfg))


def test_jog_to_the_limit_reaches_the_nearest_step_inside(rig40, capsys):
    with _emulator(rig40) as emu:
        rc = main(["device", "jog", emu.url, "--rig", str(rig40), "--motor", "1", "--deg", "40", "--hold", "0"])
        cap = capsys.readouterr()
        assert rc == 0, cap.out + cap.err
        assert 39.6 - 1e-9 <= _at(cap.out, 1) <= 39.825 and "NOT reached" not in cap.out  # within a step, inside
        assert "nearest step inside the limit, +39.825 deg (0.175 deg short)" in cap.err
        rc = main(["device", "jog", emu.url, "--rig", str(rig40), "--motor", "2", "--deg", "-40", "--hold", "0"])
        cap = capsys.readouterr()
        assert rc == 0, cap.out + cap.err
        assert -40.0 <= _at(cap.out, 2) < -40.0 + 2 * 0.225
        rc = main(
            ["device", "jog", emu.url, "--rig", str(rig40), "--motor", "3", "--deg", "55", "--clamp", "--hold", "0"]
        )
        cap = capsys.readouterr()
        assert rc == 0, cap.out + cap.err
        assert "clamped to +40 deg (by 15 deg)" in cap.err and 39.6 - 1e-9 <= _at(cap.out, 3) <= 39.825


def test_move_to_counts_one_step_away_as_reached(rig40):
    with _emulator(rig40) as emu, Device.from_rig(Rig.load(rig40), emu.url) as dev:
        lim = dev.limits.position
        assert dev.move_to([lim, -lim, 0.5 * lim], timeout=10)
        pos = dev.request_status().positions
        want = dev.actuators.to_steps_within([lim, -lim, 0.5 * lim], lim)
        assert all(abs(p - w) <= Device.REACH_STEPS for p, w in zip(pos, want))
        assert max(abs(dev.actuators.from_steps(pos))) <= lim + 1e-12  # never past the limit


def test_jog_to_the_limit_through_a_pty_emulator(rig40):
    """The issue's report: `p3dof emulate --pty --rig` and `device jog --deg 40` on a +-40 deg rig."""
    emu = subprocess.Popen(
        [sys.executable, "-m", "p3dof", "emulate", "--pty", "--rig", str(rig40), "--duration", "60"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert emu.stdout is not None
        url = [emu.stdout.readline() for _ in range(2)][1].split()[-1]
        assert url.startswith("/dev/pts/"), url
        r = subprocess.run(
            [sys.executable, "-m", "p3dof", "device", "jog", url, "--rig", str(rig40), "--motor", "1", "--deg", "40"],
            capture_output=True,
            text=True,
            timeout=60,
            stdin=subprocess.DEVNULL,
        )
        assert r.returncode == 0, r.stdout + r.stderr
        assert 39.6 - 1e-9 <= _at(r.stdout, 1) <= 39.825 and "NOT reached" not in r.stdout
    finally:
        emu.terminate()
        emu.wait(timeout=20)
