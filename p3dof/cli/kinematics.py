"""Kinematics commands: ``ik``, ``fk``, ``urdf``, ``workspace``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.cli._common import add_geometry_args, deg_list, emit, finite, geometry_from_args, pose_json, print_table
from p3dof.model.kinematics import Platform
from p3dof.model.values import Target

FK_DECIMALS = 9
"""``fk --json`` rounds mm and deg values to this many decimals (1 pm, 1e-9 deg: exact to float noise, readable)."""


def _round(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_round(v) for v in x]
    return round(float(x), FK_DECIMALS) + 0.0  # + 0.0: no "-0.0"


def _ik_with_solver(args: argparse.Namespace, platform: Platform, target: Target) -> int:
    from p3dof.solving import load_solvers

    solvers = load_solvers()

    solver = solvers.create(args.solver, platform)
    res = solver.solve(target)
    if not res.converged and not args.saturate:
        print(
            f"p3dof: unreachable: solver {args.solver} stopped at the limits "
            f"({', '.join(map(str, res.limited)) or 'no limit active'}), task error "
            f"heave {res.task_error[0] * 1e3:+.3f} mm, roll {math.degrees(res.task_error[1]):+.3f} deg, "
            f"pitch {math.degrees(res.task_error[2]):+.3f} deg",
            file=sys.stderr,
        )
        return 2
    if args.json:
        out = {
            "solver": args.solver,
            "motor_angles_deg": deg_list(res.motor_angles),
            "knee_angles_deg": deg_list(res.knee_angles),
            "pose": pose_json(res.pose),
            "converged": res.converged,
            "iterations": res.iterations,
            "closure_residual_m": res.closure_residual,
            "limited": [str(a) for a in res.limited],
            "warnings": list(res.warnings),
            "solve_time_s": res.solve_time,
        }
        print(json.dumps(out, indent=2))
    else:
        print_table(
            res.motor_angles,
            res.knee_angles,
            res.pose,
            {
                "solver": args.solver,
                "converged": f"{res.converged} in {res.iterations} iterations",
                "closure residual": f"{res.closure_residual:.2e} m",
                **({"limited": ", ".join(map(str, res.limited))} if res.limited else {}),
                **({"warnings": "; ".join(res.warnings)} if res.warnings else {}),
            },
        )
    return 0


def cmd_ik(args: argparse.Namespace) -> int:
    platform = Platform(geometry_from_args(args))
    target = Target(args.heave / 1e3, math.radians(args.roll), math.radians(args.pitch))
    if args.solver is not None:
        return _ik_with_solver(args, platform, target)
    sol = platform.inverse(target, saturate=args.saturate)
    if args.json:
        out = {
            "solver": "closed-form",
            "motor_angles_deg": deg_list(sol.motor_angles),
            "knee_angles_deg": deg_list(sol.knee_angles),
            "pose": pose_json(sol.pose),
            "branches": list(sol.branches),
            "saturated": sol.saturated,
        }
        print(json.dumps(out, indent=2))
    else:
        extra = {"saturated": "yes (target moved into reach)"} if sol.saturated else None
        print_table(sol.motor_angles, sol.knee_angles, sol.pose, extra)
    return 0


def cmd_fk(args: argparse.Namespace) -> int:
    from p3dof.engines import forward

    motors = np.radians(args.motors)
    res = forward(args.engine, motors, geometry_from_args(args))
    if args.json:
        out = {
            "engine": args.engine,
            "motor_angles_deg": _round(deg_list(motors)),
            "knee_angles_deg": _round(deg_list(res.knee_angles)),
            "pose": _round(pose_json(res.pose)),
            "ball_points_mm": _round((np.asarray(res.ball_points) * 1e3).tolist()),
            "closure_residual_m": float(f"{res.closure_residual:.3e}"),
        }
        print(json.dumps(out, indent=2))
    else:
        print_table(motors, res.knee_angles, res.pose, {"engine": args.engine})
    return 0


def cmd_urdf(args: argparse.Namespace) -> int:
    import shutil

    from p3dof.model.description import MESH_DIR, generate_urdf

    text = generate_urdf(geometry_from_args(args))
    if args.out and "<mesh " in text:  # the visuals name meshes/<link>.stl beside the URDF: copy them there
        dest = Path(args.out).resolve().parent / "meshes"
        if dest != MESH_DIR:
            dest.mkdir(parents=True, exist_ok=True)
            for f in MESH_DIR.iterdir():
                shutil.copyfile(f, dest / f.name)
    return emit(text, args.out)


def cmd_workspace(args: argparse.Namespace) -> int:
    from p3dof.model.workspace import extents, motor_rates_at, plot_workspace

    platform = Platform(geometry_from_args(args))
    ext: dict[str, Any] = extents(platform).as_human()
    ext["motor_speed_at_home_deg_s"] = motor_rates_at(platform).as_dict()
    if args.out:
        ext["figure"] = str(plot_workspace(Path(args.out) / "workspace.png", platform))
    if args.json:
        print(json.dumps(ext, indent=2))
    else:
        print("pure-axis reach from home within the motor limits:")
        print(f"  heave  {ext['heave_down_mm']:+8.2f} mm .. {ext['heave_up_mm']:+8.2f} mm")
        print(f"  roll   +/-{ext['roll_deg']:.2f} deg")
        print(
            f"  pitch  {ext['pitch_nose_up_deg']:+.2f} deg (nose up) .. {ext['pitch_nose_down_deg']:+.2f} deg (nose down)"
        )
        r = ext["motor_speed_at_home_deg_s"]
        print(
            f"motor speed needed at home: {r['heave_100mm_s']:.1f} deg/s for 100 mm/s heave, "
            f"{r['roll_10deg_s']:.1f} deg/s for 10 deg/s roll, {r['pitch_10deg_s']:.1f} deg/s for 10 deg/s pitch"
        )
        if args.out:
            print(f"  wrote {ext['figure']}")
    return 0


def add_parsers(sub: Any) -> None:
    from p3dof.engines import ENGINES

    p = sub.add_parser("ik", help="inverse kinematics: plate pose -> motor angles")
    p.add_argument("--heave", type=finite, default=0.0, metavar="MM", help="heave [mm] (default 0)")
    p.add_argument("--roll", type=finite, default=0.0, metavar="DEG", help="roll [deg], + lowers right side")
    p.add_argument("--pitch", type=finite, default=0.0, metavar="DEG", help="pitch [deg], + lowers nose")
    p.add_argument("--saturate", action="store_true", help="move an unreachable target into reach instead of failing")
    p.add_argument(
        "--solver",
        metavar="NAME",
        help="IK backend: closed-form, mink, newton, pinocchio-qp (default: the closed form directly)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    add_geometry_args(p)
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics: motor angles -> plate pose")
    p.add_argument("--motors", type=finite, nargs=3, required=True, metavar="DEG", help="motor angles 1 2 3 [deg]")
    p.add_argument(
        "--engine",
        choices=ENGINES.names(),
        default="paper",
        help="; ".join(f"{e.name}: {e.help}" for e in ENGINES),
    )
    p.add_argument("--json", action="store_true", help=f"print JSON (mm, deg rounded to {FK_DECIMALS} decimals)")
    add_geometry_args(p)
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser("urdf", help="write the URDF (with loop-closure constraints) for a geometry")
    p.add_argument("--out", metavar="FILE", help="output file (default: stdout)")
    add_geometry_args(p)
    p.set_defaults(func=cmd_urdf)

    p = sub.add_parser("workspace", help="reach of the platform (pure heave, roll, pitch) and a workspace figure")
    p.add_argument("--out", metavar="DIR", help="write workspace.png here")
    p.add_argument("--json", action="store_true", help="print JSON")
    add_geometry_args(p)
    p.set_defaults(func=cmd_workspace)
