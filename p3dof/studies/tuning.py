"""Auto-tuning of the cueing on a recording (``p3dof tune``): the classical washout or the MPC.

The search maximises the perceived-motion ``score`` of :mod:`p3dof.cueing.perception` on the recording, run
offline through the whole pipeline (cueing, soft limit, IK, motor model), subject to the rig's
limits: the cost is ``-score`` plus penalties for cueing beyond the workspace edge (the fraction of
time it asked for more than the rig has) and for the fraction of time any motor is commanded beyond
``1 - margin`` of its limit (the workspace's edge is the motor limit: a margin there is a margin to
the edge in every direction, combined poses included, whatever the algorithm). The motor speed and
acceleration limits hold by construction (the pipeline clamps every command; a profile that leans on
the clamps shows up as delay and lower correlation, so it scores worse). The optimiser is scipy's
bounded Nelder-Mead (derivative-free) in normalised coordinates (logarithmic for the MPC's weights,
which matter by ratio), started from the given profile, with a fixed seed for the initial simplex,
so a run is reproducible.

The classical search covers :data:`PARAMETERS` (gains, filter frequencies, tilt cap and rate); the
MPC search :data:`MPC_PARAMETERS` (its weights and its own rate and heave-acceleration bounds; the
horizon is left alone: it sets the solve time, not only the motion).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from p3dof.cueing import Algorithm, Profile
from p3dof.exceptions import InvalidInputError

__all__ = ["ALGORITHMS", "MPC_PARAMETERS", "PARAMETERS", "TuneResult", "evaluate", "tune"]

PARAMETERS: dict[str, tuple[str, str, float, float]] = {
    # name: (section, key, low, high); searched on a linear scale
    "tilt.gain_pitch": ("tilt", "gain_pitch", 0.2, 2.0),
    "tilt.gain_roll": ("tilt", "gain_roll", 0.2, 2.0),
    "tilt.lp_omega_radps": ("tilt", "lp_omega_radps", 1.0, 12.0),
    "tilt.max_tilt_deg": ("tilt", "max_tilt_deg", 3.0, 20.0),
    "tilt.rate_limit_deg_s": ("tilt", "rate_limit_deg_s", 1.0, 12.0),
    "heave.gain": ("heave", "gain", 0.0, 3.0),
    "heave.hp_omega_radps": ("heave", "hp_omega_radps", 0.5, 6.0),
    "rotation.gain_roll": ("rotation", "gain_roll", 0.0, 2.0),
    "rotation.gain_pitch": ("rotation", "gain_pitch", 0.0, 2.0),
    "rotation.hp_omega_radps": ("rotation", "hp_omega_radps", 0.2, 4.0),
}
"""The classical profile's searched keys and their bounds (units in the key names)."""

MPC_PARAMETERS: dict[str, tuple[str, str, float, float]] = {
    # name: (section, key, low, high); weights on a log scale (see _LOG)
    "mpc.weight_force": ("mpc", "weight_force", 0.05, 20.0),
    "mpc.weight_rate": ("mpc", "weight_rate", 0.05, 50.0),
    "mpc.weight_return": ("mpc", "weight_return", 0.01, 10.0),
    "mpc.weight_effort": ("mpc", "weight_effort", 1e-3, 2.0),
    "mpc.rate_limit_deg_s": ("mpc", "rate_limit_deg_s", 2.0, 30.0),
    "mpc.heave_accel_mps2": ("mpc", "heave_accel_mps2", 0.5, 8.0),
}
"""The MPC profile's searched keys (its ``[mpc]`` section) and their bounds."""

ALGORITHMS = {"classical": PARAMETERS, "mpc": MPC_PARAMETERS}
"""The searched keys of each cueing algorithm (``--algorithm``)."""

_LOG = {n for n in MPC_PARAMETERS if ".weight_" in n}


_ALL = {**PARAMETERS, **MPC_PARAMETERS}


def _table(names: tuple[str, ...]) -> dict[str, tuple[str, str, float, float]]:
    return {n: _ALL[n] for n in names}


def _to_value(name: str, u: float, lo: float, hi: float) -> float:
    if name in _LOG:
        return float(lo * (hi / lo) ** u)
    return float(lo + u * (hi - lo))


def _to_unit(name: str, x: float, lo: float, hi: float) -> float:
    if name in _LOG:
        return float(np.clip(math.log(max(x, 1e-12) / lo) / math.log(hi / lo), 0.0, 1.0))
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


@dataclass
class TuneResult:
    """What :func:`tune` found.

    Attributes:
        profile: The best profile; before / after: its quality reports (:class:`CueingQuality`).
        evaluations: Runs made; history: (evaluation, cost, score) of each.
        values: The searched keys' values, before and after.
    """

    profile: Profile
    before: Any
    after: Any
    evaluations: int
    history: list[tuple[int, float, float]] = field(default_factory=list)
    values: dict[str, tuple[float, float]] = field(default_factory=dict)


def _with(profile: Profile, values: dict[str, float]) -> Profile:
    out = copy.deepcopy(profile)
    for name, (sec, key, _lo, _hi) in _table(tuple(values)).items():
        setattr(getattr(out, sec), key, float(values[name]))
    return out


def evaluate(samples: list[Any], profile: Profile, rig: Any, margin: float = 0.1) -> tuple[float, Any]:
    """(cost, quality report) of ``profile`` on ``samples`` with ``rig`` (offline, simulated motors)."""
    from p3dof.cueing.perception import assess_report
    from p3dof.model.kinematics import Platform
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.telemetry import ReplaySource

    pipe = Pipeline(
        ReplaySource(samples, "tune"),
        SimulatedMotors.for_rig(rig),  # the same motor model as `assess` with this rig
        profile=profile,
        platform=Platform(rig.geometry),
        limits=rig.limits,
    )
    rep = pipe.run_offline(progress=False)
    if rep.summary.interrupted:  # Ctrl-C / SIGTERM inside a run: the search stops, nothing is written
        raise KeyboardInterrupt
    q = assess_report(rep, pipe.platform)
    near_edge = np.abs(rep.commanded).max(axis=1) > (1.0 - margin) * rig.geometry.motor_limit
    over = float(near_edge[rep.active].mean()) if rep.active.any() else 0.0
    beyond = q.beyond_edge_s / max(q.duration_s, 1e-9)
    cost = -q.score + 2.0 * beyond + 2.0 * over
    if rep.summary.limit_violations or rep.summary.rate_violations:  # never (clamped), but never accepted
        cost += 10.0
    return cost, q


def _evaluate_job(job: tuple[list[Any], Profile, Any, float]) -> tuple[float, Any]:
    return evaluate(*job)


def tune(
    samples: list[Any],
    profile: Profile,
    rig: Any,
    evaluations: int = 40,
    seed: int = 0,
    margin: float = 0.1,
    parameters: tuple[str, ...] | None = None,
    progress: Callable[[int, float, float], None] | None = None,
    algorithm: str | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> TuneResult:
    """Search the profile's keys (:data:`PARAMETERS`, or :data:`MPC_PARAMETERS` for the MPC) for the
    best score on ``samples``.

    With ``workers`` > 1 (processes) or a Dask ``scheduler`` (:func:`p3dof.parallel.run_map`), the
    runs known in advance — the start and the initial simplex, ``len(parameters) + 1`` of them —
    run at once; the search then takes them in the serial order, so the result (profile, history)
    is the serial run's. (Nelder-Mead is sequential after that: one run depends on the last.)

    Args:
        samples: The recording (telemetry samples).
        profile: The starting point (kept where the search has no key).
        rig: Geometry and limits (:class:`p3dof.model.rig.Rig`).
        evaluations: Runs the search may make (each is one offline pass over ``samples``).
        seed: Seed of the initial simplex (reproducible runs).
        margin: Share of the motor range to keep unused (penalised by the time beyond it).
        parameters: The keys to search (default all of the algorithm's table).
        progress: Called after each run with (evaluation, cost, best cost so far).
        algorithm: ``"classical"`` or ``"mpc"`` (default: the profile's); the result runs it.
        workers, scheduler: Where the initial simplex runs (see above).

    Raises:
        InvalidInputError: No samples, an unknown algorithm or parameter names, fewer than 2
            evaluations.
    """
    from scipy.optimize import minimize

    if not samples:
        raise InvalidInputError("recording", "empty", "has no samples to tune on")
    algorithm = algorithm or profile.algorithm
    if algorithm not in ALGORITHMS:
        raise InvalidInputError("algorithm", algorithm, f"unknown; choose from {', '.join(ALGORITHMS)}")
    table = ALGORITHMS[algorithm]
    names = tuple(parameters or table)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise InvalidInputError("parameters", unknown, f"unknown for {algorithm}; choose from {', '.join(table)}")
    if evaluations < 2:
        raise InvalidInputError("evaluations", evaluations, "must be at least 2")
    profile = copy.deepcopy(profile)
    profile.algorithm = Algorithm(algorithm)
    bounds = [(table[n][2], table[n][3]) for n in names]
    x0 = [float(getattr(getattr(profile, table[n][0]), table[n][1])) for n in names]
    u0 = np.array([_to_unit(n, x, lo, hi) for n, x, (lo, hi) in zip(names, x0, bounds)])

    def values_of(u: np.ndarray) -> dict[str, float]:
        return {n: _to_value(n, float(ui), lo, hi) for n, ui, (lo, hi) in zip(names, u, bounds)}

    history: list[tuple[int, float, float]] = []
    cache: dict[tuple[float, ...], tuple[float, Any]] = {}
    ahead: dict[tuple[float, ...], tuple[float, Any]] = {}  # run in parallel, not yet asked for
    best = [math.inf]

    def cost(u: np.ndarray) -> float:
        u = np.clip(u, 0.0, 1.0)
        key = tuple(np.round(u, 6))
        if key not in cache:
            if len(history) >= evaluations:
                return math.inf  # budget spent: the optimiser stops on maxfev anyway
            c, q = ahead.pop(key) if key in ahead else evaluate(samples, _with(profile, values_of(u)), rig, margin)
            cache[key] = (c, q)
            best[0] = min(best[0], c)
            history.append((len(history) + 1, c, q.score))
            if progress is not None:
                progress(len(history), c, best[0])
        return cache[key][0]

    rng = np.random.default_rng(seed)
    step = 0.15
    simplex = [u0] + [
        np.clip(u0 + step * rng.choice([-1.0, 1.0]) * np.eye(len(names))[i], 0, 1) for i in range(len(names))
    ]
    if workers > 1 or scheduler is not None:
        from p3dof.parallel import run_map

        first = {tuple(np.round(np.clip(u, 0.0, 1.0), 6)): u for u in simplex[: max(1, evaluations)]}
        jobs = [(samples, _with(profile, values_of(np.clip(u, 0.0, 1.0))), rig, margin) for u in first.values()]
        ahead.update(zip(first, run_map(_evaluate_job, jobs, workers=workers, scheduler=scheduler)))
    c0 = cost(u0)
    before = cache[tuple(np.round(u0, 6))][1]
    minimize(
        cost,
        u0,
        method="Nelder-Mead",
        bounds=[(0.0, 1.0)] * len(names),
        options={"maxfev": max(1, evaluations - 1), "initial_simplex": np.array(simplex), "xatol": 1e-3, "fatol": 1e-4},
    )
    key, (cbest, qbest) = min(cache.items(), key=lambda kv: kv[1][0])
    ubest = np.array(key)
    if cbest >= c0:  # nothing better found: keep the starting profile
        ubest, qbest = u0, before
    values = values_of(ubest)
    return TuneResult(
        profile=_with(profile, values),
        before=before,
        after=qbest,
        evaluations=len(history),
        history=history,
        values={n: (float(a), float(b)) for n, a, b in zip(names, x0, [values[n] for n in names])},
    )
