"""Live controls of a running pipeline: pause/resume, park, e-stop (latched), intensity and gains.

The web view (:mod:`p3dof.view`, or any other thread, e.g. a hardware button) writes requests
into a :class:`Controls`; the control loop reads it once per tick (plain attribute reads, no lock
on the fast path) and applies it:

* **pause** eases the cue out to the park pose over the pipeline's ``ramp_time`` (smoothstep);
  **resume** eases it back in; **park** goes to the park pose within the motor limits at once
  and stays there until resume.
* **e-stop** is latched: the sink is told at once (:meth:`p3dof.runtime.sinks.Sink.estop`, from the caller's
  thread, so it does not wait for the control loop), the loop stops commanding, and only
  :meth:`Controls.reset_estop` clears it — after which the platform stays paused until resume.
* **gains** (master intensity and heave / tilt / rotation channel gains) are bounded to
  :data:`GAIN_RANGES`; the loop moves the gains in use towards the requested ones at
  :data:`GAIN_RAMP_PER_S` per second, so a slider never makes the seat jump.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from p3dof.exceptions import InvalidInputError
from p3dof.model.values import as_finite_number

__all__ = ["GAIN_RAMP_PER_S", "GAIN_RANGES", "Controls", "Gains"]

GAIN_RANGES: dict[str, tuple[float, float]] = {
    "master": (0.0, 1.5),
    "heave": (0.0, 2.0),
    "tilt": (0.0, 2.0),
    "rotation": (0.0, 2.0),
}
"""Allowed live gains (dimensionless multipliers of the profile's own gains)."""

GAIN_RAMP_PER_S = 0.5
"""How fast a live gain in use follows its requested value [1/s]."""


@dataclass
class Gains:
    """Live multipliers of the cueing profile: ``master`` scales everything, the others one channel
    (``heave``: the heave washout; ``tilt``: tilt coordination; ``rotation``: the rotational cue)."""

    master: float = 1.0
    heave: float = 1.0
    tilt: float = 1.0
    rotation: float = 1.0

    def as_dict(self) -> dict[str, float]:
        return {"master": self.master, "heave": self.heave, "tilt": self.tilt, "rotation": self.rotation}

    def towards(self, want: Gains, dt: float) -> Gains:
        """One tick of the ramp towards ``want`` (at most :data:`GAIN_RAMP_PER_S` * dt per gain)."""
        s = GAIN_RAMP_PER_S * dt
        return Gains(*(a + min(s, max(-s, b - a)) for a, b in zip(self.as_tuple(), want.as_tuple())))

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.master, self.heave, self.tilt, self.rotation)


class Controls:
    """Requests to a running pipeline (thread-safe writers, lock-free reader).

    Attributes:
        paused: Motion eased out (or to be eased out) to the park pose.
        parked: Sent to the park pose within the limits (implies paused).
        estop: E-stop latched.
        gains: Requested live gains (:class:`Gains`).
        events: Recent control events ``(wall time, text)``, newest last (at most 50).
    """

    def __init__(self) -> None:
        self.paused = False
        self.parked = False
        self.estop = False
        self.gains = Gains()
        self.events: list[tuple[float, str]] = []
        self._lock = threading.Lock()
        self._estop_hooks: list[Callable[[], None]] = []
        self._reset_hooks: list[Callable[[], None]] = []

    def _event(self, text: str) -> None:
        self.events.append((time.time(), text))
        del self.events[:-50]

    def on_estop(self, hook: Callable[[], None], reset: Callable[[], None] | None = None) -> None:
        """Call ``hook`` (from the requesting thread) the moment e-stop is pressed, ``reset`` when it
        is cleared (the pipeline registers its sink's :meth:`~p3dof.runtime.sinks.Sink.estop`)."""
        self._estop_hooks.append(hook)
        if reset is not None:
            self._reset_hooks.append(reset)

    def pause(self) -> None:
        with self._lock:
            self.paused = True
            self._event("pause")

    def resume(self) -> None:
        """Resume motion (eased in); refused while the e-stop is latched."""
        with self._lock:
            if self.estop:
                raise InvalidInputError("resume", "estop", "e-stop is latched: reset it first")
            self.paused = self.parked = False
            self._event("resume")

    def park(self) -> None:
        with self._lock:
            self.paused = self.parked = True
            self._event("park")

    def press_estop(self) -> list[str]:
        """Latch the e-stop and tell the sink at once. Returns the hook errors (the latch holds
        whatever they say: the control loop stops commanding anyway)."""
        with self._lock:
            self.estop = True
            self.paused = True
            self._event("e-stop")
        errors = []
        for hook in self._estop_hooks:
            try:
                hook()
            except Exception as e:  # a hook failing must not undo the latch
                errors.append(f"{type(e).__name__}: {e}")
        return errors

    def reset_estop(self) -> None:
        """Clear the e-stop latch; the platform stays paused until :meth:`resume`."""
        with self._lock:
            if not self.estop:
                return
            for hook in self._reset_hooks:
                hook()  # an error here keeps the latch (raised to the caller)
            self.estop = False
            self.paused = True
            self._event("e-stop reset (paused)")

    def set_gains(self, **values: object) -> Gains:
        """Request new live gains (only those given change).

        Raises:
            InvalidInputError: An unknown name, or a value that is not a finite number within
                :data:`GAIN_RANGES`.
        """
        new = self.gains.as_dict()
        for k, v in values.items():
            if k not in GAIN_RANGES:
                raise InvalidInputError(f"gains.{k}", v, f"unknown gain; valid: {', '.join(GAIN_RANGES)}")
            lo, hi = GAIN_RANGES[k]
            fv = as_finite_number(v)
            if fv is None or not lo <= fv <= hi:
                shown = v if not isinstance(v, int) or abs(v) < 10**20 else f"an integer of {len(str(abs(v)))} digits"
                raise InvalidInputError(f"gains.{k}", shown, f"must be a number in [{lo:g}, {hi:g}]")
            new[k] = fv
        with self._lock:
            self.gains = Gains(**new)
            self._event("gains " + ", ".join(f"{k} {v:g}" for k, v in new.items()))
        return self.gains

    def as_dict(self) -> dict[str, object]:
        return {
            "paused": self.paused,
            "parked": self.parked,
            "estop": self.estop,
            "gains": self.gains.as_dict(),
        }
