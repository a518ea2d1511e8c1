"""Hardware commands: ``emulate`` (a device emulator) and ``device`` (status, home, park, jog)."""

from __future__ import annotations

import argparse
import json
import math
import signal
import time
from typing import Any

import numpy as np

from ._common import count, finite, port, positive, probability, ranged, say


def cmd_emulate(args: argparse.Namespace) -> int:
    from ..driver.emulator import Emulator, Faults

    def _term(signum: int, frame: object) -> None:  # `kill` / a supervisor: shut down like Ctrl-C
        raise KeyboardInterrupt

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
    emu = Emulator("pty" if args.pty else "tcp", port=args.tcp or 0, faults=faults, log=args.log)
    emu.start()
    t0 = time.monotonic()
    print(f"p3dof device emulator (protocol v{emu.device.protocol_version}); connect with:", flush=True)
    print(f"  p3dof device status {emu.url}", flush=True)
    print(f"  p3dof run --source sample --device {emu.url}", flush=True)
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
        emu.stop()
    return 0


def _print_status(url: str, rep: Any, as_json: bool) -> None:
    if as_json:
        print(json.dumps(rep.as_dict(), indent=2))
        return
    print(f"device {url}: firmware {rep.firmware}, protocol v{rep.protocol}")
    print("  positions [deg]: " + "  ".join(f"{x:+8.3f}" for x in rep.positions_deg or []))
    print(f"  flags: {', '.join(rep.flags or []) or 'none'}")
    print(
        f"  setpoints accepted {rep.device_accepted}, rejected {rep.device_rejected}, "
        f"frames lost {rep.device_lost}, CRC errors {rep.device_crc_errors}"
    )


def cmd_device(args: argparse.Namespace) -> int:
    from ..driver import Device
    from ..exceptions import InvalidInputError
    from ..limits import MotorLimits

    if args.action == "jog":
        if args.motor not in (1, 2, 3):
            raise InvalidInputError("--motor", args.motor, "jog needs --motor 1, 2 or 3 (which motor to move)")
        lim = math.degrees(MotorLimits().position)
        if abs(args.deg) > lim:
            raise InvalidInputError("--deg", args.deg, f"beyond the motor limit +/-{lim:g} deg; nothing was moved")
    dev = Device(args.url, baudrate=args.baud, enable=args.action in ("jog", "home"))
    dev.open()
    rc = 0
    try:
        rc = _device_action(dev, args)
    except KeyboardInterrupt:  # Ctrl-C / SIGTERM / SIGHUP: stop here, close the port cleanly
        say(f"interrupted: {args.action} stopped")
    finally:
        # jog leaves the motor where it was sent (the device's own watchdog eases it home after its
        # timeout); the other actions leave the platform parked or untouched.
        dev.close(park=False)
    return rc


def _device_action(dev: Any, args: argparse.Namespace) -> int:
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
        s = dev.request_status()
        goal = np.array(s.positions) * dev.step_angle if s else np.zeros(3)
        goal[args.motor - 1] = math.radians(args.deg)
        ok = dev.move_to(goal, timeout=args.timeout)
        pos = dev.positions
        at = math.degrees(pos[args.motor - 1]) if pos is not None else float("nan")
        print(
            f"motor {args.motor} at {at:+.3f} deg (steps of {math.degrees(dev.step_angle):.3f} deg)"
            + ("" if ok else "; NOT reached within the timeout")
        )
        rc = 0 if ok else 1
    else:
        dev.request_status()
        _print_status(args.url, dev.report(), args.json)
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
    p.set_defaults(func=cmd_emulate)

    p = sub.add_parser("device", help="talk to a motor controller: status, home, park, jog")
    p.add_argument("action", choices=("status", "home", "park", "jog"))
    p.add_argument("url", help="serial port or pyserial URL (socket://HOST:PORT, /dev/ttyACM0, COM3)")
    p.add_argument("--motor", type=int, choices=(1, 2, 3), help="jog: motor 1, 2 or 3")
    p.add_argument("--deg", type=finite, default=0.0, help="jog: target angle [deg] (within the motor limit)")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    p.add_argument(
        "--timeout", type=ranged(0.01, 3600.0, "s"), default=10.0, metavar="S", help="wait at most S seconds for motion"
    )
    p.add_argument("--json", action="store_true", help="status as JSON")
    p.set_defaults(func=cmd_device)
