"""Workspace analysis: what heave/roll/pitch the platform can reach within the motor limits.

All functions are vectorised over the closed form (``Platform.inverse_batch``). The soft workspace
limit of the pipeline (:class:`WorkspaceLimiter`) is a reachability search and lives here too.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.exceptions import UnreachableError
from p3dof.model.kinematics import Platform
from p3dof.model.values import Target

__all__ = [
    "Extents",
    "MotorRates",
    "WorkspaceLimiter",
    "extents",
    "heave_range_vs_tilt",
    "jacobian_grid",
    "jacobians",
    "motor_rates_at",
    "plot_workspace",
    "ray_edge",
    "ray_reach",
    "tilt_boundary",
    "tilt_grid",
    "workspace_figure",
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


def tilt_grid(
    platform: Platform | None = None, heave: float = 0.0, max_angle: float = math.radians(30), n: int = 121
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reachable (roll, pitch) grid at a given heave.

    Returns:
        roll [rad] (n,), pitch [rad] (n,), reachable (n, n) bool [pitch index, roll index],
        max ``|motor angle|`` (n, n) [rad] (NaN where unreachable).
    """
    p = platform or Platform()
    a = np.linspace(-max_angle, max_angle, n)
    R, Pt = np.meshgrid(a, a)
    b = p.inverse_batch(np.full(R.size, heave), R.ravel(), Pt.ravel(), knees=False)
    reach = b.reachable.reshape(n, n)
    use = np.full(R.size, np.nan)
    use[b.reachable] = np.abs(b.motor_angles[b.reachable]).max(axis=1)
    return a, a, reach, use.reshape(n, n)


def ray_edge(
    platform: Platform,
    base: np.ndarray,
    direction: np.ndarray,
    max_distance: float,
    coarse: int = 64,
    iterations: int = 40,
) -> np.ndarray:
    """Distance along each ray from ``base`` (N, 3) in ``direction`` (N, 3) (heave [m], roll, pitch
    [rad]) to the first unreachable point, vectorised: a coarse scan then bisection to
    ``max_distance * 2**-iterations``. Rays whose base is unreachable give 0; rays reachable all
    the way give ``max_distance``. (The reachable set is not star-shaped at extreme tilts, so the
    first exit is the edge a soft limit or a saturation from ``base`` meets.)"""
    base = np.atleast_2d(np.asarray(base, float))
    d = np.atleast_2d(np.asarray(direction, float))
    n = max(len(base), len(d))
    base = np.broadcast_to(base, (n, 3))
    d = np.broadcast_to(d, (n, 3))

    def ok(t: np.ndarray) -> np.ndarray:
        pts = base + t[:, None] * d
        return p.reachable(pts[:, 0], pts[:, 1], pts[:, 2])

    p = platform
    return ray_reach(ok, n, max_distance, coarse, iterations)


def ray_reach(
    ok: Callable[[np.ndarray], np.ndarray],
    shape: int | tuple[int, ...],
    max_distance: float,
    coarse: int,
    iterations: int,
) -> np.ndarray:
    """How far each of a batch of rays stays reachable: ``ok(t)`` says, for distances ``t`` of the
    given ``shape``, which rays are still inside. A coarse scan finds the first step outside, then
    ``iterations`` bisections; a ray that starts outside reaches 0, one never left ``max_distance``.
    (:func:`ray_edge` for one platform; :mod:`p3dof.sizing.design` for many candidates at once.)"""
    lo = np.zeros(shape)
    hi = np.full(shape, max_distance)
    open_ = ok(lo)  # rays that start inside
    found = ~open_
    hi[found] = 0.0
    for k in range(1, coarse + 1):
        t = np.full(shape, max_distance * k / coarse)
        r = ok(t)
        newly = ~found & ~r
        hi[newly] = t[newly]
        found |= newly
        lo = np.where(~found, t, lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        r = ok(mid)
        active = open_ & (hi < max_distance)
        lo = np.where(active & r, mid, lo)
        hi = np.where(active & ~r, mid, hi)
    return np.asarray(np.where(open_, np.where(hi >= max_distance, max_distance, lo), 0.0))


def tilt_boundary(
    platform: Platform | None = None, heave: float = 0.0, n: int = 360, max_angle: float = math.radians(60)
) -> tuple[np.ndarray, np.ndarray]:
    """The edge of the reachable (roll, pitch) region at ``heave`` [m], seen from zero tilt: for
    ``n`` directions, the first unreachable tilt along the ray (bisection to ~1e-12 rad, not a grid
    staircase). Returns roll, pitch [rad], each (n + 1,), closed."""
    p = platform or Platform()
    th = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    d = np.stack([np.zeros(n), np.cos(th), np.sin(th)], axis=1)
    r = ray_edge(p, np.array([heave, 0.0, 0.0]), d, max_angle)
    roll, pitch = r * np.cos(th), r * np.sin(th)
    return np.r_[roll, roll[:1]], np.r_[pitch, pitch[:1]]


def heave_range_vs_tilt(
    platform: Platform | None = None, tilt: np.ndarray | None = None, axis: str = "roll"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reachable heave interval [m] (lower, upper edge by bisection from heave 0) as a function of
    a pure roll or pitch [rad]; NaN where zero heave is not reachable at that tilt."""
    p = platform or Platform()
    tilt = np.radians(np.linspace(-25, 25, 101)) if tilt is None else np.asarray(tilt, float)
    if axis not in ("roll", "pitch"):
        raise ValueError(f"axis must be 'roll' or 'pitch', got {axis!r}")
    col = 1 if axis == "roll" else 2
    base = np.zeros((len(tilt), 3))
    base[:, col] = tilt
    up = ray_edge(p, base, np.array([1.0, 0.0, 0.0]), 0.5)
    down = ray_edge(p, base, np.array([-1.0, 0.0, 0.0]), 0.5)
    inside = p.reachable(base[:, 0], base[:, 1], base[:, 2])
    return tilt, np.where(inside, -down, np.nan), np.where(inside, up, np.nan)


def jacobians(platform: Platform, poses: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Motor Jacobians d(motor)/d(heave, roll, pitch) at poses (N, 3), (N, 3, 3), by central
    differences of the vectorised closed form; NaN where a pose (or its neighbourhood) is out of reach."""
    poses = np.atleast_2d(np.asarray(poses, float))
    J = np.empty((len(poses), 3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = eps
        plus = platform.inverse_batch(*(poses + d).T, knees=False).motor_angles
        minus = platform.inverse_batch(*(poses - d).T, knees=False).motor_angles
        J[:, :, j] = (plus - minus) / (2 * eps)
    return J


def jacobian_grid(
    platform: Platform | None = None,
    heave: float = 0.0,
    max_angle: float = math.radians(25),
    n: int = 61,
    eps: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Motor Jacobians d(motor)/d(heave, roll, pitch) over a (roll, pitch) grid, vectorised.

    Returns:
        roll, pitch [rad] (n,), J (n, n, 3, 3) (NaN where unreachable), condition number (n, n).
    """
    p = platform or Platform()
    a = np.linspace(-max_angle, max_angle, n)
    R, Pt = np.meshgrid(a, a)
    base = np.stack([np.full(R.size, heave), R.ravel(), Pt.ravel()], 1)
    J = jacobians(p, base, eps)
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


def workspace_figure(
    platform: Platform | None = None, heaves: tuple[float, ...] = (-0.04, -0.02, 0.0, 0.02, 0.04)
) -> Any:
    """A matplotlib Figure: the edge of the reachable roll/pitch region at several heaves (exact,
    by bisection along rays from zero tilt) and the reachable heave range vs pure roll / pitch.
    (Notebooks show it inline; :func:`plot_workspace` saves it.)"""
    import matplotlib.pyplot as plt

    p = platform or Platform()
    lim = math.degrees(p.geometry.motor_limit)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for i, h in enumerate(heaves):
        roll, pitch = tilt_boundary(p, h)
        c = cmap(i / max(1, len(heaves) - 1))
        ax1.plot(np.degrees(roll), np.degrees(pitch), color=c, lw=1.4, label=f"heave {h * 1e3:+.0f} mm")
    ax1.axhline(0, color="0.7", lw=0.6)
    ax1.axvline(0, color="0.7", lw=0.6)
    ax1.set_xlabel("roll [deg]  (+ right side down)")
    ax1.set_ylabel("pitch [deg]  (+ nose down)")
    ax1.set_title(f"Edge of the reachable roll/pitch region (motors +/-{lim:.0f} deg)")
    ax1.set_aspect("equal")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    for axis, color in (("roll", "tab:red"), ("pitch", "tab:brown")):
        t, lo, hi = heave_range_vs_tilt(p, axis=axis)
        sign = "+ right side down" if axis == "roll" else "+ nose down"
        ax2.fill_between(np.degrees(t), lo * 1e3, hi * 1e3, color=color, alpha=0.25, label=f"pure {axis} ({sign})")
        ax2.plot(np.degrees(t), lo * 1e3, color=color, lw=0.8)
        ax2.plot(np.degrees(t), hi * 1e3, color=color, lw=0.8)
    ax2.set_xlabel("tilt [deg]  (roll: + right side down; pitch: + nose down)")
    ax2.set_ylabel("reachable heave [mm]")
    ax2.set_title("Heave range vs pure roll / pitch")
    ax2.grid(alpha=0.3)
    ax2.legend()
    return fig


def plot_workspace(
    path: str | Path, platform: Platform | None = None, heaves: tuple[float, ...] = (-0.04, -0.02, 0.0, 0.02, 0.04)
) -> Path:
    """Save :func:`workspace_figure` as a PNG (Agg backend, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = workspace_figure(platform, heaves)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


class WorkspaceLimiter:
    """Smooth soft limit of a target into the reachable workspace.

    Along the ray from home through the target, let ``u`` be the target's fraction of the distance
    to the workspace edge. ``u <= knee`` passes unchanged; beyond, ``u`` is compressed by
    ``knee + (L - knee) tanh((u - knee)/(L - knee))`` with ``L = 1 - margin`` — C1-smooth, monotone,
    and always strictly inside.

    The edge along a direction is the first unreachable point of a fixed grid (in units of
    :attr:`SCALE`; at extreme tilts the reachable set has islands, so the first one matters), then
    bisection between it and the point before; for a given search start the result depends only on
    the direction, so the output is monotone along a ray; resolution ~1e-4 of the edge distance.
    The points are checked one at a time in plain floats (:meth:`Platform.reachable_one`).
    """

    SCALE = np.array([0.1, 0.5, 0.5])
    """Normalisation of (heave [m], roll [rad], pitch [rad]) for the search grid."""

    def __init__(self, platform: Platform, knee: float = 0.7, margin: float = 0.02) -> None:
        self.platform = platform
        self.knee = knee
        self.L = 1.0 - margin
        self._grid = np.linspace(0.0, 2.0, 33)[1:]
        # target / knee first (when the limit engages, it is the point that fails), then the
        # target, then the rest of the way from home
        ray = np.linspace(0.0, 1.0, 9)[1:] / knee
        self._precheck = np.r_[ray[-1], 1.0, ray[-2::-1]]
        self._last: tuple[np.ndarray, float] | None = None  # (direction, edge) of the last search

    def _first_unreachable(self, lam: np.ndarray, n: np.ndarray) -> int:
        """Index of the first ``lam[i] * n`` (a (heave, roll, pitch) point) that is not reachable,
        or -1: the points are checked one by one in plain floats and the scan stops there (a
        batch would check all of them; the answer is the same)."""
        one = self.platform.reachable_one
        nh, nr, np_ = (float(v) for v in n)
        for i, x in enumerate(lam.tolist()):
            if not one(x * nh, x * nr, x * np_):
                return i
        return -1

    def edge_distance(self, direction: np.ndarray) -> float:
        """Normalised distance from home to the workspace edge along a unit ``direction``.

        The same direction always gives the same edge (cached), so the limit is exactly monotone
        along a ray; a direction close to the previous one starts from a narrow bracket around the
        previous edge.
        """
        last = self._last
        if last is not None and np.array_equal(last[0], direction):
            return last[1]
        n = direction * self.SCALE
        edge = None
        if last is not None and float(np.dot(last[0], direction)) > 0.999 and 0.0 < last[1] < self._grid[-1]:
            lo, hi = 0.95 * last[1], 1.05 * last[1]
            if self._reachable_at(lo, n) and not self._reachable_at(hi, n):
                edge = self._bisect(n, lo, hi, 10)  # resolution 1e-4 of the edge
        if edge is None:
            edge = self._search(n)
        self._last = (direction.copy(), edge)
        return edge

    def _reachable_at(self, lam: float, n: np.ndarray) -> bool:
        return self.platform.reachable_one(lam * float(n[0]), lam * float(n[1]), lam * float(n[2]))

    def _search(self, n: np.ndarray) -> float:
        """The edge from scratch: the first unreachable point of the fixed grid, then bisection
        between it and the point before (10 halvings: ~6e-5 in normalised units)."""
        lam = self._grid
        i = self._first_unreachable(lam, n)
        if i < 0:
            return float(lam[-1])
        lo = float(lam[i - 1]) if i > 0 else 0.0
        return self._bisect(n, lo, float(lam[i]), 10)

    def _bisect(self, n: np.ndarray, lo: float, hi: float, steps: int) -> float:
        """Last reachable ``lam`` of a bracket (``lo`` reachable or home, ``hi`` not)."""
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            if self._reachable_at(mid, n):
                lo = mid
            else:
                hi = mid
        return lo

    def edge_fraction(self, target: Target) -> float:
        """``u``: 0 at home, 1 on the workspace edge along the ray (> 1 outside)."""
        a = target.as_array() / self.SCALE
        r = float(np.linalg.norm(a))
        if r == 0.0:
            return 0.0
        e = self.edge_distance(a / r)
        return math.inf if e <= 0.0 else r / e

    beyond_edge = False
    """Whether the last target was beyond the workspace edge (``u`` >= 1: compressed inside)."""

    def __call__(self, target: Target) -> tuple[Target, bool]:
        """(limited target, whether it was compressed); :attr:`beyond_edge` says if it was outside."""
        self.beyond_edge = False
        a = target.as_array()
        if not a.any():
            return target, False
        # untouched if the whole way from home to target / knee is reachable (checked at 8 points:
        # at extreme tilts the reachable set has islands, so the end point alone proves nothing)
        if self._first_unreachable(self._precheck, a) < 0:
            return target, False
        u = self.edge_fraction(target)
        if u <= self.knee:  # grid says inside: verify exactly, never return an unreachable target
            try:
                self.platform.inverse(target)
                return target, False
            except UnreachableError:
                self.beyond_edge = True
                return self.platform.inverse(target, saturate=True).target, True
        self.beyond_edge = u >= 1.0
        k, L = self.knee, self.L
        limited = target.scaled((k + (L - k) * math.tanh((u - k) / (L - k))) / u) if math.isfinite(u) else Target()
        try:
            self.platform.inverse(limited)
        except UnreachableError:  # a hole between grid points: fall back to the exact saturation
            limited = self.platform.inverse(limited, saturate=True).target
        return limited, True
