"""CAD of the rig with a real CAD kernel (CadQuery on OpenCASCADE): parts, drawings, the CAD check.

* :mod:`p3dof.cad.parts` — parametric parts from a rig's geometry and its ``[cad]`` part settings
  (:class:`p3dof.model.cadspec.CadSpec`): base plate with three motor brackets, motors, cranks, rods with
  a knee fork and a ball-joint housing, top plate with ball studs. Each part carries its joint
  datums (points and axes, in the part's own frame, which is the URDF link's frame).
* :mod:`p3dof.cad.assembly` — the paper's CAD check: CadQuery's assembly constraint solver places
  cranks, rods and plate from mates only (revolute axes at the motors and knees, ball-joint
  coincidence at the plate) and the plate pose it reaches is compared with p3dof's forward kinematics;
  clearances between rods, cranks, plates, brackets and motors at the workspace edge (OCCT distances).
* :mod:`p3dof.cad.drawings` — DXF of the flat parts (hole centres dimensioned, via ezdxf) and a PNG
  sheet of the parts with their key dimensions.
* :mod:`p3dof.cad.build` — everything for ``p3dof cad``: STEP (per part, assembly at home and at each
  reference pose), STL, DXF, the sheet and a JSON report.

CadQuery and ezdxf are an optional extra (``pip install p3dof[cad]``); :func:`require` says so in one
line when they are missing. Lengths inside the CAD are millimetres (the CAD convention, and STEP's
unit); the API around it stays in SI units.
"""

from __future__ import annotations

import importlib.util

from p3dof.exceptions import P3dofError

__all__ = ["INSTALL_HINT", "CadUnavailableError", "available", "missing", "require"]

_MODULES = ("cadquery", "ezdxf")
INSTALL_HINT = "pip install 'p3dof[cad]'"


class CadUnavailableError(P3dofError, ImportError):
    """CadQuery or ezdxf is not installed. ``missing`` names the absent modules."""

    def __init__(self, missing: list[str]) -> None:
        self.missing = list(missing)
        super().__init__(f"the CAD needs {' and '.join(missing)}: {INSTALL_HINT}")


def missing() -> list[str]:
    """The CAD extra's modules that are not installed (empty when all are)."""
    out = []
    for m in _MODULES:
        try:
            found = importlib.util.find_spec(m) is not None
        except (ImportError, ValueError):  # a broken install, or blocked (sys.modules[m] = None)
            found = False
        if not found:
            out.append(m)
    return out


def available() -> bool:
    """True when CadQuery and ezdxf can be imported."""
    return not missing()


def require() -> None:
    """Raise :class:`CadUnavailableError` (one line, with the install hint) unless the extra is here."""
    gone = missing()
    if gone:
        raise CadUnavailableError(gone)
