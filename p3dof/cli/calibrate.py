"""``p3dof calibrate``: fit the crank zero offsets (and the per-leg build errors) to measured poses
and write the corrected rig file; ``--plan N`` prints the poses to measure (``docs/calibration.md``)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from p3dof.cli._common import EXIT_OK, add_rig_arg, integer, positive, ranged, rig_from_args, say
from p3dof.exceptions import InvalidInputError


def cmd_calibrate(args: argparse.Namespace) -> int:
    from p3dof.calibration import FITS, calibrate, read_measurements, select_poses, write_rig

    rig = rig_from_args(args)
    if args.fit not in FITS:  # pragma: no cover - argparse's choices
        raise InvalidInputError("--fit", args.fit, f"one of {', '.join(FITS)}")
    if args.plan is not None:
        if args.measurements:
            raise InvalidInputError("--plan", args.plan, "plans poses to measure: give no MEASUREMENTS with it")
        poses = select_poses(
            rig,
            args.plan,
            fit=args.fit,
            heave=args.heave,
            sigma_deg=args.sigma_deg,
            sigma_mm=args.sigma_mm,
            heave_datum=args.heave_datum,
        )
        cols = "m1_deg,m2_deg,m3_deg,roll_deg,pitch_deg" + (",heave_mm" if args.heave else "")
        lines = [
            f"# p3dof calibrate --plan {args.plan} --fit {args.fit}: jog the cranks to each row (p3dof device jog),",
            "# then fill in the measured plate attitude (roll +: right side down; pitch +: nose down)"
            + (
                " and the plate-centre height [mm] above "
                + ("the design home height" if args.heave_datum == "design" else "your fixed mark")
                if args.heave
                else ""
            ),
            cols,
        ]
        lines += [",".join(f"{v:.3f}" for v in np.degrees(p)) + ",," + ("," if args.heave else "") for p in poses]
        sys.stdout.write("\n".join(lines) + "\n")
        return EXIT_OK
    if not args.measurements:
        raise InvalidInputError(
            "MEASUREMENTS", None, "give the measurements CSV (or --plan N for the poses to measure)"
        )
    if args.out and rig.path is None:
        raise InvalidInputError("--rig", None, "--out writes the rig file corrected: give the rig file with --rig FILE")
    if args.out:
        from p3dof.outputs import check_output_file

        check_output_file(args.out)
    m = read_measurements(args.measurements, rig.geometry.motor_limit)
    res = calibrate(
        rig,
        m,
        args.fit,
        sigma_deg=args.sigma_deg,
        sigma_mm=args.sigma_mm,
        max_std=args.max_std,
        heave_datum=args.heave_datum,
    )
    if args.out:
        assert rig.path is not None
        write_rig(rig.path, args.out, res, note=f"p3dof calibrate --fit {args.fit} {args.measurements}")
    if args.json:
        d = res.as_dict()
        d["written"] = args.out or None
        print(json.dumps(d, indent=2))
    else:
        _print(res, args)
    return EXIT_OK


def _print(res: Any, args: argparse.Namespace) -> None:
    cols = ", ".join(res.columns)
    print(f"calibration ({res.fit}) from {res.rows} poses ({cols}): {res.rank} of {res.free} directions fitted")

    def rms(d: dict[str, float]) -> str:
        return ", ".join(f"{k.rsplit('_', 1)[0]} {v:.3f} {k.rsplit('_', 1)[1]}" for k, v in d.items())

    print(f"  residual RMS before: {rms(res.rms_before)}")
    print(f"  residual RMS after:  {rms(res.rms_after)}  (largest: {rms(res.max_after)})")
    print(
        f"  residual / stated precision: {res.sigma:.2f}"
        + (" (> 2: the readings are worse than stated, or the model misses something)" if res.sigma > 2 else "")
    )
    involved = {n for d in res.unidentified for n in d.weights}
    print("  parameter        rig file       fitted   std error")
    for p in res.parameters:
        if not p.fitted:
            continue
        mark = " *" if p.name in involved else ""
        print(f"  {p.name:<12} {p.start:+12.4f} {p.value:+12.4f}   {p.std:.4f} {p.unit}{mark}")
    for n in range(3):
        print(
            f"  motor {n + 1}: crank error {math.degrees(res.crank_errors[n]):+.4f} deg -> zero_offset_deg "
            f"{math.degrees(res.zero_offsets[n]):+.4f}"
        )
    if res.unidentified:
        print("  not identified from these poses and columns (held at the rig file's values):")
        generic = [d for d in res.unidentified if d.description.startswith("a combination")]
        named = [d for d in res.unidentified if d not in generic]
        for d in named + generic[:3]:
            w = " ".join(f"{v:+.2f} {k}" for k, v in d.weights.items())
            std = "exactly invisible" if not math.isfinite(d.std) or d.std > 1e6 else f"alone: +/-{d.std:.2g}"
            print(f"    - {d.description} [{w}] ({std})")
        if len(generic) > 3:
            print(f"    - and {len(generic) - 3} more such combinations (--json lists them all)")
        print("  * the standard error is that of the part of the parameter these data see")
    if args.out:
        print(f"wrote {args.out}")
    else:
        say("nothing written (--out NEW.toml writes the corrected rig file)")


def add_precision_args(p: Any, prefix: str = "") -> None:
    """``--sigma-deg`` and ``--sigma-mm``: the readings' precision, as ``calibrate`` and ``device
    calibrate`` take it (``prefix`` leads the help text)."""
    p.add_argument(
        "--sigma-deg",
        type=ranged(1e-6, 45.0, "deg"),
        default=0.05,
        metavar="DEG",
        help=f"{prefix}precision of a roll/pitch reading (0.05)",
    )
    p.add_argument(
        "--sigma-mm",
        type=ranged(1e-6, 1000.0, "mm"),
        default=0.5,
        metavar="MM",
        help=f"{prefix}precision of a heave reading (0.5)",
    )


def add_parsers(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit the crank zero offsets (and build errors) to measured poses; write the corrected rig file",
        description="MEASUREMENTS: a CSV file with m1_deg,m2_deg,m3_deg (the crank angles the rig file "
        "believes, as `p3dof device status` shows them), roll_deg,pitch_deg (the plate attitude measured on "
        "the seat: roll + lowers the right side, pitch + lowers the nose) and optionally heave_mm (the "
        "plate-centre height above the design home height). See docs/calibration.md.",
    )
    p.add_argument("measurements", nargs="?", metavar="MEASUREMENTS", help="the measurements CSV file")
    p.add_argument("--out", metavar="NEW.toml", help="write the corrected rig file here (comments kept)")
    p.add_argument("--json", action="store_true", help="the report as JSON")
    p.add_argument(
        "--fit",
        choices=("offsets", "geometry"),
        default="offsets",
        help="offsets: the three crank zero offsets (default); geometry: also every leg's R, r, l1, l2 and azimuths",
    )
    add_precision_args(p)
    p.add_argument(
        "--max-std",
        type=positive,
        default=0.5,
        metavar="X",
        help="fit only directions known better than X deg or mm from these poses (0.5)",
    )
    p.add_argument(
        "--plan",
        type=integer(1, 1000, "a number of poses"),
        metavar="N",
        help="print N poses to measure (D-optimal) as a CSV to fill in, instead of fitting",
    )
    p.add_argument(
        "--heave-datum",
        choices=("design", "free"),
        default="design",
        help="design: heave_mm is the plate centre's height above the design home height (default); free: "
        "heights from any fixed mark (a tape from the floor), whose zero is fitted too",
    )
    p.add_argument("--heave", action="store_true", help="--plan: heave will be measured too")
    add_rig_arg(p)
    p.set_defaults(func=cmd_calibrate)
