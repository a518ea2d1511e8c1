"""Helpers shared by the command families: geometry flags (mm, deg), pose formatting, file output."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.model.geometry import PlatformGeometry
from p3dof.model.rig import Rig, resolve_path
from p3dof.model.values import Pose, mm_to_m
from p3dof.runtime.rigcheck import load_rig

__all__ = [
    "add_geometry_args",
    "add_parallel_args",
    "add_rig_arg",
    "deg_list",
    "emit",
    "geometry_from_args",
    "parallel_kwargs",
    "pose_json",
    "print_table",
    "rig_from_args",
]


def add_rig_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rig",
        metavar="FILE",
        help="rig file (default: $P3DOF_RIG, else ~/.config/p3dof/rig.toml, else the paper's rig); flags override it",
    )


def rig_from_args(args: argparse.Namespace) -> Rig:
    """The rig for this command: ``--rig``, ``$P3DOF_RIG``, the per-user file, or the defaults;
    geometry flags given on the command line override the file's values."""
    path = resolve_path(getattr(args, "rig", None))
    rig = load_rig(path) if path is not None else Rig()
    g = rig.geometry
    changes: dict[str, float] = {}
    for flag, name in (("R", "R"), ("r", "r"), ("l1", "l1"), ("l2", "l2")):
        v = getattr(args, flag, None)
        if v is not None:
            changes[name] = mm_to_m(v)  # mm -> m as written (281.33 -> 0.28133)
    lim = getattr(args, "motor_limit", None)
    if lim is not None:
        changes["motor_limit"] = math.radians(lim)
    if changes:
        rig = replace(rig, geometry=g.with_(**changes))
    return rig


def add_geometry_args(p: argparse.ArgumentParser) -> None:
    g = PlatformGeometry()
    add_rig_arg(p)
    grp = p.add_argument_group("geometry (mm / deg; default: the rig file, else Table I); overrides the rig")
    length = ranged(1e-3, 1e5, "mm")
    grp.add_argument("--R", type=length, metavar="MM", help=f"base radius O-A_n [mm] (Table I {g.R * 1e3:g})")
    grp.add_argument("--r", type=length, metavar="MM", help=f"plate radius to C_n [mm] (Table I {g.r * 1e3:g})")
    grp.add_argument("--l1", type=length, metavar="MM", help=f"crank length [mm] (Table I {g.l1 * 1e3:g})")
    grp.add_argument("--l2", type=length, metavar="MM", help=f"rod length [mm] (Table I {g.l2 * 1e3:g})")
    grp.add_argument(
        "--motor-limit",
        type=ranged(0.1, 90.0, "deg"),
        metavar="DEG",
        help=f"motor limit [deg] (0.1 .. 90; Table I {math.degrees(g.motor_limit):g})",
    )


def open_device(args: argparse.Namespace, enable: bool, configure: bool = True) -> tuple[Rig, Any]:
    """(rig, an open :class:`p3dof.driver.Device`) for the ``device`` commands: ``args.url`` or the
    rig's ``[link] port``, ``args.baud`` if given; ``configure=False``: HELLO and status only."""
    from p3dof.driver import Device
    from p3dof.exceptions import P3dofError

    rig = rig_from_args(args)
    url = args.url or rig.link.port
    if not url:
        raise P3dofError("no device URL: give one (e.g. /dev/ttyACM0, COM3) or set [link] port in the rig file (--rig)")
    dev = Device.from_rig(
        rig, url, enable=enable, configure=configure, **({"baudrate": args.baud} if args.baud else {})
    )
    dev.open()
    return rig, dev


def geometry_from_args(args: argparse.Namespace) -> PlatformGeometry:
    return rig_from_args(args).geometry


def pose_json(pose: Pose) -> dict[str, float]:
    """A pose in human units (mm, deg) with the units in the keys."""
    return {
        "x_mm": pose.x * 1e3,
        "y_mm": pose.y * 1e3,
        "z_mm": pose.z * 1e3,
        "heave_mm": pose.heave * 1e3,
        "roll_deg": math.degrees(pose.roll),
        "pitch_deg": math.degrees(pose.pitch),
        "yaw_deg": math.degrees(pose.yaw),
    }


def deg_list(a: Any) -> list[float]:
    return [float(math.degrees(v)) for v in np.asarray(a)]


def print_table(motor: Any, knee: Any, pose: Pose, extra: dict[str, Any] | None = None) -> None:
    print("motor angles  [deg]: " + "  ".join(f"{v:+9.4f}" for v in deg_list(motor)))
    print("knee angles   [deg]: " + "  ".join(f"{v:+9.4f}" for v in deg_list(knee)))
    pj = pose_json(pose)
    print(
        f"plate pose: x {pj['x_mm']:+.4f} mm  y {pj['y_mm']:+.4f} mm  z {pj['z_mm']:.4f} mm  "
        f"(heave {pj['heave_mm']:+.4f} mm)"
    )
    print(f"            roll {pj['roll_deg']:+.4f} deg  pitch {pj['pitch_deg']:+.4f} deg  yaw {pj['yaw_deg']:+.4f} deg")
    for k, v in (extra or {}).items():
        print(f"{k}: {v}")


def emit(text: str, out: str | None) -> int:
    """Write ``text`` to the file ``out`` (saying so on stderr) or to stdout."""
    if out:
        Path(out).write_text(text)
        print(f"wrote {out} ({len(text)} bytes)", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


# ------------------------------------------------------------------ exit codes and value types
EXIT_OK = 0
EXIT_ERROR = 1
EXIT_UNREACHABLE = 2
EXIT_LIMITS = 3
EXIT_DEVICE = 4
EXIT_NO_TELEMETRY = 5
EXIT_CANNOT_HOLD = 6
EXIT_USAGE = 64
EXIT_IO = 74
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130

EXIT_CODES = f"""\
exit status:
  {EXIT_OK:<3} success (also a run ended by Ctrl-C, SIGTERM or SIGHUP: it parks, writes its files)
  {EXIT_ERROR:<3} an invalid value or a failed operation (one line on stderr says which and why)
  {EXIT_UNREACHABLE:<3} ik: the pose is out of reach (use --saturate for the nearest reachable one)
  {EXIT_LIMITS:<3} demo/run: a command left a motor limit (a bug: please report it)
  {EXIT_DEVICE:<3} the device cannot be opened, refused a command, or was lost during a run; or the game's
      UDP port is taken by another program (SimHub?)
  {EXIT_NO_TELEMETRY:<3} run/record: no telemetry arrived at all (--allow-empty accepts that);
      assess/size/tune: the recording has no usable sample
  {EXIT_CANNOT_HOLD:<3} rig check: the file is valid, but its motors cannot hold the payload (a reduction is needed)
  {EXIT_USAGE:<3} the command line is wrong (unknown flag, a value out of its range)
  {EXIT_INTERNAL:<3} an internal error (set P3DOF_DEBUG=1 to see the traceback, and report it)
  {EXIT_IO:<3} a file cannot be read or written (missing recording, unwritable --out)
  {EXIT_INTERRUPTED:<3} interrupted before a run had started
"""


def _number(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{s!r} is not a finite number")
    return v


def finite(s: str) -> float:
    """argparse type: a finite number (rejects nan, inf)."""
    return _number(s)


def positive(s: str) -> float:
    """argparse type: a finite number > 0."""
    v = _number(s)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{s} must be > 0")
    return v


def non_negative(s: str) -> float:
    """argparse type: a finite number >= 0."""
    v = _number(s)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{s} must be >= 0")
    return v


def probability(s: str) -> float:
    """argparse type: a probability in [0, 1]."""
    v = _number(s)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"{s} must be a probability in [0, 1]")
    return v


def ranged(lo: float, hi: float, unit: str = "") -> Any:
    """argparse type factory: a finite number in [lo, hi]."""

    def check(s: str) -> float:
        v = _number(s)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{s} must be in [{lo:g}, {hi:g}]{(' ' + unit) if unit else ''}")
        return v

    return check


def integer(lo: int, hi: int | None = None, what: str = "an integer") -> Any:
    """argparse type factory: a whole number in [lo, hi] (no upper bound with ``hi=None``)."""

    def check(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{s!r} is not {what}") from None
        if hi is None and v < lo:
            raise argparse.ArgumentTypeError(f"{v} must be >= {lo}")
        if hi is not None and not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} not in {lo}..{hi}")
        return v

    return check


port = integer(0, 65535, "a port number")
"""argparse type: a TCP/UDP port 0..65535."""
count = integer(0)
"""argparse type: an integer >= 0."""


def say(msg: str) -> None:
    """One line for people on stderr, prefixed ``p3dof:``."""
    print(f"p3dof: {msg}", file=sys.stderr, flush=True)


def add_parallel_args(p: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--scheduler tcp://HOST:PORT`` (:func:`p3dof.parallel.run_map`)."""
    p.add_argument(
        "--workers",
        type=integer(1, 4096),
        metavar="N",
        help="processes to use (default: the cores); results are those of a serial run (--workers 1)",
    )
    p.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run on this Dask distributed cluster instead (pip install 'p3dof[cluster]'; see docs/scaling.md)",
    )


def parallel_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``workers``/``scheduler`` keyword arguments from :func:`add_parallel_args`' flags.

    Raises:
        InvalidInputError: A malformed ``--scheduler``.
    """
    from p3dof.parallel import default_workers, validate_scheduler

    sched = getattr(args, "scheduler", None)
    workers = getattr(args, "workers", None)
    return {
        "workers": default_workers() if workers is None else workers,
        "scheduler": None if sched is None else validate_scheduler(sched),
    }
