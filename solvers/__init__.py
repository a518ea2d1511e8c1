"""IK solvers for the p3dof platform: one interface, several backends, a registry by name.

>>> import solvers
>>> solvers.available()
['closed-form', 'mink', 'newton', 'pinocchio-qp']
>>> s = solvers.create("pinocchio-qp", max_rate=3.0)
>>> r = s.step(p3dof.Target(heave=0.02), dt=0.01)   # one real-time tick  # doctest: +SKIP

Each backend declares what it needs (every backend uses a Pinocchio model as the referee that
evaluates results); :func:`available` lists only the backends whose dependencies import, and
:func:`create` builds exactly those (the same registry pattern as :mod:`p3dof.registry`).

The package is installed as the top-level ``solvers`` (the product brief fixes that folder); the
marker ``__p3dof__`` lets p3dof detect another distribution's ``solvers`` shadowing it
(``docs/packaging.md``).
"""

from __future__ import annotations

from typing import Any

from p3dof.exceptions import UnknownSolverError
from p3dof.model.kinematics import Platform
from p3dof.registry import Registry, UnknownNameError

from .base import DEFAULT_MAX_RATE, PassivePolicy, Solver
from .results import ActiveLimit, Fallback, LimitKind, PassiveViolation, Result

__all__ = [
    "DEFAULT_MAX_RATE",
    "REGISTRY",
    "ActiveLimit",
    "Fallback",
    "LimitKind",
    "PassivePolicy",
    "PassiveViolation",
    "Result",
    "Solver",
    "available",
    "check_options",
    "create",
]

__p3dof__ = True

REGISTRY: Registry[type[Solver]] = Registry("solver")
REGISTRY.add("closed-form", "solvers.closed_form:ClosedFormSolver", ("pinocchio",), "the paper's recursive method")
REGISTRY.add(
    "mink", "solvers.mink_qp:MinkSolver", ("pinocchio", "mink", "mujoco", "qpsolvers"), "QP diff-IK, mink on MuJoCo"
)
REGISTRY.add("newton", "solvers.newton:NewtonSolver", ("pinocchio",), "Levenberg-Marquardt on [task; closure]")
REGISTRY.add(
    "pinocchio-qp",
    "solvers.pinocchio_qp:PinocchioQPSolver",
    ("pinocchio", "osqp", "scipy"),
    "QP diff-IK, Pinocchio + OSQP set up once",
)


def available() -> list[str]:
    """Names of the solvers whose declared dependencies import (sorted)."""
    return REGISTRY.available()


def create(name: str, platform: Platform | None = None, **options: Any) -> Solver:
    """Instantiate a solver by name.

    Raises:
        UnknownSolverError: The name is not registered (the message lists the available ones).
        UnavailableError: Registered, but a dependency is missing (the message has the install hint).
        InvalidOptionError: An option the solver does not know.
    """
    try:
        cls = REGISTRY.get(name)
    except UnknownNameError:
        raise UnknownSolverError(name, available()) from None
    return cls(platform, **options)


def check_options(name: str, **options: Any) -> None:
    """Validate a solver's name and options without building it (a rig file's ``[solver]``).

    Raises:
        UnknownSolverError, UnavailableError, InvalidOptionError: as :func:`create` would.
    """
    try:
        cls = REGISTRY.get(name)
    except UnknownNameError:
        raise UnknownSolverError(name, available()) from None
    cls.check_options(**options)
