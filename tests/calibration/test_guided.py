"""The guided calibration (issue 26, part 5): ``p3dof device calibrate`` through a pty with typed
attitudes and with ``p3dof fake-imu`` over UDP, against the emulator; the IMU line format and its
rejection counters; 'q', Ctrl-C and SIGTERM park and write nothing."""

from __future__ import annotations

import contextlib
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dof.calibration import simulate
from p3dof.calibration.fakeimu import StatusTap, attitude_at, query_steps
from p3dof.calibration.imu import ImuReceiver, format_imu_line, parse_imu_line, parse_udp_url
from p3dof.calibration.measurements import CalibrationError
from p3dof.cli import main
from p3dof.driver import Device
from p3dof.driver.emulated import EmulatedDevice
from p3dof.driver.emulator import Emulator
from p3dof.model.legs import LegGeometry
from p3dof.model.rig import Rig

RIG = """\
# a test rig: offsets already set by eye, one motor mounted the other way round
[rig]
name = "guided"

[geometry]
R_mm = 281.33
r_mm = 230
l1_mm = 90
l2_mm = 241.63
motor_limit_deg = 40

[actuators]
full_steps_per_rev = 200
microsteps = 8

[actuators.motor1]
zero_offset_deg = 0.3   # levelled by eye

[actuators.motor2]
direction = -1
zero_offset_deg = -0.2
"""

ERRORS_DEG = np.array([1.4, -0.9, 0.6])  # the true crank errors the calibration must find
ENV = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2]), "PYTHONUNBUFFERED": "1"}


@pytest.fixture
def rig_file(tmp_path: Path) -> Path:
    f = tmp_path / "seat.toml"
    f.write_text(RIG)
    return f


@pytest.fixture
def emulator(rig_file: Path):
    rig = Rig.load(rig_file)
    emu = Emulator("tcp", device=EmulatedDevice(config=Device.from_rig(rig, "rig").cfg))
    emu.start()
    yield emu
    emu.stop()


# ------------------------------------------------------------------------------ line format


@pytest.mark.parametrize(
    "line, want",
    [
        ("1.25,-0.40", (1.25, -0.40, None)),
        ("1.25 -0.40 3.1", (1.25, -0.40, 3.1)),
        ("1.25;-0.40;3.1\r", (1.25, -0.40, 3.1)),
        ("p3dof-imu v1 t=12.350 roll=1.250 pitch=-0.400", (1.25, -0.40, None)),
        ("p3dof-imu v1 pitch=-0.4 heave=-2.5 roll=1.25", (1.25, -0.40, -2.5)),
    ],
)
def test_imu_lines_parse(line, want):
    r = parse_imu_line(line)
    assert r is not None
    assert math.degrees(r.roll) == pytest.approx(want[0]) and math.degrees(r.pitch) == pytest.approx(want[1])
    assert (r.heave is None) == (want[2] is None)
    if want[2] is not None:
        assert r.heave == pytest.approx(want[2] * 1e-3)


@pytest.mark.parametrize(
    "line, why",
    [
        ("nan,0.5", "finite"),
        ("1,inf", "finite"),
        ("abc,1", "not a number"),
        ("1", "values"),
        ("1,2,3,4", "values"),
        ("75,0", "beyond"),
        ("1,1,5000", "beyond"),
        ("p3dof-imu v2 roll=1 pitch=1", "version"),
        ("p3dof-imu v1 roll=1", "needs roll= and pitch="),
        ("p3dof-imu v1 roll=1 pitch=2 yaw=3", "unknown key"),
        ("p3dof-imu v1 roll=1 roll=2 pitch=2", "repeats"),
        ("p3dof-imu v1 roll=x pitch=2", "not a number"),
    ],
)
def test_bad_imu_lines_are_named(line, why):
    with pytest.raises(CalibrationError, match=why):
        parse_imu_line(line)


def test_comments_and_blank_lines_are_not_readings():
    assert parse_imu_line("") is None and parse_imu_line("  # a phone app's banner") is None


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=80))
def test_any_line_is_a_finite_reading_or_a_named_rejection(text):
    try:
        r = parse_imu_line(text)
    except CalibrationError as e:
        assert "\n" not in str(e)
        return
    if r is not None:
        assert all(math.isfinite(v) for v in (r.roll, r.pitch, r.heave or 0.0))
        assert abs(r.roll) <= math.radians(60) and abs(r.pitch) <= math.radians(60)


def test_format_and_parse_round_trip():
    r = parse_imu_line(format_imu_line(0.01, -0.02, 0.0031, t=1.5))
    assert r is not None and r.roll == pytest.approx(0.01, abs=1e-6) and r.heave == pytest.approx(0.0031, abs=1e-6)


@pytest.mark.parametrize("url", ["tcp://:5005", "udp://:notaport", "udp://:5005/x", "5005", "udp://:70000"])
def test_bad_udp_urls(url):
    with pytest.raises(CalibrationError, match="udp://"):
        parse_udp_url(url, listen=True)
    with pytest.raises(CalibrationError, match="host and a port"):
        parse_udp_url("udp://:5005", listen=False)


def test_receiver_averages_and_counts_rejections():
    imu = ImuReceiver("udp://127.0.0.1:0", need_heave=True)
    try:
        t0 = time.monotonic()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        lines = [b"1.0,2.0,3.0", b"nan,1,2", b"p3dof-imu v1 roll=3 pitch=4 heave=5\n1,2", b"\xff\xfe", b"99,0,0"]
        for ln in lines:
            tx.sendto(ln, ("127.0.0.1", imu.port))
        tx.close()
        end = time.monotonic() + 5
        while imu.accepted + imu.rejected_total < 6 and time.monotonic() < end:
            time.sleep(0.01)
        assert imu.accepted == 2
        assert dict(imu.rejected) == {"not_a_number": 1, "no_heave": 1, "not_text": 1, "beyond_range": 1}
        got = imu.average(t0)
        assert got is not None and got[1] == 2
        assert math.degrees(got[0].roll) == pytest.approx(2.0) and got[0].heave == pytest.approx(4e-3)
        assert imu.average(time.monotonic() + 1) is None
    finally:
        imu.close()


def test_status_tap_and_the_attitude_it_gives(rig_file):
    rig = Rig.load(rig_file)
    tap = StatusTap(lambda: (10, -20, 30))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert query_steps(s, ("127.0.0.1", tap.port), timeout=2.0) == (10, -20, 30)
    finally:
        s.close()
        tap.close()
    e = np.radians(ERRORS_DEG)
    a = attitude_at(rig, (10, -20, 30), e)
    m = simulate(rig.actuators.from_steps((10, -20, 30))[None, :], e, LegGeometry.from_design(rig.geometry))
    assert a.roll == pytest.approx(m.roll[0], abs=1e-12) and a.heave == pytest.approx(m.heave[0], abs=1e-12)


# ------------------------------------------------------------------------------- the CLI's edges


def test_device_calibrate_refuses_bad_flags_before_moving(rig_file, tmp_path, capsys):
    assert main(["device", "calibrate", "socket://127.0.0.1:1", "--rig", str(rig_file)]) == 1
    assert "--out" in capsys.readouterr().err
    assert (
        main(["device", "calibrate", "socket://127.0.0.1:1", "--rig", str(rig_file), "--out", "/proc/x/y.toml"]) == 74
    )
    rc = main(
        ["device", "calibrate", "x", "--rig", str(rig_file), "--out", str(tmp_path / "n.toml"), "--imu", "tcp://:1"]
    )
    assert rc == 1 and "udp://" in capsys.readouterr().err
    assert main(["device", "calibrate", "x", "--out", str(tmp_path / "n.toml")]) == 1  # no rig file: nothing to correct
    assert (
        main(["fake-imu", "--errors-deg", "1,2", "--to", "udp://127.0.0.1:9", "--device-status", "udp://127.0.0.1:9"])
        == 1
    )
    assert "three crank errors" in capsys.readouterr().err
    assert not (tmp_path / "n.toml").exists()


# ------------------------------------------------------------------------------------ the pty


class Pty:
    """A command on a pseudo-terminal (its stdin, stdout and stderr)."""

    def __init__(self, argv: list[str]) -> None:
        self.master, slave = os.openpty()
        self.proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, env=ENV, close_fds=True)
        os.close(slave)
        self.text = ""
        self.pos = 0

    def expect(self, pattern: str, timeout: float = 30.0) -> re.Match[str]:
        """Wait for ``pattern`` after the previous match."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        while True:
            m = rx.search(self.text, self.pos)
            if m:
                self.pos = m.end()
                return m
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {pattern!r} in:\n{self.text}")
            if select.select([self.master], [], [], left)[0]:
                try:
                    chunk = os.read(self.master, 4096)
                except OSError:  # the child exited
                    chunk = b""
                if not chunk:
                    raise AssertionError(f"no {pattern!r} before the end:\n{self.text}")
                self.text += chunk.decode(errors="replace")

    def send(self, line: str) -> None:
        os.write(self.master, (line + "\n").encode())

    def finish(self, timeout: float = 30.0) -> int:
        end = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < end:
            r, _, _ = select.select([self.master], [], [], 0.1)
            if r:
                try:
                    self.text += os.read(self.master, 4096).decode(errors="replace")
                except OSError:
                    break
        rc = self.proc.wait(timeout=max(1.0, end - time.monotonic()))
        with_rest = select.select([self.master], [], [], 0.2)[0]
        if with_rest:
            with contextlib.suppress(OSError):
                self.text += os.read(self.master, 65536).decode(errors="replace")
        os.close(self.master)
        return rc


PROMPT = r"pose (\d+)/(\d+) at cranks \[([^\]]*)\] deg: roll_deg pitch_deg heave_mm > "


def _answer(rig: Rig, cranks: str) -> str:
    at = np.radians([float(x) for x in cranks.split(",")])
    m = simulate(at[None, :], np.radians(ERRORS_DEG), LegGeometry.from_design(rig.geometry))
    assert m.heave is not None
    return f"{math.degrees(m.roll[0]):.4f} {math.degrees(m.pitch[0]):.4f} {m.heave[0] * 1e3:.3f}"


def _offsets(path: Path) -> np.ndarray:
    return np.degrees([m.zero_offset for m in Rig.load(path).actuators.motors])


def _cmd(emulator: Emulator, rig_file: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "p3dof",
        "device",
        "calibrate",
        emulator.url,
        "--rig",
        str(rig_file),
        "--out",
        str(out),
        "--settle",
        "0",
        *extra,
    ]


def test_typed_attitudes_through_a_pty_recover_the_crank_errors(emulator, rig_file, tmp_path):
    rig = Rig.load(rig_file)
    out = tmp_path / "calibrated.toml"
    t = Pty(_cmd(emulator, rig_file, out, "--poses", "5", "--heave", "--save", str(tmp_path / "m.csv")))
    t.expect("D-optimal")
    t.expect("roll > 0: right side down; pitch > 0: nose down")
    first = True
    for _ in range(5):
        m = t.expect(PROMPT)
        if first:  # garbage first: re-asked each time, nothing moves
            for bad in ("abc 1 2", "1 2", "nan 1 2", "95 0 0", "0.1 0.2 9999"):
                t.send(bad)
                t.expect("not a reading")
                t.expect(PROMPT)
            first = False
        t.send(_answer(rig, m.group(3)))
    rc = t.finish(timeout=120.0)  # (parking on a loaded machine, the emulator in this process: slow)
    assert rc == 0, t.text
    assert f"wrote {out}" in t.text
    found = _offsets(out) - _offsets(rig_file)
    np.testing.assert_allclose(found, ERRORS_DEG, atol=0.1)
    np.testing.assert_allclose(found, ERRORS_DEG, atol=0.01)  # exact readings: only the 4 decimals typed
    assert "p3dof calibrate: was" in out.read_text() and "levelled by eye" in out.read_text()  # comments kept
    assert (tmp_path / "m.csv").read_text().startswith("m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg,heave_mm")
    assert emulator.device.positions == list(rig.actuators.to_steps([0.0, 0.0, 0.0]))  # parked at crank 0


# Open question: in one full parallel run on a loaded machine `device calibrate` processes stayed alive
# for minutes after an abort (the 30 s wait then ran out); with a 120 s wait every variant passed 3 times
# under two spinning processes, but the cause is not known: the signal variants run in the slow suite
# (`make test-slow`) until it is, 'q' here
_SLOW_SIGNAL = pytest.mark.slow


@pytest.mark.parametrize(
    "how", ["q", pytest.param("SIGINT", marks=_SLOW_SIGNAL), pytest.param("SIGTERM", marks=_SLOW_SIGNAL)]
)
def test_abort_in_the_middle_parks_and_writes_nothing(emulator, rig_file, tmp_path, how):
    rig = Rig.load(rig_file)
    out = tmp_path / "calibrated.toml"
    t = Pty(_cmd(emulator, rig_file, out, "--poses", "4", "--heave"))
    m = t.expect(PROMPT)
    t.send(_answer(rig, m.group(3)))
    t.expect(PROMPT)
    assert emulator.device.positions != [0, 0, 0]  # away from home: the second pose
    if how == "q":
        t.send("q")
    else:
        t.proc.send_signal(getattr(signal, how))
    rc = t.finish(timeout=120.0)  # (parking on a loaded machine, the emulator in this process: slow)
    assert rc == (1 if how == "q" else 130), t.text
    assert "nothing written" in t.text and "Traceback" not in t.text
    assert not out.exists()
    assert emulator.device.positions == list(rig.actuators.to_steps([0.0, 0.0, 0.0]))  # parked at crank 0


# --------------------------------------------------------------------------------- the fake IMU


def _lines_until(proc: subprocess.Popen[str], pattern: str, timeout: float = 30.0) -> re.Match[str]:
    end = time.monotonic() + timeout
    seen = ""
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        seen += line
        m = re.search(pattern, line)
        if m:
            return m
    raise AssertionError(f"no {pattern!r} in:\n{seen}")


def test_fake_imu_over_udp_against_the_emulator(rig_file, tmp_path):
    """All three commands as a builder would run them: emulate, device calibrate --imu, fake-imu."""
    py = [sys.executable, "-m", "p3dof"]
    out = tmp_path / "calibrated.toml"
    procs: list[subprocess.Popen[str]] = []

    def start(*argv: str) -> subprocess.Popen[str]:
        p = subprocess.Popen([*py, *argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV)
        procs.append(p)
        return p

    try:
        emu = start("emulate", "--tcp", "0", "--rig", str(rig_file), "--status-udp", "0", "--duration", "60")
        url = _lines_until(emu, r"device status (socket://\S+)").group(1)
        status = _lines_until(emu, r"--device-status (udp://\S+)").group(1)
        cal = start(
            "device", "calibrate", url, "--rig", str(rig_file), "--out", str(out), "--poses", "5", "--heave",
            "--imu", "udp://127.0.0.1:0", "--settle", "0.3", "--imu-timeout", "30",
        )  # fmt: skip
        port = _lines_until(cal, r"IMU on udp port (\d+)").group(1)
        errs = ",".join(str(e) for e in ERRORS_DEG)
        start(
            "fake-imu", "--rig", str(rig_file), "--errors-deg", errs, "--noise-deg", "0.01", "--noise-mm", "0.05",
            "--to", f"udp://127.0.0.1:{port}", "--device-status", status, "--garbage", "0.3", "--duration", "50",
        )  # fmt: skip
        text, _ = cal.communicate(timeout=60)
        assert cal.returncode == 0, text
        m = re.search(r"IMU: (\d+) readings accepted, (\d+) rejected", text)
        assert m and int(m.group(1)) >= 5 * 3 and int(m.group(2)) > 0, text  # the garbage was counted
        assert "rejected" in text.split("IMU:")[0]  # and said at the pose it spoiled
        found = _offsets(out) - _offsets(rig_file)
        np.testing.assert_allclose(found, ERRORS_DEG, atol=0.1)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_fit_that_fails_keeps_the_readings(emulator, rig_file, tmp_path):
    """Nonsense typed from a pipe: parked, no rig file written, the readings kept for `p3dof calibrate`."""
    out = tmp_path / "calibrated.toml"
    r = subprocess.run(
        _cmd(emulator, rig_file, out, "--poses", "4", "--heave"),
        input="30 30 500\n-30 30 500\n30 -30 -500\n0 0 0\n",
        capture_output=True,
        text=True,
        env=ENV,
        timeout=60,
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    kept = tmp_path / "calibrated.measurements.csv"
    assert f"the readings are in {kept}" in r.stderr and kept.exists() and not out.exists()
    assert len(kept.read_text().splitlines()) == 5
    assert emulator.device.positions == list(Rig.load(rig_file).actuators.to_steps([0.0, 0.0, 0.0]))  # crank 0


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=60), st.booleans())
def test_a_typed_line_is_a_finite_reading_or_a_reason(text, heave):
    from p3dof.cli.guided import _parse_typed

    got = _parse_typed(text, heave)
    if isinstance(got, str):
        assert got and "\n" not in got
    else:
        assert all(math.isfinite(v) for v in got[:2]) and (got[2] is not None) == heave
        assert abs(got[0]) <= math.radians(60) and abs(got[1]) <= math.radians(60)
