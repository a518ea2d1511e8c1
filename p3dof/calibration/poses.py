"""Which poses to measure: a greedy D-optimal design over the crank workspace.

A calibration is as good as its poses: they must move every parameter the fit wants enough that
the readings see it. The candidates are a grid of crank angles inside the motor limits (less a
margin, for the crank errors still unknown) at which the rig assembles; the design picks, one at a
time, the candidate that most increases ``det(J^T J)`` of the weighted measurement Jacobian
(:meth:`p3dof.calibration.fit.Model.jacobian`, at the rig file's parameters), i.e. that most
shrinks the volume of the parameters' confidence ellipsoid (D-optimality; Atkinson, Donev and
Tobias, *Optimum Experimental Designs, with SAS*, ch. 11, on sequential construction). A small
ridge keeps the determinant defined while fewer poses than parameters are chosen, and leaves the
directions no pose can see out of the choice; without heave the common crank offset, which the fit
then always holds (:func:`p3dof.calibration.calibrate`), is projected out first. The
guided ``p3dof device calibrate`` moves the rig to these poses.
"""

from __future__ import annotations

import math

import numpy as np

from p3dof.calibration.measurements import CalibrationError
from p3dof.calibration.model import Model, free_parameters
from p3dof.model.legs import LegGeometry, LegPlatform
from p3dof.model.rig import Rig

__all__ = ["candidate_poses", "select_poses"]


def candidate_poses(rig: Rig, *, margin_deg: float = 3.0, per_axis: int = 9) -> np.ndarray:
    """Believed crank angles [rad] (M, 3) on a grid of ``per_axis`` values per crank inside +-(limit - margin) at
    which the rig file's rig assembles."""
    lim = rig.geometry.motor_limit - math.radians(margin_deg)
    if lim <= 0:
        raise CalibrationError(f"margin {margin_deg:g} deg leaves no room inside the motor limit")
    g = np.linspace(-lim, lim, per_axis)
    c = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    legs = rig.legs if rig.legs is not None else LegGeometry.from_design(rig.geometry)
    ok = LegPlatform(legs).forward_batch(c).ok
    return np.asarray(c[ok])


def _unique(c: np.ndarray) -> np.ndarray:
    _, idx = np.unique(np.round(c, 9), axis=0, return_index=True)
    return c[np.sort(idx)]


def select_poses(
    rig: Rig,
    n: int,
    *,
    fit: str = "offsets",
    heave: bool = False,
    sigma_deg: float = 0.05,
    sigma_mm: float = 0.5,
    candidates: np.ndarray | None = None,
    include_home: bool = True,
    ridge: float = 1e-6,
    heave_datum: str = "design",
    on_steps: bool = True,
) -> np.ndarray:
    """``n`` poses to measure, greedy D-optimal for ``fit`` with the columns measured.

    Args:
        rig: The rig (its file's geometry and limits).
        n: How many poses (>= 1).
        fit: "offsets" or "geometry" (which parameters the poses should determine).
        heave: Whether heave will be measured as well as roll and pitch.
        sigma_deg, sigma_mm: The readings' precisions (they weigh heave against the angles).
        candidates: Believed crank angles [rad] (M, 3) to choose from; default :func:`candidate_poses`.
        include_home: Start with all cranks at 0 (the builder's first reading, and a check).
        ridge: Added to ``J^T J`` (scaled units) so the determinant is defined from the first pose.
        heave_datum: "free" when the heights will be read from an arbitrary mark (its zero is fitted
            too: the poses must then separate it from the common crank offset).
        on_steps: Round the candidates to the rig's whole motor steps inside the limit
            (:meth:`p3dof.model.actuators.Actuators.quantise_within`): the angles the device will report.

    Returns:
        Believed crank angles [rad], (n, 3), in the order chosen.
    """
    if n < 1:
        raise CalibrationError(f"need at least one pose, got {n}")
    free = free_parameters(fit, heave and heave_datum == "free")
    cand = candidate_poses(rig) if candidates is None else np.atleast_2d(np.asarray(candidates, float))
    if include_home:
        cand = np.vstack([np.zeros((1, 3)), cand])
    if on_steps:
        lim = rig.geometry.motor_limit
        cand = np.array([rig.actuators.quantise_within(c, lim) for c in cand]).reshape(-1, 3)
    cand = _unique(cand)  # home first, each pose once
    legs = rig.legs if rig.legs is not None else LegGeometry.from_design(rig.geometry)
    model = Model(legs, cand, heave, math.radians(sigma_deg), sigma_mm * 1e-3)
    x0 = np.concatenate([np.zeros(3), legs.as_array().ravel(), [0.0]])
    J = model.jacobian(x0, free)
    if not heave:  # the fit holds the common crank offset without heave: no pose is chosen to see it
        c = np.array([1.0 if i in (0, 1, 2) else 0.0 for i in free]) / math.sqrt(3)
        J = J - np.outer(J @ c, c)
    J = J.reshape(len(cand), model.q, len(free))
    M = ridge * np.eye(len(free))
    chosen: list[int] = []
    if include_home:
        chosen.append(0)
        M += J[0].T @ J[0]
    while len(chosen) < min(n, len(cand)):
        Minv = np.linalg.inv(M)
        # det(M + Jc^T Jc) = det(M) det(I + Jc M^-1 Jc^T): the gain of each candidate
        G = np.einsum("cqi,ij,cpj->cqp", J, Minv, J) + np.eye(model.q)
        gain = np.linalg.slogdet(G)[1]
        gain[chosen] = -np.inf
        best = int(np.argmax(gain))
        chosen.append(best)
        M += J[best].T @ J[best]
    return cand[chosen]
