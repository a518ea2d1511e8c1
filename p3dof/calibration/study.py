"""How many poses give what accuracy: calibrations of simulated rigs with known errors.

:func:`accuracy` builds rigs with random crank errors (and optionally build errors the fit may or may
not model), measures them at D-optimal poses with noisy instruments, fits, and compares the fitted
crank errors with the truth. ``benchmarks/calibration_study.py`` runs the table of
``docs/calibration.md`` with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from p3dof.calibration.fit import calibrate
from p3dof.calibration.poses import select_poses
from p3dof.calibration.simulate import random_build, simulate
from p3dof.model.legs import LegGeometry, LegPlatform
from p3dof.model.rig import Rig

__all__ = ["Accuracy", "accuracy"]


@dataclass(frozen=True)
class Accuracy:
    """Crank-error recovery over a set of simulated rigs [deg].

    Attributes:
        rms: RMS over rigs and motors of (fitted - true) crank error.
        rms_differential: The same with each rig's mean (the common offset) removed from both.
        worst: Largest absolute (fitted - true) crank error.
        std: Mean reported standard error of a crank error.
        common_seen: Fraction of the fits that identified the common offset.
        rank: Mean number of directions fitted.
        tilt_before, tilt_after: RMS error [deg] of the plate attitude (roll and pitch) the rig
            file's model predicts, before and after the calibration, against the built rig, over 200
            random poses inside the motor limits (what the offsets are for: the seat goes where the
            software thinks it goes).
        heave_before, heave_after: The same for heave [mm].
    """

    rms: float
    rms_differential: float
    worst: float
    std: float
    common_seen: float
    rank: float
    tilt_before: float
    tilt_after: float
    heave_before: float
    heave_after: float


def accuracy(
    rig: Rig,
    poses: int,
    *,
    fit: str = "offsets",
    heave: bool = True,
    sigma_deg: float = 0.05,
    sigma_mm: float = 0.5,
    zero_deg: float = 2.0,
    length_mm: float = 0.0,
    azimuth_deg: float = 0.0,
    seeds: int = 20,
) -> Accuracy:
    """Calibrate ``seeds`` simulated rigs from ``poses`` D-optimal poses (see :func:`random_build` for
    the errors, :func:`simulate` for the noise) and summarise how well the crank errors came back."""
    chosen = select_poses(rig, poses, fit=fit, heave=heave, sigma_deg=sigma_deg, sigma_mm=sigma_mm)
    err, derr, std, seen, rank = [], [], [], [], []
    tilt: list[tuple[float, float]] = []
    hv: list[tuple[float, float]] = []
    lim = rig.geometry.motor_limit - math.radians(5.0)
    check = np.random.default_rng(12345).uniform(-lim, lim, (200, 3))
    design = rig.legs if rig.legs is not None else LegGeometry.from_design(rig.geometry)
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        e, built = random_build(rig, rng, zero_deg=zero_deg, length_mm=length_mm, azimuth_deg=azimuth_deg)
        m = simulate(chosen, e, built, rng, sigma_deg=sigma_deg, sigma_mm=sigma_mm, heave=heave)
        res = calibrate(rig, m, fit, sigma_deg=sigma_deg, sigma_mm=sigma_mm)
        d = np.degrees(res.crank_errors - e)
        err.append(d)
        derr.append(d - d.mean())
        std.append([res.parameter(f"zero{n}").std for n in (1, 2, 3)])
        seen.append(not any("common to all three" in h.description for h in res.unidentified))
        rank.append(res.rank)
        true = LegPlatform(built).forward_batch(check + e)
        before = LegPlatform(design).forward_batch(check)
        after = LegPlatform(res.legs).forward_batch(check + res.crank_errors)
        ok = true.ok & before.ok & after.ok
        t_b = np.degrees(np.hypot(before.roll - true.roll, before.pitch - true.pitch))[ok]
        t_a = np.degrees(np.hypot(after.roll - true.roll, after.pitch - true.pitch))[ok]
        tilt.append((float(np.mean(t_b**2)), float(np.mean(t_a**2))))
        hv.append(
            (
                float(np.mean(((before.heave - true.heave)[ok] * 1e3) ** 2)),
                float(np.mean(((after.heave - true.heave)[ok] * 1e3) ** 2)),
            )
        )
    a, b = np.array(err), np.array(derr)
    return Accuracy(
        rms=float(np.sqrt(np.mean(a**2))),
        rms_differential=float(np.sqrt(np.mean(b**2))),
        worst=float(np.abs(a).max()),
        std=float(np.mean(std)),
        common_seen=float(np.mean(seen)),
        rank=float(np.mean(rank)),
        tilt_before=float(np.sqrt(np.mean([t[0] for t in tilt]))),
        tilt_after=float(np.sqrt(np.mean([t[1] for t in tilt]))),
        heave_before=float(np.sqrt(np.mean([h[0] for h in hv]))),
        heave_after=float(np.sqrt(np.mean([h[1] for h in hv]))),
    )
