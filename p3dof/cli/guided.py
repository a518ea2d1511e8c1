"""``p3dof device calibrate`` (the guided calibration) and ``p3dof fake-imu`` (a simulated IMU).

The guided procedure picks the poses (:func:`p3dof.calibration.select_poses`: home first, then greedy
D-optimal on whole motor steps), drives the rig there in manual mode (:meth:`Device.move_to`), waits
``--settle`` seconds at each, takes the plate attitude — typed in at a prompt, or averaged from an
IMU stream over the next ``--settle`` seconds (:class:`p3dof.calibration.imu.ImuReceiver`) — parks,
runs the fit of ``p3dof calibrate`` on the crank angles the device reported and writes the corrected
rig file. ``q`` at the prompt, end of input, Ctrl-C or SIGTERM park and write nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.cli._common import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_OK,
    add_rig_arg,
    open_device,
    positive,
    ranged,
    rig_from_args,
    say,
)
from p3dof.cli.calibrate import add_precision_args
from p3dof.exceptions import DeviceError, InvalidInputError, P3dofError

SIGNS = "roll > 0: right side down; pitch > 0: nose down; heave > 0: plate centre up [mm]"


class _Abort(Exception):
    """The builder typed q (or the input ended)."""


def _parse_typed(text: str, heave: bool) -> tuple[float, float, float | None] | str:
    """A typed reading in deg (and mm) -> SI values, or the reason it is not one."""
    from p3dof.calibration.measurements import MAX_HEAVE_MM, MAX_TILT_DEG

    parts = [p for p in re.split(r"[,;\s]+", text.strip()) if p]
    want = 3 if heave else 2
    if len(parts) != want:
        return f"give {want} numbers: roll_deg pitch_deg" + (" heave_mm" if heave else "") + " (or q to abort)"
    vals = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            return f"{p!r} is not a number"
        if not math.isfinite(v):
            return f"{p!r} is not a finite number"
        vals.append(v)
    if abs(vals[0]) > MAX_TILT_DEG or abs(vals[1]) > MAX_TILT_DEG:
        return f"an attitude beyond +/-{MAX_TILT_DEG:g} deg: a typo? (degrees, not radians or percent)"
    if heave and abs(vals[2]) > MAX_HEAVE_MM:
        return f"a heave beyond +/-{MAX_HEAVE_MM:g} mm"
    return math.radians(vals[0]), math.radians(vals[1]), (vals[2] * 1e-3 if heave else None)


def _typed(i: int, n: int, at: np.ndarray, heave: bool) -> tuple[float, float, float | None]:
    cranks = ", ".join(f"{math.degrees(a):+.3f}" for a in at)
    prompt = f"pose {i + 1}/{n} at cranks [{cranks}] deg: roll_deg pitch_deg" + (" heave_mm" if heave else "") + " > "
    while True:
        try:
            line = input(prompt)
        except EOFError:
            raise _Abort from None
        if line.strip().lower() in ("q", "quit", "exit"):
            raise _Abort
        got = _parse_typed(line, heave)
        if isinstance(got, str):
            print(f"  not a reading: {got}; {SIGNS}", flush=True)
            continue
        return got


def _from_imu(imu: Any, args: argparse.Namespace, i: int, n: int, at: np.ndarray) -> tuple[float, float, float | None]:
    time.sleep(args.settle)  # the seat settles: readings of this time are not used
    t0 = time.monotonic()
    rejected0 = imu.rejected_total
    time.sleep(args.settle)  # the averaging window
    deadline = t0 + args.settle + args.imu_timeout
    while True:
        got = imu.average(t0, None)
        if got is not None and got[1] >= args.min_readings:
            break
        if time.monotonic() > deadline:
            why = f"; rejected {imu.rejected_total} line(s), last: {imu.last_error}" if imu.rejected_total else ""
            raise P3dofError(
                f"pose {i + 1}: {0 if got is None else got[1]} IMU reading(s) on udp port {imu.port} in "
                f"{args.settle + args.imu_timeout:g} s (need {args.min_readings}; is the sender pointed at this "
                f"host and port?){why}"
            )
        time.sleep(0.02)
    r, count = got
    cranks = ", ".join(f"{math.degrees(a):+.3f}" for a in at)
    bad = imu.rejected_total - rejected0
    rs = imu.readings(t0)
    spread = math.degrees(max(float(np.std([x.roll for x in rs])), float(np.std([x.pitch for x in rs]))))
    print(
        f"pose {i + 1}/{n} at cranks [{cranks}] deg: roll {math.degrees(r.roll):+.3f} pitch "
        f"{math.degrees(r.pitch):+.3f} deg"
        + ("" if r.heave is None else f" heave {r.heave * 1e3:+.2f} mm")
        + f" (mean of {count} readings, spread {spread:.3f} deg"
        + (f"; {bad} line(s) rejected" if bad else "")
        + ")",
        flush=True,
    )
    return r.roll, r.pitch, r.heave


def cmd_device_calibrate(args: argparse.Namespace) -> int:
    from p3dof.calibration import CalibrationError, Measurements, calibrate, select_poses, write_measurements, write_rig
    from p3dof.cli.calibrate import _print
    from p3dof.outputs import check_output_file

    rig = rig_from_args(args)
    if rig.path is None:
        raise InvalidInputError("--rig", None, "device calibrate writes the rig file corrected: give --rig FILE")
    if not args.out:
        raise InvalidInputError("--out", None, "where to write the corrected rig file: --out NEW.toml")
    check_output_file(args.out)
    if args.save:
        check_output_file(args.save)
    if args.heave_datum == "free" and not args.heave:  # before any pose is measured
        raise InvalidInputError("--heave-datum", "free", "fits the zero of the heights: measure them too (--heave)")
    poses = select_poses(
        rig, args.poses, fit=args.fit, heave=args.heave, sigma_deg=args.sigma_deg, sigma_mm=args.sigma_mm
    )
    imu = None
    if args.imu:
        from p3dof.calibration.imu import ImuReceiver

        imu = ImuReceiver(args.imu, need_heave=args.heave)
    cols = "roll, pitch" + (", heave" if args.heave else "")
    lim = math.degrees(rig.geometry.motor_limit)
    print(
        f"guided calibration ({args.fit} fit, measuring {cols}) at {len(poses)} poses chosen by "
        "p3dof.calibration.select_poses: home first, then greedy D-optimal (each next pose the one that "
        "most increases det(J^T J) of the weighted measurement Jacobian) from a 9x9x9 grid of crank angles "
        f"inside +/-{lim - 3:g} deg where the rig assembles, on whole motor steps",
        flush=True,
    )
    print(f"sign conventions: {SIGNS}", flush=True)
    if imu is not None:
        print(
            f"attitude from the IMU on udp port {imu.port}: lines 'roll_deg,pitch_deg[,heave_mm]' or "
            f"'p3dof-imu v1 roll=DEG pitch=DEG [heave=MM]'; at each pose {args.settle:g} s settle, then the mean "
            f"of the next {args.settle:g} s",
            flush=True,
        )
    else:
        print(
            f"at each pose: wait for the seat to settle ({args.settle:g} s), read the level, type the values; q aborts",
            flush=True,
        )
    from p3dof.driver import protocol as P

    rows: list[tuple[np.ndarray, tuple[float, float, float | None]]] = []
    rc = EXIT_OK
    dev = None
    try:
        rig, dev = open_device(args, enable=True)
        dev.manual(True)
        for i, p in enumerate(poses):
            if not dev.move_to(p, timeout=args.timeout):
                raise DeviceError(
                    f"pose {i + 1} ({', '.join(f'{math.degrees(a):+.3f}' for a in p)} deg) NOT reached within "
                    f"{args.timeout:g} s: nothing written"
                )
            at = dev.positions
            if at is None:
                raise DeviceError("no STATUS from the device: cannot read the crank angles")
            if imu is not None:
                reading = _from_imu(imu, args, i, len(poses), at)
            else:
                time.sleep(args.settle)
                reading = _typed(i, len(poses), at, args.heave)
            rows.append((np.array(at, float), reading))
    except _Abort:
        say(f"aborted after {len(rows)} of {len(poses)} poses: parking; nothing written")
        rc = EXIT_ERROR
    except KeyboardInterrupt:
        say(f"interrupted after {len(rows)} of {len(poses)} poses: parking; nothing written")
        rc = EXIT_INTERRUPTED
    finally:
        if imu is not None:
            rej = ", ".join(f"{k} {v}" for k, v in sorted(imu.rejected.items())) or "none"
            print(f"IMU: {imu.accepted} readings accepted, {imu.rejected_total} rejected ({rej})", flush=True)
            imu.close()
        if dev is not None:
            try:
                if dev.status is not None and dev.status.has(P.Flags.MANUAL):
                    with contextlib.suppress(P3dofError):
                        dev.manual(False)
                dev.close(park=True, park_timeout=args.timeout)
            except KeyboardInterrupt:  # a second Ctrl-C while parking: stop waiting
                say("interrupted while parking")
                rc = EXIT_INTERRUPTED
    if rc != EXIT_OK:
        return rc
    m = Measurements(
        crank=np.stack([c for c, _ in rows]),
        roll=np.array([r[0] for _, r in rows]),
        pitch=np.array([r[1] for _, r in rows]),
        heave=np.array([r[2] for _, r in rows]) if args.heave else None,
        source="p3dof device calibrate",
    )
    if args.save:
        write_measurements(args.save, m)
        print(f"wrote the measurements to {args.save}")
    try:
        res = calibrate(
            rig,
            m,
            args.fit,
            sigma_deg=args.sigma_deg,
            sigma_mm=args.sigma_mm,
            max_std=args.max_std,
            heave_datum=args.heave_datum,
        )
    except CalibrationError as e:  # keep the readings: a builder should not have to measure again
        keep = args.save or str(Path(args.out).with_suffix(".measurements.csv"))
        if not args.save:
            with contextlib.suppress(OSError):
                write_measurements(keep, m)
        raise CalibrationError(
            f"{e}; the readings are in {keep} (`p3dof calibrate {keep} --rig ...` refits them)"
        ) from None
    assert rig.path is not None
    how = f"the IMU on udp port {imu.port}" if imu is not None else "typed readings"
    write_rig(rig.path, args.out, res, note=f"p3dof device calibrate --fit {args.fit}: {len(m)} poses, {how}")
    _print(res, args)
    return EXIT_OK


def add_device_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``device calibrate`` (on the ``device`` parser)."""
    from p3dof.cli._common import integer

    g = p.add_argument_group("calibrate (the guided calibration: docs/calibration.md)")
    g.add_argument("--out", metavar="NEW.toml", help="calibrate: write the corrected rig file here")
    g.add_argument(
        "--poses", type=integer(3, 200, "a number of poses"), default=12, help="calibrate: how many poses (12)"
    )
    g.add_argument("--heave", action="store_true", help="calibrate: measure the plate-centre height too (heave_mm)")
    g.add_argument(
        "--imu", metavar="udp://:PORT", help="calibrate: read the attitude from an IMU stream on this UDP port"
    )
    g.add_argument(
        "--settle", type=ranged(0.0, 600.0, "s"), default=1.0, metavar="S", help="calibrate: wait S s at each pose (1)"
    )
    g.add_argument("--imu-timeout", type=ranged(0.0, 600.0, "s"), default=5.0, metavar="S", help=argparse.SUPPRESS)
    g.add_argument("--min-readings", type=integer(1, 100000), default=3, help=argparse.SUPPRESS)
    g.add_argument("--fit", choices=("offsets", "geometry"), default="offsets", help="calibrate: what to fit (offsets)")
    add_precision_args(g, "calibrate: ")
    g.add_argument("--max-std", type=positive, default=0.5, metavar="X", help=argparse.SUPPRESS)
    g.add_argument(
        "--heave-datum",
        choices=("design", "free"),
        default="design",
        help="calibrate --heave: heights above the design home height (design), or from any fixed mark (free)",
    )
    g.add_argument("--save", metavar="CSV", help="calibrate: also write the measurements (p3dof calibrate reads them)")


def cmd_fake_imu(args: argparse.Namespace) -> int:
    from p3dof.calibration.fakeimu import FakeImu

    rig = rig_from_args(args)
    parts = args.errors_deg.split(",")
    try:
        errs = [float(x) for x in parts]
    except ValueError:
        errs = []
    if len(errs) != 3 or not all(math.isfinite(e) and abs(e) <= 20 for e in errs):
        raise InvalidInputError(
            "--errors-deg", args.errors_deg, "three crank errors [deg] within +/-20, e.g. 1.2,-0.8,0.5"
        )
    imu = FakeImu(
        rig,
        np.radians(errs),
        args.device_status,
        args.to,
        noise=math.radians(args.noise_deg),
        noise_heave=args.noise_mm * 1e-3,
        heave=not args.no_heave,
        garbage=args.garbage,
        rate=args.rate,
        seed=args.seed,
        warn=lambda msg: say(f"fake-imu: {msg}"),
    )
    print(
        f"fake IMU: crank errors {', '.join(f'{e:+g}' for e in errs)} deg, noise {args.noise_deg:g} deg"
        + ("" if args.no_heave else f" / {args.noise_mm:g} mm")
        + f", {args.rate:g} lines/s to {args.to}, crank steps from {args.device_status}",
        flush=True,
    )
    with contextlib.suppress(KeyboardInterrupt):
        imu.run(args.duration)
    print(f"fake IMU: {imu.sent} lines sent ({imu.garbled} garbled on purpose), {imu.no_status} without a status")
    return EXIT_OK


def add_parsers(sub: Any) -> None:
    from p3dof.cli._common import count, probability

    p = sub.add_parser(
        "fake-imu",
        help="a simulated IMU: the attitude of an emulated rig with known crank errors, as UDP lines",
        description="Asks `p3dof emulate --status-udp PORT` for the shafts' steps, adds the given true crank "
        "errors, computes the plate attitude with the rig's kinematics and sends 'p3dof-imu v1' lines to "
        "`p3dof device calibrate --imu`. See docs/calibration.md.",
    )
    p.add_argument("--errors-deg", required=True, metavar="E1,E2,E3", help="true minus believed crank angles [deg]")
    p.add_argument(
        "--noise-deg", type=ranged(0.0, 10.0, "deg"), default=0.02, metavar="S", help="roll/pitch noise (0.02)"
    )
    p.add_argument("--noise-mm", type=ranged(0.0, 100.0, "mm"), default=0.1, metavar="S", help="heave noise (0.1)")
    p.add_argument("--no-heave", action="store_true", help="send roll and pitch only")
    p.add_argument("--to", required=True, metavar="udp://HOST:PORT", help="where to send the lines")
    p.add_argument(
        "--device-status", required=True, metavar="udp://HOST:PORT", help="the emulator's --status-udp side channel"
    )
    p.add_argument("--rate", type=ranged(0.1, 1000.0, "Hz"), default=20.0, metavar="HZ", help="lines per second (20)")
    p.add_argument(
        "--garbage", type=probability, default=0.0, metavar="P", help="send a malformed line with probability P"
    )
    p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument("--seed", type=count, default=0, help="noise seed (0)")
    add_rig_arg(p)
    p.set_defaults(func=cmd_fake_imu)
