"""The fix search (``p3dof size``): the change to a rig that makes its run ``OK``.

:func:`search_fix` re-runs the motion with each candidate — a gearbox ratio
(:data:`~p3dof.sizing.gearing.GEAR_RATIOS`), the microstepping that keeps the step rate within the
controller's (the rig's ``max_step_rate_hz``, or a rate the device reports), and if needed a lower
crank speed limit (:data:`SPEED_CAPS`) — and returns the first one whose own run is ``OK``, or the
best one and its margin when none is; :class:`~p3dof.sizing.gearing.Fix` writes it into a rig file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.model.actuators import Actuators
from p3dof.model.rig import Rig
from p3dof.sizing.dynamics import PlatformDynamics
from p3dof.sizing.gearing import MARGIN_OK, Fix, scan_ratios
from p3dof.sizing.torque import assess_torque

__all__ = ["SPEED_CAPS", "Motion", "rig_with", "search_fix"]

SPEED_CAPS = (1.0, 0.8, 0.65, 0.5, 0.4, 0.33, 0.25, 0.2, 0.15, 0.1)
"""Shares of the rig's crank speed limit the fix search tries, fastest first."""


Motion = Callable[[Rig], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""A rig -> (t, crank angles, active) of its run (``p3dof size``: the recording through the cueing,
the IK and the rig's stepper model)."""


def rig_with(
    rig: Rig, gear_ratio: float | None = None, microsteps: int | None = None, max_speed: float | None = None
) -> Rig:
    """A copy of a :class:`p3dof.model.rig.Rig` with all three motors' gear, microsteps and/or crank
    speed limit [rad/s] set (it keeps the rig's path, or gets a placeholder: its motion is the
    rig-file model, :meth:`p3dof.runtime.sinks.SimulatedMotors.for_rig`)."""
    changes: dict[str, Any] = {}
    if gear_ratio is not None:
        changes["gear_ratio"] = float(gear_ratio)
    if microsteps is not None:
        changes["microsteps"] = int(microsteps)
    motors = []
    for m in rig.actuators.motors:
        c = dict(changes)
        if max_speed is not None:
            c["max_speed"] = float(min(max_speed, m.max_speed))
        motors.append(m.with_(**c))
    return replace(rig, actuators=Actuators((motors[0], motors[1], motors[2])), path=rig.path or Path("<p3dof fix>"))


def search_fix(
    rig: Rig,
    motion: Motion,
    payload_kg: float | None = None,
    com_height_m: float | None = None,
    max_step_rate: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> Fix:
    """The change to the rig that makes its run ``OK``: a gearbox ratio (:data:`GEAR_RATIOS`), the
    finest microstepping (:data:`FIX_MICROSTEPS`) whose step rate at the crank speed limit fits the
    controller (``max_step_rate``, default the rig's ``max_step_rate_hz``), and, if no ratio does at
    the rig's speed limit, a lower limit (:data:`SPEED_CAPS`, fastest first: the least motion given
    up). Ratios that would run the shaft beyond the datasheet curve at the limit are refused. Each
    speed limit's motion is re-run (``motion``); a candidate is verified by running and assessing
    the rig with it. Returns the first verified fix, else the best candidate with its margin.
    """
    motor = rig.motor
    rate = float(max_step_rate if max_step_rate is not None else motor.max_step_rate)
    payload = rig.payload.mass_kg if payload_kg is None else payload_kg
    com = rig.payload.com_height_m if com_height_m is None else com_height_m
    dyn = PlatformDynamics(rig.geometry, payload, com)
    full = rig.actuators.motors[0].full_steps_per_rev
    v0 = float(min(m.max_speed for m in rig.actuators.motors))
    best: Fix | None = None
    refused: list[str] = []
    for share in SPEED_CAPS:
        deg = round(math.degrees(v0 * share))
        if deg < 5:
            break
        cap = math.radians(deg) if share < 1.0 else v0
        speed_deg = None if share == 1.0 else float(deg)
        if progress:
            progress(f"fix search: crank speed limit {math.degrees(cap):.0f} deg/s")
        t, theta, active = motion(rig_with(rig, max_speed=cap))
        traj = dyn.trajectory(t, theta)
        ok = traj["ok"] & np.asarray(active, bool)
        if not ok.any():
            continue
        scan = scan_ratios(traj["torque"][ok], traj["omega"][ok], traj["alpha"][ok], motor, cap, full, rate)
        if share == 1.0:  # why the rig's own speed limit cannot be kept, ratio by ratio
            refused = [f"at {math.degrees(cap):.0f} deg/s: {r.refused}" for r in scan if r.refused]
            usable = [r for r in scan if not r.refused]
            if usable and max(r.margin for r in usable) < MARGIN_OK:
                b = max(usable, key=lambda r: r.margin)
                refused.insert(
                    0, f"at {math.degrees(cap):.0f} deg/s the best ratio is {b.k:g}:1 at {b.margin * 100:+.0f} %"
                )
        for r in scan:
            if r.refused:
                continue
            cand = Fix(r.k, r.microsteps, speed_deg, r.margin, r.step_rate, rate, r.shaft_rpm, False)
            if best is None or r.margin > best.margin:
                best = cand
            if r.margin < MARGIN_OK:
                continue
            fixed = rig_with(rig, r.k, r.microsteps, cap)
            t2, th2, act2 = motion(fixed)
            rep = assess_torque(
                t2, th2, fixed.geometry, fixed.actuators, motor, payload, com, act2, dyn, rate, speed_limit=cap
            )
            if progress:
                progress(f"fix search: {r.k:g}:1, microsteps {r.microsteps} re-run: {rep.verdict}")
            if rep.verdict == "OK":
                worst = min(m.margin for m in rep.motors)
                peak = max(m.peak_step_rate for m in rep.motors)
                return replace(
                    cand, margin=worst, verified=True, step_rate=max(r.step_rate, peak), refused=tuple(refused)
                )
    if best is None:
        return Fix(1.0, 1, None, -99.0, 0.0, rate, 0.0, False, tuple(refused))
    return replace(best, refused=tuple(refused))
