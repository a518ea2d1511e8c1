"""``p3dof device level``: level the plate by hand without a homing switch.

An interactive terminal session in manual mode (the device watchdog is off; limits and e-stop stay):
pick a motor with 1/2/3 (or Tab), move it with + / - or the up/down arrows, change the step with
[ and ], then ``s`` saves the offsets (the current shaft positions become the zeros) into the rig
file and ``q`` leaves (the platform parks at the new zero). Keys are read one at a time from the
terminal (raw mode); from a pipe, one key per character.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

STEPS_DEG = (0.05, 0.1, 0.225, 0.5, 1.0, 2.0, 5.0)
HELP = "keys: 1 2 3 / Tab motor, + - or arrows move, [ ] step, s save offsets, q quit"


@contextlib.contextmanager
def _raw(stream: Any) -> Iterator[None]:
    if not stream.isatty():
        yield
        return
    import termios
    import tty

    fd = stream.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def _keys(stream: Any) -> Iterator[str]:
    fd = stream.fileno()
    while True:
        ch = os.read(fd, 1).decode(errors="replace")
        if ch == "":
            return
        if ch == "\x1b":  # arrows: ESC [ A / ESC [ B
            seq = os.read(fd, 2).decode(errors="replace")
            yield {"[A": "+", "[B": "-", "[C": "\t", "[D": "\t"}.get(seq, "")
        else:
            yield ch


def level_session(dev: Any, rig: Any, args: argparse.Namespace, stream: Any = None) -> int:
    """Run the session on ``stream`` (default stdin). Returns the exit status (0)."""
    from p3dof.model.rig import save_offsets

    stream = stream or sys.stdin
    lim = rig.geometry.motor_limit
    dev.manual(True)
    st = dev.request_status()
    goal = dev.actuators.from_steps(st.positions) if st else np.zeros(3)
    motor, k = 0, 2
    out = sys.stdout

    def show(msg: str = "") -> None:
        a = " ".join(
            f"{'[' if n == motor else ' '}{math.degrees(goal[n]):+8.3f}{']' if n == motor else ' '}" for n in range(3)
        )
        out.write(f"\rmotors [deg] {a}  step {STEPS_DEG[k]:g} deg  {msg}\n")
        out.flush()

    saved = False
    with _raw(stream):  # raw mode first: a key typed as soon as the help shows is not lost
        print(HELP)
        show()
        for key in _keys(stream):
            if key in "123" and key:
                motor = int(key) - 1
            elif key == "\t":
                motor = (motor + 1) % 3
            elif key in ("+", "=", "-", "_"):
                sign = 1.0 if key in "+=" else -1.0
                goal[motor] = max(-lim, min(lim, goal[motor] + sign * math.radians(STEPS_DEG[k])))
                dev.move_to(goal, timeout=args.timeout)
            elif key == "[":
                k = max(0, k - 1)
            elif key == "]":
                k = min(len(STEPS_DEG) - 1, k + 1)
            elif key in ("s", "S"):
                if rig.path is None:
                    show("no rig file to save into (--rig FILE)")
                    continue
                now = dev.actuators.from_steps(dev.request_status().positions)
                offs = {n + 1: math.degrees(dev.actuators[n].zero_offset - now[n]) for n in range(3)}
                save_offsets(rig.path, offs)
                dev.set_zero_offsets([math.radians(offs[n]) for n in (1, 2, 3)])
                goal = np.zeros(3)  # the levelled pose is the new zero
                saved = True
                show(f"offsets saved to {rig.path}: " + ", ".join(f"{v:+.3f}" for v in offs.values()) + " deg")
                continue
            elif key in ("q", "Q", "\x03", "\x04"):
                break
            else:
                continue
            show()
    print("leaving manual mode: parking" + (" at the new zero" if saved else ""))
    return 0
