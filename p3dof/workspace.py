"""Workspace analysis: what heave/roll/pitch the platform can reach within the motor limits.

All functions are vectorised over the closed form (``Platform.inverse_batch``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .kinematics import Platform, Target

__all__ = [
    "Extents",
    "extents",
    "heave_range_vs_tilt",
    "jacobian_grid",
    "motor_rates_at",
    "plot_workspace",
    "tilt_grid",
]


@dataclass(frozen=True)
class Extents:
    """Pure-axis reach from home [m, rad] and the motor usage at each extreme."""

    heave_up: float
    heave_down: float
    roll: float
    pitch_nose_down: float
    pitch_nose_up: float

    def as_human(self) -> dict:
        return {
            "heave_up_mm": self.heave_up * 1e3,
            "heave_down_mm": self.heave_down * 1e3,
            "roll_deg": math.degrees(self.roll),
            "pitch_nose_down_deg": math.degrees(self.pitch_nose_down),
            "pitch_nose_up_deg": math.degrees(self.pitch_nose_up),
        }


def extents(platform: Platform | None = None) -> Extents:
    """Largest pure heave (up/down), roll and pitch (both signs) reachable from home."""
    p = platform or Platform()

    def reach(t: Target) -> Target:
        return p.inverse(t, saturate=True).target

    return Extents(
        heave_up=reach(Target(heave=0.5)).heave,
        heave_down=reach(Target(heave=-0.5)).heave,
        roll=reach(Target(roll=1.2)).roll,
        pitch_nose_down=reach(Target(pitch=1.2)).pitch,
        pitch_nose_up=reach(Target(pitch=-1.2)).pitch,
    )


def tilt_grid(platform: Platform | None = None, heave: float = 0.0, max_angle: float = math.radians(30), n: int = 121):
    """Reachable (roll, pitch) grid at a given heave.

    Returns:
        roll [rad] (n,), pitch [rad] (n,), reachable (n, n) bool [pitch index, roll index],
        max |motor angle| (n, n) [rad] (NaN where unreachable).
    """
    p = platform or Platform()
    a = np.linspace(-max_angle, max_angle, n)
    R, Pt = np.meshgrid(a, a)
    b = p.inverse_batch(np.full(R.size, heave), R.ravel(), Pt.ravel())
    reach = b.reachable.reshape(n, n)
    use = np.full(R.size, np.nan)
    use[b.reachable] = np.abs(b.motor_angles[b.reachable]).max(axis=1)
    use = use.reshape(n, n)
    return a, a, reach, use


def heave_range_vs_tilt(platform: Platform | None = None, tilt: np.ndarray | None = None, axis: str = "roll"):
    """Reachable heave interval [m] as a function of a pure roll or pitch [rad]."""
    p = platform or Platform()
    tilt = np.radians(np.linspace(-25, 25, 101)) if tilt is None else np.asarray(tilt)
    h = np.linspace(-0.12, 0.12, 961)
    lo, hi = np.full(len(tilt), np.nan), np.full(len(tilt), np.nan)
    for i, t in enumerate(tilt):
        r, pi = (t, 0.0) if axis == "roll" else (0.0, t)
        ok = p.inverse_batch(h, r, pi).reachable
        if ok.any():
            lo[i], hi[i] = h[ok].min(), h[ok].max()
    return tilt, lo, hi


def jacobian_grid(
    platform: Platform | None = None,
    heave: float = 0.0,
    max_angle: float = math.radians(25),
    n: int = 61,
    eps: float = 1e-6,
):
    """Motor Jacobians d(motor)/d(heave, roll, pitch) over a (roll, pitch) grid, vectorised.

    Returns:
        roll, pitch [rad] (n,), J (n, n, 3, 3) (NaN where unreachable), condition number (n, n).
    """
    p = platform or Platform()
    a = np.linspace(-max_angle, max_angle, n)
    R, Pt = np.meshgrid(a, a)
    base = np.stack([np.full(R.size, heave), R.ravel(), Pt.ravel()], 1)
    J = np.empty((R.size, 3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        plus = p.inverse_batch(*(base + d).T).motor_angles
        minus = p.inverse_batch(*(base - d).T).motor_angles
        J[:, :, j] = (plus - minus) / (2 * eps)
    ok = np.isfinite(J).all(axis=(1, 2))
    cond = np.full(R.size, np.nan)
    cond[ok] = np.linalg.cond(J[ok])
    return a, a, J.reshape(n, n, 3, 3), cond.reshape(n, n)


def motor_rates_at(platform: Platform | None = None, target: Target | None = None) -> dict:
    """Motor speeds [deg/s] needed for 100 mm/s heave, 10 deg/s roll and 10 deg/s pitch at a pose
    (home by default): the largest of the three motors for each."""
    p = platform or Platform()
    J = p.motor_jacobian(target or Target())
    rates = {"heave_100mm_s": 0.1, "roll_10deg_s": math.radians(10), "pitch_10deg_s": math.radians(10)}
    return {k: float(np.degrees(np.max(np.abs(J[:, j] * v)))) for j, (k, v) in enumerate(rates.items())}


def plot_workspace(path: str | Path, platform: Platform | None = None, heaves=(-0.04, -0.02, 0.0, 0.02, 0.04)) -> Path:
    """Figure: reachable roll/pitch regions at several heaves, and heave range vs tilt."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = platform or Platform()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for i, h in enumerate(heaves):
        roll, pitch, reach, _ = tilt_grid(p, h, n=161)
        ax1.contour(
            np.degrees(roll),
            np.degrees(pitch),
            reach.astype(float),
            levels=[0.5],
            colors=[cmap(i / max(1, len(heaves) - 1))],
        )
        ax1.plot([], [], color=cmap(i / max(1, len(heaves) - 1)), label=f"heave {h * 1e3:+.0f} mm")
    ax1.set_xlabel("roll [deg] (+ right side down)")
    ax1.set_ylabel("pitch [deg] (+ nose down)")
    ax1.set_title("Reachable roll/pitch within +/-45 deg motors")
    ax1.set_aspect("equal")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    for axis, color in (("roll", "tab:red"), ("pitch", "tab:brown")):
        t, lo, hi = heave_range_vs_tilt(p, axis=axis)
        ax2.fill_between(np.degrees(t), lo * 1e3, hi * 1e3, color=color, alpha=0.25, label=f"pure {axis}")
    ax2.set_xlabel("tilt [deg]")
    ax2.set_ylabel("reachable heave [mm]")
    ax2.set_title("Heave range vs pure roll / pitch")
    ax2.grid(alpha=0.3)
    ax2.legend()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
