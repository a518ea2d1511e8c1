"""Effects on top of the cueing: road texture and kerbs, engine vibration, gear-shift kicks, impacts.

Each effect has an on/off switch and a gain in the profile's ``[effects]`` table
(:class:`p3dof.cueing.profile.EffectsSettings`, its ranges :data:`p3dof.cueing.profile.EFFECT_RANGES`;
all off by default: the output is then exactly the cueing's). They add small heave / pitch offsets to
the cueing target *before* the soft limit, so the workspace limit and the motor limits still hold.
Everything is band-limited to what the motors can render (``max_hz``, 15 Hz by default: above it a
stepper seat only buzzes or aliases): a vibration whose frequency goes beyond it fades out instead,
and the broadband ones (road texture, impacts) pass a 2nd-order Butterworth low-pass at ``max_hz``.
(So at the default ``engine_order`` 0.5 the engine renders up to 1800 rpm only: idle and launches;
at racing revs its vibration is far above what a 100 Hz stepper seat can play.)

* road: the vertical acceleration high-passed above ``road_hp_hz`` (or, when the game sends them,
  the mean suspension travel high-passed), as heave: ``road_gain`` mm per m/s^2 (per cm of travel);
  kerbs (``surface`` 1) add a ``kerb_hz`` rumble of ``kerb_mm``;
* engine: a heave sine at ``rpm / 60 * engine_order`` Hz, ``engine_mm`` at the top of the rev range
  (scaled by rpm / ``engine_max_rpm``), faded out between 0.8 and 1.0 of ``max_hz``;
* shift: a gear change gives a half-sine pitch kick of ``shift_deg`` over ``shift_s`` (an upshift
  throws the driver back: nose up; a downshift forward: nose down);
* impacts: a jump of the acceleration beyond ``impact_mps3`` (jerk) gives a heave jolt decaying
  with ``impact_decay_s``, ``impact_mm`` per 100 m/s^3 of jerk, at most 3 times that.
"""

from __future__ import annotations

import math

from p3dof.cueing.filters import TransferFunction
from p3dof.cueing.profile import EffectsSettings
from p3dof.telemetry.sample import TelemetrySample

__all__ = ["Effects"]


class Effects:
    """Stateful effect generator: ``update(sample, dt)`` -> (heave [m], roll [rad], pitch [rad]) offsets."""

    def __init__(self, settings: EffectsSettings) -> None:
        self.s = settings
        w = 2 * math.pi * settings.road_hp_hz
        self._hp_acc = TransferFunction([1.0, 0.0, 0.0], [1.0, math.sqrt(2) * w, w * w])  # 2nd-order high-pass
        self._hp_susp = TransferFunction([1.0, 0.0, 0.0], [1.0, math.sqrt(2) * w, w * w])
        wc = 2 * math.pi * settings.max_hz
        self._lp = TransferFunction([wc * wc], [1.0, math.sqrt(2) * wc, wc * wc])  # band limit (broadband)
        self.reset()

    def reset(self) -> None:
        self._hp_acc.reset()
        self._hp_susp.reset()
        self._lp.reset()
        self._phase_engine = 0.0
        self._phase_kerb = 0.0
        self._gear: int | None = None
        self._kick_t = math.inf
        self._kick_sign = 0.0
        self._jolt = 0.0
        self._last_acc: tuple[float, float, float] | None = None

    def _fade(self, f: float) -> float:
        """1 below 0.8 max_hz, 0 above max_hz, linear between (no frequency the motors cannot render)."""
        top = self.s.max_hz
        return max(0.0, min(1.0, (top - f) / (0.2 * top)))

    def update(self, smp: TelemetrySample, dt: float) -> tuple[float, float, float]:
        s = self.s
        heave = pitch = broad = 0.0
        if s.road:
            if smp.suspension is not None:
                travel = sum(smp.suspension) / 4.0
                broad += s.road_gain * 0.1 * self._hp_susp(travel, dt)  # 1 mm per cm of travel at gain 1
            else:
                broad += s.road_gain * 1e-3 * self._hp_acc(smp.accel[2], dt)
            if smp.surface == 1:
                self._phase_kerb = (self._phase_kerb + 2 * math.pi * s.kerb_hz * dt) % (2 * math.pi)
                heave += s.kerb_mm * 1e-3 * self._fade(s.kerb_hz) * math.sin(self._phase_kerb)
        if s.engine and smp.rpm is not None and smp.rpm > 0:
            f = smp.rpm / 60.0 * s.engine_order
            self._phase_engine = (self._phase_engine + 2 * math.pi * f * dt) % (2 * math.pi)
            amp = s.engine_mm * 1e-3 * min(1.0, smp.rpm / s.engine_max_rpm) * self._fade(f)
            heave += amp * math.sin(self._phase_engine)
        if s.shift and smp.gear is not None:
            if self._gear is not None and smp.gear != self._gear and smp.gear > 0 and self._gear > 0:
                self._kick_t, self._kick_sign = 0.0, (-1.0 if smp.gear > self._gear else 1.0)
            self._gear = smp.gear
            if self._kick_t < s.shift_s:
                pitch += self._kick_sign * math.radians(s.shift_deg) * math.sin(math.pi * self._kick_t / s.shift_s)
                self._kick_t += dt
        if s.impacts:
            a = smp.accel
            if self._last_acc is not None and dt > 0:
                jerk = math.sqrt(sum((x - y) ** 2 for x, y in zip(a, self._last_acc))) / dt
                if jerk > s.impact_mps3:
                    self._jolt = max(self._jolt, min(3.0, jerk / 100.0) * s.impact_mm * 1e-3)
            self._last_acc = (a[0], a[1], a[2])
            broad += self._jolt
            self._jolt *= math.exp(-dt / s.impact_decay_s)
        if s.road or s.impacts:
            heave += self._lp(broad, dt)
        return heave, 0.0, pitch
