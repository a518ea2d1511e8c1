"""The ``cad`` command: parts, drawings and assemblies of the rig, and the CAD check (``p3dof[cad]``)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from p3dof.cli._common import add_rig_arg, rig_from_args, say


def cmd_cad(args: argparse.Namespace) -> int:
    from p3dof import cad

    cad.require()  # one line with the install hint when CadQuery or ezdxf is missing
    from p3dof.cad.build import CHECK_TOLERANCE_M, build
    from p3dof.outputs import check_output_dir

    rig = rig_from_args(args)
    out = check_output_dir(args.out)
    try:
        rep = build(
            rig.geometry,
            rig.cad,
            out,
            rig_name=rig.name,
            clearance=not args.no_clearance,
            progress=None if args.json else (lambda m: say(f"cad: {m}")),
        )
    except ImportError as e:  # Ctrl-C / SIGTERM while OCCT's modules load surfaces as an ImportError
        if isinstance(e.__context__, KeyboardInterrupt) or isinstance(e.__cause__, KeyboardInterrupt):
            raise KeyboardInterrupt from None
        raise
    if args.json:
        print(json.dumps(rep.as_dict(), indent=2))
        return 0 if rep.check_passed else 1
    g = rep.geometry_mm
    print(f"p3dof cad: {rig.name} (R {g['R']:.2f}, r {g['r']:.2f}, l1 {g['l1']:.2f}, l2 {g['l2']:.2f} mm)")
    print("CAD check: CadQuery's assembly solver (mates only, started at home) vs p3dof FK")
    print(f"  {'pose':<26} {'|dp| [mm]':>10} {'angle [deg]':>12} {'max |dC| [mm]':>14} {'mates [mm]':>11}")
    for c in rep.checks:
        print(f"  {c.name:<26} {c.d_position_mm:10.2e} {c.d_angle_deg:12.2e} {c.d_ball_mm:14.2e} {c.residual_mm:11.1e}")
    verdict = "PASS" if rep.check_passed else "FAIL"
    print(
        f"  {verdict}: worst {rep.worst_position_mm:.2e} mm, {rep.worst_angle_deg:.2e} deg (tolerance {CHECK_TOLERANCE_M * 1e3:g} mm)"
    )
    if rep.clearances:
        rows: list[dict[str, Any]] = rep.pair_minima()
        hits = [r for r in rows if r["min_clearance_mm"] <= 0.0]
        print(f"clearance (reference poses and the +/-limit sweeps): {len(hits)} interference(s); closest pairs:")
        for r in rows[:8]:
            print(f"  {r['a']:<10} {r['b']:<11} {r['min_clearance_mm']:8.2f} mm  at {r['pose']}")
        if rep.skipped_poses:
            print(f"  not assembled (skipped): {', '.join(rep.skipped_poses)}")
    n = sum(len(v) for v in rep.files.values())
    print(f"wrote {n} files under {out}: parts/ (STEP, STL), assembly/ (STEP), drawings/ (DXF), sheet.png, cad.json")
    return 0 if rep.check_passed else 1


def _folder(s: str) -> str:
    if not s.strip():
        raise argparse.ArgumentTypeError("give an output folder (an empty name would write into the current one)")
    return s


def add_parsers(sub: Any) -> None:
    p = sub.add_parser(
        "cad",
        help="CAD of the rig (STEP, STL, DXF, sheet) and the CAD check against the FK (needs p3dof[cad])",
        description="Generate the rig's parts from the rig file ([geometry] and [cad]), draw the flat "
        "parts, assemble the rig with CadQuery's constraint solver at home and at each reference pose, "
        "compare the plate with p3dof's forward kinematics and check clearances. Needs the optional "
        "extra: pip install 'p3dof[cad]'.",
    )
    p.add_argument("--out", default="cad-out", type=_folder, metavar="DIR", help="output folder (default cad-out)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--no-clearance", action="store_true", help="skip the clearance check (the slow part)")
    add_rig_arg(p)
    p.set_defaults(func=cmd_cad)
