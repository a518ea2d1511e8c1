"""Hardware commands: ``size`` (will the motors hold a session? what to buy), ``motors`` (the motor
library) and ``design`` (geometry sweeps)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from p3dof.cli._common import EXIT_OK, add_rig_arg, integer, positive, ranged, rig_from_args, say
from p3dof.exceptions import InvalidInputError, OutputError

__all__ = ["add_parsers", "cmd_design", "cmd_motors", "cmd_size"]


def _motion(args: argparse.Namespace, url: str, profile: Any) -> Any:
    """rig -> (t, crank angles, active) of the recording run on that rig's stepper model (the
    motion the fix search re-runs for each candidate)."""
    import numpy as np

    from p3dof.model.kinematics import Platform
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.telemetry import open_source

    def run(rig: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pipe = Pipeline(
            open_source(url),
            SimulatedMotors.for_rig(rig),
            profile=profile,
            platform=Platform(rig.geometry),
            limits=rig.limits,
            park=rig.park,
        )
        rep = pipe.run_offline(duration=args.duration, progress=False)
        return rep.t, rep.actual, rep.active

    return run


def cmd_size(args: argparse.Namespace) -> int:
    """A recording through the cueing, IK and motor model, then the dynamics: a verdict per motor,
    and (when it is not OK) the fix, re-run and verified: what to buy."""
    from p3dof.cli.runtime import _recording_url, open_recording_source
    from p3dof.cueing.washout import load_profile
    from p3dof.model.kinematics import Platform
    from p3dof.model.rig import template
    from p3dof.outputs import check_output_dir, check_output_file
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.sizing.fixes import search_fix
    from p3dof.sizing.torque import assess_run, plot_torque

    out = check_output_dir(args.out) if args.out else None  # before minutes of work
    write_fix = None
    if args.write_fix:
        from pathlib import Path

        write_fix = Path(args.write_fix).expanduser()
        check_output_file(write_fix)
    rig = rig_from_args(args)
    url = _recording_url(args.recording)
    profile = load_profile(args.profile if args.profile else rig.profile_for(url))
    source = open_recording_source(args.recording)  # no usable sample: exit 5, as assess and tune
    pipe = Pipeline(
        source,
        SimulatedMotors.for_rig(rig),
        profile=profile,
        platform=Platform(rig.geometry),
        limits=rig.limits,
        park=rig.park,
    )
    rep = pipe.run_offline(duration=args.duration, progress=not args.json and sys.stderr.isatty())
    if len(rep.t) < 3:
        raise InvalidInputError(
            "--duration", args.duration, f"{len(rep.t)} control tick(s) are too short to judge the torque: give more"
        )
    rate_source = "--max-step-rate (the controller's)" if args.max_step_rate is not None else None
    tr = assess_run(rep, rig, args.payload_kg, args.com_height_m, args.max_step_rate, rate_source)
    if tr.verdict != "OK" and not args.no_fix_search and not rep.summary.interrupted:
        fix = search_fix(
            rig,
            _motion(args, url, profile),
            args.payload_kg,
            args.com_height_m,
            args.max_step_rate,
            progress=None if args.json else say,
        )
        tr.fix = fix
        tr.fixes = [fix.text()] + [f for f in tr.fixes if "gearbox" not in f and not f.startswith("refused")]
        if fix.refused:
            tr.fixes.insert(1, "refused: " + "; ".join(fix.refused[:3]) + ("; ..." if len(fix.refused) > 3 else ""))
    files = []
    if write_fix is not None:
        if tr.fix is None or not tr.fix.verified:
            raise InvalidInputError(
                "--write-fix", str(write_fix), f"no verified fix to write (the verdict is {tr.verdict})"
            )
        if rig.path is not None:
            files.append(tr.fix.apply(rig.path, write_fix))
        else:  # the built-in rig: the documented template with the fix
            try:
                write_fix.write_text(template())
            except OSError as e:
                raise OutputError(f"cannot write {write_fix}: {e.strerror or e}") from None
            files.append(tr.fix.apply(write_fix))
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
    tel = rep.summary.telemetry
    if tel.get("rejected"):
        rej = ", ".join(f"{k} {v}" for k, v in tel["rejected"].items())
        print(f"telemetry: {tel['accepted']} samples accepted, rejected: {rej}")
    if rep.summary.interrupted:
        print("stopped by a signal: the report covers the session up to then")
    for line in tr.lines():
        print(line)
    for f in files:
        print(f"wrote {f}")
    return EXIT_OK


def cmd_motors(args: argparse.Namespace) -> int:
    """The motor library (datasheet motors for [motor]), with sources and curves."""
    from p3dof.model.motorlib import library

    lib = library()
    if args.json:
        print(json.dumps([m.as_dict() for m in lib.values()], indent=2))
        return EXIT_OK
    print(
        f"p3dof motor library: {len(lib)} motors from makers' datasheets (p3dof rig init --motor NAME [--supply-v V])"
    )
    for m in lib.values():
        figs = [f"holding {m.holding_torque:g} N m" if m.kind == "stepper" else f"rated {m.rated_torque:g} N m"]
        if m.peak_torque:
            figs.append(f"peak {m.peak_torque:g} N m")
        if m.rated_rpm:
            figs.append(f"rated {m.rated_rpm:g} rpm" + (f" (max {m.max_rpm:g})" if m.max_rpm else ""))
        figs.append(f"rotor {m.rotor_inertia:.3g} kg m^2")
        print(f"\n{m.name} ({m.kind}): {m.description}")
        print(f"  {', '.join(figs)}")
        print(f"  source: {m.source}")
        for c in m.curves:
            what = "pull-out" if m.kind == "stepper" else "peak"
            pts = " ".join(f"{n:g}:{t:g}" for n, t in zip(c.rpm, c.torque))
            print(f"  {c.supply_v:g} V, {c.driver}: {what} [rpm:N m] {pts}")
            if c.continuous_rpm:
                cpts = " ".join(f"{n:g}:{t:g}" for n, t in zip(c.continuous_rpm, c.continuous_torque))
                print(f"  {' ' * len(f'{c.supply_v:g} V, {c.driver}')}  continuous [rpm:N m] {cpts}")
        if m.note:
            print(f"  note: {m.note}")
    print(
        "\nnot in the library (no maker's datasheet with numbers found): NEMA 34 closed-loop steppers, the AASD-15A"
        " family's 80/110/130 mm servos, wiper/worm DC motors (see p3dof/data/motors.toml)"
    )
    return EXIT_OK


def _bounds(args: argparse.Namespace, g: Any) -> Any:
    import math

    from p3dof.exceptions import InvalidInputError
    from p3dof.sizing.design import Bounds

    def pair(flag: str, value: float, scale: float) -> tuple[float, float]:
        given = getattr(args, flag)
        if given is None:
            return (value * (1 - args.spread), value * (1 + args.spread)) if flag != "limit_deg" else (value, value)
        lo, hi = given
        name = "--" + flag.replace("_", "-")
        if lo > hi:
            raise InvalidInputError(name, given, f"the low bound {lo:g} is above the high bound {hi:g} (give LOW HIGH)")
        top = 90.0 if flag == "limit_deg" else 1e5
        if not (math.isfinite(lo) and math.isfinite(hi) and lo > 0 and hi <= top):
            unit = "deg" if flag == "limit_deg" else "mm"
            raise InvalidInputError(name, given, f"bounds must be finite, in (0, {top:g}] {unit}")
        return lo * scale, hi * scale

    return Bounds(
        R=pair("R_mm", g.R, 1e-3),
        r=pair("r_mm", g.r, 1e-3),
        l1=pair("l1_mm", g.l1, 1e-3),
        l2=pair("l2_mm", g.l2, 1e-3),
        motor_limit=pair("limit_deg", g.motor_limit, math.radians(1.0)),
    )


def cmd_design(args: argparse.Namespace) -> int:
    """Sweep the geometry for the chosen objectives; Pareto plot, candidates and rig files."""
    import csv
    import math

    from p3dof.cli._common import parallel_kwargs
    from p3dof.exceptions import InvalidInputError
    from p3dof.outputs import check_output_dir
    from p3dof.sizing.design import OBJECTIVES, plot_pareto, rig_text, sweep

    out = check_output_dir(args.out)
    rig = rig_from_args(args)
    objectives = tuple(o.strip() for o in args.objectives.split(",") if o.strip())
    bad = [o for o in objectives if o not in OBJECTIVES]
    if bad or not objectives:
        raise InvalidInputError("--objectives", args.objectives, f"choose from {', '.join(OBJECTIVES)}")
    bounds = _bounds(args, rig.geometry)
    payload = rig.payload.mass_kg if args.payload_kg is None else args.payload_kg
    com = rig.payload.com_height_m if args.com_height_m is None else args.com_height_m
    bar = None
    if sys.stderr.isatty() and not args.json:
        from tqdm import tqdm

        bar = tqdm(total=args.candidates, desc="design", unit="rig", file=sys.stderr)

    shown = [0]

    def progress(i: int, n: int) -> None:
        if bar is not None:
            bar.update(i - bar.n)
        elif not args.json and (i == n or i - shown[0] >= max(500, n // 10)):
            shown[0] = i
            say(f"design: {i}/{n} candidates")

    try:
        res = sweep(
            bounds,
            args.candidates,
            args.seed,
            objectives,
            payload,
            com,
            args.task_heave_mm * 1e-3,
            math.radians(args.task_tilt_deg),
            reference=rig.geometry,
            progress=progress,
            **parallel_kwargs(args),
        )
    finally:
        if bar is not None:
            bar.close()
    files = [plot_pareto(res, out / "pareto.png")]
    path = out / "candidates.csv"
    try:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["R_mm", "r_mm", "l1_mm", "l2_mm", "motor_limit_deg", *OBJECTIVES, "feasible", "pareto"])
            for i, x in enumerate(res.x):
                w.writerow(
                    [
                        f"{x[0] * 1e3:.3f}",
                        f"{x[1] * 1e3:.3f}",
                        f"{x[2] * 1e3:.3f}",
                        f"{x[3] * 1e3:.3f}",
                        f"{math.degrees(x[4]):.3f}",
                        *(f"{res.values[o][i]:.6g}" for o in OBJECTIVES),
                        int(res.feasible[i]),
                        int(res.pareto[i]),
                    ]
                )
        files.append(path)
        best = []
        for rank, i in enumerate(res.ranked[: args.best], start=1):
            g = res.geometry(i)
            summary = ", ".join(f"{o} {res.values[o][i]:.4g}" for o in objectives)
            p = out / f"candidate-{rank}.toml"
            p.write_text(rig_text(g, f"p3dof design candidate {rank}", f"p3dof design, Pareto rank {rank}: {summary}"))
            files.append(p)
            best.append((rank, i, g, p))
    except OSError as e:
        raise OutputError(f"cannot write in {out}: {e.strerror or e}") from None
    if args.json:
        print(
            json.dumps(
                {
                    "candidates": len(res.x),
                    "feasible": int(res.feasible.sum()),
                    "pareto": int(res.pareto.sum()),
                    "objectives": list(objectives),
                    "reference": res.reference,
                    "best": [
                        {
                            "rank": r,
                            "file": str(p),
                            "R_mm": g.R * 1e3,
                            "r_mm": g.r * 1e3,
                            "l1_mm": g.l1 * 1e3,
                            "l2_mm": g.l2 * 1e3,
                            "motor_limit_deg": math.degrees(g.motor_limit),
                            **{o: float(res.values[o][i]) for o in OBJECTIVES},
                        }
                        for r, i, g, p in best
                    ],
                    "files": [str(f) for f in files],
                },
                indent=2,
                default=float,
            )
        )
        return EXIT_OK
    print(
        f"p3dof design: {len(res.x)} candidates around {rig.name} ({int(res.feasible.sum())} reach the task grid of"
        f" +/-{args.task_heave_mm:g} mm heave and +/-{args.task_tilt_deg:g} deg roll/pitch), {int(res.pareto.sum())} on"
        f" the Pareto front over {', '.join(objectives)}; payload {payload:g} kg"
    )
    head = "  rank  R_mm    r_mm    l1_mm   l2_mm   limit  " + "  ".join(f"{o:>12}" for o in objectives)
    print(head)
    ref = res.reference
    if ref:
        g = rig.geometry
        print(
            f"  this  {g.R * 1e3:6.1f}  {g.r * 1e3:6.1f}  {g.l1 * 1e3:6.1f}  {g.l2 * 1e3:6.1f}  {math.degrees(g.motor_limit):5.1f}  "
            + "  ".join(f"{ref.get(o, math.nan):12.4g}" for o in objectives)
        )
    for r, i, g, _ in best:
        print(
            f"  {r:<4}  {g.R * 1e3:6.1f}  {g.r * 1e3:6.1f}  {g.l1 * 1e3:6.1f}  {g.l2 * 1e3:6.1f}  {math.degrees(g.motor_limit):5.1f}  "
            + "  ".join(f"{res.values[o][i]:12.4g}" for o in objectives)
        )
    print("  (maximised: heave_mm, roll_deg, pitch_deg; minimised: dexterity, torque_Nm, parasitic_mm)")
    for f in files:
        print(f"wrote {f}")
    return EXIT_OK


def _add_payload_args(p: argparse.ArgumentParser) -> None:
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


def add_parsers(sub: Any) -> None:
    from p3dof.cli.runtime import add_recording_arg

    p = sub.add_parser(
        "size",
        help="will the motors hold? torque demand of a recording's motion vs the motors' pull-out curve",
    )
    add_recording_arg(p)
    _add_payload_args(p)
    p.add_argument("--profile", metavar="FILE", help="cueing profile (default: the rig's, else bundled)")
    p.add_argument("--duration", type=positive, metavar="S", help="only the first S seconds")
    p.add_argument("--out", metavar="DIR", help="write torque.png and size.json here")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--max-step-rate",
        type=ranged(1.0, 1e7, "steps/s"),
        metavar="HZ",
        help="step pulses/s per motor the controller can issue (default: the rig's [motor] max_step_rate_hz)",
    )
    p.add_argument(
        "--write-fix",
        metavar="FILE",
        help="write the rig file with the verified fix applied here (a copy of --rig, or the template)",
    )
    p.add_argument("--no-fix-search", action="store_true", help="skip re-running the motion for the fix")
    add_rig_arg(p)
    p.set_defaults(func=cmd_size)

    p = sub.add_parser("motors", help="the motor library: datasheet motors, their sources and torque curves")
    p.add_argument("--json", action="store_true", help="print the library as JSON")
    p.set_defaults(func=cmd_motors)

    p = sub.add_parser(
        "design",
        help="sweep the geometry (R, r, l1, l2, motor limit) for workspace, dexterity, torque and parasitic motion;"
        " Pareto plot and candidate rig files",
    )
    for flag, what in (("R-mm", "base radius"), ("r-mm", "plate radius"), ("l1-mm", "crank"), ("l2-mm", "rod")):
        p.add_argument(
            f"--{flag}",
            type=float,
            nargs=2,
            metavar=("LO", "HI"),
            help=f"{what} bounds [mm] (default: the rig's +/- spread)",
        )
    p.add_argument(
        "--limit-deg", type=float, nargs=2, metavar=("LO", "HI"), help="motor limit bounds [deg] (default: the rig's)"
    )
    p.add_argument("--spread", type=ranged(0.0, 0.9, ""), default=0.2, help="default bounds: +/- this share (0.2)")
    p.add_argument(
        "--candidates", type=integer(2, 1_000_000), default=2000, metavar="N", help="geometries to try (default 2000)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sample (reproducible; default 0)")
    p.add_argument(
        "--objectives",
        default="heave_mm,roll_deg,pitch_deg,dexterity,torque_Nm,parasitic_mm",
        help="comma list of heave_mm, roll_deg, pitch_deg, dexterity, torque_Nm, parasitic_mm (default: all)",
    )
    p.add_argument("--task-heave-mm", type=ranged(0.0, 500.0, "mm"), default=20.0, help="task grid heave (+/-, 20)")
    p.add_argument("--task-tilt-deg", type=ranged(0.0, 60.0, "deg"), default=6.0, help="task grid roll/pitch (+/-, 6)")
    _add_payload_args(p)
    p.add_argument(
        "--best", type=integer(0, 1000), default=5, metavar="K", help="rig files for the K best of the front (5)"
    )
    p.add_argument("--out", required=True, metavar="DIR", help="pareto.png, candidates.csv, candidate-K.toml")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    from p3dof.cli._common import add_parallel_args

    add_parallel_args(p)
    add_rig_arg(p)
    p.set_defaults(func=cmd_design)
