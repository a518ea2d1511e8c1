"""A synthetic 50 s driving session from a small vehicle model (labelled synthetic).

The paper drove its platform with 50 s of Assetto Corsa data. p3dof ships a stand-in generated
here, so the demo runs without a game: a point-mass car on a track described by speed targets and
curvature, with a first-order body roll/pitch suspension model, kerb strikes and road bumps.

* longitudinal acceleration a_x = dv/dt (acceleration, braking up to ~0.9 g);
* lateral acceleration a_y = v^2 kappa (left corners kappa > 0, right corners kappa < 0);
* yaw rate = v kappa; body roll = +k_roll a_y (a left turn rolls the body right side down), body
  pitch = -k_pitch a_x (braking dips the nose); their rates by differentiation;
* vertical acceleration: road bumps (a band-limited random signal) and kerbs (12 Hz bursts).

Regenerate the shipped file with ``python -m p3dof.telemetry.synthetic``.
"""

from __future__ import annotations

import numpy as np

from .replay import SAMPLE_PATH, write_recording
from .sample import GameState, TelemetrySample

# (time [s], target speed [m/s], curvature [1/m]) knots of the lap
_KNOTS = [
    (0.0, 12.0, 0.0),
    (1.0, 12.0, 0.0),
    (6.0, 38.0, 0.0),  # full-throttle straight
    (7.0, 38.0, 0.0),
    (9.5, 16.0, 0.0),  # hard braking
    (10.5, 16.0, 1 / 28),  # left hairpin
    (14.5, 17.0, 1 / 28),
    (15.5, 22.0, 0.0),
    (19.0, 33.0, 0.0),
    (20.5, 22.0, 0.0),  # braking
    (21.0, 22.0, -1 / 45),  # right corner
    (25.5, 23.0, -1 / 45),
    (26.5, 26.0, 1 / 60),  # left-right chicane
    (28.0, 26.0, -1 / 60),
    (29.5, 28.0, 0.0),
    (34.0, 40.0, 0.0),  # long straight
    (36.0, 40.0, 0.0),
    (38.0, 20.0, 0.0),  # braking
    (39.0, 20.0, -1 / 32),  # right hairpin
    (43.0, 19.0, -1 / 32),
    (44.0, 24.0, 0.0),
    (48.0, 34.0, 0.0),
    (50.0, 35.0, 0.0),
]
_KERBS = [(14.8, 0.5), (25.8, 0.4), (28.3, 0.4), (43.3, 0.5)]  # (start [s], duration [s])


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    k = np.hanning(2 * n + 1)
    k /= k.sum()
    pad = np.r_[np.full(n, x[0]), x, np.full(n, x[-1])]
    return np.convolve(pad, k, mode="valid")


def generate(duration: float = 50.0, rate: float = 100.0, seed: int = 1) -> list[TelemetrySample]:
    """The synthetic session: ``duration`` [s] at ``rate`` [Hz]."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    t = np.arange(round(duration * rate) + 1) * dt
    kt, kv, kk = (np.array(c) for c in zip(*_KNOTS))
    v = _smooth(np.interp(t, kt, kv), int(0.4 * rate))
    kappa = _smooth(np.interp(t, kt, kk), int(0.3 * rate))
    ax = np.gradient(v, dt)
    ay = v * v * kappa
    yaw_rate = v * kappa
    yaw = np.cumsum(yaw_rate) * dt
    # body motion: first-order suspension lag (time constant 0.15 s)
    k_roll, k_pitch, tau = np.radians(0.35), np.radians(0.30), 0.15
    a = dt / (tau + dt)
    roll = np.zeros_like(t)
    pitch = np.zeros_like(t)
    for i in range(1, len(t)):
        roll[i] = roll[i - 1] + a * (k_roll * ay[i] - roll[i - 1])
        pitch[i] = pitch[i - 1] + a * (-k_pitch * ax[i] - pitch[i - 1])
    # vertical: band-limited road noise scaled with speed, plus kerb bursts
    az = _smooth(rng.normal(0.0, 1.0, len(t)), 3) * 0.25 * (v / 30.0)
    for start, dur in _KERBS:
        m = (t >= start) & (t < start + dur)
        az[m] += 3.5 * np.sin(2 * np.pi * 12.0 * (t[m] - start)) * np.sin(np.pi * (t[m] - start) / dur)
    wx = np.gradient(roll, dt)
    wy = np.gradient(pitch, dt)
    return [
        TelemetrySample(
            float(t[i]),
            (float(ax[i]), float(ay[i]), float(az[i])),
            (float(wx[i]), float(wy[i]), float(yaw_rate[i])),
            (float(roll[i]), float(pitch[i]), float(yaw[i])),
            float(v[i]),
            GameState.DRIVING,
        )
        for i in range(len(t))
    ]


def main() -> None:
    n = write_recording(
        SAMPLE_PATH,
        generate(),
        comment="SYNTHETIC data: p3dof.telemetry.synthetic vehicle model, 50 s at 100 Hz (not from a game).",
    )
    print(f"wrote {SAMPLE_PATH} ({n} rows, {SAMPLE_PATH.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
