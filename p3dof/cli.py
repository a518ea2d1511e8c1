"""The ``p3dof`` command line. Human units (mm, deg) at this edge only, always labelled."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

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


def _emit(text: str, out: str | None) -> int:
    """Write ``text`` to the file ``out`` (saying so on stderr) or to stdout."""
    if out:
        Path(out).write_text(text)
        print(f"wrote {out} ({len(text)} bytes)", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def cmd_urdf(args) -> int:
    from .description import generate_urdf

    return _emit(generate_urdf(geometry_from_args(args)), args.out)


def cmd_reference_poses(args) -> int:
    from . import reference

    return _emit(reference.dump(reference.generate()), args.out)


def _print_summary(summary: dict, title: str = "p3dof run summary") -> None:
    print(title)
    print(
        f"  source {summary['source']} -> solver {summary['solver']} -> {summary['sink']} at {summary['rate_hz']:g} Hz"
    )
    print(f"  samples: {summary['samples']} control ticks ({summary['active_samples']} driven by telemetry)")
    tel = summary["telemetry"]
    rej = ", ".join(f"{k} {v}" for k, v in tel["rejected"].items()) or "none"
    print(f"  telemetry: {tel['accepted']} accepted of {tel['received']} received; rejected: {rej}")
    for name, mm in summary.get("motors_deg", {}).items():
        print(f"  {name}: min {mm['min']:+7.2f} deg  max {mm['max']:+7.2f} deg")
    print(
        f"  saturated samples: {summary['samples_saturated']} "
        "(soft-limited: beyond the knee of the way to the workspace edge, compressed, never outside)"
    )
    print(f"  limit violations: {summary['limit_violations']}   rate violations: {summary['rate_violations']}")
    print(f"  watchdog trips: {summary['watchdog_trips']}   overruns: {summary['overruns']}")
    print(
        f"  loop latency p50 {summary['latency_ms_p50']:.3f} ms, p99 {summary['latency_ms_p99']:.3f} ms; "
        f"real-time factor {summary['real_time_factor']:.1f}x ({summary['sim_time_s']:.2f} s in {summary['wall_time_s']:.2f} s)"
    )
    if "tracking_rms_deg" in summary:
        print(
            f"  stepper tracking RMS error {summary['tracking_rms_deg']:.3f} deg with gain k = {summary['motor_gain_k']:g}"
        )
    if "gain_k_rms_deg" in summary:
        study = ", ".join(f"k={k}: {v:.3f}" for k, v in summary["gain_k_rms_deg"].items())
        print(f"  gain k study (RMS tracking error, deg): {study}")
    dev = summary.get("device")
    if dev:
        print(
            f"  device: {dev.get('setpoints_sent')} setpoints sent, {dev.get('device_accepted')} accepted, "
            f"{dev.get('device_rejected')} rejected, {dev.get('device_lost')} frames lost, "
            f"{dev.get('device_crc_errors')} CRC errors, {dev.get('superseded')} superseded, "
            f"{dev.get('reconnects')} reconnects"
        )
    for f in summary.get("files", []):
        print(f"  wrote {f}")


def _run_pipeline(args, source_url: str, offline: bool) -> int:
    from .cueing import load_profile
    from .pipeline import Pipeline, SimulatedMotors, gain_study, write_outputs
    from .telemetry import open_source

    profile = load_profile(args.profile)
    source = open_source(source_url)
    sink = SimulatedMotors()
    device = getattr(args, "device", None)
    if device:
        from .driver import DeviceSink

        sink = DeviceSink(device)
    pipe = Pipeline(source, sink, solver=args.solver, profile=profile, rate=args.rate, watchdog_timeout=args.watchdog)
    if offline and source.replay and not device:
        report = pipe.run_offline(duration=args.duration, progress=not args.json and sys.stderr.isatty())
    else:
        report = pipe.run_realtime(duration=args.duration)
    summary = report.stats
    if sink is not None and hasattr(sink, "stats"):
        summary["device"] = sink.stats()
    if args.out:
        files = write_outputs(report, args.out, pipe.limit, pipe.k)
        summary["files"] = [str(f) for f in files]
    if offline:
        summary["gain_k_rms_deg"] = gain_study(report, limit=pipe.limit, max_rate=pipe.max_rate)
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        _print_summary(summary, "p3dof demo summary" if offline else "p3dof run summary")
    bad = summary["limit_violations"] + summary["rate_violations"]
    return 3 if bad else 0


def cmd_demo(args) -> int:
    return _run_pipeline(args, "sample", offline=True)


def cmd_run(args) -> int:
    return _run_pipeline(args, args.source, offline=False)


def cmd_record(args) -> int:
    import time as _time

    from .telemetry import open_source, write_recording

    src = open_source(args.source)
    samples = []
    t0 = _time.monotonic()
    try:
        with src:
            while args.duration is None or _time.monotonic() - t0 < args.duration:
                samples.extend(src.poll(_time.monotonic() - t0))
                if src.replay and src.exhausted:
                    break
                _time.sleep(0.001)
    except KeyboardInterrupt:
        pass
    n = write_recording(args.out, samples, comment=f"recorded from {args.source}")
    rej = src.stats.rejected_total
    print(f"wrote {args.out}: {n} samples ({rej} rejected)", file=sys.stderr)
    return 0


def cmd_fake_ac(args) -> int:
    import time as _time

    from .telemetry.fake_ac import FakeACServer

    srv = FakeACServer(args.host, args.port, rate=args.rate)
    print(f"fake Assetto Corsa server replaying the bundled session at {args.rate:g} Hz; connect with:", flush=True)
    print(f"  p3dof run --source {srv.url}", flush=True)
    srv.start()
    try:
        while True:
            _time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    return 0


def cmd_workspace(args) -> int:
    from .workspace import extents, motor_rates_at, plot_workspace

    platform = Platform(geometry_from_args(args))
    ext = extents(platform).as_human()
    ext["motor_speed_at_home_deg_s"] = motor_rates_at(platform)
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


def cmd_scene(args) -> int:
    from . import scene

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    vis, rows = scene.reference_scene()
    try:
        html = out / "reference_poses.html"
        html.write_text(vis.static_html())
    finally:
        scene.close(vis)
    res = {"html": str(html), "poses": rows, "max_dC_m": max(r["max_dC_m"] for r in rows)}
    if args.screenshot:
        res["png"] = str(scene.screenshot(html, out / "reference_poses.png"))
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print("reference poses: p3dof closed form (links) vs MuJoCo assembly (red C_n spheres)")
        for r in rows:
            print(f"  {r['name']:<26} max |C_n(p3dof) - C_n(reference)| = {r['max_dC_m']:.2e} m")
        print(f"  wrote {html}" + (f" and {res['png']}" if "png" in res else ""))
    return 0


def cmd_emulate(args) -> int:
    import signal
    import time as _time

    from .driver.emulator import Emulator, Faults

    def _term(signum, frame):  # `kill` / a supervisor: shut down like Ctrl-C (log flushed and closed)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _term)
    faults = Faults(drop=args.drop, corrupt=args.corrupt, delay=args.delay, disconnect_after=args.disconnect_after)
    emu = Emulator("pty" if args.pty else "tcp", port=args.tcp or 0, faults=faults, log=args.log)
    emu.start()
    print(f"p3dof device emulator (protocol v{emu.device.protocol_version}); connect with:", flush=True)
    print(f"  p3dof device status {emu.url}", flush=True)
    print(f"  p3dof run --source sample --device {emu.url}", flush=True)
    if args.log:
        print(f"logging accepted setpoints and positions to {args.log}", flush=True)
    try:
        while args.duration is None or _time.monotonic() - emu.device._t0 < args.duration:
            _time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        d = emu.device
        print(
            f"emulator: {d.accepted} setpoints accepted, {d.rejected} rejected, {d.lost} frames lost, "
            f"{d.parser.crc_errors} CRC errors",
            flush=True,
        )
        emu.stop()
    return 0


def cmd_device(args) -> int:
    from .driver import Device

    dev = Device(args.url, baudrate=args.baud, enable=args.action in ("jog", "home"))
    dev.open()
    rc = 0
    try:
        if args.action == "home":
            ok = dev.home(timeout=args.timeout)
            print("home reached" if ok else "home NOT reached within the timeout")
            rc = 0 if ok else 1
        elif args.action == "park":
            ok = dev.park(timeout=args.timeout)
            print("parked" if ok else "park NOT completed within the timeout")
            rc = 0 if ok else 1
        elif args.action == "jog":
            if args.motor not in (1, 2, 3):
                raise ValueError("--motor must be 1, 2 or 3")
            import time as _time

            s = dev.request_status()
            start = np.array(s.positions) * dev.step_angle if s else np.zeros(3)
            goal = start.copy()
            goal[args.motor - 1] = math.radians(args.deg)
            # ramp within the rate limit, then wait for the shaft
            end = _time.monotonic() + args.timeout
            while _time.monotonic() < end:
                sent = dev.send_setpoint(goal)
                _time.sleep(0.01)
                st = dev.status
                # done when the last setpoint is the goal and the shaft is exactly on it
                if (
                    np.allclose(sent, goal, atol=dev.step_angle / 2)
                    and st is not None
                    and np.allclose(np.array(st.positions) * dev.step_angle, sent, atol=1e-9)
                ):
                    break
            print(
                f"motor {args.motor} at {math.degrees(dev.positions[args.motor - 1]):+.3f} deg "
                f"(steps of {math.degrees(dev.step_angle):.3f} deg)"
            )
        rep = dev.report() if args.action == "status" else None
        if rep is not None:
            s = dev.request_status()
            rep = dev.report()
            if args.json:
                print(json.dumps(rep, indent=2))
            else:
                print(f"device {args.url}: firmware {rep.get('firmware')}, protocol v{rep.get('protocol')}")
                print("  positions [deg]: " + "  ".join(f"{x:+8.3f}" for x in rep.get("positions_deg", [])))
                print(f"  flags: {', '.join(rep.get('device_flags', [])) or 'none'}")
                print(
                    f"  setpoints accepted {rep.get('device_accepted')}, rejected {rep.get('device_rejected')}, "
                    f"frames lost {rep.get('device_lost')}, CRC errors {rep.get('device_crc_errors')}"
                )
    finally:
        # jog leaves the motor where it was sent (the device's own watchdog eases it home after its
        # timeout); the other actions leave the platform parked or untouched.
        dev.close(park=False)
    return rc


def _add_run_args(p, with_source: bool) -> None:
    if with_source:
        p.add_argument(
            "--source",
            required=True,
            metavar="URL",
            help="sample | file://PATH | ac-udp://HOST:9996 | ac-shm:// | forza://:5300 | outsim://:4123",
        )
        p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    else:
        p.add_argument("--duration", type=float, metavar="S", help="replay only the first S seconds")
    p.add_argument("--device", metavar="URL", help="send to a device (serial path, socket://HOST:PORT, loop://)")
    p.add_argument("--solver", default="closed-form", metavar="NAME", help="IK backend (default closed-form)")
    p.add_argument("--profile", metavar="FILE", help="cueing profile TOML (default: bundled)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="control rate [Hz] (default 100)")
    p.add_argument(
        "--watchdog",
        type=float,
        default=0.5,
        metavar="S",
        help="no valid telemetry for S seconds (or the game paused) -> ease home (default 0.5)",
    )
    p.add_argument("--out", metavar="DIR", help="write motors.csv and the figures here")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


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

    p = sub.add_parser("demo", help="replay the bundled 50 s session through the whole pipeline (simulated motors)")
    _add_run_args(p, with_source=False)
    p.set_defaults(func=cmd_demo, out_default="demo-out")

    p = sub.add_parser("run", help="live: telemetry source -> cueing -> IK -> motors (Ctrl-C parks)")
    _add_run_args(p, with_source=True)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("record", help="record a telemetry source to a CSV recording")
    p.add_argument("--source", required=True, metavar="URL", help="any source URL (see `p3dof run --help`)")
    p.add_argument("--out", required=True, metavar="FILE", help="output CSV (.csv or .csv.gz)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("fake-ac", help="a fake Assetto Corsa UDP telemetry server (replays the bundled session)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=9996, help="UDP port (default 9996)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="packet rate [Hz]")
    p.set_defaults(func=cmd_fake_ac)

    p = sub.add_parser("workspace", help="reach of the platform (pure heave, roll, pitch) and a workspace figure")
    p.add_argument("--out", metavar="DIR", help="write workspace.png here")
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_geometry_args(p)
    p.set_defaults(func=cmd_workspace)

    p = sub.add_parser("scene", help="meshcat scene of the reference poses vs p3dof's solution (HTML, PNG)")
    p.add_argument("--out", default="scene-out", metavar="DIR", help="output folder (default scene-out)")
    p.add_argument("--screenshot", action="store_true", help="also render a PNG with headless Chromium")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("emulate", help="run a device emulator (the serial protocol + stepper model)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pty", action="store_true", help="on a pseudo-terminal (prints its /dev/pts path)")
    g.add_argument("--tcp", type=int, metavar="PORT", help="on TCP 127.0.0.1:PORT (default: a free port)")
    p.add_argument("--log", metavar="FILE", help="CSV log of accepted setpoints and simulated positions")
    p.add_argument("--duration", type=float, metavar="S", help="exit after S seconds (default: Ctrl-C)")
    p.add_argument("--drop", type=float, default=0.0, help="fault injection: probability to drop a received byte")
    p.add_argument("--corrupt", type=float, default=0.0, help="fault injection: probability to flip a bit")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="fault injection: delay per received chunk")
    p.add_argument(
        "--disconnect-after",
        type=int,
        default=0,
        metavar="N",
        help="fault injection: drop the TCP client after N frames",
    )
    p.set_defaults(func=cmd_emulate)

    p = sub.add_parser("device", help="talk to a motor controller: status, home, park, jog")
    p.add_argument("action", choices=("status", "home", "park", "jog"))
    p.add_argument("url", help="serial port or pyserial URL (socket://HOST:PORT, /dev/ttyACM0, COM3)")
    p.add_argument("--motor", type=int, help="jog: motor 1, 2 or 3")
    p.add_argument("--deg", type=float, default=0.0, help="jog: target angle [deg]")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S", help="wait at most S seconds for motion")
    p.add_argument("--json", action="store_true", help="status as JSON")
    p.set_defaults(func=cmd_device)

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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
