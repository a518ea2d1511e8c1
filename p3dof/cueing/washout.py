"""Classical washout: car telemetry -> platform target (heave, roll, pitch).

Classical washout (Reid & Nahon 1985), three channels:

1. heave: vertical acceleration through a 3rd-order washout to a displacement that returns to zero;
2. tilt coordination: low-passed longitudinal/lateral acceleration -> pitch/roll = asin(a/g),
   rate-limited so the tilt itself is not felt;
3. rotational: the onset of the car's body roll/pitch (high-passed rates, integrated).

The filters are :mod:`p3dof.cueing.filters` (Tustin at whatever step they are called with), their
settings the profile's ``[heave]``, ``[tilt]`` and ``[rotation]`` sections
(:mod:`p3dof.cueing.profile`); the ``[effects]`` layer (:mod:`p3dof.cueing.effects`) adds on top.

Then the target is rotated about the chosen point on the plate normal; the pipeline soft-limits it
into the *reachable* workspace (:class:`p3dof.model.workspace.WorkspaceLimiter`).
"""

from __future__ import annotations

import math

import numpy as np

from p3dof.cueing.effects import Effects
from p3dof.cueing.filters import RateLimiter, TransferFunction
from p3dof.cueing.profile import Profile, load_profile
from p3dof.exceptions import InvalidInputError
from p3dof.model.values import STANDARD_GRAVITY, Target
from p3dof.telemetry.sample import TelemetrySample

__all__ = ["MotionCueing"]


class MotionCueing:
    """Classical washout from :class:`TelemetrySample` to :class:`Target`.

    Args:
        profile: Settings (default: ``load_profile()``).
    """

    def __init__(self, profile: Profile | None = None) -> None:
        self.profile = profile if profile is not None else load_profile()
        h, t, r = self.profile.heave, self.profile.tilt, self.profile.rotation
        w, z, wb = h.hp_omega_radps, h.hp_zeta, h.hp_omega_b_radps
        # heave displacement = s / ((s^2 + 2 z w s + w^2)(s + wb)) * a
        self.heave_tf = TransferFunction([1.0, 0.0], np.convolve([1.0, 2 * z * w, w * w], [1.0, wb]))
        lw, lz = t.lp_omega_radps, t.lp_zeta
        self.lp_x = TransferFunction([lw * lw], [1.0, 2 * lz * lw, lw * lw])
        self.lp_y = TransferFunction([lw * lw], [1.0, 2 * lz * lw, lw * lw])
        self.tilt_rate_pitch = RateLimiter(math.radians(t.rate_limit_deg_s))
        self.tilt_rate_roll = RateLimiter(math.radians(t.rate_limit_deg_s))
        # rotational: angle = 1/(s + w) * rate  (high-passed rate, integrated)
        self.rot_roll = TransferFunction([1.0], [1.0, r.hp_omega_radps])
        self.rot_pitch = TransferFunction([1.0], [1.0, r.hp_omega_radps])
        self.last: dict[str, float] = {}
        self.live = (1.0, 1.0, 1.0, 1.0)
        """Live multipliers (master, heave, tilt, rotation) on the profile's gains (the view's sliders)."""
        fx = self.profile.effects
        self.effects = Effects(fx) if fx.any else None
        self.last_effects = (0.0, 0.0, 0.0)
        """The ``[effects]`` layer, or None when every effect is off (the output is then the washout's)."""

    def reset(self) -> None:
        for f in (self.heave_tf, self.lp_x, self.lp_y, self.rot_roll, self.rot_pitch):
            f.reset()
        self.tilt_rate_pitch.reset()
        self.tilt_rate_roll.reset()
        if self.effects is not None:
            self.effects.reset()

    def timing(self) -> dict[str, float]:
        """The cueing's own counters for the run summary: none for the washout (the MPC has its solves)."""
        return {}

    def update(self, s: TelemetrySample, dt: float) -> Target:
        """Advance the filters by ``dt`` [s] with sample ``s``; return the (unlimited) target."""
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        h, t, r, p = self.profile.heave, self.profile.tilt, self.profile.rotation, self.profile.platform
        ax, ay, az = s.accel
        lim = h.input_limit_mps2
        gm, gh, gt, gr = self.live
        heave = gm * gh * h.gain * self.heave_tf(max(-lim, min(lim, az)), dt) * (-1 if h.invert else 1)
        max_tilt = math.radians(t.max_tilt_deg)

        def tilt(a: float) -> float:
            return math.asin(max(-1.0, min(1.0, a / STANDARD_GRAVITY)))

        # braking (ax < 0) lowers the nose (+pitch); left turn (ay > 0) lowers the right side (+roll)
        pitch_t = -gm * gt * t.gain_pitch * tilt(self.lp_x(ax, dt)) * (-1 if t.invert_pitch else 1)
        roll_t = gm * gt * t.gain_roll * tilt(self.lp_y(ay, dt)) * (-1 if t.invert_roll else 1)
        pitch_t = self.tilt_rate_pitch(max(-max_tilt, min(max_tilt, pitch_t)), dt)
        roll_t = self.tilt_rate_roll(max(-max_tilt, min(max_tilt, roll_t)), dt)
        roll_r = gm * gr * r.gain_roll * self.rot_roll(s.angular_velocity[0], dt)
        pitch_r = gm * gr * r.gain_pitch * self.rot_pitch(s.angular_velocity[1], dt)
        roll, pitch = roll_t + roll_r, pitch_t + pitch_r
        hc = p.rotation_center_height_m
        heave += hc * (1.0 - math.cos(roll) * math.cos(pitch))
        if self.effects is not None:
            eh, er, ep = self.effects.update(s, dt)
            self.last_effects = (gm * eh, gm * er, gm * ep)
            heave, roll, pitch = heave + gm * eh, roll + gm * er, pitch + gm * ep
        self.last = {
            "heave": heave,
            "roll_tilt": roll_t,
            "pitch_tilt": pitch_t,
            "roll_rot": roll_r,
            "pitch_rot": pitch_r,
        }
        return Target(heave, roll, pitch)
