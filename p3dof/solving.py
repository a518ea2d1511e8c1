"""The bridge from the library to the IK backends of the top-level ``solvers`` package.

``solvers`` is a top-level name (the product brief fixes the folder, ``docs/packaging.md``); another
distribution could install a package of the same name. Ours carries the marker ``__p3dof__``, and
p3dof reaches the backends only through :func:`load_solvers`, which checks it.
"""

from __future__ import annotations

from typing import Any

from p3dof.exceptions import P3dofError

__all__ = ["load_solvers"]


def load_solvers() -> Any:
    """The ``solvers`` package of this distribution (the IK backends).

    Raises:
        P3dofError: Another ``solvers`` package shadows p3dof's (the message names its path).
    """
    import solvers

    if not getattr(solvers, "__p3dof__", False):
        raise P3dofError(
            f"the 'solvers' package at {getattr(solvers, '__file__', '?')} is not p3dof's (another "
            "distribution installs a top-level 'solvers'); uninstall it or install p3dof into its own venv"
        )
    return solvers
