"""Washout filters, sign rules, the soft workspace limit, profiles, the stepper model."""

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.cueing import MotionCueing, TransferFunction, load_profile
from p3dof.model.actuators import Actuator
from p3dof.model.values import STANDARD_GRAVITY as G
from p3dof.model.workspace import WorkspaceLimiter
from p3dof.runtime.motor import StepperBank, StepperSettings
from p3dof.telemetry import TelemetrySample
from tests.strategies import targets

PLATFORM = p3dof.Platform()


def run(cue, accel=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), T=20.0, dt=0.01):
    out = []
    for i in range(int(T / dt)):
        out.append(cue.update(TelemetrySample(i * dt, accel, rates), dt))
    return np.array([o.as_array() for o in out])


def test_tustin_matches_continuous_first_order():
    tf = TransferFunction([1.0], [1.0, 2.0])  # 1/(s+2): step -> 0.5 (1 - exp(-2t))
    dt = 0.001
    y = [tf(1.0, dt) for _ in range(2000)]
    t = np.arange(2000) * dt  # the step starts at sample 0 (Tustin averages it: half a sample lead)
    np.testing.assert_allclose(y, 0.5 * (1 - np.exp(-2 * (t + dt / 2))), atol=1e-6)


def test_heave_highpass_returns_to_zero():
    cue = MotionCueing()
    out = run(cue, accel=(0.0, 0.0, 3.0), T=30.0)
    heave = out[:, 0]
    assert heave.max() > 0.05  # a real transient cue
    assert abs(heave[-1]) < 1e-4  # washed out
    assert np.all(np.isfinite(out))


def test_heave_response_is_rate_independent():
    a = run(MotionCueing(), accel=(0, 0, 2.0), T=4.0, dt=0.01)[::1, 0]
    b = run(MotionCueing(), accel=(0, 0, 2.0), T=4.0, dt=0.001)[9::10, 0]
    np.testing.assert_allclose(a, b, atol=2e-3)


def test_steady_tilt_is_asin_a_over_g():
    cue = MotionCueing()
    ax = -1.5  # braking, small enough to stay under max_tilt
    out = run(cue, accel=(ax, 0.0, 0.0), T=30.0)
    assert out[-1, 2] == pytest.approx(math.asin(1.5 / G), abs=1e-6)  # +pitch: nose down
    ay = 1.2  # left turn
    out = run(MotionCueing(), accel=(0.0, ay, 0.0), T=30.0)
    assert out[-1, 1] == pytest.approx(math.asin(ay / G), abs=1e-6)  # +roll: right side down


def test_tilt_rate_limit_holds():
    prof = load_profile()
    cue = MotionCueing(prof)
    dt = 0.01
    out = run(cue, accel=(-8.0, 9.0, 0.0), T=10.0, dt=dt)
    rate = np.abs(np.diff(out[:, 1:], axis=0)).max() / dt
    assert rate <= math.radians(prof.tilt.rate_limit_deg_s) * (1 + 1e-9)
    assert out[-1, 1] == pytest.approx(math.radians(prof.tilt.max_tilt_deg), abs=1e-9)


def test_sign_rules_through_the_ik():
    # a sustained left turn lowers the right side of the plate (driver pushed outward)
    t = run(MotionCueing(), accel=(0.0, 5.0, 0.0), T=5.0)[-1]
    sol = PLATFORM.inverse(p3dof.Target(*t))
    assert sol.ball_points[2, 2] < sol.ball_points[1, 2]  # C3 (right rear) below C2 (left rear)
    # braking lowers the nose; accelerating raises it
    t = run(MotionCueing(), accel=(-5.0, 0.0, 0.0), T=5.0)[-1]
    assert PLATFORM.inverse(p3dof.Target(*t)).ball_points[0, 2] < PLATFORM.home_height
    t = run(MotionCueing(), accel=(4.0, 0.0, 0.0), T=5.0)[-1]
    assert PLATFORM.inverse(p3dof.Target(*t)).ball_points[0, 2] > PLATFORM.home_height


def test_invert_and_gain_settings(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[tilt]\ninvert_roll = true\ngain_pitch = 0.5\n")
    prof = load_profile(f)
    t = run(MotionCueing(prof), accel=(-1.0, 1.0, 0.0), T=20.0)[-1]
    assert t[1] == pytest.approx(-math.asin(1.0 / G), abs=1e-6)
    assert t[2] == pytest.approx(0.5 * math.asin(1.0 / G), abs=1e-6)


def test_rotation_center_height_keeps_the_seat_height():
    f_prof = load_profile()
    f_prof.platform.rotation_center_height_m = 0.5
    cue = MotionCueing(f_prof)
    t = run(cue, accel=(0.0, 6.0, 0.0), T=10.0)[-1]
    assert t[0] == pytest.approx(0.5 * (1 - math.cos(t[1]) * math.cos(t[2])), abs=1e-9)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[nope]\na = 1\n", "unknown profile section"),
        ("[heave]\ngainn = 1\n", "unknown key; valid: gain"),
        ("[heave]\ngain = 'x'\n", "finite number"),
        ("[heave]\ninvert = 1\n", "true or false"),
    ],
)
def test_profile_errors(tmp_path, text, match):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(p3dof.InvalidInputError, match=match):
        load_profile(f)


LIMITER = WorkspaceLimiter(PLATFORM, 0.7, 0.02)


@given(targets(max_heave=0.3, max_angle_deg=60))
@settings(max_examples=300)
@example(p3dof.Target(heave=-0.06640625, roll=0.9375, pitch=-0.5))  # an island of reach at big tilts
def test_soft_limit_never_leaves_the_workspace(target):
    out, limited = LIMITER(target)
    PLATFORM.inverse(out)  # raises if outside
    # along the same ray, not farther than the request
    assert np.linalg.norm(out.as_array()) <= np.linalg.norm(target.as_array()) + 1e-15
    if not limited:
        assert out == target


def test_soft_limit_is_identity_inside_and_smooth_at_the_edge():
    small = p3dof.Target(0.005, 0.01, -0.01)
    assert LIMITER(small) == (small, False)
    # along a ray through the edge the output is continuous and monotone, and never reaches it
    ray = [LIMITER(p3dof.Target(0.0, s * 0.4, 0.0))[0].roll for s in np.linspace(0.01, 1.5, 300)]
    d = np.diff(ray)
    assert np.all(d >= -1e-12) and np.max(d) < 0.005
    edge = PLATFORM.inverse(p3dof.Target(roll=1.0), saturate=True).target.roll
    assert max(ray) < edge


def test_stepper_model_speed_accel_and_steps():
    st = StepperSettings(Actuator(microsteps=8), max_speed=2.0, max_accel=20.0)
    bank = StepperBank(st)
    dt = 0.001
    prev = bank.angles.copy()
    for _ in range(2000):
        a = bank.update([0.5, -0.3, 0.0], dt)
        v = (a - prev) / dt
        assert np.all(np.abs(v) <= st.max_speed + st.step_angle / dt)  # one step of quantisation
        prev = a.copy()
        steps = a / st.step_angle
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    np.testing.assert_allclose(bank.angles, [0.5, -0.3, 0.0], atol=st.step_angle)


@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-0.02, 0.02))
@settings(max_examples=60, deadline=None)
def test_soft_limit_edge_matches_a_dense_batch_scan(h, r, p, turn):
    """The edge search (plain-float checks, first unreachable grid point, bisection; warm-started
    from a nearby direction) against a dense vectorised scan of the same ray with reachable()."""
    d = np.array([h, r, p])
    assume(np.linalg.norm(d) > 0.1)
    d /= np.linalg.norm(d)

    def dense(direction):
        lam = np.linspace(0.0, 2.0, 40001)[1:]
        pts = lam[:, None] * (direction * WorkspaceLimiter.SCALE)[None, :]
        ok = PLATFORM.reachable(pts[:, 0], pts[:, 1], pts[:, 2])
        if ok.all():
            return 2.0
        i = int(np.argmin(ok))
        return float(lam[i - 1]) if i > 0 else 0.0

    lim = WorkspaceLimiter(PLATFORM)
    assert lim.edge_distance(d) == pytest.approx(dense(d), abs=2e-4)
    d2 = d + turn * np.array([d[1], -d[0], 0.3])  # a nearby direction: the warm bracket
    d2 /= np.linalg.norm(d2)
    assert lim.edge_distance(d2) == pytest.approx(dense(d2), abs=2e-4)
