"""Will the motors hold? Torque demand of a run against the motors' pull-out curve.

From the motor angles a run achieved (or any motor trajectory), :mod:`p3dof.dynamics` gives the
crank torques the closed chain needs with the payload (gravity, inertia, the loops closed). Through
each motor's gear (ratio k, efficiency eta when k != 1) the motor shaft must give

    T_shaft = T_crank / (k eta) + J_rotor k alpha_crank       at  n = k omega_crank 60 / (2 pi) rpm

and the :class:`~p3dof.actuators.MotorSpec` pull-out curve says what it can give at that speed.
Where the demand exceeds it the stepper loses synchronism: **predicted missed steps**. The margin
is (available - demand) / available; the verdict per motor: ``OK`` (margin >= 30 % throughout),
``marginal`` (0..30 %), ``will miss steps`` (below 0 at some moment). With the fixes that would
make it OK: the smallest standard gearbox ratio, a motor with more torque, or lower cueing gains
(only when the motion, not the static payload, is what overloads the motor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .actuators import Actuators, MotorSpec
from .dynamics import PlatformDynamics
from .geometry import PlatformGeometry

__all__ = [
    "GEAR_RATIOS",
    "MARGIN_OK",
    "MotorVerdict",
    "TorqueReport",
    "assess_run",
    "assess_torque",
    "plot_torque",
    "shaft_demand",
]

MARGIN_OK = 0.30
"""A motor with at least this share of its pull-out torque left throughout is ``OK``."""

GEAR_RATIOS = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0)
"""Gearbox ratios the fix search tries (common planetary and belt reductions)."""

VERDICTS = ("OK", "marginal", "will miss steps")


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
        verdict: ``OK``, ``marginal`` or ``will miss steps``.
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
        out = [
            f"motor torque ({self.motor.name}, holding {self.motor.holding_torque:g} N m, gear {gears}; payload"
            f" {self.payload_kg:g} kg, centre of mass {self.com_height_m * 1e3:.0f} mm above the seat pan):"
            f" {self.verdict.upper()}",
            "  motor   peak     RMS      static   peak speed   margin (when)               missed steps    verdict",
        ]
        for n, m in enumerate(self.motors, start=1):
            miss = f"{len(m.missed_events)} x, {m.missed_s:.2f} s" if m.missed_events else "none"
            out.append(
                f"  {n}     {m.peak_Nm:6.2f}   {m.rms_Nm:6.2f}   {m.static_Nm:6.2f}   {m.peak_rpm:6.0f} rpm"
                f"   {m.margin * 100:+5.0f} % (t={m.margin_t:5.2f} s, {m.margin_rpm:4.0f} rpm)"
                f"   {miss:<14}  {m.verdict}"
            )
        out.append("  (torques in N m at the motor shaft; margin = share of the pull-out torque left)")
        if self.worst:
            out.append(
                "  worst moments: " + "; ".join(f"t={t:.2f} s motor {n} ({mg * 100:+.0f} %)" for t, n, mg in self.worst)
            )
        worst_static = max(m.static_Nm for m in self.motors)
        if 0 < worst_static < self.motor.holding_torque:
            # a hybrid stepper's torque vs rotor lag is ~T_hold sin(pi/2 * lag / full step)
            lag = (360.0 / self.full_steps) * (2 / math.pi) * math.asin(worst_static / self.motor.holding_torque)
            crank = lag / max(self.gear_ratios)
            inc = self.motor.incremental_torque(self.microsteps)
            out.append(
                f"  stiffness: the static load makes the rotor lag its step by ~{lag:.2f} deg ({crank:.3f} deg at the"
                f" crank); one 1/{self.microsteps} microstep takes {inc:.2f} N m of torque change"
            )
        peak_rate = max(m.peak_step_rate for m in self.motors)
        if peak_rate > self.motor.max_step_rate:
            out.append(
                f"  step rate: {peak_rate:.0f} microsteps/s asked, the controller gives {self.motor.max_step_rate:.0f}"
                " per motor: it will lag (fewer microsteps or a faster controller)"
            )
        if self.skipped:
            out.append(f"  ({self.skipped} ticks skipped: no assembly or non-finite angles)")
        for f in self.fixes:
            out.append(f"  fix: {f}")
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "motor": self.motor.name,
            "holding_torque_Nm": self.motor.holding_torque,
            "payload_kg": self.payload_kg,
            "com_height_m": self.com_height_m,
            "gear_ratios": list(self.gear_ratios),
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
                    "verdict": m.verdict,
                }
                for m in self.motors
            ],
            "worst": [{"t_s": t, "motor": n, "margin": mg} for t, n, mg in self.worst],
            "fixes": list(self.fixes),
            "skipped_ticks": self.skipped,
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


def _verdict(margin: float) -> str:
    if margin >= MARGIN_OK:
        return "OK"
    return "marginal" if margin >= 0.0 else "will miss steps"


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
) -> TorqueReport:
    """The torque report of a motor trajectory.

    Args:
        t: (N,) times [s]. theta: (N, 3) crank angles [rad] (the *actual* ones of a run).
        geometry, actuators, motor: The rig (defaults: Table I, direct drive, 34HS59-5004D).
        payload_kg, com_height_m: Seat + driver and their centre of mass above the seat pan.
        active: (N,) bool, the ticks to judge (default all).
        dynamics: A :class:`PlatformDynamics` to reuse (its geometry and payload win).

    Raises:
        InvalidInputError: Bad shapes or times, payload out of range.
    """
    motor = motor or MotorSpec()
    act = actuators or Actuators()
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
        motors.append(
            MotorVerdict(
                peak_Nm=float(d.max()),
                rms_Nm=float(np.sqrt(np.mean(d**2))),
                peak_crank_Nm=float(np.abs(traj["torque"][ok, n]).max()),
                static_Nm=float(static[n]),
                peak_rpm=float(rpm[ok, n].max()),
                peak_step_rate=float(step_rate[ok, n].max()),
                margin=float(max(mg[j], -99.0)),
                margin_t=float(tt[ok][j]),
                margin_rpm=float(rpm[ok, n][j]),
                missed_s=float(over.sum() * dt),
                missed_events=ev,
                verdict=_verdict(float(mg[j])),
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
    )
    if ok.any():
        tok, mok = tt[ok], margin[ok]
        for i in np.argsort(mok.min(axis=1)):  # the three worst moments, at least 0.5 s apart
            if all(abs(tok[i] - w[0]) >= 0.5 for w in rep.worst):
                rep.worst.append((float(tok[i]), int(np.argmin(mok[i])) + 1, float(max(mok[i].min(), -99.0))))
            if len(rep.worst) == 3:
                break
        rep.fixes = _fixes(rep, traj, ok, gear, motor)
    return rep


def assess_run(
    report: Any, rig: Any, payload_kg: float | None = None, com_height_m: float | None = None
) -> TorqueReport:
    """:func:`assess_torque` of a run (:class:`p3dof.pipeline.RunReport`: its actual angles, the
    ticks telemetry drove) on a :class:`p3dof.rig.Rig`, with the rig's ``[payload]`` unless given."""
    return assess_torque(
        report.t,
        report.actual,
        rig.geometry,
        rig.actuators,
        rig.motor,
        rig.payload.mass_kg if payload_kg is None else payload_kg,
        rig.payload.com_height_m if com_height_m is None else com_height_m,
        active=report.active,
    )


def _fixes(
    rep: TorqueReport, traj: dict[str, np.ndarray], ok: np.ndarray, gear: np.ndarray, motor: MotorSpec
) -> list[str]:
    if rep.verdict == "OK":
        return []
    out = []
    tau, om, al = traj["torque"][ok], traj["omega"][ok], traj["alpha"][ok]

    def worst_margin(k: np.ndarray, spec: MotorSpec, scale: float = 1.0) -> float:
        d, n = shaft_demand(tau * scale, om, al, k, spec)
        return float(_margins(d, spec.pullout(n)).min())

    for k in GEAR_RATIOS:
        ks = np.maximum(gear, k)
        if k > gear.max() and worst_margin(ks, motor) >= MARGIN_OK:
            rate = float((np.abs(om) * ks * 60 / (2 * math.pi)).max())
            text = (
                f"a {k:g}:1 gearbox (gear_ratio = {k:g} in [actuators]) leaves >= {MARGIN_OK:.0%} margin (shaft up to"
                f" {rate:.0f} rpm"
            )
            steps = rate / 60.0 * rep.steps_per_rev
            if steps > motor.max_step_rate:
                ms = max(
                    (m for m in (1, 2, 4, 8, 16, 32) if rate / 60 * rep.full_steps * m <= motor.max_step_rate),
                    default=0,
                )
                text += f", {steps:.0f} microsteps/s: more than the controller's {motor.max_step_rate:.0f};" + (
                    f" microsteps = {ms} would do" if ms else " it needs a faster step generator"
                )
            out.append(text + ")")
            break
    else:
        out.append(f"no gearbox up to {GEAR_RATIOS[-1]:g}:1 is enough with this motor")
    # a motor with more torque, the same curve shape
    d, n = shaft_demand(tau, om, al, gear, motor)
    avail = motor.pullout(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.nanmax(np.where(avail > 0, d / avail, np.nan))
    if np.isfinite(need):
        hold = motor.holding_torque * need / (1 - MARGIN_OK)
        out.append(f"or a motor with >= {hold:.0f} N m holding torque (the same curve shape) at this gear")
    static_share = max(m.static_Nm / m.peak_Nm for m in rep.motors if m.peak_Nm > 0)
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
        ax.plot(rep.t, rep.available[:, n], color="0.3", lw=1.0, label="available (pull-out at that speed)")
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
    ax.plot(n_grid, rep.motor.pullout(n_grid), color="0.2", lw=1.5, label=f"{rep.motor.name} pull-out")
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
