"""Hardware commands: ``size`` (will the motors hold a session?) and ``design`` (geometry sweeps)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..exceptions import OutputError
from ._common import EXIT_OK, add_rig_arg, positive, ranged, rig_from_args

__all__ = ["add_parsers", "cmd_size"]


def cmd_size(args: argparse.Namespace) -> int:
    """A recording through the cueing, IK and motor model, then the dynamics: a verdict per motor."""
    from ..cueing import load_profile
    from ..kinematics import Platform
    from ..outputs import check_output_dir
    from ..pipeline import Pipeline
    from ..sinks import SimulatedMotors
    from ..telemetry import open_source
    from ..torque import assess_torque, plot_torque
    from .runtime import _recording_url, _stepper_settings

    out = check_output_dir(args.out) if args.out else None  # before minutes of work
    rig = rig_from_args(args)
    url = _recording_url(args.recording)
    profile = load_profile(args.profile if args.profile else rig.profile_for(url))
    source = open_source(url)
    sink = SimulatedMotors(_stepper_settings(rig) if rig.path is not None else None)
    pipe = Pipeline(source, sink, profile=profile, platform=Platform(rig.geometry), limits=rig.limits, park=rig.park)
    rep = pipe.run_offline(duration=args.duration, progress=not args.json and sys.stderr.isatty())
    payload = rig.payload.mass_kg if args.payload_kg is None else args.payload_kg
    com = rig.payload.com_height_m if args.com_height_m is None else args.com_height_m
    tr = assess_torque(rep.t, rep.actual, rig.geometry, rig.actuators, rig.motor, payload, com, active=rep.active)
    files = []
    if out is not None:
        files.append(plot_torque(tr, out / "torque.png"))
        path = out / "size.json"
        try:
            path.write_text(json.dumps(tr.as_dict(), indent=2, default=float) + "\n")
        except OSError as e:
            raise OutputError(f"cannot write {path}: {e.strerror or e}") from None
        files.append(path)
    if args.json:
        print(json.dumps(tr.as_dict(), indent=2, default=float))
        return EXIT_OK
    print(f"p3dof size: {args.recording} ({rep.t[-1] - rep.t[0]:.1f} s) on {rig.name}")
    for line in tr.lines():
        print(line)
    for f in files:
        print(f"wrote {f}")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    p = sub.add_parser(
        "size",
        help="will the motors hold? torque demand of a recording's motion vs the motors' pull-out curve",
    )
    p.add_argument("recording", metavar="RECORDING", help="a telemetry recording (.csv, .csv.gz, .ibt) or 'sample'")
    p.add_argument(
        "--payload-kg",
        type=ranged(0.0, 1000.0, "kg"),
        metavar="KG",
        help="seat + driver on the plate (default: the rig's [payload], 95)",
    )
    p.add_argument(
        "--com-height-m",
        type=ranged(-1.0, 3.0, "m"),
        metavar="M",
        help="their centre of mass above the seat pan (default: the rig's [payload], 0.30)",
    )
    p.add_argument("--profile", metavar="FILE", help="cueing profile (default: the rig's, else bundled)")
    p.add_argument("--duration", type=positive, metavar="S", help="only the first S seconds")
    p.add_argument("--out", metavar="DIR", help="write torque.png and size.json here")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    add_rig_arg(p)
    p.set_defaults(func=cmd_size)
