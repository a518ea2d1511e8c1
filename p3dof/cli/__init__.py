"""The ``p3dof`` command line. Human units (mm, deg) at this edge only, always labelled.

The commands are grouped by family, one module each: :mod:`~p3dof.cli.kinematics` (ik, fk, urdf,
workspace), :mod:`~p3dof.cli.runtime` (demo, run, record, fake-ac), :mod:`~p3dof.cli.hardware`
(emulate, device) and :mod:`~p3dof.cli.tools` (scene, reference-poses). A command parses its flags,
calls the library and formats the result; the domain logic lives in the library.
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from ..exceptions import P3dofError, UnreachableError
from . import hardware, kinematics, runtime, tools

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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3dof", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"p3dof {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for family in (kinematics, runtime, hardware, tools):
        family.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    if getattr(args, "out_default", None) and not args.out:
        args.out = args.out_default
    try:
        return int(args.func(args) or 0)
    except UnreachableError as e:
        print(f"p3dof: unreachable: {e}", file=sys.stderr)
        return 2
    except (P3dofError, ValueError) as e:
        print(f"p3dof: error: {e}", file=sys.stderr)
        return 1
