"""Will the motors hold? Torque demand of a run against the motors' datasheet curve — and what to buy.

From the motor angles a run achieved (or any motor trajectory), :mod:`p3dof.sizing.dynamics` gives the
crank torques the closed chain needs with the payload (gravity, inertia, the loops closed). Through
each motor's gear (ratio k, efficiency eta when k != 1) the motor shaft must give

    T_shaft = T_crank / (k eta) + J_rotor k alpha_crank       at  n = k omega_crank 60 / (2 pi) rpm

and the :class:`~p3dof.model.motorlib.MotorSpec` curve says what it can give at that speed: a
stepper's pull-out torque (exceeding it: **predicted missed steps**), a servo's peak torque
(exceeding it: **overload**; and its RMS torque over the session against the continuous, rated
torque). The margin is (available - demand) / available; the verdict per motor: ``OK`` (margin
>= 30 % throughout and the controller can issue the steps), ``marginal`` (0..30 %), ``too fast for
the controller`` (more step pulses per second than it can issue), ``overload`` / ``will miss
steps`` (below 0 at some moment).

**Beyond the datasheet curve** (a shaft speed above its last point) nothing is extrapolated:
the motor is counted as giving no torque there, the report says so, and the fix search refuses a
ratio whose shaft speed at the rig's speed limit would leave the curve.

The fixes: :func:`search_fix` (``p3dof size``) re-runs the motion with each candidate — a gearbox
ratio, the microstepping that keeps the step rate within the controller's (the rig's
``max_step_rate_hz``, or a rate the device reports), and if needed a lower crank speed limit — and
returns the first one whose own run is ``OK``, or the best one and its margin when none is;
:class:`Fix` writes it into a rig file. On a fixed motion (``run``, ``assess``) the report also
names a bigger motor or lower cueing gains.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.model.actuators import Actuators
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.motorlib import MotorKind, MotorSpec
from p3dof.sizing.dynamics import PlatformDynamics

__all__ = [
    "GEAR_RATIOS",
    "MARGIN_OK",
    "Fix",
    "MotorVerdict",
    "TorqueReport",
    "assess_run",
    "assess_torque",
    "plot_torque",
    "position_signal",
    "rig_with",
    "search_fix",
    "shaft_demand",
]

MARGIN_OK = 0.30
"""A motor with at least this share of its curve's torque left throughout is ``OK``."""

GEAR_RATIOS = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0)
"""Gearbox ratios the fix search tries (common planetary and belt reductions)."""

FIX_MICROSTEPS = (16, 8, 4, 2, 1)
"""Microstep settings a fix may name, finest first (the finest that fits the step rate wins)."""

SPEED_CAPS = (1.0, 0.8, 0.65, 0.5, 0.4, 0.33, 0.25, 0.2, 0.15, 0.1)
"""Shares of the rig's crank speed limit the fix search tries, fastest first."""

VERDICTS = ("OK", "marginal", "too fast for the controller", "overload", "will miss steps")
"""Verdicts, mildest first (the report's verdict is its worst motor's)."""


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
    signal: str = "actual"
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


@dataclass(frozen=True)
class Fix:
    """A change to the rig file that makes ``p3dof size`` say OK (``verified``: its own run did),
    or, when none does, the best one found and its margin.

    Attributes:
        gear_ratio: Motor turns per crank turn (``[actuators] gear_ratio``).
        microsteps: The driver's microstepping (``[actuators] microsteps``): the finest that keeps
            the step rate at the speed limit within the controller's.
        max_speed_deg_s: A lower crank speed limit (``[actuators] max_speed_deg_s``), or None (unchanged).
        margin: The smallest margin of the fixed rig's run (or of the best candidate).
        step_rate: Step pulses/s per motor at the crank speed limit. max_step_rate: The controller's.
        shaft_rpm: Motor shaft speed at the crank speed limit [rpm].
        verified: The rig with this fix was run and assessed ``OK``.
        refused: Why larger or smaller ratios were refused (beyond the curve, the step rate).
    """

    gear_ratio: float
    microsteps: int
    max_speed_deg_s: float | None
    margin: float
    step_rate: float
    max_step_rate: float
    shaft_rpm: float
    verified: bool
    refused: tuple[str, ...] = ()

    def snippet(self) -> str:
        """The rig file lines of the fix (``[actuators]``)."""
        out = ["[actuators]", f"gear_ratio = {self.gear_ratio:g}", f"microsteps = {self.microsteps}"]
        if self.max_speed_deg_s is not None:
            out.append(f"max_speed_deg_s = {self.max_speed_deg_s:g}")
        return "\n".join(out) + "\n"

    def text(self) -> str:
        speed = (
            f", the crank speed limit at {self.max_speed_deg_s:g} deg/s (max_speed_deg_s)"
            if self.max_speed_deg_s is not None
            else ""
        )
        what = (
            f"a {self.gear_ratio:g}:1 gearbox (gear_ratio = {self.gear_ratio:g}), microsteps = {self.microsteps}{speed}"
        )
        rate = (
            f"{self.step_rate:.0f} microsteps/s per motor at the speed limit (the controller gives"
            f" {self.max_step_rate:.0f}), shaft up to {self.shaft_rpm:.0f} rpm"
        )
        if self.verified:
            return f"{what}: re-run with it, margin {self.margin * 100:+.0f} %, OK ({rate})"
        return (
            f"no ratio keeps {MARGIN_OK:.0%} margin at every tick within the controller's step rate and the datasheet"
            f" curve; the best is {what} at {self.margin * 100:+.0f} % ({rate})"
        )

    def apply(self, path: str | Path, out: str | Path | None = None) -> Path:
        """Write the fix into rig file ``path`` (or into ``out``, a copy), keeping its comments
        (tomlkit); per-motor overrides of the keys it sets are removed. Returns the file written.

        Raises:
            p3dof.model.rig.RigError: The file cannot be read or written, or would not be valid.
        """
        import tomlkit

        from p3dof.model.rig import Rig, RigError, load_toml

        src = Path(path)
        dst = Path(out) if out is not None else src
        try:
            doc = tomlkit.parse(src.read_text())
        except OSError as e:
            raise RigError(str(src), [f"cannot read the rig file: {e.strerror or e}"]) from None
        except Exception as e:  # tomlkit's parse errors
            raise RigError(str(src), [f"not a valid TOML file: {e}"]) from None
        if "actuators" not in doc:
            doc["actuators"] = tomlkit.table()
        act: Any = doc["actuators"]
        keys = {"gear_ratio": self.gear_ratio, "microsteps": self.microsteps}
        if self.max_speed_deg_s is not None:
            keys["max_speed_deg_s"] = self.max_speed_deg_s
        for k, v in keys.items():
            act[k] = int(v) if float(v).is_integer() else float(v)
            for n in (1, 2, 3):
                sub = act.get(f"motor{n}")
                if sub is not None and k in sub:
                    del sub[k]
        text = tomlkit.dumps(doc)
        Rig.from_dict(load_toml(text), dst)  # still valid
        try:
            dst.write_text(text)
        except OSError as e:
            raise RigError(str(dst), [f"cannot write the rig file: {e.strerror or e}"]) from None
        return dst

    def as_dict(self) -> dict[str, Any]:
        return {
            "gear_ratio": self.gear_ratio,
            "microsteps": self.microsteps,
            "max_speed_deg_s": self.max_speed_deg_s,
            "margin": self.margin,
            "step_rate": self.step_rate,
            "max_step_rate": self.max_step_rate,
            "shaft_rpm": self.shaft_rpm,
            "verified": self.verified,
            "refused": list(self.refused),
            "snippet": self.snippet(),
        }


def shaft_demand(
    crank_torque: np.ndarray, omega: np.ndarray, alpha: np.ndarray, gear: np.ndarray, motor: MotorSpec
) -> tuple[np.ndarray, np.ndarray]:
    """(torque [N m], speed [rpm]) at the motor shafts for crank torques, rates [rad/s] and
    accelerations [rad/s^2] (N, 3), with per-motor gear ratios (3,)."""
    gear = np.asarray(gear, float)
    eta = np.where(gear == 1.0, 1.0, motor.gearbox_efficiency)
    torque = np.abs(crank_torque / (gear * eta) + motor.rotor_inertia * gear * alpha)
    return torque, np.abs(omega) * gear * 60.0 / (2 * math.pi)


def _verdict(margin: float, motor: MotorSpec, rate_ok: bool = True) -> str:
    if margin < 0.0:
        return "will miss steps" if motor.kind is MotorKind.STEPPER else "overload"
    if margin < MARGIN_OK:
        return "marginal"
    return "OK" if rate_ok else "too fast for the controller"


def _events(t: np.ndarray, over: np.ndarray) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    start = None
    for i, o in enumerate(over):
        if o and start is None:
            start = i
        elif not o and start is not None:
            out.append((float(t[start]), float(t[i - 1])))
            start = None
    if start is not None:
        out.append((float(t[start]), float(t[-1])))
    return out


def _margins(demand: np.ndarray, available: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        m = (available - demand) / available
    return np.where(available > 0, m, np.where(demand > 0, -np.inf, 1.0))


def _rms_load(demand: np.ndarray, rpm: np.ndarray, motor: MotorSpec) -> np.ndarray | None:
    """Per motor, RMS over the ticks of demand / continuous torque at that speed (None: a stepper)."""
    cont = motor.continuous(rpm)
    if cont is None or len(demand) == 0:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(cont > 0, demand / cont, np.where(demand > 0, np.inf, 0.0))
    return np.asarray(np.sqrt(np.mean(r**2, axis=0)))


def _worst_margin(d: np.ndarray, n: np.ndarray, motor: MotorSpec) -> float:
    """The smallest margin of demands ``d`` at speeds ``n`` (rows: ticks): against the curve and,
    for a servo, 1 - RMS load."""
    if len(d) == 0:
        return 1.0
    m = float(_margins(d, motor.pullout(n)).min())
    rl = _rms_load(d, n, motor)
    if rl is not None:
        m = min(m, 1.0 - float(rl.max()))
    return max(m, -99.0)


def position_signal(
    t: np.ndarray,
    actual: np.ndarray,
    commanded: np.ndarray,
    speed_limit: float,
    crank_step: float = 0.0,
) -> tuple[np.ndarray, str, str]:
    """Which motor angles a run's torque report may differentiate: (angles, ``"actual"`` or
    ``"commanded"``, a note saying why).

    A simulated stepper reports its position every tick; a device reports it with its STATUS
    replies (20 Hz): between two replies the position is frozen, then it jumps — a stair whose
    differences turn into hundreds of N m of "acceleration". The reported positions are judged a
    stair when more than half of the ticks where the command moves show no change at all, or when
    a tick's change exceeds what the speed limit allows (1.5 x the limit x dt plus a microstep);
    then the torque comes from the commanded angles (rate- and acceleration-limited by the
    pipeline's command law, so fit for differentiation) and the note gives the stair's update
    interval, longest gap and largest jump.
    """
    t = np.asarray(t, float)
    a = np.asarray(actual, float)
    c = np.asarray(commanded, float)
    if len(t) < 3 or a.shape != c.shape:
        return a, "actual", ""
    dt = float(np.median(np.diff(t)))
    da = np.abs(np.diff(a, axis=0))
    fin = np.isfinite(da).all(axis=1)
    changed = np.any(da > 1e-12, axis=1)
    moving = np.any(np.abs(np.diff(c, axis=0)) > max(crank_step, 1e-6), axis=1) & fin
    frozen = float(np.mean(~changed[moving])) if moving.sum() >= 10 else 0.0
    jump_limit = 1.5 * speed_limit * dt + crank_step + 1e-9
    jumps = fin & np.any(da > jump_limit, axis=1)
    if frozen <= 0.5 and not jumps.any():
        return a, "actual", ""
    idx = np.flatnonzero(changed & fin)
    gaps = np.diff(t[idx]) if len(idx) > 1 else np.array([t[-1] - t[0]])
    interval = float(np.median(gaps)) if len(gaps) else float("nan")
    longest = float(gaps.max()) if len(gaps) else float("nan")
    big = float(np.degrees(np.nanmax(da))) if da.size else 0.0
    note = (
        f"the reported positions are a stair (updates every {interval * 1e3:.0f} ms median, longest gap"
        f" {longest:.2f} s, largest jump {big:.1f} deg, {int(jumps.sum())} jumps faster than the speed limit):"
        " not fit for differentiation; the torque is computed from the commanded angles"
    )
    return c, "commanded", note


def assess_torque(
    t: Any,
    theta: Any,
    geometry: PlatformGeometry | None = None,
    actuators: Actuators | None = None,
    motor: MotorSpec | None = None,
    payload_kg: float = 95.0,
    com_height_m: float = 0.30,
    active: Any = None,
    dynamics: PlatformDynamics | None = None,
    max_step_rate: float | None = None,
    step_rate_source: str | None = None,
    speed_limit: float | None = None,
) -> TorqueReport:
    """The torque report of a motor trajectory.

    Args:
        t: (N,) times [s]. theta: (N, 3) crank angles [rad] (a signal fit for differentiation:
            see :func:`position_signal`).
        geometry, actuators, motor: The rig (defaults: Table I, direct drive, 34HS59-5004D at 48 V).
        payload_kg, com_height_m: Seat + driver and their centre of mass above the seat pan.
        active: (N,) bool, the ticks to judge (default all).
        dynamics: A :class:`PlatformDynamics` to reuse (its geometry and payload win).
        max_step_rate: Step pulses/s per motor the controller can issue (default the motor's
            ``max_step_rate``, i.e. the rig's ``max_step_rate_hz``; pass the rate a device reports
            in its HELLO capabilities to judge against that). step_rate_source: Its origin, for the text.
        speed_limit: The rig's crank speed limit [rad/s] (the step rate the quick fixes name is
            checked at it; default: the run's fastest crank speed).

    Raises:
        InvalidInputError: Bad shapes or times, payload out of range.
    """
    motor = motor or MotorSpec()
    act = actuators or Actuators()
    rate_max = float(max_step_rate if max_step_rate is not None else motor.max_step_rate)
    source = step_rate_source or (
        "the rig's [motor] max_step_rate_hz" if max_step_rate is None else "the controller's reported rate"
    )
    dyn = dynamics or PlatformDynamics(geometry, payload_kg, com_height_m)
    traj = dyn.trajectory(t, theta)
    tt, ok = traj["t"], traj["ok"]
    if active is not None:
        ok = ok & np.asarray(active, bool)
    gear = np.array([m.gear_ratio for m in act.motors])
    demand, rpm = shaft_demand(traj["torque"], traj["omega"], traj["alpha"], gear, motor)
    demand = np.where(ok[:, None], demand, 0.0)
    rpm = np.where(ok[:, None], rpm, 0.0)
    available = motor.pullout(rpm)
    margin = _margins(demand, available)
    beyond = motor.beyond(rpm) & ok[:, None]
    rms_load = _rms_load(demand[ok], rpm[ok], motor)
    steps_per_rad = np.array([m.gear_ratio / m.step_angle for m in act.motors])
    step_rate = np.abs(traj["omega"]) * steps_per_rad
    # the payload alone at each pose (no motion): what lower gains could never take away
    static = np.zeros(3)
    if ok.any():  # at the 25 most demanding ticks and every 10th one
        idx = np.flatnonzero(ok)
        pick = np.union1d(idx[np.argsort(-demand[idx].max(axis=1))[:25]], idx[::10])
        for i in pick:
            zero = np.zeros((1, 3))
            hold = shaft_demand(dyn.holding_torques(traj["theta"][i])[None], zero, zero, gear, motor)[0][0]
            static = np.maximum(static, hold)
    motors = []
    dt = float(np.median(np.diff(tt)))
    for n in range(3):
        d, mg = demand[ok, n], margin[ok, n]
        if len(d) == 0:
            motors.append(MotorVerdict(0, 0, 0, 0, 0, 0, 1.0, 0.0, 0.0, 0.0))
            continue
        j = int(np.argmin(mg))
        over = np.zeros(len(tt), bool)
        over[ok] = mg < 0
        ev = _events(tt, over)
        worst = float(mg[j])
        rl = None if rms_load is None else float(rms_load[n])
        judged = worst if rl is None else min(worst, 1.0 - rl)
        peak_rate = float(step_rate[ok, n].max())
        motors.append(
            MotorVerdict(
                peak_Nm=float(d.max()),
                rms_Nm=float(np.sqrt(np.mean(d**2))),
                peak_crank_Nm=float(np.abs(traj["torque"][ok, n]).max()),
                static_Nm=float(static[n]),
                peak_rpm=float(rpm[ok, n].max()),
                peak_step_rate=peak_rate,
                margin=float(max(judged, -99.0)),
                margin_t=float(tt[ok][j]),
                margin_rpm=float(rpm[ok, n][j]),
                missed_s=float(over.sum() * dt),
                missed_events=ev,
                verdict=_verdict(judged, motor, peak_rate <= rate_max),
                beyond_s=float(beyond[:, n].sum() * dt),
                rms_load=rl,
            )
        )
    rep = TorqueReport(
        motors=motors,
        t=tt,
        demand=demand,
        available=available,
        rpm=rpm,
        motor=motor,
        payload_kg=dyn.payload_kg,
        com_height_m=dyn.com_height_m,
        gear_ratios=(float(gear[0]), float(gear[1]), float(gear[2])),
        skipped=int((~traj["ok"]).sum()),
        full_steps=act.motors[0].full_steps_per_rev,
        microsteps=act.motors[0].microsteps,
        max_step_rate=rate_max,
        step_rate_source=source,
    )
    if ok.any():
        tok, mok = tt[ok], margin[ok]
        for i in np.argsort(mok.min(axis=1)):  # the three worst moments, at least 0.5 s apart
            if all(abs(tok[i] - w[0]) >= 0.5 for w in rep.worst):
                rep.worst.append((float(tok[i]), int(np.argmin(mok[i])) + 1, float(max(mok[i].min(), -99.0))))
            if len(rep.worst) == 3:
                break
        if speed_limit is None:
            speed_limit = float(np.abs(traj["omega"][ok]).max())
        rep.fixes = _fixes(rep, traj, ok, gear, motor, speed_limit)
    return rep


def assess_run(
    report: Any,
    rig: Any,
    payload_kg: float | None = None,
    com_height_m: float | None = None,
    max_step_rate: float | None = None,
    step_rate_source: str | None = None,
    signal: str = "auto",
) -> TorqueReport:
    """:func:`assess_torque` of a run (:class:`p3dof.runtime.pipeline.RunReport`, the ticks telemetry
    drove) on a :class:`p3dof.model.rig.Rig`, with the rig's ``[payload]`` unless given.

    ``signal``: ``"auto"`` (the reported angles unless they are a stair, see
    :func:`position_signal`), ``"actual"`` or ``"commanded"``.
    """
    limit = float(min(m.max_speed for m in rig.actuators.motors))
    step = float(max(m.crank_step for m in rig.actuators.motors))
    if signal == "commanded":
        theta, used, note = report.commanded, "commanded", "the commanded angles (as asked)"
    elif signal == "actual":
        theta, used, note = report.actual, "actual", ""
    else:
        theta, used, note = position_signal(report.t, report.actual, report.commanded, limit, step)
    rep = assess_torque(
        report.t,
        theta,
        rig.geometry,
        rig.actuators,
        rig.motor,
        rig.payload.mass_kg if payload_kg is None else payload_kg,
        rig.payload.com_height_m if com_height_m is None else com_height_m,
        active=report.active,
        max_step_rate=max_step_rate,
        step_rate_source=step_rate_source,
        speed_limit=limit,
    )
    rep.signal, rep.signal_note = used, note
    return rep


@dataclass(frozen=True)
class _Ratio:
    k: float
    margin: float
    microsteps: int
    step_rate: float
    shaft_rpm: float
    refused: str = ""


def _scan_ratios(
    tau: np.ndarray,
    om: np.ndarray,
    al: np.ndarray,
    motor: MotorSpec,
    speed_limit: float,
    full_steps: int,
    max_rate: float,
    ratios: tuple[float, ...] = GEAR_RATIOS,
) -> list[_Ratio]:
    """Each ratio on a fixed motion: its worst margin, the finest microstepping whose step rate at
    the crank speed limit fits the controller, or why it is refused (beyond the curve, step rate)."""
    out = []
    for k in ratios:
        shaft = k * speed_limit * 60.0 / (2 * math.pi)
        fits = [m for m in FIX_MICROSTEPS if k * speed_limit / (2 * math.pi) * full_steps * m <= max_rate]
        ms = fits[0] if fits else 0
        rate = k * speed_limit / (2 * math.pi) * full_steps * max(ms, 1)
        d, n = shaft_demand(tau, om, al, np.full(3, k), motor)
        mg = _worst_margin(d, n, motor)
        why = ""
        if shaft > motor.top_rpm * (1 + 1e-9):
            why = f"{k:g}:1 puts the shaft at {shaft:.0f} rpm at the speed limit, beyond the datasheet curve ({motor.top_rpm:g} rpm)"
        elif not ms:
            why = f"{k:g}:1 needs {rate:.0f} full steps/s at the speed limit, more than the controller's {max_rate:.0f}"
        out.append(_Ratio(k, mg, ms, rate, shaft, why))
    return out


def _fixes(
    rep: TorqueReport,
    traj: dict[str, np.ndarray],
    ok: np.ndarray,
    gear: np.ndarray,
    motor: MotorSpec,
    speed_limit: float,
) -> list[str]:
    if rep.verdict == "OK":
        return []
    out = []
    tau, om, al = traj["torque"][ok], traj["omega"][ok], traj["alpha"][ok]
    scan = [
        r for r in _scan_ratios(tau, om, al, motor, speed_limit, rep.full_steps, rep.max_step_rate) if r.k > gear.max()
    ]
    good = [r for r in scan if not r.refused and r.margin >= MARGIN_OK]
    if good:
        r = good[0]
        out.append(
            f"a {r.k:g}:1 gearbox (gear_ratio = {r.k:g} in [actuators]) with microsteps = {r.microsteps} leaves"
            f" {r.margin * 100:+.0f} % on this motion ({r.step_rate:.0f} microsteps/s at the speed limit, the"
            f" controller gives {rep.max_step_rate:.0f}; shaft up to {r.shaft_rpm:.0f} rpm); `p3dof size` re-runs it"
        )
    else:
        usable = [r for r in scan if not r.refused]
        if usable:
            b = max(usable, key=lambda r: r.margin)
            out.append(
                f"no gearbox keeps {MARGIN_OK:.0%} margin at every tick within the step rate and the datasheet curve;"
                f" the best is {b.k:g}:1 (microsteps = {b.microsteps}) at {b.margin * 100:+.0f} %"
                " (`p3dof size` also tries a lower crank speed limit)"
            )
        else:
            out.append("no gearbox ratio fits the datasheet curve and the controller's step rate at this speed limit")
        refused = [r.refused for r in scan if r.refused]
        if refused:
            out.append("refused: " + "; ".join(refused[:2]) + ("; ..." if len(refused) > 2 else ""))
    # a motor with more torque, the same curve shape
    d, n = shaft_demand(tau, om, al, gear, motor)
    avail = motor.pullout(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.nanmax(np.where(avail > 0, d / avail, np.nan)) if d.size else np.nan
    if np.isfinite(need):
        hold = motor.holding_torque * need / (1 - MARGIN_OK)
        out.append(f"or a motor with >= {hold:.0f} N m holding torque (the same curve shape) at this gear")
    static_share = max((m.static_Nm / m.peak_Nm for m in rep.motors if m.peak_Nm > 0), default=0.0)
    if static_share > 1 - MARGIN_OK:
        out.append(
            f"lower cueing gains will not do: holding the payload still takes {static_share:.0%} of the peak torque"
        )
    else:  # the motion part scales with the gains, the payload's weight does not (approximately)
        st = np.array([m.static_Nm for m in rep.motors])
        for s in (0.8, 0.6, 0.5, 0.4, 0.3):
            if _scaled_ok(d, avail, st, s):
                out.append(f"or the cueing gains at ~{s:.0%} (live intensity, or the profile's gains)")
                break
    return out


def _scaled_ok(d: np.ndarray, avail: np.ndarray, static: np.ndarray, s: float) -> bool:
    scaled = np.minimum(d, static) + s * np.maximum(d - static, 0.0)
    return bool(_margins(scaled, avail).min() >= MARGIN_OK)


Motion = Callable[[Any], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""A rig -> (t, crank angles, active) of its run (``p3dof size``: the recording through the cueing,
the IK and the rig's stepper model)."""


def rig_with(
    rig: Any, gear_ratio: float | None = None, microsteps: int | None = None, max_speed: float | None = None
) -> Any:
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
    rig: Any,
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
        scan = _scan_ratios(traj["torque"][ok], traj["omega"][ok], traj["alpha"][ok], motor, cap, full, rate)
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


def plot_torque(rep: TorqueReport, path: Any, title: str = "") -> Any:
    """``torque.png``: per motor, demand vs available pull-out torque over time (missed-step spans
    shaded), and every tick on the torque-speed plane against the pull-out curve."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 10))
    gs = fig.add_gridspec(4, 1, height_ratios=[1, 1, 1, 1.4])
    colours = ("tab:blue", "tab:orange", "tab:green")
    for n in range(3):
        ax = fig.add_subplot(gs[n])
        m = rep.motors[n]
        ax.plot(
            rep.t, rep.available[:, n], color="0.3", lw=1.0, label=f"available ({rep.motor.curve_name} at that speed)"
        )
        ax.plot(rep.t, rep.demand[:, n], color=colours[n], lw=1.0, label="demand")
        for a, b in m.missed_events:
            ax.axvspan(a, b + 1e-3, color="tab:red", alpha=0.25, lw=0)
        ax.set_ylabel(f"motor {n + 1}\n[N m]", fontsize=8)
        ax.set_title(
            f"motor {n + 1}: peak {m.peak_Nm:.1f} N m, margin {m.margin * 100:+.0f} %, {m.verdict}"
            + (f" (red: {m.missed_s:.2f} s of predicted missed steps)" if m.missed_events else ""),
            fontsize=9,
            loc="left",
        )
        ax.grid(alpha=0.3)
        if n == 0:
            ax.legend(loc="upper right", fontsize=8)
        if n == 2:
            ax.set_xlabel("time [s]")
    ax = fig.add_subplot(gs[3])
    top = max(float(rep.rpm.max()) * 1.2, 60.0)
    n_grid = np.linspace(0, max(top, rep.motor.curve_rpm[-1]), 300)
    ax.plot(n_grid, rep.motor.pullout(n_grid), color="0.2", lw=1.5, label=f"{rep.motor.name} {rep.motor.curve_name}")
    ax.plot(
        n_grid,
        (1 - MARGIN_OK) * rep.motor.pullout(n_grid),
        color="0.5",
        lw=1.0,
        ls="--",
        label=f"{MARGIN_OK:.0%} margin",
    )
    for n in range(3):
        ax.scatter(rep.rpm[:, n], rep.demand[:, n], s=2, color=colours[n], alpha=0.4, label=f"motor {n + 1}")
    if rep.motor.top_rpm <= top:
        ax.axvline(rep.motor.top_rpm, color="tab:red", lw=1.0, ls=":", label="end of the datasheet curve")
    ax.set_xlim(0, top)
    ax.set_xlabel("motor shaft speed [rpm]")
    ax.set_ylabel("torque [N m]")
    ax.set_title("torque-speed plane: every tick of the run", fontsize=9, loc="left")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, markerscale=4)
    gears = ", ".join(f"{k:g}:1" for k in rep.gear_ratios)
    fig.suptitle(
        title
        or f"motor torque: {rep.verdict} ({rep.payload_kg:g} kg payload, gear {gears}; torques at the motor shaft)"
    )
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
