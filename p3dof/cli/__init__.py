"""The ``p3dof`` command line. Human units (mm, deg) at this edge only, always labelled.

The commands are grouped by family, one module each: :mod:`~p3dof.cli.kinematics` (ik, fk, urdf,
workspace), :mod:`~p3dof.cli.run` (demo, run, assess: a run assembled by
:class:`p3dof.runtime.session.Session`), :mod:`~p3dof.cli.tune` (tune), :mod:`~p3dof.cli.runtime`
(view, record, fake-game, dcs-export, fake-ac),
:mod:`~p3dof.cli.hardware` (emulate, device), :mod:`~p3dof.cli.rigcmd` (rig init/check/show),
:mod:`~p3dof.cli.tools` (bench, scene, reference-poses), :mod:`~p3dof.cli.vr` (vr-setup,
vr-monitor), :mod:`~p3dof.cli.cadcmd` (cad), :mod:`~p3dof.cli.calibrate` (calibrate) and
:mod:`~p3dof.cli.guided` (device calibrate, fake-imu). A command parses its flags, calls the library
and formats the result; the domain logic lives in the library.
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import sys
import threading
from typing import NoReturn, TextIO

from p3dof import __version__
from p3dof.cli import cadcmd, calibrate, guided, hardware, kinematics, rigcmd, run, runtime, sizing, tools, tune, vr
from p3dof.cli._common import (
    EXIT_CODES,
    EXIT_DEVICE,
    EXIT_ERROR,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_IO,
    EXIT_NO_TELEMETRY,
    EXIT_UNREACHABLE,
    EXIT_USAGE,
    say,
)
from p3dof.cli.runtime import NoUsableSamplesError
from p3dof.exceptions import DeviceError, InvalidInputError, OutputError, P3dofError, TelemetryError, UnreachableError

__all__ = ["build_parser", "main"]

DESCRIPTION = """\
p3dof: kinematics and control of 3-DOF 2-link motion platforms (heave, roll, pitch).

Units on the command line: lengths in millimetres (mm), angles in degrees (deg).
The Python API uses SI units (m, rad, s).

Conventions (ISO 8855 vehicle axes):
  world frame O   centre of the base at motor-axis height; x forward (towards motor 1),
                  y left, z up; motors at azimuth 0, 120, 240 deg.
  motor angle     0 when the crank points horizontally at the centre; positive raises it.
  knee angle      between the extension of the crank and the rod (the paper's theta_n2).
  plate pose      R = Rz(yaw) Ry(pitch) Rx(roll); positive roll lowers the right side,
                  positive pitch lowers the nose; heave = plate height - home height.
  x, y, yaw       parasitic motion forced by the legs (reported, not commanded).
Default geometry: the paper's Table I (R 281.33, r 230, l1 90, l2 241.63 mm), motor limit +/-45 deg.
"""


class _Parser(argparse.ArgumentParser):
    """argparse with p3dof's exit status for a wrong command line (64, not argparse's 2, which means
    "unreachable" here)."""

    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="p3dof", description=DESCRIPTION, epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"p3dof {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for family in (kinematics, run, tune, runtime, hardware, rigcmd, calibrate, guided, sizing, tools, vr, cadcmd):
        family.add_parsers(sub)
    return parser


def _signals_like_ctrl_c() -> None:
    """SIGTERM and SIGHUP end a command the way Ctrl-C does (runs park and write their files)."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        for name in ("SIGTERM", "SIGHUP"):
            if hasattr(signal, name):
                signal.signal(getattr(signal, name), handler)


_STREAMING = frozenset({"vr-monitor", "emulate", "fake-game", "fake-ac", "fake-imu", "run", "record", "view"})
"""Commands that write to standard output until they are stopped."""


class _PipeSafe(io.TextIOBase):
    """Standard output that a closed pipe does not stop (``p3dof … | head``): once the reader has
    gone, the rest of the output is dropped and the command ends with its own exit status (a
    ``size`` verdict, a limit violation), not with a write error."""

    def __init__(self, stream: TextIO, stop_when_gone: bool = False) -> None:
        self.stream: TextIO | None = stream
        self.stop_when_gone = stop_when_gone
        """A command that streams until stopped (``vr-monitor``, ``emulate``, a run) ends as on
        Ctrl-C when its reader has gone: it parks and writes its files, then exits with its status."""

    def write(self, s: str) -> int:
        if self.stream is not None:
            try:
                self.stream.write(s)
            except BrokenPipeError:
                self._gone()
        return len(s)

    def flush(self) -> None:
        if self.stream is not None:
            try:
                self.stream.flush()
            except BrokenPipeError:
                self._gone()

    def _gone(self) -> None:
        if self.stop_when_gone:
            import _thread

            _thread.interrupt_main()  # KeyboardInterrupt in the main thread: the command's Ctrl-C path
        # Python flushes sys.stdout at exit: point the descriptor at /dev/null so that flush is quiet
        try:
            fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(fd, self.stream.fileno() if self.stream is not None else 1)
            os.close(fd)
        except (OSError, ValueError):
            pass
        self.stream = None

    def isatty(self) -> bool:
        return self.stream is not None and self.stream.isatty()

    def fileno(self) -> int:
        if self.stream is None:
            raise OSError("standard output is closed")
        return self.stream.fileno()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return getattr(self.stream, "encoding", None) or "utf-8"


def _as_flag(e: Exception, argv: list[str] | None) -> str:
    """A library error names the value it refuses by its parameter (``workers``); when the user set
    that value with a flag on this command line (``--workers``), say the flag."""
    if not isinstance(e, InvalidInputError) or e.field.startswith("-"):  # the command line's own errors name it
        return str(e)
    flag = "--" + e.field.replace("_", "-")
    words = sys.argv[1:] if argv is None else argv
    value = e.value if not (isinstance(e.value, str) and (not e.value or e.value != e.value.strip())) else repr(e.value)
    # as typed: the whole flag, FLAG=VALUE, or a prefix argparse took for it (--supply for --supply-v)
    typed = [w.split("=", 1)[0] for w in words if w.startswith("--") and len(w.split("=", 1)[0]) > 2]
    if not any(flag.startswith(w) for w in typed):
        if e.value is not None and str(e.value) in words:  # a positional argument: the value says which
            return f"{value}: {e.reason}"
        return str(e)
    return f"{flag} {value}: {e.reason}" if e.value is not None else f"{flag}: {e.reason}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version (0) or a wrong command line (64)
        return int(e.code or 0) if not isinstance(e.code, str) else EXIT_USAGE
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    if getattr(args, "out_default", None) and not args.out:
        args.out = args.out_default
    _signals_like_ctrl_c()
    for name in ("stdout", "stderr"):  # started with a closed descriptor (`>&-`): write nowhere, not crash
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))  # noqa: SIM115 - for the life of the process
    stdout = sys.stdout
    if not isinstance(stdout, _PipeSafe):
        sys.stdout = _PipeSafe(stdout, stop_when_gone=args.command in _STREAMING)
    try:
        return _run(args, argv)
    finally:
        if isinstance(sys.stdout, _PipeSafe):
            sys.stdout.flush()  # a reader gone by now is noticed here, not by Python's flush at exit
            if sys.stdout.stream is not None:
                sys.stdout = stdout


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    """The command, and what each error means for the exit status."""
    try:
        return int(args.func(args) or 0)
    except UnreachableError as e:
        say(f"unreachable: {e}")
        return EXIT_UNREACHABLE
    except DeviceError as e:
        say(f"error: {e}")
        return EXIT_DEVICE
    except NoUsableSamplesError as e:
        say(f"error: {e}")
        return EXIT_NO_TELEMETRY
    except (OutputError, TelemetryError) as e:
        say(f"error: {e.detail or e}" if isinstance(e, TelemetryError) else f"error: {e}")
        if isinstance(e, TelemetryError) and e.reason == "port_in_use":
            return EXIT_DEVICE
        return EXIT_IO if isinstance(e, OutputError) or e.reason in ("missing_file", "unreadable") else EXIT_ERROR
    except (P3dofError, ValueError) as e:
        say(f"error: {_as_flag(e, argv)}")
        return EXIT_ERROR
    except KeyboardInterrupt:
        say("interrupted")
        return EXIT_INTERRUPTED
    except OSError as e:
        say(f"error: {e.strerror or e}{f': {e.filename}' if getattr(e, 'filename', None) else ''}")
        return EXIT_IO
    except Exception as e:  # never a traceback for a user; P3DOF_DEBUG=1 shows it
        if os.environ.get("P3DOF_DEBUG"):
            raise
        say(f"internal error: {type(e).__name__}: {e} (P3DOF_DEBUG=1 shows the traceback; please report it)")
        return EXIT_INTERNAL
