"""Motion cueing: game telemetry (vehicle accelerations and rates) to platform targets.

The modules, from the bottom up (each imports only the ones before it):

* :mod:`~p3dof.cueing.filters`: the filter primitives (Tustin transfer functions, rate limiter);
* :mod:`~p3dof.cueing.profile`: the settings of every section, :class:`Profile`,
  :func:`load_profile` / :func:`save_profile`, the allowed ranges;
* :mod:`~p3dof.cueing.effects`: road, engine, shift and impact effects on top of the cueing;
* :mod:`~p3dof.cueing.washout`: the classical washout (:class:`MotionCueing`);
* :mod:`~p3dof.cueing.perception`: the vestibular models and the cueing-quality report;
* :mod:`~p3dof.cueing.mpc`: model-predictive cueing (:class:`MpcCueing`) on the perception model.

Here: :class:`Cueing`, what the pipeline asks of a cueing, and :func:`create_cueing`, which builds
the one a profile names.
"""

from __future__ import annotations

from typing import Protocol

from p3dof.cueing.effects import Effects
from p3dof.cueing.filters import RateLimiter, TransferFunction
from p3dof.cueing.mpc import MpcCueing
from p3dof.cueing.perception import CueingQuality, assess, assess_report, plot_perception
from p3dof.cueing.profile import (
    DEFAULT_PROFILE_PATH,
    MPC_PROFILE_PATH,
    Algorithm,
    EffectsSettings,
    HeaveSettings,
    MpcSettings,
    PlatformSettings,
    Profile,
    RotationSettings,
    TiltSettings,
    load_profile,
    save_profile,
)
from p3dof.cueing.washout import MotionCueing
from p3dof.model.kinematics import Platform
from p3dof.model.values import Target
from p3dof.telemetry.sample import TelemetrySample

__all__ = [
    "DEFAULT_PROFILE_PATH",
    "MPC_PROFILE_PATH",
    "Algorithm",
    "Cueing",
    "CueingQuality",
    "Effects",
    "EffectsSettings",
    "HeaveSettings",
    "MotionCueing",
    "MpcCueing",
    "MpcSettings",
    "PlatformSettings",
    "Profile",
    "RateLimiter",
    "RotationSettings",
    "TiltSettings",
    "TransferFunction",
    "assess",
    "assess_report",
    "create_cueing",
    "load_profile",
    "plot_perception",
    "save_profile",
]


class Cueing(Protocol):
    """What the pipeline asks of a cueing (:class:`MotionCueing` and :class:`MpcCueing` are ones).

    Attributes:
        profile: The profile it was built from.
        live: Live multipliers (master, heave, tilt, rotation) on the profile's gains; the pipeline
            sets them every tick the live gains move.
        last: The last update's channels (heave [m], tilt and rotation parts [rad], ...), for views.
    """

    profile: Profile
    live: tuple[float, float, float, float]
    last: dict[str, float]

    def update(self, s: TelemetrySample, dt: float) -> Target:
        """Advance by ``dt`` [s] with sample ``s``; return the (unlimited) target."""
        ...

    def reset(self) -> None:
        """Back to rest (the filters' state to zero): no telemetry drives the platform."""
        ...

    def timing(self) -> dict[str, float]:
        """The cueing's own counters for the run summary (the MPC's solves; empty for the washout)."""
        ...


def create_cueing(profile: Profile, platform: Platform, dt: float) -> Cueing:
    """The cueing the profile asks for (its :class:`Algorithm`): :class:`MotionCueing` or
    :class:`MpcCueing` (built for ``platform`` and the control step ``dt`` [s])."""
    if profile.algorithm == Algorithm.MPC:
        return MpcCueing(profile, platform, dt)
    return MotionCueing(profile)
