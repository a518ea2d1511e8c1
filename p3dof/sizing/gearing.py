"""Through the gear to the motor shaft: what a crank motion asks of a motor, the margin against its
datasheet curve and the verdict; which gearbox ratios and microstepping fit a motion; and the
rig-file change that names them (:class:`Fix`).

Through each motor's gear (ratio k, efficiency eta when k != 1) the motor shaft must give

    T_shaft = T_crank / (k eta) + J_rotor k alpha_crank       at  n = k omega_crank 60 / (2 pi) rpm

(:func:`shaft_demand`); the margin is (available - demand) / available (:func:`margins`). A ratio
whose shaft speed at the rig's speed limit would leave the datasheet curve, or whose step rate
there exceeds the controller's at every microstepping, is refused (:func:`scan_ratios`). The torque
report is :mod:`p3dof.sizing.torque`, the fix search :mod:`p3dof.sizing.fixes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.model.motorlib import MotorKind, MotorSpec
from p3dof.model.rig import Rig, RigError, load_toml

__all__ = [
    "FIX_MICROSTEPS",
    "GEAR_RATIOS",
    "MARGIN_OK",
    "VERDICTS",
    "Fix",
    "Ratio",
    "margins",
    "rms_loads",
    "scan_ratios",
    "shaft_demand",
    "verdict_for",
    "worst_margin",
]

MARGIN_OK = 0.30
"""A motor with at least this share of its curve's torque left throughout is ``OK``."""

GEAR_RATIOS = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0)
"""Gearbox ratios the fix search tries (common planetary and belt reductions)."""

FIX_MICROSTEPS = (16, 8, 4, 2, 1)
"""Microstep settings a fix may name, finest first (the finest that fits the step rate wins)."""

VERDICTS = ("OK", "marginal", "too fast for the controller", "overload", "will miss steps")
"""Verdicts, mildest first (the report's verdict is its worst motor's)."""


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


def verdict_for(margin: float, motor: MotorSpec, rate_ok: bool = True) -> str:
    """The verdict (:data:`VERDICTS`) of a motor's smallest margin; ``rate_ok``: the controller can
    issue its step rate."""
    if margin < 0.0:
        return "will miss steps" if motor.kind is MotorKind.STEPPER else "overload"
    if margin < MARGIN_OK:
        return "marginal"
    return "OK" if rate_ok else "too fast for the controller"


def margins(demand: np.ndarray, available: np.ndarray) -> np.ndarray:
    """(available - demand) / available per element; where nothing is available, -inf under a
    demand and 1 without one."""
    with np.errstate(divide="ignore", invalid="ignore"):
        m = (available - demand) / available
    return np.where(available > 0, m, np.where(demand > 0, -np.inf, 1.0))


def rms_loads(demand: np.ndarray, rpm: np.ndarray, motor: MotorSpec) -> np.ndarray | None:
    """Per motor, RMS over the ticks of demand / continuous torque at that speed (None: a stepper)."""
    cont = motor.continuous(rpm)
    if cont is None or len(demand) == 0:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(cont > 0, demand / cont, np.where(demand > 0, np.inf, 0.0))
    return np.asarray(np.sqrt(np.mean(r**2, axis=0)))


def worst_margin(d: np.ndarray, n: np.ndarray, motor: MotorSpec) -> float:
    """The smallest margin of demands ``d`` at speeds ``n`` (rows: ticks): against the curve and,
    for a servo, 1 - RMS load."""
    if len(d) == 0:
        return 1.0
    m = float(margins(d, motor.pullout(n)).min())
    rl = rms_loads(d, n, motor)
    if rl is not None:
        m = min(m, 1.0 - float(rl.max()))
    return max(m, -99.0)


@dataclass(frozen=True)
class Ratio:
    """One gearbox ratio on a fixed motion (:func:`scan_ratios`).

    Attributes:
        k: The ratio (motor turns per crank turn). margin: Its worst margin on the motion.
        microsteps: The finest microstepping whose step rate at the speed limit fits (0: none).
        step_rate: Step pulses/s per motor at the speed limit. shaft_rpm: Shaft speed there [rpm].
        refused: Why it cannot be used (beyond the curve, the step rate), or "".
    """

    k: float
    margin: float
    microsteps: int
    step_rate: float
    shaft_rpm: float
    refused: str = ""


def scan_ratios(
    tau: np.ndarray,
    om: np.ndarray,
    al: np.ndarray,
    motor: MotorSpec,
    speed_limit: float,
    full_steps: int,
    max_rate: float,
    ratios: tuple[float, ...] = GEAR_RATIOS,
) -> list[Ratio]:
    """Each ratio on a fixed motion: its worst margin, the finest microstepping whose step rate at
    the crank speed limit fits the controller, or why it is refused (beyond the curve, step rate)."""
    out = []
    for k in ratios:
        shaft = k * speed_limit * 60.0 / (2 * math.pi)
        fits = [m for m in FIX_MICROSTEPS if k * speed_limit / (2 * math.pi) * full_steps * m <= max_rate]
        ms = fits[0] if fits else 0
        rate = k * speed_limit / (2 * math.pi) * full_steps * max(ms, 1)
        d, n = shaft_demand(tau, om, al, np.full(3, k), motor)
        mg = worst_margin(d, n, motor)
        why = ""
        if shaft > motor.top_rpm * (1 + 1e-9):
            why = f"{k:g}:1 puts the shaft at {shaft:.0f} rpm at the speed limit, beyond the datasheet curve ({motor.top_rpm:g} rpm)"
        elif not ms:
            why = f"{k:g}:1 needs {rate:.0f} full steps/s at the speed limit, more than the controller's {max_rate:.0f}"
        out.append(Ratio(k, mg, ms, rate, shaft, why))
    return out
