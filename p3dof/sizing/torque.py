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

The fixes: on a fixed motion (``run``, ``assess``) the report names a gearbox ratio
(:func:`p3dof.sizing.gearing.scan_ratios`), a bigger motor or lower cueing gains; ``p3dof size``
re-runs the motion with each candidate (:func:`p3dof.sizing.fixes.search_fix`) and the
:class:`~p3dof.sizing.gearing.Fix` it finds writes itself into a rig file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError
from p3dof.model.actuators import Actuators
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.motorlib import MotorSpec
from p3dof.model.rig import Rig
from p3dof.sizing.dynamics import PlatformDynamics
from p3dof.sizing.gearing import (
    MARGIN_OK,
    margins,
    rms_loads,
    scan_ratios,
    shaft_demand,
    verdict_for,
)
from p3dof.sizing.report import MotorVerdict, PositionSignal, TorqueReport

__all__ = [
    "Run",
    "assess_run",
    "assess_torque",
    "plot_torque",
    "position_signal",
]


class Run(Protocol):
    """What :func:`assess_run` reads of a run (:class:`p3dof.runtime.pipeline.RunReport` has it)."""

    @property
    def t(self) -> np.ndarray:
        """(N,) session time [s]."""

    @property
    def commanded(self) -> np.ndarray:
        """(N, 3) commanded crank angles [rad]."""

    @property
    def actual(self) -> np.ndarray:
        """(N, 3) reported crank angles [rad]."""

    @property
    def active(self) -> np.ndarray:
        """(N,) bool: telemetry driving the platform."""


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


def position_signal(
    t: ArrayLike,
    actual: ArrayLike,
    commanded: ArrayLike,
    speed_limit: float,
    crank_step: float = 0.0,
) -> tuple[np.ndarray, PositionSignal, str]:
    """Which motor angles a run's torque report may differentiate: (angles,
    :attr:`PositionSignal.ACTUAL` or :attr:`PositionSignal.COMMANDED`, a note saying why).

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
        return a, PositionSignal.ACTUAL, ""
    dt = float(np.median(np.diff(t)))
    da = np.abs(np.diff(a, axis=0))
    fin = np.isfinite(da).all(axis=1)
    changed = np.any(da > 1e-12, axis=1)
    moving = np.any(np.abs(np.diff(c, axis=0)) > max(crank_step, 1e-6), axis=1) & fin
    frozen = float(np.mean(~changed[moving])) if moving.sum() >= 10 else 0.0
    jump_limit = 1.5 * speed_limit * dt + crank_step + 1e-9
    jumps = fin & np.any(da > jump_limit, axis=1)
    if frozen <= 0.5 and not jumps.any():
        return a, PositionSignal.ACTUAL, ""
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
    return c, PositionSignal.COMMANDED, note


def assess_torque(
    t: ArrayLike,
    theta: ArrayLike,
    geometry: PlatformGeometry | None = None,
    actuators: Actuators | None = None,
    motor: MotorSpec | None = None,
    payload_kg: float = 95.0,
    com_height_m: float = 0.30,
    active: ArrayLike | None = None,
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
    margin = margins(demand, available)
    beyond = motor.beyond(rpm) & ok[:, None]
    loads = rms_loads(demand[ok], rpm[ok], motor)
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
        rl = None if loads is None else float(loads[n])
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
                verdict=verdict_for(judged, motor, peak_rate <= rate_max),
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
    report: Run,
    rig: Rig,
    payload_kg: float | None = None,
    com_height_m: float | None = None,
    max_step_rate: float | None = None,
    step_rate_source: str | None = None,
    signal: PositionSignal | str = PositionSignal.AUTO,
) -> TorqueReport:
    """:func:`assess_torque` of a run (:class:`p3dof.runtime.report.RunReport`, the ticks telemetry
    drove) on a :class:`p3dof.model.rig.Rig`, with the rig's ``[payload]`` unless given.

    ``signal``: a :class:`PositionSignal` (or its value): ``auto`` (the reported angles unless
    they are a stair, see :func:`position_signal`), ``actual`` or ``commanded``.

    Raises:
        InvalidInputError: An unknown ``signal``.
    """
    limit = float(min(m.max_speed for m in rig.actuators.motors))
    step = float(max(m.crank_step for m in rig.actuators.motors))
    try:
        mode = PositionSignal(signal)
    except ValueError:
        raise InvalidInputError(
            "signal", signal, f"must be one of {', '.join(s.value for s in PositionSignal)}"
        ) from None
    if mode is PositionSignal.COMMANDED:
        theta, used, note = report.commanded, PositionSignal.COMMANDED, "the commanded angles (as asked)"
    elif mode is PositionSignal.ACTUAL:
        theta, used, note = report.actual, PositionSignal.ACTUAL, ""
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
        r for r in scan_ratios(tau, om, al, motor, speed_limit, rep.full_steps, rep.max_step_rate) if r.k > gear.max()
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
    return bool(margins(scaled, avail).min() >= MARGIN_OK)


def plot_torque(rep: TorqueReport, path: str | Path, title: str = "") -> Path:
    """``torque.png``: per motor, demand vs available pull-out torque over time (missed-step spans
    shaded), and every tick on the torque-speed plane against the pull-out curve."""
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
