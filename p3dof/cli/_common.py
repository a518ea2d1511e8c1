"""Helpers shared by the command families: geometry flags (mm, deg), pose formatting, file output."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..geometry import PlatformGeometry
from ..values import Pose

__all__ = ["add_geometry_args", "deg_list", "emit", "geometry_from_args", "pose_json", "print_table"]


def add_geometry_args(p: argparse.ArgumentParser) -> None:
    g = PlatformGeometry()
    grp = p.add_argument_group("geometry (mm / deg; default: Table I)")
    grp.add_argument("--R", type=float, default=g.R * 1e3, metavar="MM", help="base radius O-A_n [mm]")
    grp.add_argument("--r", type=float, default=g.r * 1e3, metavar="MM", help="plate radius to C_n [mm]")
    grp.add_argument("--l1", type=float, default=g.l1 * 1e3, metavar="MM", help="crank length [mm]")
    grp.add_argument("--l2", type=float, default=g.l2 * 1e3, metavar="MM", help="rod length [mm]")
    grp.add_argument(
        "--motor-limit", type=float, default=math.degrees(g.motor_limit), metavar="DEG", help="motor limit [deg]"
    )


def geometry_from_args(args: argparse.Namespace) -> PlatformGeometry:
    return PlatformGeometry(
        R=args.R / 1e3,
        r=args.r / 1e3,
        l1=args.l1 / 1e3,
        l2=args.l2 / 1e3,
        motor_limit=math.radians(args.motor_limit),
    )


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
