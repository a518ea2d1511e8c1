"""What a calibration found: the parameters with their standard errors, what could not be
identified, and the residuals before and after."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from p3dof.model.legs import LegGeometry

__all__ = ["CalibrationResult", "Direction", "Parameter"]


@dataclass(frozen=True)
class Parameter:
    """One model parameter of a fit (human units: deg, mm).

    Attributes:
        name: As in :data:`PARAMETERS` (``zero1``, ``l2_3``, ``motor_az2``, ...).
        unit: "deg" or "mm".
        start: The rig file's value (for ``zeroN``: 0, the crank error is relative).
        value: The fitted value.
        std: Its standard error (0 when not fitted).
        fitted: Whether it was free in this fit.
    """

    name: str
    unit: str
    start: float
    value: float
    std: float
    fitted: bool

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "unit": self.unit,
            "start": self.start,
            "value": self.value,
            "change": self.value - self.start,
            "std": self.std,
            "fitted": self.fitted,
        }


@dataclass(frozen=True)
class Direction:
    """A combination of parameters these measurements cannot determine (held at the rig file's).

    Attributes:
        weights: Parameter name -> weight (unit vector in scaled units; the largest entries).
        std: Its standard error had it been fitted, from the stated precisions [deg or mm]
            (inf when exactly invisible).
        description: What it is, in words.
    """

    weights: dict[str, float]
    std: float
    description: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "weights": self.weights,
            "std": None if math.isinf(self.std) else self.std,
            "description": self.description,
        }


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes:
        fit: "offsets" or "geometry".
        rows: Poses used.
        columns: Readings per pose ("roll", "pitch"[, "heave"]).
        parameters: Every model parameter, fitted or not.
        unidentified: The directions held at the rig file's values.
        rank: Directions fitted (of ``len(free)`` free parameters).
        rms_before, rms_after: RMS residual per column [deg, deg, mm] with the rig file's and the
            fitted parameters.
        max_after: Largest absolute residual per column after the fit [deg, deg, mm].
        sigma: Residual standard deviation of the weighted fit (1.0 = as precise as stated; the
            standard errors use at least the stated precision, so a fit below 1 does not shrink them).
        crank_errors: Fitted true-minus-believed crank angles [rad], (3,).
        zero_offsets: The rig file's new zero offsets [rad], (3,) (old + crank error).
        legs: The fitted per-leg geometry.
        residuals_after: Residuals per pose (N, q) [deg, deg, mm] after the fit.
        basis: The fitted directions, (len(free), rank), orthonormal in scaled units (1 deg, 1 mm)
            over the free parameters: the fit moved the parameters only within their span.
        free_names: The free parameters' names (the rows of ``basis``).
    """

    fit: str
    rows: int
    columns: tuple[str, ...]
    parameters: list[Parameter]
    unidentified: list[Direction]
    rank: int
    free: int
    rms_before: dict[str, float]
    rms_after: dict[str, float]
    max_after: dict[str, float]
    sigma: float
    crank_errors: np.ndarray
    zero_offsets: np.ndarray
    legs: LegGeometry
    residuals_after: np.ndarray = field(repr=False)
    basis: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))
    free_names: tuple[str, ...] = ()

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"no parameter {name!r}; parameters: {', '.join(p.name for p in self.parameters)}")

    def as_dict(self) -> dict[str, Any]:
        return {
            "fit": self.fit,
            "rows": self.rows,
            "columns": list(self.columns),
            "rank": self.rank,
            "free": self.free,
            "rms_before": self.rms_before,
            "rms_after": self.rms_after,
            "max_after": self.max_after,
            "sigma": self.sigma,
            "zero_offset_deg": {f"motor{n + 1}": math.degrees(v) for n, v in enumerate(self.zero_offsets)},
            "parameters": [p.as_dict() for p in self.parameters],
            "unidentified": [d.as_dict() for d in self.unidentified],
        }
