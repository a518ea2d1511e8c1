"""The torque report (``p3dof size``, ``run --out``): per motor its figures and verdict
(:class:`MotorVerdict`), and the :class:`TorqueReport` with the arrays behind them, its text and its
JSON. :func:`p3dof.sizing.torque.assess_torque` makes one; :func:`p3dof.sizing.torque.plot_torque`
draws it.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from p3dof.model.motorlib import MotorKind, MotorSpec
from p3dof.sizing.gearing import VERDICTS, Fix

__all__ = ["MotorVerdict", "PositionSignal", "TorqueReport"]


class PositionSignal(str, enum.Enum):
    """Which motor angles of a run the torque report differentiates (:func:`assess_run`)."""

    AUTO = "auto"
    """The reported angles unless they are a stair (:func:`position_signal` decides)."""
    ACTUAL = "actual"
    """The angles the sink reported."""
    COMMANDED = "commanded"
    """The commanded angles (rate- and acceleration-limited by the pipeline)."""

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


@dataclass
class MotorVerdict:
    """One motor's figures (motor shaft, SI; speeds also in rpm).

    Attributes:
        peak_Nm, rms_Nm: Demand at the motor shaft. peak_crank_Nm: at the crank.
        static_Nm: The largest holding torque of the run (the payload alone, no motion).
        peak_rpm: Fastest shaft speed. peak_step_rate: Fastest microstep rate [1/s].
        margin: Smallest (available - demand) / available over the run (negative: overload).
        margin_t: When [s]. margin_rpm: At what speed.
        missed_s: Time the demand exceeds the curve [s]; missed_events: (start, end) [s] of each.
        verdict: One of :data:`VERDICTS`.
        beyond_s: Time the shaft runs beyond the datasheet curve's last point [s] (counted as no torque).
        rms_load: A servo's RMS of demand / continuous torque over the run (> 1: it overheats), or None.
    """

    peak_Nm: float
    rms_Nm: float
    peak_crank_Nm: float
    static_Nm: float
    peak_rpm: float
    peak_step_rate: float
    margin: float
    margin_t: float
    margin_rpm: float
    missed_s: float
    missed_events: list[tuple[float, float]] = field(default_factory=list)
    verdict: str = "OK"
    beyond_s: float = 0.0
    rms_load: float | None = None


@dataclass
class TorqueReport:
    """The torque assessment of a run: per motor :class:`MotorVerdict`, the arrays behind them and
    the fixes. Arrays are (N, 3) per motor: ``demand`` and ``available`` [N m], ``rpm``."""

    motors: list[MotorVerdict]
    t: np.ndarray
    demand: np.ndarray
    available: np.ndarray
    rpm: np.ndarray
    motor: MotorSpec
    payload_kg: float
    com_height_m: float
    gear_ratios: tuple[float, float, float]
    skipped: int = 0
    full_steps: int = 200
    microsteps: int = 8
    fixes: list[str] = field(default_factory=list)
    worst: list[tuple[float, int, float]] = field(default_factory=list)
    max_step_rate: float = 4000.0 / 3.0
    step_rate_source: str = "the rig's [motor] max_step_rate_hz"
    signal: PositionSignal = PositionSignal.ACTUAL
    signal_note: str = ""
    fix: Fix | None = None

    @property
    def steps_per_rev(self) -> int:
        """Microsteps per motor shaft revolution."""
        return self.full_steps * self.microsteps

    @property
    def verdict(self) -> str:
        """The worst motor's verdict."""
        return max((m.verdict for m in self.motors), key=VERDICTS.index)

    def lines(self) -> list[str]:
        """The report as text (N m, rpm, %)."""
        gears = ", ".join(f"{k:g}:1" for k in self.gear_ratios)
        mo = self.motor
        volts = f" at {mo.supply_v:g} V" if mo.supply_v else ""
        out = [
            f"motor torque ({mo.name}{volts}, holding {mo.holding_torque:g} N m, gear {gears}; payload"
            f" {self.payload_kg:g} kg, centre of mass {self.com_height_m * 1e3:.0f} mm above the seat pan):"
            f" {self.verdict.upper()}",
        ]
        if mo.generic:
            out.append(
                "  WARNING: the motor curve is the GENERIC shape scaled to the holding torque, not a datasheet;"
                " put your motor's curve in [motor] (p3dof motors; p3dof rig init --motor NAME)"
            )
        if self.signal_note:
            out.append(f"  position signal: {self.signal_note}")
        over = "missed steps" if mo.kind is MotorKind.STEPPER else "over curve  "
        out.append(f"  motor   peak     RMS      static   peak speed   margin (when)               {over}    verdict")
        for n, m in enumerate(self.motors, start=1):
            miss = f"{len(m.missed_events)} x, {m.missed_s:.2f} s" if m.missed_events else "none"
            out.append(
                f"  {n}     {m.peak_Nm:6.2f}   {m.rms_Nm:6.2f}   {m.static_Nm:6.2f}   {m.peak_rpm:6.0f} rpm"
                f"   {m.margin * 100:+5.0f} % (t={m.margin_t:5.2f} s, {m.margin_rpm:4.0f} rpm)"
                f"   {miss:<14}  {m.verdict}"
            )
        out.append(f"  (torques in N m at the motor shaft; margin = share of the {mo.curve_name} torque left)")
        for n, m in enumerate(self.motors, start=1):
            if m.beyond_s > 0:
                out.append(
                    f"  motor {n}: {m.beyond_s:.2f} s beyond the datasheet curve (up to {m.peak_rpm:.0f} rpm; the curve ends"
                    f" at {mo.top_rpm:g} rpm): not extrapolated, counted as no torque"
                )
            if m.rms_load is not None:
                out.append(
                    f"  motor {n}: RMS torque {m.rms_load:.0%} of the continuous (rated) torque over the session"
                    + (" - it will overheat" if m.rms_load > 1 else "")
                )
        if self.worst:
            out.append(
                "  worst moments: " + "; ".join(f"t={t:.2f} s motor {n} ({mg * 100:+.0f} %)" for t, n, mg in self.worst)
            )
        worst_static = max(m.static_Nm for m in self.motors)
        if mo.kind is MotorKind.STEPPER and 0 < worst_static < mo.holding_torque:
            # a hybrid stepper's torque vs rotor lag is ~T_hold sin(pi/2 * lag / full step)
            lag = (360.0 / self.full_steps) * (2 / math.pi) * math.asin(worst_static / mo.holding_torque)
            crank = lag / max(self.gear_ratios)
            inc = mo.incremental_torque(self.microsteps)
            out.append(
                f"  stiffness: the static load makes the rotor lag its step by ~{lag:.2f} deg ({crank:.3f} deg at the"
                f" crank); one 1/{self.microsteps} microstep takes {inc:.2f} N m of torque change"
            )
        peak_rate = max(m.peak_step_rate for m in self.motors)
        if peak_rate > self.max_step_rate:
            out.append(
                f"  step rate: {peak_rate:.0f} microsteps/s asked, the controller gives {self.max_step_rate:.0f}"
                f" per motor ({self.step_rate_source}): it will lag (fewer microsteps or a faster controller)"
            )
        if self.skipped:
            out.append(f"  ({self.skipped} ticks skipped: no assembly or non-finite angles)")
        for f in self.fixes:
            out.append(f"  fix: {f}")
        if self.fix is not None and self.fix.verified:
            out.append(
                "  the fix as a rig file snippet (p3dof size --write-fix FILE writes it into a copy of the rig):"
            )
            out += ["    " + ln for ln in self.fix.snippet().splitlines()]
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "motor": self.motor.name,
            "motor_kind": self.motor.kind,
            "supply_v": self.motor.supply_v,
            "generic_curve": self.motor.generic,
            "curve_top_rpm": self.motor.top_rpm,
            "holding_torque_Nm": self.motor.holding_torque,
            "payload_kg": self.payload_kg,
            "com_height_m": self.com_height_m,
            "gear_ratios": list(self.gear_ratios),
            "microsteps": self.microsteps,
            "max_step_rate": self.max_step_rate,
            "step_rate_source": self.step_rate_source,
            "position_signal": self.signal,
            "position_signal_note": self.signal_note,
            "motors": [
                {
                    "peak_Nm": m.peak_Nm,
                    "rms_Nm": m.rms_Nm,
                    "peak_crank_Nm": m.peak_crank_Nm,
                    "static_Nm": m.static_Nm,
                    "peak_rpm": m.peak_rpm,
                    "peak_step_rate": m.peak_step_rate,
                    "margin": m.margin,
                    "margin_t_s": m.margin_t,
                    "missed_s": m.missed_s,
                    "missed_events": [list(e) for e in m.missed_events],
                    "beyond_curve_s": m.beyond_s,
                    "rms_load": m.rms_load,
                    "verdict": m.verdict,
                }
                for m in self.motors
            ],
            "worst": [{"t_s": t, "motor": n, "margin": mg} for t, n, mg in self.worst],
            "fixes": list(self.fixes),
            "fix": self.fix.as_dict() if self.fix is not None else None,
            "skipped_ticks": self.skipped,
        }
