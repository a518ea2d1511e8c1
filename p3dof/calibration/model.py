"""The measurement model of a calibration: the parameters (crank errors, per-leg geometry, the heave
readings' zero) and the readings the project's forward kinematics predicts for them
(:class:`p3dof.model.legs.LegPlatform`), with their Jacobian."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from p3dof.calibration.measurements import CalibrationError
from p3dof.exceptions import GeometryError
from p3dof.model.legs import LEG_PARAMETERS, LegGeometry, LegPlatform

__all__ = ["DATUM", "FITS", "PARAMETERS", "Model", "free_parameters"]

FITS = ("offsets", "geometry")
"""What ``p3dof calibrate --fit`` can fit: the crank zero offsets, or those and the per-leg geometry."""


def _names() -> list[tuple[str, str]]:
    out = [(f"zero{n}", "deg") for n in (1, 2, 3)]
    label = {"R": "R", "r": "r", "l1": "l1_", "l2": "l2_", "motor_azimuth": "motor_az", "joint_azimuth": "joint_az"}
    for p in LEG_PARAMETERS:
        out += [(f"{label[p]}{n}", "deg" if p.endswith("azimuth") else "mm") for n in (1, 2, 3)]
    return [*out, ("heave_datum", "mm")]


PARAMETERS: tuple[tuple[str, str], ...] = tuple(_names())
"""The 22 model parameters (name, human unit): crank errors zero1..3 [deg] (true crank angle minus
the believed one), then per leg R, r, l1, l2 [mm], motor and ball-joint azimuths [deg], and the
zero of the heave readings [mm] (0: heave measured from the design home height; fitted with
``heave_datum="free"``: the readings are heights from any fixed mark, a tape from the floor)."""

DATUM = len(PARAMETERS) - 1
"""Index of ``heave_datum`` in :data:`PARAMETERS`."""
_LEGS = slice(3, DATUM)

_UNIT = np.array([math.radians(1.0) if u == "deg" else 1e-3 for _, u in PARAMETERS])
"""1 deg or 1 mm in SI, per parameter: the scaled units of the fit."""


def free_parameters(fit: str, heave_datum: bool = False) -> list[int]:
    """Indices into :data:`PARAMETERS` that ``fit`` ("offsets" or "geometry") frees (and the heave
    readings' zero, with ``heave_datum``)."""
    extra = [DATUM] if heave_datum else []
    if fit == "offsets":
        return [0, 1, 2, *extra]
    if fit == "geometry":
        return [*range(DATUM), *extra]
    raise CalibrationError(f"unknown fit {fit!r}; fits: {', '.join(FITS)}")


def _pack(errors: ArrayLike, legs: LegGeometry) -> np.ndarray:
    return np.concatenate([np.asarray(errors, float).reshape(3), legs.as_array().ravel(), [0.0]])


class Model:
    """The measurement model: predicted readings and their Jacobian for a parameter vector.

    Args:
        legs: The geometry the parameters start from (the rig file's).
        crank: Believed crank angles [rad], (N, 3).
        heave: Whether heave is measured.
        sigma_angle: Precision of a roll or pitch reading [rad].
        sigma_heave: Precision of a heave reading [m].
    """

    def __init__(
        self, legs: LegGeometry, crank: np.ndarray, heave: bool, sigma_angle: float, sigma_heave: float
    ) -> None:
        self.legs = legs
        self.crank = np.asarray(crank, float)
        self.heave = heave
        w = [1.0 / sigma_angle, 1.0 / sigma_angle] + ([1.0 / sigma_heave] if heave else [])
        self.weights = np.array(w)
        self._knees: np.ndarray | None = None  # warm start: the knees of the first assembled evaluation

    @property
    def q(self) -> int:
        """Readings per pose."""
        return 3 if self.heave else 2

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Readings (N, q) [rad, rad, m] for the parameters ``x`` (SI, :data:`PARAMETERS` order)
        and whether each pose assembles (N,)."""
        try:
            legs = self.legs.with_array(x[_LEGS])
        except GeometryError:  # a search stepped to a negative length: nothing assembles there
            n = len(self.crank)
            return np.full((n, self.q), np.nan), np.zeros(n, bool)
        fk = LegPlatform(legs).forward_batch(self.crank + x[:3], self._knees)
        if self._knees is None and fk.ok.all():
            self._knees = fk.knee_angles
        cols = [fk.roll, fk.pitch] + ([fk.heave + x[DATUM]] if self.heave else [])
        return np.stack(cols, axis=1), fk.ok

    def weighted(self, x: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Weighted residuals (N * q,) (predicted minus measured, over the precisions); a pose that
        does not assemble counts as a large residual (1e6) so a search turns away from it."""
        pred, ok = self.predict(x)
        r = (pred - measured) * self.weights
        r[~ok] = 1e6
        return np.asarray(r.ravel())

    def jacobian(self, x: np.ndarray, free: list[int], h: float = 1e-3) -> np.ndarray:
        """d(weighted readings)/d(free parameters) in scaled units (1 deg, 1 mm), (N * q, len(free)),
        by central differences of step ``h`` scaled units (the forward kinematics is exact to
        ~1e-12, so the truncation error dominates: ~h^2)."""
        cols = []
        for i in free:
            d = np.zeros_like(x)
            d[i] = h * _UNIT[i]
            plus, ok1 = self.predict(x + d)
            minus, ok2 = self.predict(x - d)
            if not (ok1.all() and ok2.all()):
                raise CalibrationError("a measured pose is at the edge of assembly: the Jacobian cannot be formed")
            cols.append(((plus - minus) * self.weights).ravel() / (2.0 * h))
        return np.stack(cols, axis=1)
