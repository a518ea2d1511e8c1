"""VR commands: ``vr-setup`` (OpenXR-MotionCompensation's settings for the rig) and ``vr-monitor``
(what a reader of the ``--pose-out oxrmc://`` mapping sees). See docs/vr.md."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

from p3dof.cli._common import EXIT_OK, add_rig_arg, positive, rig_from_args
from p3dof.exceptions import InvalidInputError


def cmd_vr_setup(args: argparse.Namespace) -> int:
    """Print the OXRMC settings matching the rig's ``[vr]`` table."""
    from p3dof.controllers.oxrmc import TRACKERS, CentreOfRotation
    from p3dof.model.kinematics import Platform

    rig = rig_from_args(args)
    tr = TRACKERS[args.tracker]
    platform = Platform(rig.geometry)
    c = rig.vr.cor
    head = rig.vr.head if rig.vr.head is not None else c
    home = [round(v, 9) + 0.0 for v in CentreOfRotation(platform, c).home]  # no "-0.0" from rounding noise
    # OXRMC puts the centre of rotation at the headset + offsets along the calibrated forward, right
    # and down directions, in cm (tracker.cpp:1005-1028, 1386-1393); at home the plate is level.
    fwd, right, down = (round(v * 100, 9) + 0.0 for v in (c[0] - head[0], head[1] - c[1], head[2] - c[2]))
    mm = [v * 1e3 for v in c]
    print(f"p3dof vr-setup: OpenXR-MotionCompensation (OXRMC) for {rig.name}")
    print(
        f"  p3dof writes the seat's achieved pose at the centre of rotation (CoR) forward {mm[0]:+.0f} mm, "
        f"left {mm[1]:+.0f} mm, up {mm[2]:+.0f} mm from the plate centre"
    )
    print(
        f"  (at home: {home[0] * 1e3:+.1f} mm forward, {home[1] * 1e3:+.1f} mm left of the base centre, "
        f"{home[2] * 1e3:.1f} mm above the motor axes; the plate centre is {platform.home_height * 1e3:.1f} mm above them)"
    )
    if rig.vr.head is None:
        print(
            "  [vr] head_*_mm not set: the offsets below assume your headset is at the CoR; measure your eyes' "
            "position from the plate centre and set head_forward_mm, head_left_mm, head_up_mm (or the CoR there)"
        )
    else:
        h = [v * 1e3 for v in rig.vr.head]
        print(f"  headset: forward {h[0]:+.0f} mm, left {h[1]:+.0f} mm, up {h[2]:+.0f} mm from the plate centre")
    print(f"in OpenXR-MotionCompensation.ini (the {tr.software} virtual tracker):")
    print("  [tracker]")
    print(f"  type = {tr.name}")
    print(f"  offset_forward = {fwd:.1f}")
    print(f"  offset_down = {down:.1f}")
    print(f"  offset_right = {right:.1f}")
    print("  offset_yaw_angle = 0.0")
    print("  non_neutral_calibration = 0")
    where = f"oxrmc://{tr.name}" if sys.platform == "win32" else f"'oxrmc://{tr.name}?dir=DIR'"
    print(f"then: p3dof run --source URL --pose-out {where}; calibrate OXRMC with the rig at home, facing forward")
    if args.session:
        from p3dof.controllers.oxrmc import parasitic_motion
        from p3dof.runtime.session import Session

        rep = Session.from_rig(rig, "sample").run(offline=True)  # the rig's profile, solver and motor model
        par = parasitic_motion(rep.actual, rep.target, platform, c, rep.active)
        print(f"on the bundled session ({par.ticks} ticks, the rig's motor model), at the CoR:")
        for line in par.lines():
            print(f"  {line}")
    park = rig.park
    if park.heave or park.roll or park.pitch:
        print(
            "  note: the rig parks off home ([park]); calibrate once the run has eased to home, or set "
            "non_neutral_calibration = 1"
        )
    return EXIT_OK


def _pick_tracker(directory: str | None, name: str) -> str:
    from p3dof.controllers.oxrmc import TRACKERS
    from p3dof.telemetry.shm import mapping_file

    if name != "auto":
        return name
    if directory is not None:
        for n, tr in TRACKERS.items():
            if mapping_file(directory, tr.mapping).exists():
                return n
    return "flypt"


def _line(rec: Any, tracker: Any, age: float | None) -> str:
    from p3dof.controllers.oxrmc import oxrmc_rig_pose
    from p3dof.model.values import euler_zyx

    def num(v: float, width: int, prec: int) -> str:  # garbage in a file stays one readable line
        return f"{v:+{width}.{prec}f}" if abs(v) < 1e6 else f"{v:+.3e}"

    sway, surge, heave, yaw, roll, pitch = rec.fields
    head = f"#{rec.updates} t {num(rec.t, 8, 3)} s" if rec.t is not None else "(plain 48-byte struct)"
    raw = (
        f"sway {num(sway, 8, 2)} mm  surge {num(surge, 8, 2)} mm  heave {num(heave, 8, 2)} mm  "
        f"yaw {num(yaw, 7, 3)} deg  roll {num(roll, 7, 2)} deg  pitch {num(pitch, 7, 2)} deg"
    )
    try:
        R, d = oxrmc_rig_pose(rec.fields, tracker)
    except InvalidInputError:
        seat = "seat: not finite as float - OXRMC would fail on this record"
    else:
        r, p, y = (math.degrees(a) for a in euler_zyx(R))
        seat = (
            f"seat: forward {d[0] * 1e3:+.2f}, left {d[1] * 1e3:+.2f}, up {d[2] * 1e3:+.2f} mm; "
            f"roll {r:+.2f} (right down), pitch {p:+.2f} (nose down), yaw {y:+.3f} (nose left) deg"
        )
    note = ""
    if not rec.consistent:
        note = "  [no whole record: the writer stopped mid-write]"
    elif age is not None and age > 1.0:
        note = f"  [no new record for {age:.0f} s: is p3dof running?]"
    return f"{head}  {raw}  |  {seat}{note}"


def cmd_vr_monitor(args: argparse.Namespace) -> int:
    """Print what OXRMC reads from the mapping, and what it makes of it, until Ctrl-C."""
    from p3dof.controllers.oxrmc import TRACKERS, MappingReader, oxrmc_rig_pose
    from p3dof.model.values import euler_zyx

    if args.dir is not None and not os.path.isdir(args.dir):
        raise InvalidInputError("DIR", args.dir, "not a folder (the ?dir= of --pose-out 'oxrmc://flypt?dir=DIR')")
    tracker = TRACKERS[_pick_tracker(args.dir, args.tracker)]
    reader = MappingReader(tracker, args.dir)
    if not args.json:
        print(
            f"reading {reader.where} as OXRMC's {tracker.name} tracker does (six doubles, cast to float); "
            "'seat' is the pose OXRMC applies, in p3dof's axes",
            flush=True,
        )
    end = time.monotonic() + (args.duration if args.duration else math.inf)
    last_updates, last_change = None, time.monotonic()
    try:
        while True:
            rec = reader.read()
            now = time.monotonic()
            if rec.updates != last_updates:
                last_updates, last_change = rec.updates, now
            age = now - last_change if rec.updates is not None else None
            if args.json:
                seat: dict[str, float] | None = None
                try:
                    R, d = oxrmc_rig_pose(rec.fields, tracker)
                    roll, pitch, yaw = euler_zyx(R)
                    seat = {"x_m": d[0], "y_m": d[1], "z_m": d[2], "roll_rad": roll, "pitch_rad": pitch}
                    seat["yaw_rad"] = yaw
                except InvalidInputError:
                    pass  # not finite as float: "seat": null
                fields = {
                    k: str(v) if isinstance(v, float) and not math.isfinite(v) else v for k, v in rec.as_dict().items()
                }
                print(json.dumps({"tracker": tracker.name, **fields, "seat": seat}), flush=True)
            else:
                print(_line(rec, tracker, age), flush=True)
            if args.once or now >= end:
                break
            time.sleep(min(args.interval, max(0.0, end - now)))
    except KeyboardInterrupt:
        pass
    finally:
        reader.close()
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    p = sub.add_parser(
        "vr-setup",
        help="OpenXR-MotionCompensation's settings (tracker type, centre-of-rotation offsets) for the rig's [vr] table",
    )
    p.add_argument("--tracker", choices=["flypt", "srs"], default="flypt", help="OXRMC tracker type (default flypt)")
    p.add_argument(
        "--session",
        action="store_true",
        help="also run the bundled session through the rig and print its parasitic motion at the CoR, and the "
        "error of writing the commanded pose instead of the achieved one (a few seconds)",
    )
    add_rig_arg(p)
    p.set_defaults(func=cmd_vr_setup)

    p = sub.add_parser(
        "vr-monitor",
        help="print what OpenXR-MotionCompensation reads from --pose-out oxrmc:// (check a set-up without a headset)",
    )
    p.add_argument(
        "dir", nargs="?", metavar="DIR", help="the ?dir= folder of a file-backed mapping (default: the Windows one)"
    )
    p.add_argument(
        "--tracker", choices=["auto", "flypt", "srs"], default="auto", help="whose file (default: the one in DIR)"
    )
    p.add_argument("--interval", type=positive, default=0.25, metavar="S", help="seconds between lines (0.25)")
    p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--once", action="store_true", help="print one reading and exit")
    p.add_argument("--json", action="store_true", help="one JSON object per reading")
    p.set_defaults(func=cmd_vr_monitor)
