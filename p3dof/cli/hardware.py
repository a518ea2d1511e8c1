"""Hardware commands: ``emulate`` (a device emulator) and ``device`` (status, home, park, jog)."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import time
from typing import Any

import numpy as np

from p3dof.cli._common import (
    add_rig_arg,
    count,
    finite,
    integer,
    open_device,
    port,
    positive,
    probability,
    ranged,
    rig_from_args,
    say,
)
from p3dof.driver import protocol as P
from p3dof.exceptions import InvalidInputError, P3dofError


def cmd_emulate(args: argparse.Namespace) -> int:
    from p3dof.driver.emulator import Emulator, Faults, Transport

    def _term(signum: int, frame: object) -> None:  # `kill` / a supervisor: shut down like Ctrl-C
        raise KeyboardInterrupt

    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _term)
        if hasattr(signal, "SIGHUP"):
            signal.signal(signal.SIGHUP, _term)
    faults = Faults(
        drop=args.drop,
        corrupt=args.corrupt,
        tx_drop=args.tx_drop,
        tx_corrupt=args.tx_corrupt,
        delay=args.delay,
        disconnect_after=args.disconnect_after,
        seed=args.seed,
    )
    from p3dof.driver import Device

    rig = rig_from_args(args)
    cfg = Device.from_rig(rig, "rig").cfg if rig.path is not None else None  # the rig's steps and speeds
    from p3dof.driver.emulated import EmulatedDevice

    device = EmulatedDevice(
        log_path=args.log,
        config=cfg,
        switches=_three(args.switch_at, none_ok=True) if args.switch_at else None,
        start=_three(args.start) if args.start else (0, 0, 0),
        estop_input=args.estop_input,
        **({} if args.max_step_rate is None else {"max_step_rate": args.max_step_rate}),
    )
    emu = Emulator(Transport.PTY if args.pty else Transport.TCP, port=args.tcp or 0, faults=faults, device=device)
    tap = None
    if args.status_udp is not None:  # the side channel `p3dof fake-imu` reads the shafts' steps on
        from p3dof.calibration.fakeimu import StatusTap

        tap = StatusTap(lambda: device.positions, port=args.status_udp)
    emu.start()
    t0 = time.monotonic()
    print(f"p3dof device emulator (protocol v{emu.device.protocol_version}); connect with:", flush=True)
    print(f"  p3dof device status {emu.url}", flush=True)
    print(f"  p3dof run --source sample --device {emu.url}", flush=True)
    if tap is not None:
        print(f"  p3dof fake-imu --device-status {tap.url} ...  (the shafts' steps, for a simulated IMU)", flush=True)
    if args.log:
        print(f"logging accepted setpoints and positions to {args.log}", flush=True)
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        d = emu.device
        print(
            f"emulator: {d.accepted} setpoints accepted, {d.rejected} rejected, {d.lost} frames lost, "
            f"{d.parser.crc_errors} CRC errors",
            flush=True,
        )
        if tap is not None:
            tap.close()
        emu.stop()
    return 0


def _three(text: str, none_ok: bool = False) -> tuple[Any, Any, Any]:
    parts = text.split(",")
    if len(parts) != 3:
        raise InvalidInputError("--switch-at/--start", text, "needs three comma-separated microstep counts")
    out: list[int | None] = []
    for p in parts:
        if none_ok and p.strip() == "none":
            out.append(None)
            continue
        try:
            out.append(int(p))
        except ValueError:
            raise InvalidInputError("--switch-at/--start", text, f"{p!r} is not a whole number of microsteps") from None
    return (out[0], out[1], out[2])


def _print_status(url: str, rep: Any, as_json: bool) -> None:
    if as_json:
        print(json.dumps(rep.as_dict(), indent=2))
        return
    rate = "" if rep.max_step_rate is None else f", up to {rep.max_step_rate} microsteps/s per motor"
    print(f"device {url}: firmware {rep.firmware}, protocol v{rep.protocol}{rate}")
    print("  positions [deg]: " + "  ".join(f"{x:+8.3f}" for x in rep.positions_deg or []))
    print(f"  flags: {', '.join(rep.flags or []) or 'none'}")
    if rep.switches is not None:
        print(f"  inputs triggered: {', '.join(rep.switches) or 'none'}")
    print(
        f"  setpoints accepted {rep.device_accepted}, rejected {rep.device_rejected}, "
        f"frames lost {rep.device_lost}, CRC errors {rep.device_crc_errors}"
    )


UNO_IDS = {(0x2341, 0x0043): "Arduino Uno R3", (0x2341, 0x0001): "Arduino Uno", (0x2A03, 0x0043): "Arduino Uno R3"}
"""USB vendor:product ids of the boards p3dof recognises by name (CH340 clones show their chip)."""


def cmd_device_list(args: argparse.Namespace) -> int:
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    if args.json:
        print(
            json.dumps(
                [
                    {
                        "device": p.device,
                        "description": p.description,
                        "vid": p.vid,
                        "pid": p.pid,
                        "board": UNO_IDS.get((p.vid, p.pid)) if p.vid is not None else None,
                    }
                    for p in ports
                ],
                indent=2,
            )
        )
        return 0
    if not ports:
        print("no serial ports found (is the board plugged in? on Linux you may need the dialout group)")
        return 0
    for p in ports:
        ident = f"{p.vid:04x}:{p.pid:04x}" if p.vid is not None and p.pid is not None else "-"
        board = UNO_IDS.get((p.vid, p.pid), "") if p.vid is not None else ""
        print(f"{p.device:<20} {ident:<10} {board or p.description}")
    return 0


def cmd_device(args: argparse.Namespace) -> int:
    if args.action == "list":
        return cmd_device_list(args)
    if args.action == "calibrate":
        from p3dof.cli.guided import cmd_device_calibrate

        return cmd_device_calibrate(args)
    if args.action == "jog" and args.motor not in (1, 2, 3):
        raise InvalidInputError("--motor", args.motor, "jog needs --motor 1, 2 or 3 (which motor to move)")
    rig = rig_from_args(args)
    lim = math.degrees(rig.geometry.motor_limit)
    if args.action == "jog" and abs(args.deg) > lim and not args.clamp:
        raise InvalidInputError(
            "--deg", args.deg, f"beyond the motor limit +/-{lim:g} deg; nothing was moved (--clamp clamps it)"
        )
    if args.action == "set-zero" and rig.path is None:
        raise P3dofError("set-zero writes the offsets into a rig file: give --rig FILE")
    rig, dev = open_device(args, enable=args.action in ("jog", "home", "level"), configure=args.action != "status")
    rc = 0
    try:
        rc = _device_action(dev, rig, args)
    except KeyboardInterrupt:  # Ctrl-C / SIGTERM / SIGHUP: stop here, close the port cleanly
        say(f"interrupted: {args.action} stopped")
    finally:
        manual = dev.status is not None and dev.status.has(P.Flags.MANUAL)
        if args.action in ("jog", "level") and manual:
            with contextlib.suppress(P3dofError):  # leaving manual mode parks, then disables
                dev.manual(False)
        dev.close(park=args.action in ("jog", "level"), park_timeout=args.timeout)
    return rc


def _hold(args: argparse.Namespace, dev: Any) -> None:
    """Keep a jogged motor where it is until released: Enter on a terminal, else ``--hold`` s."""
    if args.hold is None and sys.stdin.isatty():
        say("holding (manual mode: the device watchdog is off, limits and e-stop stay); press Enter to release")
        sys.stdin.readline()
    else:
        end = time.monotonic() + (args.hold or 0.0)
        while time.monotonic() < end:
            dev.request_status()
            time.sleep(0.05)


def _set_zero(dev: Any, rig: Any, args: argparse.Namespace) -> int:
    from p3dof.model.rig import save_offsets

    st = dev.request_status()
    if st is None:
        raise InvalidInputError("device", args.url, "no STATUS: cannot read the shaft positions")
    now = dev.actuators.from_steps(st.positions)  # crank angles with the current offsets
    old = np.array([m.zero_offset for m in dev.actuators.motors])
    motors = [args.motor] if args.motor else [1, 2, 3]
    new = old.copy()
    for n in motors:
        new[n - 1] = old[n - 1] - now[n - 1]  # the current shaft position becomes the crank's 0
    for n in motors:
        print(f"motor {n}: zero offset {math.degrees(old[n - 1]):+.4f} deg -> {math.degrees(new[n - 1]):+.4f} deg")
    if not args.yes:
        if not sys.stdin.isatty():
            raise P3dofError(f"not written to {rig.path}: there is no terminal to ask on; add --yes to write it")
        if input(f"write to {rig.path}? [y/N] ").strip().lower() not in ("y", "yes"):
            print("nothing written")
            return 0
    save_offsets(rig.path, {n: float(math.degrees(new[n - 1])) for n in motors})
    print(f"wrote the offsets to {rig.path}")
    return 0


def _device_action(dev: Any, rig: Any, args: argparse.Namespace) -> int:
    rc = 0
    if args.action == "home":
        ok = dev.home(timeout=args.timeout)
        print("home reached" if ok else "home NOT reached within the timeout")
        rc = 0 if ok else 1
    elif args.action == "park":
        ok = dev.park(timeout=args.timeout)
        print("parked" if ok else "park NOT completed within the timeout")
        rc = 0 if ok else 1
    elif args.action == "jog":
        lim = rig.geometry.motor_limit
        n = args.motor - 1
        want = math.radians(args.deg)
        inside = max(-lim, min(lim, want))
        if abs(want) > lim:
            say(
                f"jog: {args.deg:g} deg is beyond the limit; clamped to {math.degrees(inside):+g} deg "
                f"(by {abs(args.deg) - math.degrees(lim):g} deg)"
            )
        dev.manual(True)
        s = dev.request_status()
        goal = dev.actuators.from_steps(s.positions) if s else np.zeros(3)
        goal[n] = inside
        act = dev.actuators[n]
        target = act.from_steps(act.to_steps_within(inside, lim))
        if act.to_steps_within(inside, lim) != act.to_steps(inside):
            say(
                f"jog: {math.degrees(inside):+g} deg is not a whole number of {math.degrees(act.crank_step):.4f} deg "
                f"steps; going to the nearest step inside the limit, {math.degrees(target):+.3f} deg "
                f"({abs(math.degrees(target - inside)):.3f} deg short)"
            )
        ok = dev.move_to(goal, timeout=args.timeout)
        pos = dev.positions
        at = math.degrees(pos[n]) if pos is not None else float("nan")
        print(
            f"motor {args.motor} at {at:+.3f} deg (steps of {math.degrees(act.crank_step):.4f} deg)"
            + ("" if ok else f"; NOT reached within the timeout (target {math.degrees(target):+.3f} deg)")
        )
        rc = 0 if ok else 1
        _hold(args, dev)
    elif args.action == "set-zero":
        rc = _set_zero(dev, rig, args)
    elif args.action == "level":
        from p3dof.cli.level import level_session

        rc = level_session(dev, rig, args)
    else:
        dev.request_status()
        _print_status(dev.url, dev.report(), args.json)
        problem = dev.config_problem()
        if problem:
            say(f"configuration mismatch: {problem}")
    return rc


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("emulate", help="run a device emulator (the serial protocol + stepper model)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pty", action="store_true", help="on a pseudo-terminal (prints its /dev/pts path)")
    g.add_argument("--tcp", type=port, metavar="PORT", help="on TCP 127.0.0.1:PORT (default: a free port)")
    p.add_argument("--log", metavar="FILE", help="CSV log of accepted setpoints and simulated positions")
    p.add_argument("--duration", type=positive, metavar="S", help="exit after S seconds (default: Ctrl-C)")
    p.add_argument("--drop", type=probability, default=0.0, metavar="P", help="faults: drop a received byte (0..1)")
    p.add_argument(
        "--corrupt", type=probability, default=0.0, metavar="P", help="faults: flip a bit of a received byte"
    )
    p.add_argument("--tx-drop", type=probability, default=0.0, metavar="P", help="faults: drop a sent byte (0..1)")
    p.add_argument("--tx-corrupt", type=probability, default=0.0, metavar="P", help="faults: flip a bit of a sent byte")
    p.add_argument("--seed", type=count, default=0, help="faults: random seed (default 0)")
    p.add_argument(
        "--delay", type=ranged(0.0, 10.0, "s"), default=0.0, metavar="S", help="faults: delay per received chunk [s]"
    )
    p.add_argument(
        "--disconnect-after",
        type=count,
        default=0,
        metavar="N",
        help="fault injection: drop the TCP client after N frames",
    )
    p.add_argument(
        "--switch-at",
        metavar="A,B,C",
        help="homing switches: where each trips [microsteps from the zero] ('none': never trips); "
        "write --switch-at=-210,-210,-210 (with '=': the values start with a minus)",
    )
    p.add_argument("--start", metavar="A,B,C", help="where the shafts really are at power-up [microsteps]")
    p.add_argument("--estop-input", action="store_true", help="the device has a hardware e-stop loop")
    p.add_argument(
        "--status-udp",
        type=port,
        metavar="PORT",
        help="answer the shafts' steps on UDP 127.0.0.1:PORT (0: a free one) for `p3dof fake-imu`",
    )
    p.add_argument(
        "--max-step-rate",
        type=integer(1, 1_000_000),
        metavar="N",
        help="microsteps/s per motor the device reports (HELLO) and accepts in CONFIGURE (default 25000, as the firmware)",
    )
    add_rig_arg(p)
    p.set_defaults(func=cmd_emulate)

    p = sub.add_parser(
        "device",
        help="talk to a motor controller: list, status, home, park, jog, set-zero, level, calibrate",
        description="list: serial ports; status; home; park; jog (manual mode: holds until released, then "
        "parks); set-zero (the current shaft position becomes the zero, saved in the rig file); level "
        "(interactive: +/- per motor, saves the offsets); calibrate (the guided calibration: moves through "
        "D-optimal poses, takes the attitude typed in or from --imu, fits and writes --out NEW.toml).",
    )
    p.add_argument("action", choices=("list", "status", "home", "park", "jog", "set-zero", "level", "calibrate"))
    p.add_argument(
        "url",
        nargs="?",
        help="serial port (COM3 on Windows, /dev/ttyACM0 on Linux) or pyserial URL (default: the rig's [link] port)",
    )
    p.add_argument("--motor", type=int, choices=(1, 2, 3), help="jog: motor 1, 2 or 3; set-zero: only this motor")
    p.add_argument("--deg", type=finite, default=0.0, help="jog: target angle [deg] (within the motor limit)")
    p.add_argument("--clamp", action="store_true", help="jog: clamp a target beyond the limit (and say so)")
    p.add_argument(
        "--hold", type=ranged(0.0, 86400.0, "s"), metavar="S", help="jog: hold S seconds (default: until Enter)"
    )
    p.add_argument("--yes", action="store_true", help="set-zero: write without asking")
    p.add_argument("--baud", type=int, help="baud rate (default: the rig's, 115200)")
    p.add_argument(
        "--timeout", type=ranged(0.01, 3600.0, "s"), default=10.0, metavar="S", help="wait at most S seconds for motion"
    )
    p.add_argument("--json", action="store_true", help="status / list as JSON")
    from p3dof.cli.guided import add_device_arguments

    add_device_arguments(p)
    add_rig_arg(p)
    p.set_defaults(func=cmd_device)
