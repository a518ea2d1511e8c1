"""Rig commands: ``rig init``, ``rig check``, ``rig show``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.cli._common import EXIT_CANNOT_HOLD, EXIT_ERROR, EXIT_OK, add_rig_arg, ranged, rig_from_args, say
from p3dof.exceptions import InvalidInputError
from p3dof.model.rig import Rig, RigError, default_path, resolve_path, template
from p3dof.runtime.rigcheck import rig_problems


def cmd_rig_init(args: argparse.Namespace) -> int:
    if args.motor is not None and not args.motor.strip():
        raise InvalidInputError("--motor", args.motor, "give a motor name (p3dof motors lists them)")
    if args.supply_v is not None and not args.motor:
        args.motor = "34HS59-5004D"
    text = template(args.motor, args.supply_v)
    if not args.out:
        sys.stdout.write(text)
        return EXIT_OK
    out = Path(args.out).expanduser()
    if out.exists() and not args.force:
        raise InvalidInputError("--out", str(out), "exists; --force overwrites it")
    from p3dof.outputs import check_output_file

    check_output_file(out)
    out.write_text(text)
    say(f"wrote {out}: edit it for your seat, then `p3dof rig check {out}`")
    return EXIT_OK


def cueing_demand(rig: Rig, duration: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """Peak and 99th-percentile crank speed [rad/s] per motor that the rig's cueing asks for on the
    bundled session (closed-form IK of the soft-limited cue, no rate limit)."""
    from p3dof.cueing import MotionCueing, load_profile
    from p3dof.model.kinematics import Platform
    from p3dof.model.workspace import WorkspaceLimiter
    from p3dof.telemetry import open_source

    platform = Platform(rig.geometry)
    profile = load_profile(rig.profile_for("sample"))
    cue = MotionCueing(profile)
    lim = WorkspaceLimiter(platform, profile.platform.soft_knee, profile.platform.soft_margin)
    src = open_source("sample")
    dt = 0.01
    targets = []
    for k in range(int(duration / dt) + 1):
        for s in src.poll(k * dt):
            targets.append(lim(cue.update(s, dt))[0].as_array())
    t = np.array(targets)
    b = platform.inverse_batch(t[:, 0], t[:, 1], t[:, 2], knees=False)
    m = np.where(b.reachable[:, None], b.motor_angles, np.nan)
    v = np.abs(np.diff(m, axis=0)) / dt
    return np.nanmax(v, axis=0), np.nanpercentile(v, 99, axis=0)


def cmd_rig_check(args: argparse.Namespace) -> int:
    from p3dof.model.kinematics import Platform
    from p3dof.model.workspace import extents, motor_rates_at

    path = Path(args.file).expanduser()
    problems: list[str] = []
    rig: Rig | None = None
    try:
        rig = Rig.load(path)
    except RigError as e:
        problems += e.problems
    if rig is not None:
        problems += rig_problems(rig)  # the same rule every command applies at load (rig_from_args)
    if problems:
        say(f"error: {path}: {len(problems)} problem(s):")
        for p in problems:
            print(f"  {p}", file=sys.stderr)
        return EXIT_ERROR
    assert rig is not None
    platform = Platform(rig.geometry)
    ext = extents(platform).as_human()
    rates = motor_rates_at(platform)
    peak, p99 = cueing_demand(rig)
    speeds = np.array([m.max_speed for m in rig.actuators.motors])
    ok = bool(np.all(peak <= speeds))
    hold, hold_verdict = _holding_at_home(rig)
    if args.json:
        print(
            json.dumps(
                {
                    "file": str(path),
                    "valid": True,
                    "workspace": ext,
                    "motor_speed_at_home_deg_s": rates.as_dict(),
                    "cueing_demand_peak_deg_s": np.degrees(peak).tolist(),
                    "cueing_demand_p99_deg_s": np.degrees(p99).tolist(),
                    "max_speed_deg_s": np.degrees(speeds).tolist(),
                    "speed_ok": ok,
                    "holding_torque_at_home_Nm": hold.tolist(),
                    "holding_verdict": hold_verdict,
                    "can_hold_payload": not hold_verdict.startswith("NOT"),
                },
                indent=2,
            )
        )
        return EXIT_CANNOT_HOLD if hold_verdict.startswith("NOT") else EXIT_OK
    mo, pl = rig.motor, rig.payload
    if hold_verdict.startswith("NOT"):  # the verdict first: a valid file for a rig that cannot carry a person
        print(
            f"{path}: valid, but its motors CANNOT HOLD the {pl.mass_kg:g} kg payload still at home "
            f"({hold.max():.1f} N m needed per motor shaft, {mo.name} gives {_available(rig):g} N m): exit "
            f"{EXIT_CANNOT_HOLD}. Add a reduction or a bigger motor: `p3dof size sample --rig {path}` finds one"
        )
    else:
        print(f"{path}: valid")
    for line in rig.describe():
        print(f"  {line}")
    print("workspace (pure axes from home, within the motor limits):")
    print(
        f"  heave {ext['heave_down_mm']:+.1f} .. {ext['heave_up_mm']:+.1f} mm, roll +/-{ext['roll_deg']:.2f} deg, "
        f"pitch {ext['pitch_nose_up_deg']:+.2f} (nose up) .. {ext['pitch_nose_down_deg']:+.2f} deg (nose down)"
    )
    print("motor speed the cueing demands on the bundled session (peak / 99th percentile vs the rig's limit):")
    for n in range(3):
        verdict = "ok" if peak[n] <= speeds[n] else "EXCEEDS: the rate limit will slow the motion"
        print(
            f"  motor {n + 1}: {math.degrees(peak[n]):6.1f} / {math.degrees(p99[n]):6.1f} deg/s "
            f"vs {math.degrees(speeds[n]):6.1f} deg/s  {verdict}"
        )
    print(
        f"holding {pl.mass_kg:g} kg still at home (motor shaft, through the gear): "
        + ", ".join(f"{t:.1f}" for t in hold)
        + (
            f" N m vs {mo.name}'s {mo.continuous_torque[0]:g} N m continuous (rated) torque at standstill"
            if mo.continuous_rpm
            else f" N m vs {mo.name}'s {mo.curve_torque[0]:g} N m {mo.curve_name} torque at {mo.curve_rpm[0]:g} rpm"
            " (the curve's slowest point)"
        )
        + f": {hold_verdict}"
        + ("" if hold_verdict == "ok" else " (p3dof size RECORDING for the whole session)")
    )
    return EXIT_CANNOT_HOLD if hold_verdict.startswith("NOT") else EXIT_OK


def _available(rig: Any) -> float:
    """The torque a motor of ``rig`` holds with at standstill [N m] (continuous for a servo)."""
    cont = rig.motor.continuous(np.zeros(1))
    return float(cont[0]) if cont is not None else float(rig.motor.curve_torque[0])


def _holding_at_home(rig: Any) -> tuple[np.ndarray, str]:
    """Static motor-shaft torques [N m] that hold the rig's payload at home, and a verdict."""
    from p3dof.sizing.dynamics import PlatformDynamics
    from p3dof.sizing.gearing import shaft_demand

    crank = PlatformDynamics(rig.geometry, rig.payload.mass_kg, rig.payload.com_height_m).holding_torques(np.zeros(3))
    gear = np.array([m.gear_ratio for m in rig.actuators.motors])
    zero = np.zeros((1, 3))
    shaft = shaft_demand(crank[None], zero, zero, gear, rig.motor)[0][0]
    avail = _available(rig)  # a servo holds on its continuous torque, not its peak
    if shaft.max() <= 0.7 * avail:
        return shaft, "ok"
    return shaft, ("marginal" if shaft.max() <= avail else "NOT ENOUGH: it cannot hold the payload")


def cmd_rig_show(args: argparse.Namespace) -> int:
    rig = rig_from_args(args)
    src = resolve_path(getattr(args, "rig", None))
    for line in rig.describe():
        print(line)
    if src is None:
        print(f"(no rig file: --rig FILE, $P3DOF_RIG or {default_path()} would be used)")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("rig", help="the rig file: init (a commented template), check FILE, show (effective settings)")
    rs = p.add_subparsers(dest="rig_command", metavar="ACTION", required=True)
    q = rs.add_parser("init", help="write a commented rig file with the defaults (stdout, or --out FILE)")
    q.add_argument("--out", metavar="FILE", help=f"where to write it (e.g. {default_path()})")
    q.add_argument("--force", action="store_true", help="overwrite an existing file")
    q.add_argument(
        "--motor",
        metavar="NAME",
        help="a motor of the library (`p3dof motors`) for [motor], with its datasheet curve (default 34HS59-5004D)",
    )
    q.add_argument(
        "--supply-v",
        type=ranged(0.1, 1000.0, "V"),
        metavar="V",
        help="the supply voltage whose curve to use (default: the lowest)",
    )
    q.set_defaults(func=cmd_rig_init)
    q = rs.add_parser("check", help="validate a rig file (every problem listed) and print its workspace and speeds")
    q.add_argument("file", metavar="FILE")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.set_defaults(func=cmd_rig_check)
    q = rs.add_parser("show", help="the effective settings (--rig, $P3DOF_RIG, the per-user file or the defaults)")
    add_rig_arg(q)
    q.set_defaults(func=cmd_rig_show)
