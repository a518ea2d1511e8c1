"""Workspace analysis: what heave/roll/pitch the platform can reach within the motor limits.

All functions are vectorised over the closed form (``Platform.inverse_batch``). The soft workspace
limit of the pipeline (:class:`WorkspaceLimiter`) is a reachability search and lives here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .exceptions import UnreachableError
from .kinematics import Platform
from .values import Target

__all__ = [
    "Extents",
    "MotorRates",
    "WorkspaceLimiter",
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


@dataclass(frozen=True)
class MotorRates:
    """Largest motor speed [deg/s] needed for a unit task rate at a pose.

    Attributes:
        heave_100mm_s: For 100 mm/s of heave.
        roll_10deg_s: For 10 deg/s of roll.
        pitch_10deg_s: For 10 deg/s of pitch.
    """

    heave_100mm_s: float
    roll_10deg_s: float
    pitch_10deg_s: float

    def as_dict(self) -> dict[str, float]:
        return {
            "heave_100mm_s": self.heave_100mm_s,
            "roll_10deg_s": self.roll_10deg_s,
            "pitch_10deg_s": self.pitch_10deg_s,
        }


def motor_rates_at(platform: Platform | None = None, target: Target | None = None) -> MotorRates:
    """Motor speeds [deg/s] needed for 100 mm/s heave, 10 deg/s roll and 10 deg/s pitch at a pose
    (home by default): the largest of the three motors for each."""
    p = platform or Platform()
    J = p.motor_jacobian(target or Target())
    rates = (0.1, math.radians(10), math.radians(10))
    h, r, pt = (float(np.degrees(np.max(np.abs(J[:, j] * v)))) for j, v in enumerate(rates))
    return MotorRates(h, r, pt)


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


class WorkspaceLimiter:
    """Smooth soft limit of a target into the reachable workspace.

    Along the ray from home through the target, let ``u`` be the target's fraction of the distance
    to the workspace edge. ``u <= knee`` passes unchanged; beyond, ``u`` is compressed by
    ``knee + (L - knee) tanh((u - knee)/(L - knee))`` with ``L = 1 - margin`` — C1-smooth, monotone,
    and always strictly inside.

    The edge along a direction is found with three vectorised closed-form batches on a grid that
    depends only on the direction (in units of :attr:`SCALE`), so one ray always gets the same edge
    and the output is exactly monotone along it; resolution ~1e-4 of the edge distance.
    """

    SCALE = np.array([0.1, 0.5, 0.5])
    """Normalisation of (heave [m], roll [rad], pitch [rad]) for the search grid."""

    def __init__(self, platform: Platform, knee: float = 0.7, margin: float = 0.02) -> None:
        self.platform = platform
        self.knee = knee
        self.L = 1.0 - margin
        self._grid = np.linspace(0.0, 2.0, 33)[1:]
        self._ray = np.linspace(0.0, 1.0, 9)[1:]
        self._last: tuple[np.ndarray, float] | None = None  # (direction, edge) of the last search

    def _reachable(self, pts: np.ndarray) -> np.ndarray:
        return self.platform.reachable(pts[:, 0], pts[:, 1], pts[:, 2])

    def edge_distance(self, direction: np.ndarray) -> float:
        """Normalised distance from home to the workspace edge along a unit ``direction``.

        The same direction always gives the same edge (cached), so the limit is exactly monotone
        along a ray; a direction close to the previous one starts from a narrow bracket around the
        previous edge (two batches instead of three).
        """
        last = self._last
        if last is not None and np.array_equal(last[0], direction):
            return last[1]
        n = direction * self.SCALE
        lam, rounds, lo = self._grid, 3, 0.0
        if last is not None and float(np.dot(last[0], direction)) > 0.999 and 0.0 < last[1] < self._grid[-1]:
            e = last[1]
            lam = np.linspace(0.95 * e, 1.05 * e, 26)
            ok = self._reachable(lam[:, None] * n[None, :])
            if ok[0] and not ok[-1]:
                i = int(np.argmin(ok))
                lam, rounds = np.linspace(lam[i - 1], lam[i], 27)[1:-1], 1
                lo = float(lam[0]) - (lam[1] - lam[0])
            else:
                lam = self._grid
        edge = self._search(n, lam, rounds, lo)
        self._last = (direction.copy(), edge)
        return edge

    def _search(self, n: np.ndarray, lam: np.ndarray, rounds: int, lo: float) -> float:
        for _ in range(rounds):
            ok = self._reachable(lam[:, None] * n[None, :])
            if ok.all():
                return float(lam[-1])
            i = int(np.argmin(ok))
            lo = float(lam[i - 1]) if i > 0 else lo
            hi = float(lam[i])
            lam = np.linspace(lo, hi, 27)[1:-1]
        return lo

    def edge_fraction(self, target: Target) -> float:
        """``u``: 0 at home, 1 on the workspace edge along the ray (> 1 outside)."""
        a = target.as_array() / self.SCALE
        r = float(np.linalg.norm(a))
        if r == 0.0:
            return 0.0
        e = self.edge_distance(a / r)
        return math.inf if e <= 0.0 else r / e

    def __call__(self, target: Target) -> tuple[Target, bool]:
        """(limited target, whether it was compressed)."""
        a = target.as_array()
        if not a.any():
            return target, False
        # untouched if the whole way from home to target / knee is reachable (checked at 8 points:
        # at extreme tilts the reachable set has islands, so the end point alone proves nothing)
        if self._reachable(np.vstack([a, self._ray[:, None] * a[None, :] / self.knee])).all():
            return target, False
        u = self.edge_fraction(target)
        if u <= self.knee:  # grid says inside: verify exactly, never return an unreachable target
            try:
                self.platform.inverse(target)
                return target, False
            except UnreachableError:
                return self.platform.inverse(target, saturate=True).target, True
        k, L = self.knee, self.L
        limited = target.scaled((k + (L - k) * math.tanh((u - k) / (L - k))) / u) if math.isfinite(u) else Target()
        try:
            self.platform.inverse(limited)
        except UnreachableError:  # a hole between grid points: fall back to the exact saturation
            limited = self.platform.inverse(limited, saturate=True).target
        return limited, True
