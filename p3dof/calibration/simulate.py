"""Simulated calibrations: a rig as a builder might build it, and what the instruments would read."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from p3dof.calibration.measurements import CalibrationError, Measurements
from p3dof.model.legs import LegGeometry, LegPlatform
from p3dof.model.rig import Rig

__all__ = ["random_build", "simulate"]


def random_build(
    rig: Rig,
    rng: np.random.Generator,
    *,
    zero_deg: float = 2.0,
    length_mm: float = 0.0,
    azimuth_deg: float = 0.0,
) -> tuple[np.ndarray, LegGeometry]:
    """A rig as a builder might make it: crank errors uniform in +-``zero_deg`` [deg], each length
    off by up to +-``length_mm`` [mm], each azimuth by up to +-``azimuth_deg`` [deg].

    Returns:
        The crank errors (true minus believed) [rad], (3,), and the as-built geometry.
    """
    legs = rig.legs if rig.legs is not None else LegGeometry.from_design(rig.geometry)
    a = legs.as_array()
    a[:4] += rng.uniform(-1, 1, (4, 3)) * length_mm * 1e-3
    a[4:] += np.radians(rng.uniform(-1, 1, (2, 3)) * azimuth_deg)
    return np.radians(rng.uniform(-1, 1, 3) * zero_deg), legs.with_array(a)


def simulate(
    crank: ArrayLike,
    errors: ArrayLike,
    built: LegGeometry,
    rng: np.random.Generator | None = None,
    *,
    sigma_deg: float = 0.05,
    sigma_mm: float = 0.5,
    heave: bool = True,
) -> Measurements:
    """Measurements of a built rig: at believed crank angles ``crank`` [rad] (N, 3) the cranks are
    really at ``crank + errors``; the plate pose of ``built`` there, plus Gaussian noise of
    ``sigma_deg`` on roll and pitch and ``sigma_mm`` on heave (none without ``rng``).

    Raises:
        CalibrationError: A pose the built rig cannot assemble at.
    """
    c = np.atleast_2d(np.asarray(crank, float))
    fk = LegPlatform(built).forward_batch(c + np.asarray(errors, float))
    if not fk.ok.all():
        raise CalibrationError(f"the built rig cannot assemble at pose {int(np.flatnonzero(~fk.ok)[0]) + 1}")
    n = len(c)

    def noise(s: float) -> np.ndarray:
        return rng.normal(0.0, s, n) if rng is not None else np.zeros(n)

    return Measurements(
        crank=c.copy(),
        roll=fk.roll + noise(math.radians(sigma_deg)),
        pitch=fk.pitch + noise(math.radians(sigma_deg)),
        heave=fk.heave + noise(sigma_mm * 1e-3) if heave else None,
        source="simulated",
    )
