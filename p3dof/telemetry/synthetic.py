"""A synthetic 50 s driving session from a small vehicle model (labelled synthetic).

The paper drove its platform with 50 s of Assetto Corsa data. p3dof ships a stand-in generated
here, so the demo runs without a game. It is **synthetic**: no game produced it. The model:

* a point-mass car on a track given by speed targets and curvature knots: longitudinal acceleration
  a_x = dv/dt (throttle, braking up to ~0.9 g), lateral a_y = v^2 kappa (left corners kappa > 0),
  yaw rate v kappa; body roll +k_roll a_y (a left turn rolls the body right side down) and pitch
  -k_pitch a_x (braking dips the nose) through a first-order lag;
* a road with an elevation profile along the distance driven: two crests (one taken flat out at
  ~38 m/s, ~-3 m/s^2: the car goes light), two compressions (up to ~+3 m/s^2), the grade showing
  in the body pitch; a random surface of ISO 8608 class A roughness (a smooth circuit:
  displacement PSD 16e-6 m^3 at 0.1 cycle/m, falling as n^-2), different but correlated under the
  left and right wheels; kerbs (rumble kerbs: 25 mm bumps every 1.6 m, ~12 Hz at corner speed)
  under the inside wheels at four apexes, reported as ``surface`` 1;
* four quarter-car suspensions (sprung 300 kg, unsprung 35 kg, spring 30 kN/m, damper 2.5 kN s/m,
  tyre 250 kN/m: body ~1.5 Hz, wheel hop ~14 Hz), integrated at 1 kHz and sampled at ``rate``;
  the rear wheels meet the road a wheelbase (2.6 m) later. The body's heave acceleration is the
  mean of the four corners (``az``), its pitch and roll from their differences are added to the
  body attitude and rates; suspension travel per wheel (compression positive) includes the load
  transfer of braking and cornering;
* a six-speed gearbox (upshift at 7800 rpm, downshift below 4200 rpm when braking, at most one
  shift per 0.4 s) gives ``rpm`` and ``gear``.

Regenerate the shipped file with ``python -m p3dof.telemetry.synthetic``.
"""

from __future__ import annotations

import numpy as np

from p3dof.telemetry.replay import SAMPLE_PATH, write_recording
from p3dof.telemetry.sample import GameState, TelemetrySample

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
# kerbs: (start [s], duration [s], side: +1 left wheels, -1 right wheels) -- the inside of the corner
_KERBS = [(14.8, 0.5, 1), (25.8, 0.4, -1), (28.3, 0.4, -1), (43.3, 0.5, -1)]
# elevation features: (time at the top [s], height [m], half-width [m]); negative height = compression
_HILLS = [(4.0, -0.35, 14.0), (17.5, 0.5, 18.0), (33.0, 0.6, 24.0), (46.5, -0.4, 15.0)]

_WHEELBASE, _TRACK = 2.6, 1.6  # [m]
_MS, _MU, _KS, _CS, _KT = 300.0, 35.0, 30e3, 2.5e3, 250e3  # quarter car [kg, kg, N/m, N s/m, N/m]
_GEARS = (3.2, 2.3, 1.75, 1.4, 1.15, 0.95)  # gearbox ratios
_RPM_PER_MPS = 60.0 / (2 * np.pi * 0.31) * 3.9  # engine rpm per m/s per unit ratio: final drive 3.9, wheel 0.31 m


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    k = np.hanning(2 * n + 1)
    k /= k.sum()
    pad = np.r_[np.full(n, x[0]), x, np.full(n, x[-1])]
    return np.convolve(pad, k, mode="valid")


def _road(s_grid: np.ndarray, rng: np.random.Generator, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Left and right road heights [m] on a distance grid: ISO 8608 class A roughness."""
    sigma = np.sqrt(2 * np.pi**2 * 16e-6 * 0.1**2 / ds)  # slope samples of an n^-2 displacement PSD
    common = np.cumsum(rng.normal(0.0, sigma, len(s_grid))) * ds
    sides = [common + 0.5 * np.cumsum(rng.normal(0.0, sigma, len(s_grid))) * ds for _ in range(2)]
    n = int(20.0 / ds)  # take out wavelengths beyond ~40 m (they are the hills' job)
    return sides[0] - _smooth(sides[0], n), sides[1] - _smooth(sides[1], n)


def _quarter_cars(road: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Sprung and unsprung displacements [m] of quarter cars (columns) driven by road heights."""
    zs = road[0].copy()  # at rest on the road
    vs = np.zeros_like(zs)
    zu = road[0].copy()
    vu = np.zeros_like(zs)
    out_s = np.empty_like(road)
    out_u = np.empty_like(road)
    for i, r in enumerate(road):  # semi-implicit Euler
        f = _KS * (zu - zs) + _CS * (vu - vs)
        vs = vs + dt * f / _MS
        vu = vu + dt * (-f + _KT * (r - zu)) / _MU
        zs = zs + dt * vs
        zu = zu + dt * vu
        out_s[i], out_u[i] = zs, zu
    return out_s, out_u


def _gearbox(v: np.ndarray, ax: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    gear = np.empty(len(v), dtype=int)
    g, hold = 1, 0.0
    for i, vi in enumerate(v):
        rpm = vi * _RPM_PER_MPS * _GEARS[g - 1]
        hold -= dt
        if hold <= 0 and rpm > 7800 and g < len(_GEARS):
            g, hold = g + 1, 0.4
        elif hold <= 0 and rpm < 4200 and g > 1 and ax[i] < 0:
            g, hold = g - 1, 0.4
        gear[i] = g
    rpm = np.maximum(v * _RPM_PER_MPS * np.array(_GEARS)[gear - 1], 1100.0)
    return _smooth(rpm, 5), gear


def generate(duration: float = 50.0, rate: float = 100.0, seed: int = 1) -> list[TelemetrySample]:
    """The synthetic session: ``duration`` [s] at ``rate`` [Hz]."""
    rng = np.random.default_rng(seed)
    sub = 10  # the suspension runs at 10x the output rate
    dt = 1.0 / (rate * sub)
    t = np.arange(round(duration * rate * sub) + 1) * dt
    kt, kv, kk = (np.array(c) for c in zip(*_KNOTS))
    v = _smooth(np.interp(t, kt, kv), int(0.4 * rate * sub))
    kappa = _smooth(np.interp(t, kt, kk), int(0.3 * rate * sub))
    ax = np.gradient(v, dt)
    ay = v * v * kappa
    yaw_rate = v * kappa
    yaw = np.cumsum(yaw_rate) * dt
    dist = np.cumsum(v) * dt
    # the road: hills (by time of passage -> distance), roughness, kerbs; under each wheel
    ds = 0.02
    s_grid = np.arange(-_WHEELBASE - 1.0, dist[-1] + 1.0, ds)
    hill = np.zeros_like(s_grid)
    for t_top, height, width in _HILLS:
        hill += height * np.exp(-(((s_grid - np.interp(t_top, t, dist)) / width) ** 2))
    rough_l, rough_r = _road(s_grid, rng, ds)
    kerb_l, kerb_r = np.zeros_like(s_grid), np.zeros_like(s_grid)
    surface = np.zeros(len(t), dtype=int)
    for start, dur, side in _KERBS:
        s0, s1 = np.interp([start, start + dur], t, dist)
        m = (s_grid >= s0) & (s_grid < s1 + _WHEELBASE)
        bump = 0.025 * (0.5 - 0.5 * np.cos(2 * np.pi * (s_grid[m] - s0) / 1.6))
        (kerb_l if side > 0 else kerb_r)[m] += bump
        surface[(t >= start) & (t < start + dur + _WHEELBASE / np.interp(start, t, v))] = 1
    wheels = []  # fl, fr, rl, rr: road height relative to the hill surface under the car's centre
    for back in (0.0, _WHEELBASE):
        for rough, kerb in ((rough_l, kerb_l), (rough_r, kerb_r)):
            wheels.append(np.interp(dist - back, s_grid, rough + kerb))
    zs, zu = _quarter_cars(np.array(wheels).T, dt)
    # the hills move the whole car along the road: z'' = h''(s) v^2 + h'(s) a_x, lagged by the body
    h = np.interp(dist - _WHEELBASE / 2, s_grid, hill)
    grade = np.gradient(h, dt) / np.maximum(v, 1.0)
    az_hill = _smooth(np.gradient(np.gradient(h, dt), dt), int(0.06 * rate * sub))
    body_acc = np.gradient(np.gradient(zs.mean(axis=1), dt), dt)
    az = az_hill + _smooth(body_acc, sub)  # (anti-aliased before sampling at ``rate``)
    # body attitude: the chassis model, the suspension's pitch and roll, the road grade
    k_roll, k_pitch, tau = np.radians(0.35), np.radians(0.30), 0.15
    a = dt / (tau + dt)
    roll = np.zeros_like(t)
    pitch = np.zeros_like(t)
    for i in range(1, len(t)):
        roll[i] = roll[i - 1] + a * (k_roll * ay[i] - roll[i - 1])
        pitch[i] = pitch[i - 1] + a * (-k_pitch * ax[i] - pitch[i - 1])
    pitch += (zs[:, 2] + zs[:, 3] - zs[:, 0] - zs[:, 1]) / (2 * _WHEELBASE) - np.arctan(grade)
    roll += (zs[:, 0] + zs[:, 2] - zs[:, 1] - zs[:, 3]) / (2 * _TRACK)
    wx = _smooth(np.gradient(roll, dt), sub)
    wy = _smooth(np.gradient(pitch, dt), sub)
    # suspension travel (compression +): wheel vs body, plus the load transfer of braking / cornering
    travel = zu - zs  # relative to the static ride height
    travel[:, :2] += -0.0022 * ax[:, None]
    travel[:, 2:] -= -0.0022 * ax[:, None]
    travel[:, [1, 3]] += 0.0018 * ay[:, None]  # a left turn loads the right wheels
    travel[:, [0, 2]] -= 0.0018 * ay[:, None]
    rpm, gear = _gearbox(v, ax, dt)
    idx = np.arange(0, len(t), sub)

    def q(x: np.ndarray) -> list[float]:  # 6 significant digits: a compact file, read back exactly
        return [float(f"{v:.6g}") for v in x[idx]]

    cols = [q(c) for c in (t, ax, ay, az, wx, wy, yaw_rate, roll, pitch, yaw, v, rpm, *travel.T)]
    return [
        TelemetrySample(
            c[0],
            (c[1], c[2], c[3]),
            (c[4], c[5], c[6]),
            (c[7], c[8], c[9]),
            c[10],
            GameState.DRIVING,
            rpm=c[11],
            gear=int(gear[i]),
            suspension=(c[12], c[13], c[14], c[15]),
            surface=int(surface[i]),
        )
        for i, c in zip(idx, zip(*cols))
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
