"""IK solvers for the p3dof platform: one interface, several backends, a registry by name.

>>> import solvers
>>> solvers.available()
['closed-form', 'mink', 'newton', 'pinocchio-qp']
>>> s = solvers.create("pinocchio-qp", max_rate=3.0)
>>> r = s.step(p3dof.Target(heave=0.02), dt=0.01)   # one real-time tick  # doctest: +SKIP

Backends register only if their imports work (mink needs mink + mujoco + qpsolvers; pinocchio-qp
needs osqp), like qpsolvers' ``available_solvers``.
"""

from __future__ import annotations

import importlib

from p3dof.exceptions import UnknownSolverError

from .base import DEFAULT_MAX_RATE, Result, Solver

__all__ = ["DEFAULT_MAX_RATE", "Result", "Solver", "available", "create", "register"]

_REGISTRY: dict[str, type[Solver]] = {}
_BACKENDS = (
    ("closed-form", "solvers.closed_form", "ClosedFormSolver", ()),
    ("mink", "solvers.mink_qp", "MinkSolver", ("mink", "mujoco", "qpsolvers")),
    ("newton", "solvers.newton", "NewtonSolver", ("pinocchio",)),
    ("pinocchio-qp", "solvers.pinocchio_qp", "PinocchioQPSolver", ("pinocchio", "osqp")),
)
_UNAVAILABLE: dict[str, str] = {}


def register(cls: type[Solver]) -> type[Solver]:
    """Register a solver class under ``cls.name``."""
    _REGISTRY[cls.name] = cls
    return cls


for _name, _mod, _cls, _deps in _BACKENDS:
    try:
        for _d in _deps:
            importlib.import_module(_d)
        register(getattr(importlib.import_module(_mod), _cls))
    except ImportError as _e:  # pragma: no cover - depends on the installation
        _UNAVAILABLE[_name] = str(_e)


def available() -> list[str]:
    """Names of the solvers whose dependencies import."""
    return sorted(_REGISTRY)


def create(name: str, platform=None, **options) -> Solver:
    """Instantiate a solver by name.

    Raises:
        UnknownSolverError: The name is not registered (the message lists the available ones).
        InvalidOptionError: An option the solver does not know.
    """
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise UnknownSolverError(name, available()) from None
    return cls(platform, **options)
