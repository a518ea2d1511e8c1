"""Platform geometry (the paper's Table I) as a validated dataclass.

All lengths are in metres, all angles in radians. See ``docs/conventions.md``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from p3dof.exceptions import GeometryError

__all__ = ["TABLE_I", "PlatformGeometry"]


def _default_azimuths() -> tuple[float, float, float]:
    return (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)


@dataclass(frozen=True)
class PlatformGeometry:
    """Geometry of a 3-DOF 2-link platform.

    Attributes:
        R: Distance from O to each motor axis point A_n (base radius) [m].
        r: Distance from the plate centre to each ball joint C_n (plate radius) [m].
        l1: Crank length A_nB_n [m].
        l2: Rod length B_nC_n [m].
        azimuths: Azimuth of motor n around z, measured from x [rad]. Default 0, 120, 240 deg.
        motor_limit: Symmetric motor angle limit, eq. (14) [rad]. Default 45 deg.

    Raises:
        GeometryError: A length is non-finite or non-positive, the azimuths are not three
            distinct finite angles, the motor limit is not in (0, pi/2], or the linkage cannot
            assemble at home (all motors at 0).
    """

    R: float = 0.28133
    r: float = 0.230
    l1: float = 0.090
    l2: float = 0.24163
    azimuths: tuple[float, float, float] = field(default_factory=_default_azimuths)
    motor_limit: float = math.radians(45.0)

    def __post_init__(self) -> None:
        for name in ("R", "r", "l1", "l2"):
            v = getattr(self, name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise GeometryError(name, v, "must be a number in metres") from None
            if not math.isfinite(fv):
                raise GeometryError(name, v, "must be finite")
            if fv <= 0.0:
                raise GeometryError(name, v, "must be positive (metres)")
            if fv > 100.0:
                raise GeometryError(name, v, "must be at most 100 m (lengths are in metres)")
            object.__setattr__(self, name, fv)
        az = tuple(float(a) for a in self.azimuths)
        if len(az) != 3 or not all(math.isfinite(a) for a in az):
            raise GeometryError("azimuths", self.azimuths, "must be three finite angles [rad]")
        object.__setattr__(self, "azimuths", az)
        lim = float(self.motor_limit)
        if not math.isfinite(lim) or not 0.0 < lim <= math.pi / 2:
            raise GeometryError("motor_limit", self.motor_limit, "must be in (0, pi/2] rad")
        object.__setattr__(self, "motor_limit", lim)
        if not np.allclose(az, _default_azimuths(), atol=1e-12):
            # The closed-form parasitic-motion solution and the paper's transforms assume
            # the symmetric 120-degree layout.
            raise GeometryError("azimuths", az, "only the symmetric layout 0, 120, 240 deg is supported")
        # Home assembly: crank horizontal and pointing at O, so B_n is at radius R - l1 at
        # height 0; C_n is at radius r. The rod must span the radial gap.
        gap = abs(self.R - self.l1 - self.r)
        if gap >= self.l2:
            raise GeometryError(
                "l2",
                self.l2,
                f"rod too short to assemble at home: |R - l1 - r| = {gap:.6f} m >= l2",
            )
        if self.r >= self.R + self.l1 + self.l2:
            raise GeometryError("r", self.r, "plate radius larger than the legs can reach")

    # ----------------------------------------------------------------- derived figures
    @functools.cached_property
    def home_height(self) -> float:
        """Height of the plate centre above O with all motors at 0 [m]."""
        gap = self.R - self.l1 - self.r
        return math.sqrt(self.l2**2 - gap**2)

    @functools.cached_property
    def home_knee_angle(self) -> float:
        """Knee angle theta_n2 at home [rad] (angle between crank extension and rod)."""
        gap = self.R - self.l1 - self.r  # radial coordinate of C minus B, inward positive
        # Rod direction from B to C expressed as (inward, up): (gap, h).
        return math.atan2(self.home_height, gap)

    @property
    def side(self) -> float:
        """Side of the equilateral C_n triangle, sqrt(3)*r [m] (eq. 13)."""
        return math.sqrt(3.0) * self.r

    def motor_points(self) -> np.ndarray:
        """A_n in the world frame, shape (3, 3) [m]."""
        a = np.asarray(self.azimuths)
        return np.stack([self.R * np.cos(a), self.R * np.sin(a), np.zeros(3)], axis=1)

    def plate_points(self) -> np.ndarray:
        """C_n in the plate frame P, shape (3, 3) [m]."""
        a = np.asarray(self.azimuths)
        return np.stack([self.r * np.cos(a), self.r * np.sin(a), np.zeros(3)], axis=1)

    def with_(self, **changes: Any) -> PlatformGeometry:
        """Copy with some parameters changed (validated again)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """Parameters as a plain dict (SI units)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


TABLE_I = PlatformGeometry()
"""The paper's Table I: R = 281.33 mm, r = 230 mm, l1 = 90 mm, l2 = 241.63 mm."""
