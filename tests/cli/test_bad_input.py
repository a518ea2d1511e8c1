"""Bad command lines and bad environments: one clear line on stderr, a documented exit code, never a
traceback. (The exit codes are listed in ``p3dof --help``.)"""

from __future__ import annotations

import subprocess
import sys

import pytest

from p3dof.cli import main

USAGE, ERROR, UNREACHABLE, DEVICE, NO_TELEMETRY, IO = 64, 1, 2, 4, 5, 74

CASES = [
    ("ik --heave nan", USAGE, "finite"),
    ("ik --heave inf", USAGE, "finite"),
    ("ik --l2 1e308", USAGE, "--l2"),
    ("ik --R 0", USAGE, "--R"),
    ("ik --motor-limit 200", USAGE, "--motor-limit"),
    ("ik --l2 30", ERROR, "too short"),
    ("ik --heave -80", UNREACHABLE, "motor limit"),
    ("fk --motors 0 0 nan", USAGE, "finite"),
    ("fk --motors 0 0 60", UNREACHABLE, "leg 3"),
    ("fk --motors 1 2", USAGE, "expected 3"),
    ("fk --motors 0 0 0 --engine nope", USAGE, "invalid choice"),
    ("urdf --out /proc/nowhere/x.urdf", IO, "/proc/nowhere"),
    ("urdf --out /tmp", IO, "directory"),
    ("workspace --out /proc/p3dof-nowhere", IO, "/proc/p3dof-nowhere"),
    ("demo --duration -1", USAGE, "> 0"),
    ("demo --duration inf", USAGE, "finite"),
    ("demo --duration nan", USAGE, "finite"),
    ("demo --duration 0", USAGE, "> 0"),
    ("demo --duration 1 --out /proc/p3dof-nowhere", IO, "cannot create output folder"),
    ("demo --duration 1 --profile /nonexistent.toml", ERROR, "cannot read the cueing profile"),
    ("demo --duration 1 --rate 0", USAGE, "--rate"),
    ("demo --duration 1 --rate 1e9", USAGE, "--rate"),
    ("demo --duration 1 --watchdog nan", USAGE, "--watchdog"),
    ("demo --duration 1 --watchdog -1", USAGE, "--watchdog"),
    ("demo --duration 1 --solver nope", ERROR, "available: closed-form"),
    ("demo --duration 1 --out /etc/passwd", IO, "choose another output folder"),
    ("run --source file:///nonexistent/lap.csv.gz --duration 1", IO, "no such recording"),
    ("run --source udp://x --duration 1", ERROR, "available:"),
    ("run --source forza://:99999 --duration 1", ERROR, "not in 0..65535"),
    ("run --source forza://:abc --duration 1", ERROR, "bad port"),
    ("run --source forza://::1:5300 --duration 0.3", ERROR, "brackets"),
    ("run --source forza://[::1]:0 --duration 0.3", NO_TELEMETRY, "no telemetry received"),
    ("run --source forza://192.0.2.1:5300 --duration 0.3", ERROR, "cannot listen"),
    ("run --source ac-udp://:9996 --duration 1", ERROR, "needs the game's host"),
    ("run --source ac-shm:// --duration 1", ERROR, "Windows"),
    ("run --source sample --duration 1 --device /dev/ttyNOPE0", DEVICE, "no such port"),
    ("run --source sample --duration 1 --device socket://127.0.0.1:1", DEVICE, "connection refused"),
    ("run --source sample --duration 1 --device bogus://x", DEVICE, "cannot open"),
    ("run --source sample --duration -5", USAGE, "> 0"),
    ("record --source sample --out /proc/nowhere/lap.csv", IO, "cannot create folder"),
    ("record --source sample --out /tmp", IO, "is a folder"),
    ("record --source file:///nonexistent.csv --out {tmp}/x.csv", IO, "no such recording"),
    ("device status socket://127.0.0.1:1", DEVICE, "connection refused"),
    ("device status /dev/ttyNOPE", DEVICE, "no such port"),
    ("device jog socket://127.0.0.1:1 --motor 1 --deg 90", ERROR, "beyond the motor limit"),
    ("device jog socket://127.0.0.1:1 --motor 4 --deg 10", USAGE, "invalid choice"),
    ("device jog socket://127.0.0.1:1 --deg 10", ERROR, "jog needs --motor"),
    ("device park socket://127.0.0.1:1 --timeout nan", USAGE, "finite"),
    ("emulate --drop 2 --duration 0.1", USAGE, "probability"),
    ("emulate --corrupt -1 --duration 0.1", USAGE, "probability"),
    ("emulate --tcp 99999 --duration 0.1", USAGE, "0..65535"),
    ("fake-ac --port 99999", USAGE, "0..65535"),
    ("scene --out /proc/nowhere", IO, "/proc/nowhere"),
    ("reference-poses --out /proc/nowhere/x.yaml", IO, "/proc/nowhere"),
    ("nosuchcommand", USAGE, "invalid choice"),
]


@pytest.mark.parametrize(("line", "code", "words"), CASES, ids=[c[0] for c in CASES])
def test_bad_line_gives_one_clear_line(line, code, words, capsys, tmp_path):
    rc = main(line.format(tmp=tmp_path).split())
    out, err = capsys.readouterr()
    assert rc == code, (rc, err)
    assert "Traceback" not in err + out
    last = err.strip().splitlines()[-1]
    assert last.startswith("p3dof"), err
    assert words in last, last


def test_profile_values_are_range_checked(tmp_path, capsys):
    for text, key in (
        ("[heave]\nhp_omega_radps = -1.0\n", "heave.hp_omega_radps"),
        ("[tilt]\nmax_tilt_deg = 90\n", "tilt.max_tilt_deg"),
        ("not toml [[[", "not a valid TOML"),
        ("[nope]\nx = 1\n", "unknown profile section"),
        ("heave = 3\n", "table"),
    ):
        f = tmp_path / "p.toml"
        f.write_text(text)
        rc = main(["demo", "--duration", "0.1", "--profile", str(f)])
        err = capsys.readouterr().err
        assert rc == 1 and key in err and "Traceback" not in err, err


def test_help_documents_the_exit_codes(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for code in ("64", "74", "4 ", "5 ", "2 "):
        assert f"\n  {code}" in out, code


def test_internal_errors_are_one_line_unless_debugging(monkeypatch, capsys):
    from p3dof.cli import kinematics

    def boom(args):
        raise ZeroDivisionError("oops")

    monkeypatch.setattr(kinematics, "cmd_urdf", boom)
    from p3dof.cli import build_parser

    monkeypatch.setattr("p3dof.cli.build_parser", lambda: _with(build_parser(), boom))
    rc = main(["urdf"])
    err = capsys.readouterr().err
    assert rc == 70 and "internal error: ZeroDivisionError: oops" in err and "Traceback" not in err


def _with(parser, func):
    parser.set_defaults()
    for action in parser._subparsers._group_actions:  # point the urdf command at func
        action.choices["urdf"].set_defaults(func=func)
    return parser


def test_python_m_p3dof_entry_point():
    r = subprocess.run([sys.executable, "-m", "p3dof", "ik", "--heave", "nan"], capture_output=True, text=True)
    assert r.returncode == USAGE and "Traceback" not in r.stderr


# ------------------------------------------------------------ bad files: rig files, profiles, recordings
def _files(tmp):
    """Bad inputs written to ``tmp``: each name is used in FILE_CASES as {name}."""
    from p3dof.model.rig import template

    t = template()
    rigs = {
        "wd0": t.replace("watchdog_ms = 500", "watchdog_ms = 0"),
        "tolnan": t.replace("[solver.options]", "[solver.options]\ntol = nan"),
        "acc_bad": t.replace("[solver.options]", "[solver.options]\nmax_accel = -3"),
        "bigint": t.replace("baud = 115200", "baud = 1" + "0" * 400),
        "degenerate": t.replace("l2_mm = 241.63", "l2_mm = 38.7"),
        "badprofile": t.replace('profile = "default"', "profile = { heave = { gain = 1" + "0" * 400 + " } }"),
    }
    for name, text in rigs.items():
        assert text != t, name
        (tmp / f"{name}.toml").write_text(text)
    header = "t_s,ax_mps2,ay_mps2,az_mps2,wx_radps,wy_radps,wz_radps,roll_rad,pitch_rad,yaw_rad,speed_mps,state\n"
    (tmp / "allbad.csv").write_text(header + "".join(f"{i * 0.01},nan,0,0,0,0,0,0,0,0,10,0\n" for i in range(50)))
    (tmp / "empty.csv").write_text(header)
    (tmp / "good.toml").write_text(t)
    from p3dof.runtime.report import MOTORS_COLUMNS

    back = tmp / "backwards"
    back.mkdir()
    rows = [",".join([str(3.0 - 0.01 * i)] + ["0"] * (len(MOTORS_COLUMNS) - 1)) for i in range(5)]
    (back / "motors.csv").write_text(",".join(MOTORS_COLUMNS) + "\n" + "\n".join(rows) + "\n")


FILE_CASES = [
    ("rig check /dev/zero", ERROR, "longer than 1024 KiB"),
    ("demo --duration 0.1 --rig /dev/zero", ERROR, "longer than 1024 KiB"),
    ("demo --duration 0.1 --profile /dev/zero", ERROR, "longer than 1024 KiB"),
    ("assess ibt:///dev/zero", IO, "not a regular file"),
    ("size ibt:///dev/zero", IO, "not a regular file"),
    ("rig check {tmp}/wd0.toml", ERROR, 'watchdog_ms = "off"'),
    ("demo --duration 0.1 --rig {tmp}/wd0.toml", ERROR, 'watchdog_ms = "off"'),
    ("rig check {tmp}/tolnan.toml", ERROR, "'tol'"),
    ("demo --duration 0.1 --rig {tmp}/tolnan.toml", ERROR, "'tol'"),
    ("ik --heave 0.01 --rig {tmp}/acc_bad.toml", ERROR, "'max_accel'"),
    ("demo --duration 0.1 --rig {tmp}/bigint.toml", ERROR, "an integer of 401 digits"),
    ("rig check {tmp}/degenerate.toml", ERROR, "knee of leg 1"),
    ("fk --motors 0 0 0 --rig {tmp}/degenerate.toml", ERROR, "knee of leg 1"),
    ("demo --duration 0.1 --rig {tmp}/badprofile.toml", ERROR, "cueing.profile"),
    ("size {tmp}/allbad.csv", NO_TELEMETRY, "no usable telemetry sample"),
    ("assess {tmp}/allbad.csv", NO_TELEMETRY, "no usable telemetry sample"),
    ("tune {tmp}/allbad.csv --out {tmp}/p.toml", NO_TELEMETRY, "no usable telemetry sample"),
    ("size {tmp}/empty.csv", NO_TELEMETRY, "no data rows"),
    ("assess {tmp}/empty.csv", NO_TELEMETRY, "no data rows"),
    ("calibrate /dev/zero --rig {tmp}/good.toml", ERROR, "longer than"),
    ("view /dev/zero --duration 1", ERROR, "not a regular file"),
    ("view {tmp}/backwards --duration 1", ERROR, "do not increase"),
    ("size sample --duration 0.01", ERROR, "too short to judge the torque"),
    ("design --R-mm 300 200 --candidates 8 --out {tmp}/d", ERROR, "low bound 300 is above the high bound 200"),
]


@pytest.mark.parametrize(("line", "code", "words"), FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_files_give_a_clear_error(line, code, words, capsys, tmp_path):
    _files(tmp_path)
    rc = main(line.format(tmp=tmp_path).split())
    out, err = capsys.readouterr()
    assert rc == code, (rc, err)
    assert "Traceback" not in err + out
    assert words in err, err
    assert err.strip().splitlines()[0].startswith("p3dof"), err


def test_a_taken_game_port_names_the_port_and_the_likely_culprit(capsys):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:  # SimHub, say, already listening
        other.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        other.bind(("127.0.0.1", 0))
        port = other.getsockname()[1]
        rc = main(["run", "--source", f"forza://127.0.0.1:{port}", "--duration", "0.5"])
    err = capsys.readouterr().err
    assert rc == DEVICE, err
    assert f"UDP port {port} is taken" in err and "SimHub" in err and "Traceback" not in err


def test_watchdog_off_is_explicit_and_warned_at_every_start(tmp_path, capsys):
    from p3dof.model.rig import Rig, template

    f = tmp_path / "rig.toml"
    f.write_text(template().replace("watchdog_ms = 500", 'watchdog_ms = "off"'))
    assert Rig.load(f).link.watchdog == 0.0
    import logging

    from p3dof.driver.device import Device
    from p3dof.driver.emulator import Emulator

    class Keep(logging.Handler):
        def __init__(self):
            super().__init__()
            self.lines = []

        def emit(self, record):
            self.lines.append(record.getMessage())

    keep = Keep()
    logging.getLogger("p3dof.driver").addHandler(keep)
    try:
        with Emulator("tcp") as emu:
            for _ in range(2):  # every start says so
                dev = Device.from_rig(Rig.load(f), emu.url)
                dev.open()
                dev.close()
            assert emu.device.config.watchdog_ms == 0
    finally:
        logging.getLogger("p3dof.driver").removeHandler(keep)
    assert sum("watchdog is OFF" in line for line in keep.lines) == 2, keep.lines


def test_tiny_and_exact_mm_values_in_a_rig_file(tmp_path):
    from p3dof.model.rig import Rig, template
    from p3dof.model.values import mm_to_m

    f = tmp_path / "rig.toml"
    f.write_text(template().replace("heave_mm = 0.0", "heave_mm = 0.00001"))
    assert Rig.load(f).park.heave == 1e-8
    assert mm_to_m(281.33) == 0.28133 and mm_to_m(1e-5) == 1e-8 and mm_to_m(-0.5) == -0.0005


@pytest.mark.parametrize(("cmd", "code"), [("workspace --json", 0), ("rig show", 0), ("ik --heave 500", UNREACHABLE)])
def test_a_reader_that_leaves_early_is_not_an_error(cmd, code):
    """``p3dof … | true``: the of the output is dropped, the command's own exit status
    stands (not 74 "Broken pipe"), and nothing is said on stderr but the command's own verdict."""
    p = subprocess.Popen(
        [sys.executable, "-m", "p3dof", *cmd.split()], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # gone before the command writes a byte
    err = p.stderr.read()
    assert p.wait(timeout=120) == code, err
    assert "Broken pipe" not in err and "Traceback" not in err and "Exception ignored" not in err, err


@pytest.mark.parametrize(
    ("cmd", "starts", "absent"),
    [
        ("assess /nonexistent-p3dof.csv", "p3dof: error: no such recording: /nonexistent-p3dof.csv", "missing_file"),
        ("view /nonexistent-p3dof", "p3dof: error: /nonexistent-p3dof: cannot read it", "recording="),
        ("design --out /tmp/p3dof-never --scheduler nope", "p3dof: error: --scheduler nope:", "scheduler="),
    ],
)
def test_errors_speak_of_what_the_user_typed(cmd, starts, absent):
    """No internal reason code or parameter name leads a message: a positional value is named as
    given, a flag as typed."""
    r = subprocess.run([sys.executable, "-m", "p3dof", *cmd.split()], capture_output=True, text=True, timeout=120)
    assert r.stderr.startswith(starts) and absent not in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("fd", [1, 2])
@pytest.mark.parametrize("cmd", ["rig init", "calibrate --plan 6", "demo --duration 1"])
def test_a_command_started_with_a_closed_stdout_or_stderr_still_runs(cmd, fd):
    """``p3dof … >&-`` / ``2>&-``: the output goes nowhere, the command does its work and exits
    with its own status (it used to be an internal error: sys.stdout is None then)."""
    import os

    r = subprocess.run(
        [sys.executable, "-m", "p3dof", *cmd.split()],
        preexec_fn=lambda: os.close(fd),
        stdout=subprocess.PIPE if fd == 2 else None,
        stderr=subprocess.PIPE if fd == 1 else None,
        text=True,
        timeout=120,
    )
    out = (r.stdout or "") + (r.stderr or "")
    assert r.returncode == 0 and "internal error" not in out and "Traceback" not in out, out


def test_a_flag_given_by_its_prefix_or_an_empty_value_is_shown_as_such():
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "rig", "init", "--motor", "34HS59-5004S", "--supply", "47"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and r.stderr.startswith("p3dof: error: --supply-v 47.0:"), r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "p3dof", "demo", "--duration", "1", "--view", "127.0.0.1:0", "--view-host", ""],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 1 and r.stderr.startswith("p3dof: error: --view-host '':"), r.stderr


def test_a_streaming_command_stops_when_its_reader_has_gone():
    """``p3dof vr-monitor … | head -1``: a command that writes until it is stopped ends as on
    Ctrl-C once a write finds the reader gone (the one-shot commands drop the rest instead)."""
    import os
    import time

    from p3dof.cli import _PipeSafe

    r, w = os.pipe()
    os.close(r)
    out = _PipeSafe(os.fdopen(w, "w"), stop_when_gone=True)
    with pytest.raises(KeyboardInterrupt):
        for _ in range(100):
            out.write("status line\n")
            out.flush()
            time.sleep(0.01)  # the interrupt lands in this (the main) thread
    out.write("dropped\n")  # and nothing more fails
    r2, w2 = os.pipe()
    os.close(r2)
    quiet = _PipeSafe(os.fdopen(w2, "w"), stop_when_gone=False)
    for _ in range(3):
        quiet.write("x\n")
        quiet.flush()
    assert quiet.stream is None
