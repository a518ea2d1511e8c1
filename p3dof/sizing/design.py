"""Rig design: sweep the geometry (R, r, l1, l2, motor limit) for the objectives a builder cares
about, find the Pareto front, write the best candidates as rig files (``p3dof design``).

Each candidate is judged with the closed form, vectorised (:meth:`Platform.inverse_batch` and
:func:`p3dof.model.workspace.ray_edge`), so thousands of candidates take seconds:

* ``heave_mm``: pure heave range (up + down) from home; ``roll_deg``, ``pitch_deg``: the smaller of
  the two pure-tilt reaches (left/right, nose down/up) — maximised;
* ``dexterity``: the worst condition number of the motor Jacobian d(theta)/d(heave·s, roll, pitch)
  over a *task grid* (heave within ``task_heave``, roll and pitch within ``task_tilt``; heave
  scaled by s = 1 m / 1 rad so the columns are comparable) — minimised; a candidate that cannot
  reach the whole task grid is infeasible;
* ``torque_Nm``: the worst static holding torque over the task grid for the payload, from virtual
  work (:func:`holding_torques`; the payload only, the links add ~10 %) — minimised;
* ``parasitic_mm``: the largest parasitic plate-centre travel sqrt(x^2 + y^2) over the task grid —
  minimised.

:func:`p3dof.sizing.pareto.pareto_front` keeps the candidates no other beats on every chosen objective; :func:`optimise`
refines a custom objective from the best sample with Nelder-Mead (bounded).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from p3dof.exceptions import GeometryError, InvalidInputError
from p3dof.model.forward import wrap_angles as _wrap
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.kinematics import LIMIT_TOLERANCE, Platform
from p3dof.model.values import STANDARD_GRAVITY as GRAVITY
from p3dof.model.workspace import ray_reach
from p3dof.sizing.pareto import pareto_front

__all__ = [
    "OBJECTIVES",
    "Bounds",
    "DesignResult",
    "evaluate_candidate",
    "evaluate_candidates",
    "holding_torques",
    "optimise",
    "plot_pareto",
    "rig_text",
    "sweep",
    "valid_geometries",
]

OBJECTIVES: dict[str, tuple[str, int]] = {
    # name: (label with unit, +1 maximise / -1 minimise)
    "heave_mm": ("heave range [mm]", +1),
    "roll_deg": ("roll reach [deg]", +1),
    "pitch_deg": ("pitch reach [deg]", +1),
    "dexterity": ("worst Jacobian condition number", -1),
    "torque_Nm": ("worst holding torque [N m]", -1),
    "parasitic_mm": ("worst parasitic travel [mm]", -1),
}
"""The objectives :func:`sweep` computes: label and sense."""

_KEYS = ("R", "r", "l1", "l2", "motor_limit")


@dataclass(frozen=True)
class Bounds:
    """Search box, SI: lengths [m], motor limit [rad]; (lo, hi) each, lo == hi fixes a parameter."""

    R: tuple[float, float]
    r: tuple[float, float]
    l1: tuple[float, float]
    l2: tuple[float, float]
    motor_limit: tuple[float, float]

    def __post_init__(self) -> None:
        for k in _KEYS:
            lo, hi = getattr(self, k)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise InvalidInputError(k, (lo, hi), "bounds must be finite, positive and lo <= hi")
        if self.motor_limit[1] > math.radians(90):
            raise InvalidInputError("motor_limit", self.motor_limit, "at most 90 deg")

    @classmethod
    def around(cls, g: PlatformGeometry, spread: float = 0.2) -> Bounds:
        """+-``spread`` (share) around a geometry's lengths, its motor limit fixed."""

        def pm(v: float) -> tuple[float, float]:
            return (v * (1 - spread), v * (1 + spread))

        return cls(R=pm(g.R), r=pm(g.r), l1=pm(g.l1), l2=pm(g.l2), motor_limit=(g.motor_limit, g.motor_limit))

    def lo_hi(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([getattr(self, k)[0] for k in _KEYS]), np.array([getattr(self, k)[1] for k in _KEYS])


def _geometry(x: Sequence[float]) -> PlatformGeometry | None:
    try:
        return PlatformGeometry(R=x[0], r=x[1], l1=x[2], l2=x[3], motor_limit=x[4])
    except (GeometryError, InvalidInputError):
        return None


def _task_grid(task_heave: float, task_tilt: float, n: int = 3) -> np.ndarray:
    h = np.linspace(-task_heave, task_heave, n)
    a = np.linspace(-task_tilt, task_tilt, n)
    H, R, P = np.meshgrid(h, a, a, indexing="ij")
    return np.stack([H.ravel(), R.ravel(), P.ravel()], 1)


def holding_torques(
    platform: Platform, poses: np.ndarray, payload_kg: float, com_height_m: float, J: np.ndarray | None = None
) -> np.ndarray:
    """Static motor torques [N m] (N, 3) holding a payload at poses (N, 3) (heave [m], roll, pitch
    [rad]) by virtual work: J^T tau = m g grad z_com with J = d(theta)/d(heave, roll, pitch) from the
    closed form and z_com = heave + c cos(roll) cos(pitch), c the centre of mass above the plate
    (``com_height_m`` above the seat pan + the seat pan's height). The payload only: no link masses.
    NaN rows where a pose is out of reach."""
    from p3dof.model.description import SEAT_HEIGHT
    from p3dof.model.workspace import jacobians

    poses = np.atleast_2d(np.asarray(poses, float))
    if J is None:
        J = jacobians(platform, poses)
    c = com_height_m + SEAT_HEIGHT
    r, pt = poses[:, 1], poses[:, 2]
    grad = np.stack([np.ones(len(poses)), -c * np.sin(r) * np.cos(pt), -c * np.cos(r) * np.sin(pt)], 1)
    out = np.full((len(poses), 3), np.nan)
    ok = np.isfinite(J).all(axis=(1, 2))
    if ok.any():
        out[ok] = payload_kg * GRAVITY * np.linalg.solve(np.transpose(J[ok], (0, 2, 1)), grad[ok][:, :, None])[:, :, 0]
    return out


def evaluate_candidate(
    geometry: PlatformGeometry,
    payload_kg: float = 95.0,
    com_height_m: float = 0.30,
    task_heave: float = 0.02,
    task_tilt: float = math.radians(6.0),
) -> dict[str, float]:
    """The objectives of one geometry (:data:`OBJECTIVES`), NaN where it cannot reach the task
    grid (then ``feasible`` is 0). ``com_height_m``: the payload's centre of mass above the seat pan."""
    from p3dof.model.workspace import jacobians, ray_edge

    p = Platform(geometry)
    out: dict[str, float] = {}
    home = np.zeros(3)
    heave = ray_edge(p, home, np.array([[1.0, 0, 0], [-1.0, 0, 0]]), 0.5, coarse=50, iterations=30)
    tilt = np.array([[0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    reach = np.r_[heave, ray_edge(p, home, tilt, 1.2, coarse=48, iterations=30)]
    out["heave_mm"] = float((reach[0] + reach[1]) * 1e3)
    out["roll_deg"] = float(math.degrees(min(reach[2], reach[3])))
    out["pitch_deg"] = float(math.degrees(min(reach[4], reach[5])))
    grid = _task_grid(task_heave, task_tilt)
    base = p.inverse_batch(*grid.T, knees=False)
    feasible = bool(base.reachable.all())
    out["feasible"] = float(feasible)
    if not feasible:
        out.update(dexterity=math.nan, torque_Nm=math.nan, parasitic_mm=math.nan)
        return out
    J = jacobians(p, grid)
    if not np.isfinite(J).all():
        out.update(feasible=0.0, dexterity=math.nan, torque_Nm=math.nan, parasitic_mm=math.nan)
        return out
    out["dexterity"] = float(np.linalg.cond(J).max())  # heave column per metre, tilts per radian
    out["torque_Nm"] = float(np.abs(holding_torques(p, grid, payload_kg, com_height_m, J)).max())
    out["parasitic_mm"] = float(np.hypot(base.x, base.y).max() * 1e3)
    return out


# ------------------------------------------------------------ many candidates at once (issue 27)
class _Candidates:
    """The closed form over candidates x poses: the operations of
    :class:`p3dof.model.batch.BatchClosedForm` (``plate``, ``legs``, ``reachable``, and ``inverse``
    with ``knees=False``) with the geometry as arrays, legs-major (3, C, P), so one numpy call serves
    a chunk of candidates (the per-candidate code, :func:`evaluate_candidate`, is the reference the
    tests compare with)."""

    def __init__(self, x: np.ndarray) -> None:
        col = [x[:, i][None, :, None] for i in range(5)]  # (1, C, 1)
        self.R, self.r, self.l1, self.l2, self.lim = col
        gap = self.R - self.l1 - self.r
        self.h0 = np.sqrt(self.l2**2 - gap**2)
        a = np.asarray(PlatformGeometry().azimuths)  # the symmetric layout (the only one supported)
        ux, uy = np.cos(a)[:, None, None], np.sin(a)[:, None, None]  # (3, 1, 1)
        self.ux, self.uy = ux, uy
        self.cx, self.cy = self.r * ux, self.r * uy  # C_n in P, (3, C, 1)

    def solve(self, heave: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> tuple[np.ndarray, ...]:
        """Poses (C, P): x, y (C, P), reach ratio and home-branch motor angles (3, C, P)."""
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        cx, cy, ux, uy = self.cx, self.cy, self.ux, self.uy
        srsp, srcp = sr * sp, sr * cp
        qx = cx * cp + cy * srsp
        qy = cy * cr
        qz = cy * srcp - cx * sp
        alpha = (ux * qx + uy * qy).sum(axis=0)
        beta = (ux * qy - uy * qx).sum(axis=0)
        yaw = np.arctan2(-beta, alpha)
        cyw, syw = np.cos(yaw), np.sin(yaw)
        Qx = cyw * qx - syw * qy
        Qy = syw * qx + cyw * qy
        t = ux * Qy - uy * Qx
        x = (2.0 / 3.0) * (uy * t).sum(axis=0)
        y = -(2.0 / 3.0) * (ux * t).sum(axis=0)
        z = heave + self.h0[0]
        Cx, Cy, Cz = x + Qx, y + Qy, z + qz
        din = self.R - (ux * Cx + uy * Cy)
        D = np.hypot(din, Cz)
        ratio = (D * D + self.l1**2 - self.l2**2) / (2.0 * self.l1 * D)
        t1 = np.arctan2(Cz, din) - np.arccos(np.clip(ratio, -1.0, 1.0))
        return x, y, ratio, _wrap(t1)

    def reachable(self, heave: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
        """(C, P) bool: :meth:`Platform.reachable` per candidate."""
        with np.errstate(invalid="ignore", over="ignore"):
            _, _, ratio, t1 = self.solve(heave, roll, pitch)
            ok = (np.abs(ratio) <= 1.0) & (np.abs(t1) <= self.lim + LIMIT_TOLERANCE)
        return np.asarray(ok[0] & ok[1] & ok[2])

    def motors(self, heave: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> tuple[np.ndarray, ...]:
        """Motor angles (C, P, 3) (NaN where out of reach, as :meth:`Platform.inverse_batch`), x, y
        (C, P) and reachable (C, P)."""
        with np.errstate(invalid="ignore", over="ignore"):
            x, y, ratio, t1 = self.solve(heave, roll, pitch)
            rod_bad = ~(np.abs(ratio) <= 1.0)
            lim_bad = ~rod_bad & ~(np.abs(t1) <= self.lim + LIMIT_TOLERANCE)
        ok = ~(rod_bad.any(axis=0) | lim_bad.any(axis=0)) & np.isfinite(x)
        t1 = np.clip(t1, -self.lim, self.lim)
        m = np.where(ok[None], t1, np.nan)
        return np.moveaxis(m, 0, -1), np.where(ok, x, np.nan), np.where(ok, y, np.nan), ok

    def ray_edge(self, direction: np.ndarray, max_distance: float, coarse: int, iterations: int) -> np.ndarray:
        """:func:`p3dof.model.workspace.ray_edge` from home along ``direction`` (k, 3) for every
        candidate, (C, k)."""
        n = (self.R.shape[1], len(direction))
        d = [direction[:, j][None, :] for j in range(3)]

        def ok(t: np.ndarray) -> np.ndarray:
            return self.reachable(t * d[0], t * d[1], t * d[2])

        return ray_reach(ok, n, max_distance, coarse, iterations)


def valid_geometries(x: np.ndarray) -> np.ndarray:
    """(C,) bool: which rows of ``x`` (C, 5) [R, r, l1, l2, motor_limit] (SI) make a
    :class:`PlatformGeometry` (its checks, vectorised)."""
    x = np.asarray(x, float)
    with np.errstate(invalid="ignore", over="ignore"):
        L = x[:, :4]
        ok = (np.isfinite(L) & (L > 0.0) & (L <= 100.0)).all(axis=1)
        lim = x[:, 4]
        ok &= np.isfinite(lim) & (lim > 0.0) & (lim <= math.pi / 2)
        R, r, l1, l2 = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        ok &= (np.abs(R - l1 - r) < l2) & (r < R + l1 + l2)
    return np.asarray(ok, bool)


def evaluate_candidates(
    x: np.ndarray,
    payload_kg: float = 95.0,
    com_height_m: float = 0.30,
    task_heave: float = 0.02,
    task_tilt: float = math.radians(6.0),
    *,
    chunk: int = 2048,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """:func:`evaluate_candidate` for many geometries at once: ``x`` (C, 5) [R, r, l1, l2,
    motor_limit] (SI) -> each objective of :data:`OBJECTIVES` and ``feasible`` as arrays (C,) (NaN
    and 0 for a row that is not a valid geometry). Evaluated ``chunk`` candidates at a time (arrays
    candidates x poses); ``progress(done, total)`` after each chunk."""
    from p3dof.model.description import SEAT_HEIGHT

    x = np.atleast_2d(np.asarray(x, float))
    n = len(x)
    out = {k: np.full(n, np.nan) for k in OBJECTIVES}
    out["feasible"] = np.zeros(n)
    valid = valid_geometries(x)
    grid = _task_grid(task_heave, task_tilt)
    heave_dirs = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    tilt_dirs = np.array([[0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    c = com_height_m + SEAT_HEIGHT
    r_, pt = grid[:, 1], grid[:, 2]
    grad = np.stack([np.ones(len(grid)), -c * np.sin(r_) * np.cos(pt), -c * np.cos(r_) * np.sin(pt)], 1)
    eps = 1e-6
    for s in range(0, n, max(1, chunk)):
        idx = np.flatnonzero(valid[s : s + chunk]) + s
        if len(idx):
            b = _Candidates(x[idx])
            reach = np.concatenate([b.ray_edge(heave_dirs, 0.5, 50, 30), b.ray_edge(tilt_dirs, 1.2, 48, 30)], axis=1)
            out["heave_mm"][idx] = (reach[:, 0] + reach[:, 1]) * 1e3
            out["roll_deg"][idx] = np.degrees(np.minimum(reach[:, 2], reach[:, 3]))
            out["pitch_deg"][idx] = np.degrees(np.minimum(reach[:, 4], reach[:, 5]))
            P = np.broadcast_to(grid[None], (len(idx), *grid.shape))
            _, bx, by, ok = b.motors(P[..., 0], P[..., 1], P[..., 2])
            J = np.empty((len(idx), len(grid), 3, 3))
            for j in range(3):
                d = np.zeros(3)
                d[j] = eps
                plus = b.motors(*(P + d).transpose(2, 0, 1))[0]
                minus = b.motors(*(P - d).transpose(2, 0, 1))[0]
                J[..., j] = (plus - minus) / (2 * eps)
            feas = ok.all(axis=1) & np.isfinite(J).all(axis=(1, 2, 3))
            fi = idx[feas]
            out["feasible"][fi] = 1.0
            if len(fi):
                Jf = J[feas]
                out["dexterity"][fi] = np.linalg.cond(Jf).max(axis=1)
                tau = payload_kg * GRAVITY * np.linalg.solve(np.swapaxes(Jf, -1, -2), grad[None, :, :, None])[..., 0]
                out["torque_Nm"][fi] = np.abs(tau).max(axis=(1, 2))
                out["parasitic_mm"][fi] = np.hypot(bx[feas], by[feas]).max(axis=1) * 1e3
        if progress is not None:
            progress(min(s + chunk, n), n)
    return out


@dataclass
class DesignResult:
    """A sweep: the candidates (N, 5) [R, r, l1, l2, motor_limit] (SI), their objectives, which are
    feasible and on the Pareto front, the chosen objectives, and the ranking of the front."""

    x: np.ndarray
    values: dict[str, np.ndarray]
    feasible: np.ndarray
    pareto: np.ndarray
    objectives: tuple[str, ...]
    reference: dict[str, float] = field(default_factory=dict)
    ranked: list[int] = field(default_factory=list)

    def geometry(self, i: int) -> PlatformGeometry:
        g = _geometry(self.x[i])
        assert g is not None
        return g


def sweep(
    bounds: Bounds,
    n: int = 2000,
    seed: int = 0,
    objectives: Sequence[str] = tuple(OBJECTIVES),
    payload_kg: float = 95.0,
    com_height_m: float = 0.30,
    task_heave: float = 0.02,
    task_tilt: float = math.radians(6.0),
    reference: PlatformGeometry | None = None,
    progress: Callable[[int, int], None] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> DesignResult:
    """Sample ``n`` geometries in ``bounds`` (a scrambled Sobol sequence, reproducible with
    ``seed``), evaluate them (:func:`evaluate_candidates`: candidates x poses arrays, in chunks;
    ``workers`` processes or the Dask cluster at ``scheduler`` share the chunks, see
    :func:`p3dof.parallel.run_map`; the result does not depend on either), and find the Pareto
    front over ``objectives``. ``progress(done, n)`` after each chunk.

    Raises:
        InvalidInputError: Unknown objectives, n < 2.
    """
    from scipy.stats import qmc

    unknown = [o for o in objectives if o not in OBJECTIVES]
    if unknown or not objectives:
        raise InvalidInputError("objectives", list(objectives), f"choose from {', '.join(OBJECTIVES)}")
    if n < 2:
        raise InvalidInputError("candidates", n, "at least 2")
    lo, hi = bounds.lo_hi()
    u = qmc.Sobol(5, scramble=True, seed=seed).random_base2(math.ceil(math.log2(n)))[:n]
    x = lo + u * (hi - lo)
    values = _evaluate_all(x, (payload_kg, com_height_m, task_heave, task_tilt), workers, scheduler, progress)
    feasible = values.pop("feasible") > 0.5
    cols = np.stack([values[o] for o in objectives], 1)
    cols[~feasible] = np.nan
    front = pareto_front(cols, [OBJECTIVES[o][1] for o in objectives])
    ref = evaluate_candidate(reference, payload_kg, com_height_m, task_heave, task_tilt) if reference else {}
    res = DesignResult(x, values, feasible, front, tuple(objectives), ref)
    res.ranked = _rank(res)
    return res


_CHUNK = 1024
"""Candidates per numpy chunk (and per task for the workers: 4 x this)."""


def _evaluate_chunk(job: tuple[np.ndarray, tuple[float, float, float, float]]) -> dict[str, np.ndarray]:
    x, (payload_kg, com_height_m, task_heave, task_tilt) = job
    return evaluate_candidates(x, payload_kg, com_height_m, task_heave, task_tilt, chunk=_CHUNK)


def _evaluate_all(
    x: np.ndarray,
    params: tuple[float, float, float, float],
    workers: int,
    scheduler: str | None,
    progress: Callable[[int, int], None] | None,
) -> dict[str, np.ndarray]:
    from p3dof.parallel import run_map

    n = len(x)
    size = _CHUNK if workers == 1 and scheduler is None else 4 * _CHUNK
    starts = list(range(0, n, size))
    jobs = [(x[s : s + size], params) for s in starts]

    def said(done: int, total: int) -> None:  # chunks -> candidates (the last chunk may be short)
        if progress is not None:
            progress(n if done == total else min(n, done * size), n)

    parts = run_map(_evaluate_chunk, jobs, workers=workers, scheduler=scheduler, progress=said)
    return {k: np.concatenate([p[k] for p in parts]) for k in (*OBJECTIVES, "feasible")}


def _rank(res: DesignResult) -> list[int]:
    """The front ordered by the mean over the objectives of the candidate's normalised standing
    (0 worst .. 1 best among the feasible)."""
    idx = np.flatnonzero(res.pareto)
    if not len(idx):
        return []
    score = np.zeros(len(idx))
    for o in res.objectives:
        v = res.values[o][res.feasible]
        lo, hi = np.nanmin(v), np.nanmax(v)
        s = (res.values[o][idx] - lo) / (hi - lo) if hi > lo else np.ones(len(idx))
        score += s if OBJECTIVES[o][1] > 0 else 1 - s
    return [int(i) for i in idx[np.argsort(-score)]]


def optimise(
    bounds: Bounds,
    objective: Callable[[PlatformGeometry], float],
    n: int = 256,
    seed: int = 0,
    refine: int = 200,
) -> tuple[PlatformGeometry, float]:
    """Maximise a custom ``objective(geometry)`` in ``bounds``: the best of ``n`` Sobol samples,
    then a bounded Nelder-Mead refinement (``refine`` evaluations). Invalid geometries and
    non-finite values count as -inf. Returns the best geometry and its value."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    lo, hi = bounds.lo_hi()

    def f(u: np.ndarray) -> float:
        g = _geometry(lo + np.clip(u, 0, 1) * (hi - lo))
        if g is None:
            return math.inf
        try:
            v = float(objective(g))
        except (GeometryError, InvalidInputError, ArithmeticError):
            return math.inf
        return -v if math.isfinite(v) else math.inf

    u = qmc.Sobol(5, scramble=True, seed=seed).random_base2(math.ceil(math.log2(n)))[:n]
    costs = np.array([f(ui) for ui in u])
    if not np.isfinite(costs).any():
        raise InvalidInputError("bounds", bounds, "no valid geometry with a finite objective in the box")
    best = u[int(np.argmin(costs))]
    free = hi > lo
    opts: Any = {"maxfev": refine, "xatol": 1e-7, "fatol": 1e-12}

    def g_free(v: np.ndarray) -> float:  # fixed parameters stay where the sample had them
        return f(np.where(free, np.clip(v, 0, 1), best))

    res = minimize(
        g_free,
        best,
        method="Nelder-Mead",
        bounds=[(0.0, 1.0)] * 5,
        options=opts,
    )
    ub = np.where(free, np.clip(res.x, 0, 1), best)
    g = _geometry(lo + ub * (hi - lo))
    assert g is not None
    return g, -f(ub)


def rig_text(geometry: PlatformGeometry, name: str, comment: str = "") -> str:
    """A rig file (the commented template) with this geometry."""
    import re

    from p3dof.model.rig import template

    text = template()
    values = {
        "R_mm": geometry.R * 1e3,
        "r_mm": geometry.r * 1e3,
        "l1_mm": geometry.l1 * 1e3,
        "l2_mm": geometry.l2 * 1e3,
        "motor_limit_deg": math.degrees(geometry.motor_limit),
    }
    for key, v in values.items():
        text = re.sub(rf"^{key} = [^\s#]+", f"{key} = {v:.2f}", text, count=1, flags=re.M)
    text = re.sub(r'^name = "[^"]*"', f'name = "{name}"', text, count=1, flags=re.M)
    return (f"# {comment}\n" if comment else "") + text


def plot_pareto(res: DesignResult, path: str | Path, title: str = "") -> Path:
    """``pareto.png``: every pair of the chosen objectives, all feasible candidates in grey, the
    Pareto front in colour, the reference rig (Table I) as a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obj = res.objectives
    k = len(obj)
    pairs = [(a, b) for i, a in enumerate(obj) for b in obj[i + 1 :]] or [(obj[0], obj[0])]
    cols = min(3, len(pairs))
    rows = math.ceil(len(pairs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
    f, pf = res.feasible, res.pareto
    top = res.ranked[:5]
    for ax, (a, b) in zip(axes.ravel(), pairs):
        ax.scatter(res.values[a][f], res.values[b][f], s=4, color="0.75", label="feasible candidates")
        ax.scatter(res.values[a][pf], res.values[b][pf], s=9, color="tab:red", label="Pareto front")
        ax.scatter(res.values[a][top], res.values[b][top], s=40, facecolors="none", edgecolors="k", label="best 5")
        if res.reference and np.isfinite(res.reference.get(a, np.nan)):
            ax.scatter([res.reference[a]], [res.reference[b]], marker="*", s=160, color="tab:blue", label="this rig")
        ax.set_xlabel(OBJECTIVES[a][0], fontsize=8)
        ax.set_ylabel(OBJECTIVES[b][0], fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(pairs) :]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7, loc="best")
    fig.suptitle(
        title
        or f"rig design: {int(f.sum())} feasible of {len(f)} candidates, {int(pf.sum())} on the front over {k} objectives"
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    p = Path(path)
    fig.savefig(p, dpi=100)
    plt.close(fig)
    return p
