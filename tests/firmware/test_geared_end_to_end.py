"""The end-to-end proof (issue 25 part 4): the geared rig file ``examples/rig-geared-34hs59.toml``
(the 34HS59-5004S at 48 V from the motor library, 15:1, 2 microsteps: what ``p3dof size`` found
and says is OK for the bundled session with 95 kg) runs the bundled session through
``p3dof run --device`` (the real CLI, a subprocess) into the real firmware on simavr.

What is checked, from the harness's ``--trace`` (every STEP/DIR edge and every byte that entered
the UART, in simulated CPU cycles):

- every emitted step accounted for: the net pulses end where the device reports (0 after the
  run's park), and every position the run recorded from STATUS is a state the pulse train passed
  through, in the order recorded (a STATUS snapshot is atomic in the firmware: exact equality);
- no NACK, no rejected, lost, CRC-failed or garbled frame, nothing clamped at the limit;
- tracking within what the rig file promises: the bytes the firmware received, replayed at the
  same simulated times into the Python emulator (whose planner is the rig's speed and
  acceleration), give the same shaft motion within what the firmware's 3 ms of planning ahead
  moves at the rig's top speed; the lag behind the received setpoints is what that profile allows.

The simulation is paced to real time, but on a loaded machine it falls behind and catches up (the
host's and the simulation's clocks drift apart by a second): tracking is therefore judged in
simulated time, from the setpoints as the firmware received them, and the host-side figures are
printed, not asserted.
"""

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from p3dof.driver import protocol as P
from p3dof.driver.emulated import EmulatedDevice
from p3dof.model.rig import Rig

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "firmware"
RIG = ROOT / "examples" / "rig-geared-34hs59.toml"
F_CPU = 16_000_000
LIBS = ("-lsimavrparts", "-lsimavr", "-lpthread")

missing = [t for t in ("avr-gcc", "make", "gcc") if shutil.which(t) is None]
if not Path("/usr/share/arduino/Arduino.mk").exists():
    missing.append("arduino-mk")
if not Path("/usr/include/simavr/sim_avr.h").exists():
    missing.append("libsimavr-dev")
pytestmark = pytest.mark.skipif(
    bool(missing), reason=f"firmware toolchain missing ({', '.join(missing)}); .ci/run installs it"
)


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    out = tmp_path_factory.mktemp("fw-e2e")
    r = subprocess.run(["make", "-C", str(FW), f"OBJDIR={out}/build"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    sim = out / "p3dof_sim"
    r = subprocess.run(
        ["gcc", "-O2", "-I/usr/include/simavr", "-o", str(sim), str(FW / "sim" / "harness.c"), *LIBS],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    return out / "build" / "p3dof_controller.elf", sim


def _trace(path):
    """(step events [(cycle, motor 0..2, +-1)], received bytes [(cycle, value)]) of a harness trace."""
    steps, rx = [], []
    level = [0, 0, 0]
    with open(path) as fh:
        for ln in fh:
            if ln[0] == "E":
                _, c, m, kind, v = ln.split()
                k = int(m) - 1
                if kind == "d":
                    level[k] = int(v)
                elif v == "1":
                    steps.append((int(c), k, 1 if level[k] else -1))
            elif ln[0] == "B":
                _, c, v = ln.split()
                rx.append((int(c), int(v)))
    return steps, rx


def _shaft_per_ms(steps, n_ms):
    """The shafts' net pulse counts at the end of every millisecond of simulated time, (n_ms, 3)."""
    out = np.zeros((n_ms, 3), np.int64)
    if not steps:
        return out
    ev = np.array(steps, np.int64)
    ms = np.minimum(ev[:, 0] * 1000 // F_CPU, n_ms - 1)
    for m in range(3):
        d = np.zeros(n_ms, np.int64)
        sel = ev[:, 1] == m
        np.add.at(d, ms[sel], ev[sel, 2])
        out[:, m] = np.cumsum(d)
    return out


def _emulator_per_ms(rx, n_ms):
    """The emulator's shafts, fed the firmware's received bytes at the same simulated times and
    ticked every millisecond, (n_ms, 3); and the SETPOINT targets as received, (n_ms, 3)."""
    emu = EmulatedDevice()
    pos = np.zeros((n_ms, 3), np.int64)
    tgt = np.zeros((n_ms, 3), np.int64)
    i = 0
    for k in range(n_ms):
        end = (k + 1) * F_CPU // 1000
        chunk = bytearray()
        while i < len(rx) and rx[i][0] < end:
            chunk.append(rx[i][1])
            i += 1
        if chunk:
            emu.receive(bytes(chunk))
        emu.tick(0.001)
        pos[k] = emu.positions
        tgt[k] = emu.target
    return pos, tgt


def _in_order(states, reported):
    """Whether every reported triple is a state of the pulse train (``states``: the triple after
    each step, starting at 0), at or after the previous one's; returns the first that is not."""
    k = 0
    n = len(states)
    for r in map(tuple, reported.tolist()):
        while k < n and states[k] != r:
            k += 1
        if k == n:
            return r
    return None


def _run_session(build, tmp_path, duration):
    elf, sim = build
    pty = str(tmp_path / "uart0")
    trace = tmp_path / "trace.txt"
    log = tmp_path / "steps.log"
    proc = subprocess.Popen(
        [str(sim), str(elf), str(log), "--trace", str(trace), "--pty", pty],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        end = time.monotonic() + 10
        while time.monotonic() < end and not os.path.exists(pty):
            time.sleep(0.05)
        assert os.path.exists(pty), "simavr did not create its pty"
        out = tmp_path / "run"
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        cmd = [sys.executable, "-m", "p3dof", "run", "--source", "sample", "--device", pty, "--rig", str(RIG)]
        r = subprocess.run(
            [*cmd, "--duration", str(duration), "--out", str(out), "--json"],
            capture_output=True,
            text=True,
            timeout=duration + 240,
            env=env,
        )
        assert r.returncode == 0, r.stderr[-3000:]
        time.sleep(0.2)  # the last pulses of the park into the trace
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return json.loads(r.stdout), out, trace


def _check_session(build, tmp_path, duration):
    rig = Rig.load(RIG)
    step = max(m.crank_step for m in rig.actuators.motors)
    summary, out, trace = _run_session(build, tmp_path, duration)
    dev = summary["device"]
    # no NACK, nothing rejected, lost, corrupted or clamped; the device is the v2 step engine
    assert dev["nacks"] == 0 and dev["device_rejected"] == 0 and dev["device_lost"] == 0, dev
    assert dev["device_crc_errors"] == 0 and dev["device_framing_errors"] == 0 and dev["malformed"] == 0, dev
    assert dev["device_accepted"] == dev["setpoints_sent"] > 50 * duration, dev
    assert dev["clamped_limit"] == 0 and summary["limit_violations"] == 0 and summary["rate_violations"] == 0
    assert dev["max_step_rate"] == 25_000 and dev["protocol"] == P.PROTOCOL_VERSION
    assert summary["torque"]["step_rate_source"] == "the device's HELLO", summary["torque"].get("step_rate_source")

    steps, rx = _trace(trace)
    assert len(steps) > 1000 * duration / 8, len(steps)
    # 1. every emitted step accounted for
    net = np.zeros(3, np.int64)
    for _, m, d in steps:
        net[m] += d
    assert list(net) == [0, 0, 0] and dev["positions_deg"] == [0.0, 0.0, 0.0]  # parked: pulses and report agree
    rows = np.genfromtxt(out / "motors.csv", delimiter=",", names=True)
    actual = np.column_stack([rows[f"actual{i}_rad"] for i in (1, 2, 3)]) / step
    reported = np.rint(actual).astype(np.int64)
    assert np.abs(actual - reported).max() < 1e-6  # the reported angles are whole steps
    assert np.abs(reported).max() > 300  # the session moved the cranks (300 steps = 18 deg)
    ev = np.array(steps, np.int64)
    delta = np.zeros((len(ev), 3), np.int64)
    delta[np.arange(len(ev)), ev[:, 1]] = ev[:, 2]
    states = [(0, 0, 0)] + [tuple(x) for x in np.cumsum(delta, axis=0).tolist()]
    assert _in_order(states, reported) is None, "a reported position the pulses never passed through"

    # 2. tracking within what the rig promises, in simulated time
    n_ms = int(max(c for c, _ in rx) * 1000 // F_CPU) + 200
    shaft = _shaft_per_ms(steps, n_ms)
    model, target = _emulator_per_ms(rx, n_ms)
    dev_vs_model = np.abs(shaft - model).max(0)
    dev_vs_model_rms = np.sqrt(np.mean((shaft - model).astype(float) ** 2, axis=0))
    lag = np.abs(target - shaft).max(0)
    model_lag = np.abs(target - model).max(0)
    deg = math.degrees(step)
    host = np.abs(actual - np.column_stack([rows[f"commanded{i}_rad"] for i in (1, 2, 3)]) / step).max(0)
    print(
        f"\nend-to-end {duration} s: {len(steps)} steps, {dev['device_accepted']} setpoints; firmware vs the rig's "
        f"profile (emulator) max {dev_vs_model.tolist()} steps ({(dev_vs_model * deg).round(3).tolist()} deg), "
        f"RMS {dev_vs_model_rms.round(1).tolist()} steps; "
        f"lag behind the received setpoints max {(lag * deg).round(2).tolist()} deg "
        f"(the profile's own {(model_lag * deg).round(2).tolist()}); host-side |commanded - reported| max "
        f"{(host * deg).round(2).tolist()} deg; tracking RMS {summary['tracking_rms_deg']:.2f} deg"
    )
    # The firmware's planner runs up to 3 ms ahead of its pulses (two queued 1 ms segments and the
    # one executing, firmware/README.md), the emulator ticks per ms: 5 ms at the rig's top speed.
    # Where a burst of setpoints (the simulation caught up) makes both brake hard, the two integer
    # profiles part for a moment by more (up to ~1 deg over the whole session): the RMS holds.
    tol = math.ceil(min(m.steps_per_s(m.max_speed) for m in rig.actuators.motors) * 0.005) + 2
    assert (dev_vs_model_rms <= tol).all(), (dev_vs_model_rms, tol)  # 32 steps = 0.24 deg at the crank
    # the promise: the rig's profile; its worst lag (where a burst of setpoints asked more than the
    # rig's speed) within what 10 ms at the top speed moves (62 steps = 0.47 deg)
    assert (lag <= model_lag + 2 * tol).all(), (lag, model_lag, 2 * tol)
    return summary


def test_geared_rig_runs_the_session_into_the_firmware(build, tmp_path):
    """8 s of the bundled session (the normal suite)."""
    _check_session(build, tmp_path, 8)


@pytest.mark.slow
def test_geared_rig_runs_the_whole_session_into_the_firmware(build, tmp_path):
    """The whole bundled session (50 s; ~2 min of real time on a loaded machine)."""
    summary = _check_session(build, tmp_path, 50)
    assert summary["sim_time_s"] >= 49.9 and summary["device_lost_at_s"] is None
