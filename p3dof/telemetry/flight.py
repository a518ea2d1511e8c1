"""Flight simulators' aircraft state -> a car-axes sample (shared by ``xplane://`` and ``dcs://``).

Aircraft report attitude as aviation Euler angles (heading psi from true north, clockwise; pitch
theta, nose up positive; bank phi, right wing down positive; rotation order heading, pitch, bank)
and body rates in aviation body axes (x forward, y right wing, z down: p roll, q pitch, r yaw). The
acceleration the cueing needs (gravity excluded) is the derivative of the velocity in a north-east-
down frame, turned into the body by the Euler angles. Only these standard definitions are used:

* body (forward, right, down) -> ISO (forward, left, up): (x, -y, -z); rates (p, -q, -r);
* orientation: roll = phi (right side down), pitch = -theta (nose down), yaw = -psi (to the left).

When a game gives no body rates they are the Euler-angle derivatives turned into the body
(p = phi' - psi' sin theta, q = theta' cos phi + psi' cos theta sin phi, r = -theta' sin phi +
psi' cos theta cos phi). A simulation clock that stops while packets keep coming means the sim is
paused: the sample's state is PAUSED.
"""

from __future__ import annotations

import math

from p3dof.telemetry.sample import GameState, TelemetrySample, require_finite

__all__ = ["FlightKinematics", "body_from_ned", "ned_from_body", "wrap_pi"]

Vec = tuple[float, float, float]


def wrap_pi(a: float) -> float:
    """``a`` wrapped to (-pi, pi] [rad]."""
    return math.atan2(math.sin(a), math.cos(a))


def _rows(psi: float, theta: float, phi: float) -> tuple[Vec, Vec, Vec]:
    """The body -> NED rotation matrix R = Rz(psi) Ry(theta) Rx(phi), by rows."""
    cps, sps, cth, sth, cph, sph = (
        math.cos(psi),
        math.sin(psi),
        math.cos(theta),
        math.sin(theta),
        math.cos(phi),
        math.sin(phi),
    )
    return (
        (cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps),
        (cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps),
        (-sth, sph * cth, cph * cth),
    )


def body_from_ned(v: Vec, psi: float, theta: float, phi: float) -> Vec:
    """A NED vector in aviation body axes (forward, right, down): R^T v."""
    r = _rows(psi, theta, phi)
    return (
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    )


def ned_from_body(v: Vec, psi: float, theta: float, phi: float) -> Vec:
    """A body vector (forward, right, down) in NED: R v (the fakes use it)."""
    r = _rows(psi, theta, phi)
    return tuple(row[0] * v[0] + row[1] * v[1] + row[2] * v[2] for row in r)  # type: ignore[return-value]


class FlightKinematics:
    """Consecutive aircraft states -> samples (the previous state is kept for the derivatives)."""

    max_gap = 0.5
    """Longest gap [s] a derivative is taken over; after a longer one the next sample gives zeros."""

    def __init__(self) -> None:
        self.prev: tuple[float, float, float, float, Vec] | None = None
        self.stalled = 0

    def reset(self) -> None:
        self.prev = None
        self.stalled = 0

    def sample(
        self,
        t: float,
        psi: float,
        theta: float,
        phi: float,
        v_ned: Vec,
        body_rates: Vec | None = None,
        speed: float | None = None,
    ) -> TelemetrySample:
        """One state: sim time ``t`` [s], Euler angles [rad], velocity north, east, down [m/s],
        optional (p, q, r) [rad/s] and airspeed [m/s] (default: the velocity's norm)."""
        require_finite("aircraft state", (t, psi, theta, phi, *v_ned, *(body_rates or ()), speed or 0.0))
        prev = self.prev
        if prev is not None and t < prev[0]:
            prev = self.prev = None  # a new flight / restart
        accel: Vec = (0.0, 0.0, 0.0)
        rates: Vec = body_rates if body_rates is not None else (0.0, 0.0, 0.0)
        state = GameState.DRIVING
        if prev is not None and t == prev[0]:
            self.stalled += 1
            state = GameState.PAUSED if self.stalled >= 2 else GameState.DRIVING
        elif prev is not None and t - prev[0] < self.max_gap:
            self.stalled = 0
            dt = t - prev[0]
            a_ned = tuple((a - b) / dt for a, b in zip(v_ned, prev[4]))
            accel = body_from_ned(a_ned, psi, theta, phi)  # type: ignore[arg-type]
            if body_rates is None:
                dpsi, dth, dph = wrap_pi(psi - prev[1]) / dt, wrap_pi(theta - prev[2]) / dt, wrap_pi(phi - prev[3]) / dt
                cth, sth, cph, sph = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
                rates = (dph - dpsi * sth, dth * cph + dpsi * cth * sph, -dth * sph + dpsi * cth * cph)
        else:
            self.stalled = 0
        if state == GameState.PAUSED:
            rates = (0.0, 0.0, 0.0)
        self.prev = (t, psi, theta, phi, v_ned)
        sp = math.sqrt(sum(x * x for x in v_ned)) if speed is None else abs(speed)
        return TelemetrySample(
            t=t,
            accel=(accel[0], -accel[1], -accel[2]),
            angular_velocity=(rates[0], -rates[1], -rates[2]),
            orientation=(wrap_pi(phi), -wrap_pi(theta), -psi),
            speed=sp,
            state=state,
        )
