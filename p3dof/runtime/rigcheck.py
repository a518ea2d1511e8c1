"""Everything a rig file says, validated once at load, the same for ``p3dof rig check`` and every
command that takes ``--rig``.

:meth:`p3dof.Rig.load` checks each value in its own table (types, ranges, units) and the geometry's
home assembly. What needs the higher layers is checked here: the cueing profiles the file names
(the bundled default, a file, or an inline table; per source too), the solver's name and options
(:func:`solvers.check_options`, without building the solver), and a geometry that assembles at home
but cannot move (a rod nearly folded onto its crank, a singular leg): such a rig would load and then
fail at the first step.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from p3dof.exceptions import P3dofError
from p3dof.model.rig import Rig, RigError

__all__ = ["HOME_KNEE_RANGE_DEG", "load_rig", "rig_problems"]

HOME_KNEE_RANGE_DEG = (20.0, 160.0)
"""The knee angle a leg must have at home [deg] (the solvers' default passive range)."""

_MAX_HOME_CONDITION = 1e4
"""The largest condition number of the motor Jacobian at home (above: a singular, degenerate leg)."""


def rig_problems(rig: Rig) -> list[str]:
    """What is wrong with ``rig`` beyond its single values (empty when it is usable), one line each,
    naming the key."""
    from p3dof.cueing import load_profile
    from p3dof.model.kinematics import Platform
    from p3dof.solving import load_solvers

    out: list[str] = []
    for name, prof in [
        ("cueing.profile", rig.cueing),
        *((f"cueing.sources.{k}", v) for k, v in rig.cueing_by_source.items()),
    ]:
        try:
            load_profile(prof)
        except P3dofError as e:
            out.append(f"{name}: {e}")
    solvers = load_solvers()
    try:
        solvers.check_options(rig.solver, limits=rig.limits, **rig.solver_options)
    except P3dofError as e:
        out.append(f"solver: {e}")
    platform = Platform(rig.geometry)
    try:
        home = platform.inverse((0.0, 0.0, 0.0))
    except P3dofError as e:
        out.append(f"geometry: the plate does not assemble at home: {e}")
        return out
    lo, hi = HOME_KNEE_RANGE_DEG
    for n, k in enumerate(np.degrees(home.knee_angles), start=1):
        if not lo <= k <= hi:
            out.append(
                f"geometry: at home the knee of leg {n} is at {k:.1f} deg, outside {lo:g}..{hi:g} deg: the rod is "
                "nearly folded onto (or stretched along) its crank, so the rig cannot move (change l1, l2, R or r)"
            )
            return out
    try:
        cond = float(np.linalg.cond(platform.motor_jacobian((0.0, 0.0, 0.0))))
    except (P3dofError, np.linalg.LinAlgError):
        cond = math.inf
    if not math.isfinite(cond) or cond > _MAX_HOME_CONDITION:
        out.append(
            f"geometry: the mechanism is singular at home (motor Jacobian condition {cond:.3g}); change its lengths"
        )
    return out


def load_rig(path: str | Path) -> Rig:
    """:meth:`Rig.load` plus :func:`rig_problems`.

    Raises:
        RigError: Every problem at once, each naming its key.
    """
    rig = Rig.load(path)
    probs = rig_problems(rig)
    if probs:
        raise RigError(str(rig.path or path), probs)
    return rig
