"""The ``p3dof`` command line. Human units (mm, deg) at this edge only, always labelled."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from . import __version__
from .exceptions import P3dofError, UnreachableError
from .geometry import PlatformGeometry
from .kinematics import Platform, Pose, Target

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


def _add_geometry_args(p: argparse.ArgumentParser) -> None:
    g = PlatformGeometry()
    grp = p.add_argument_group("geometry (mm / deg; default: Table I)")
    grp.add_argument("--R", type=float, default=g.R * 1e3, metavar="MM", help="base radius O-A_n [mm]")
    grp.add_argument("--r", type=float, default=g.r * 1e3, metavar="MM", help="plate radius to C_n [mm]")
    grp.add_argument("--l1", type=float, default=g.l1 * 1e3, metavar="MM", help="crank length [mm]")
    grp.add_argument("--l2", type=float, default=g.l2 * 1e3, metavar="MM", help="rod length [mm]")
    grp.add_argument(
        "--motor-limit", type=float, default=math.degrees(g.motor_limit), metavar="DEG", help="motor limit [deg]"
    )


def geometry_from_args(args) -> PlatformGeometry:
    return PlatformGeometry(
        R=args.R / 1e3,
        r=args.r / 1e3,
        l1=args.l1 / 1e3,
        l2=args.l2 / 1e3,
        motor_limit=math.radians(args.motor_limit),
    )


def pose_json(pose: Pose) -> dict:
    return {
        "x_mm": pose.x * 1e3,
        "y_mm": pose.y * 1e3,
        "z_mm": pose.z * 1e3,
        "heave_mm": pose.heave * 1e3,
        "roll_deg": math.degrees(pose.roll),
        "pitch_deg": math.degrees(pose.pitch),
        "yaw_deg": math.degrees(pose.yaw),
    }


def _deg_list(a) -> list[float]:
    return [float(math.degrees(v)) for v in np.asarray(a)]


def _print_table(motor, knee, pose: Pose, extra: dict | None = None) -> None:
    print("motor angles  [deg]: " + "  ".join(f"{v:+9.4f}" for v in _deg_list(motor)))
    print("knee angles   [deg]: " + "  ".join(f"{v:+9.4f}" for v in _deg_list(knee)))
    pj = pose_json(pose)
    print(
        f"plate pose: x {pj['x_mm']:+.4f} mm  y {pj['y_mm']:+.4f} mm  z {pj['z_mm']:.4f} mm  "
        f"(heave {pj['heave_mm']:+.4f} mm)"
    )
    print(f"            roll {pj['roll_deg']:+.4f} deg  pitch {pj['pitch_deg']:+.4f} deg  yaw {pj['yaw_deg']:+.4f} deg")
    for k, v in (extra or {}).items():
        print(f"{k}: {v}")


def _ik_with_solver(args, platform: Platform, target: Target) -> int:
    import solvers

    solver = solvers.create(args.solver, platform)
    res = solver.solve(target)
    if not res.converged and not args.saturate:
        print(
            f"p3dof: unreachable: solver {args.solver} stopped at the limits "
            f"({', '.join(res.limited) or 'no limit active'}), task error "
            f"heave {res.task_error[0] * 1e3:+.3f} mm, roll {math.degrees(res.task_error[1]):+.3f} deg, "
            f"pitch {math.degrees(res.task_error[2]):+.3f} deg",
            file=sys.stderr,
        )
        return 2
    if args.json:
        out = {
            "solver": args.solver,
            "motor_angles_deg": _deg_list(res.motor_angles),
            "knee_angles_deg": _deg_list(res.knee_angles),
            "pose": pose_json(res.pose),
            "converged": res.converged,
            "iterations": res.iterations,
            "closure_residual_m": res.closure_residual,
            "limited": list(res.limited),
            "warnings": list(res.warnings),
            "solve_time_s": res.solve_time,
        }
        print(json.dumps(out, indent=2))
    else:
        _print_table(
            res.motor_angles,
            res.knee_angles,
            res.pose,
            {
                "solver": args.solver,
                "converged": f"{res.converged} in {res.iterations} iterations",
                "closure residual": f"{res.closure_residual:.2e} m",
                **({"limited": ", ".join(res.limited)} if res.limited else {}),
                **({"warnings": "; ".join(res.warnings)} if res.warnings else {}),
            },
        )
    return 0


def cmd_ik(args) -> int:
    platform = Platform(geometry_from_args(args))
    target = Target(args.heave / 1e3, math.radians(args.roll), math.radians(args.pitch))
    if args.solver is not None:
        return _ik_with_solver(args, platform, target)
    sol = platform.inverse(target, saturate=args.saturate)
    if args.json:
        out = {
            "motor_angles_deg": _deg_list(sol.motor_angles),
            "knee_angles_deg": _deg_list(sol.knee_angles),
            "pose": pose_json(sol.pose),
            "branches": list(sol.branches),
            "saturated": sol.saturated,
        }
        print(json.dumps(out, indent=2))
    else:
        extra = {"saturated": "yes (target moved into reach)"} if sol.saturated else None
        _print_table(sol.motor_angles, sol.knee_angles, sol.pose, extra)
    return 0


ENGINES = ("paper", "pinocchio", "mujoco")


def forward_by_engine(engine: str, geometry: PlatformGeometry, motor_angles) -> dict:
    """FK with one engine; returns knee angles, pose, ball points, closure residual [m]."""
    platform = Platform(geometry)
    if engine == "paper":
        sol = platform.forward(motor_angles)
        return {
            "knee_angles": sol.knee_angles,
            "pose": sol.pose,
            "ball_points": sol.ball_points,
            "iterations": sol.iterations,
            "closure_residual_m": sol.residual,
        }
    # limits and input checks are the same for every engine
    platform.forward(motor_angles)
    from .model import MujocoModel, PinocchioModel

    m = MujocoModel(geometry) if engine == "mujoco" else PinocchioModel(geometry)
    q = m.assemble(np.asarray(motor_angles, float))
    return {
        "knee_angles": q[m.knee_idx],
        "pose": m.plate_pose(q),
        "ball_points": m.ball_points(q),
        "closure_residual_m": float(np.max(np.abs(m.closure_residual(q)))),
    }


def cmd_fk(args) -> int:
    motors = np.radians(args.motors)
    res = forward_by_engine(args.engine, geometry_from_args(args), motors)
    if args.json:
        out = {
            "engine": args.engine,
            "motor_angles_deg": _deg_list(motors),
            "knee_angles_deg": _deg_list(res["knee_angles"]),
            "pose": pose_json(res["pose"]),
            "ball_points_mm": (np.asarray(res["ball_points"]) * 1e3).tolist(),
            "closure_residual_m": res["closure_residual_m"],
        }
        print(json.dumps(out, indent=2))
    else:
        _print_table(motors, res["knee_angles"], res["pose"], {"engine": args.engine})
    return 0


def cmd_urdf(args) -> int:
    from .description import generate_urdf

    text = generate_urdf(geometry_from_args(args))
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out} ({len(text)} bytes)", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def cmd_reference_poses(args) -> int:
    from . import reference

    text = reference.dump(reference.generate())
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3dof", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"p3dof {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("ik", help="inverse kinematics: plate pose -> motor angles")
    p.add_argument("--heave", type=float, default=0.0, metavar="MM", help="heave [mm] (default 0)")
    p.add_argument("--roll", type=float, default=0.0, metavar="DEG", help="roll [deg], + lowers right side")
    p.add_argument("--pitch", type=float, default=0.0, metavar="DEG", help="pitch [deg], + lowers nose")
    p.add_argument("--saturate", action="store_true", help="move an unreachable target into reach instead of failing")
    p.add_argument(
        "--solver",
        metavar="NAME",
        help="IK backend: closed-form, mink, newton, pinocchio-qp (default: the closed form directly)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_geometry_args(p)
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics: motor angles -> plate pose")
    p.add_argument("--motors", type=float, nargs=3, required=True, metavar="DEG", help="motor angles 1 2 3 [deg]")
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="paper",
        help="paper: Newton on eq. (13); pinocchio: URDF + point-anchor closures; mujoco: URDF + connects",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_geometry_args(p)
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser("urdf", help="write the URDF (with loop-closure constraints) for a geometry")
    p.add_argument("--out", metavar="FILE", help="output file (default: stdout)")
    _add_geometry_args(p)
    p.set_defaults(func=cmd_urdf)

    p = sub.add_parser("reference-poses", help="regenerate the reference poses with MuJoCo (Table I)")
    p.add_argument("--out", metavar="FILE", help="output YAML (default: stdout)")
    p.set_defaults(func=cmd_reference_poses)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except UnreachableError as e:
        print(f"p3dof: unreachable: {e}", file=sys.stderr)
        return 2
    except (P3dofError, ValueError) as e:
        print(f"p3dof: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
