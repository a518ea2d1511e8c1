import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import p3dof
from p3dof import InvalidInputError, Target, UnreachableError
from tests.strategies import targets

DEG = math.pi / 180


def _reachable(platform, target):
    try:
        return platform.inverse(target)
    except UnreachableError:
        assume(False)


def test_home(platform):
    sol = platform.inverse(Target())
    np.testing.assert_allclose(sol.motor_angles, 0, atol=1e-14)
    np.testing.assert_allclose(sol.knee_angles, platform.geometry.home_knee_angle, atol=1e-14)
    assert sol.pose.z == pytest.approx(platform.geometry.home_height)
    assert sol.pose.heave == 0 and sol.pose.x == pytest.approx(0, abs=1e-15)
    assert sol.branches == ("home", "home", "home")
    assert not sol.saturated


@given(targets())
def test_solution_satisfies_all_constraints(target):
    platform = p3dof.Platform()
    sol = _reachable(platform, target)
    g = platform.geometry
    C = sol.ball_points
    # each C_n in its leg's vertical plane through O and A_n (the parasitic-motion constraints)
    for n, az in enumerate(g.azimuths):
        normal = np.array([-math.sin(az), math.cos(az), 0.0])
        assert C[n] @ normal == pytest.approx(0.0, abs=1e-12)
        assert C[n] @ np.array([math.cos(az), math.sin(az), 0.0]) > 0
    # rigid plate: C_n = p + R c_n with the requested heave, roll, pitch
    pose = sol.pose
    np.testing.assert_allclose(pose.position + g.plate_points() @ pose.rotation.T, C, atol=1e-12)
    assert pose.heave == pytest.approx(target.heave, abs=1e-15)
    assert pose.z - g.home_height == pytest.approx(target.heave, abs=1e-15)
    assert (pose.roll, pose.pitch) == (target.roll, target.pitch)
    # link lengths
    B, _ = platform.leg_points(sol.motor_angles, sol.knee_angles)
    np.testing.assert_allclose(np.linalg.norm(B - g.motor_points(), axis=1), g.l1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(C - B, axis=1), g.l2, atol=1e-12)
    assert np.all(np.abs(sol.motor_angles) <= g.motor_limit)


@given(targets())
def test_fk_of_ik_round_trip(target):
    platform = p3dof.Platform()
    sol = _reachable(platform, target)
    fk = platform.forward(sol.motor_angles)
    np.testing.assert_allclose(fk.knee_angles, sol.knee_angles, atol=1e-9)
    p, q = fk.pose, sol.pose
    np.testing.assert_allclose([p.x, p.y, p.z], [q.x, q.y, q.z], atol=1e-10)
    np.testing.assert_allclose([p.roll, p.pitch, p.yaw], [q.roll, q.pitch, q.yaw], atol=1e-10)
    assert fk.residual <= 1e-12


@given(st.lists(st.floats(-45 * DEG, 45 * DEG), min_size=3, max_size=3))
def test_ik_of_fk_round_trip(motors):
    platform = p3dof.Platform()
    try:
        fk = platform.forward(motors)
    except p3dof.AssemblyError:
        assume(False)
        return
    sol = platform.inverse(fk.pose.target, previous=fk)
    np.testing.assert_allclose(sol.motor_angles, motors, atol=1e-9)
    assert sol.pose.yaw == pytest.approx(fk.pose.yaw, abs=1e-10)
    assert sol.pose.x == pytest.approx(fk.pose.x, abs=1e-10)


def test_sign_conventions(platform):
    # positive roll lowers the right side (y < 0, motor 3) and raises the left (motor 2)
    s = platform.inverse(Target(roll=5 * DEG))
    assert s.ball_points[2, 2] < s.ball_points[1, 2]
    assert s.motor_angles[2] < 0 < s.motor_angles[1]
    # positive pitch lowers the nose (x > 0, motor 1)
    s = platform.inverse(Target(pitch=5 * DEG))
    assert s.motor_angles[0] < 0 < s.motor_angles[1]
    assert s.ball_points[0, 2] < platform.geometry.home_height
    # positive heave raises every motor
    assert np.all(platform.inverse(Target(heave=0.01)).motor_angles > 0)


def test_parasitic_motion_is_nonzero_but_small(platform):
    s = platform.inverse(Target(0.01, 8 * DEG, 6 * DEG))
    assert 1e-5 < math.hypot(s.pose.x, s.pose.y) < 0.01
    assert 1e-5 < abs(s.pose.yaw) < 2 * DEG


def test_branch_continuity_near_switch():
    """Heave up to just short of full rod extension, where both branches nearly meet, and back."""
    g = p3dof.PlatformGeometry(motor_limit=math.pi / 2)
    platform = p3dof.Platform(g)
    hmax = platform.inverse_batch(np.linspace(0.085, 0.095, 20001), 0, 0)
    top = np.linspace(0.085, 0.095, 20001)[hmax.reachable].max()
    path = np.concatenate([np.linspace(0, top - 1e-7, 4000), np.linspace(top - 1e-7, -0.05, 4000)])
    prev = None
    angles = []
    for h in path:
        sol = platform.inverse(Target(h), previous=prev)
        angles.append(np.r_[sol.motor_angles, sol.knee_angles])
        prev = sol
        assert sol.branches == ("home", "home", "home")
    angles = np.array(angles)
    # the other branch is close at the top: both solutions differ by < 10 deg there
    legs = platform._solve_scalar(top - 1e-7, 0.0, 0.0)[-1]  # per leg (t1 home, t1 alt, t2 home, t2 alt)
    assert abs(legs[0][0] - legs[0][1]) < 10 * DEG
    jumps = np.abs(np.diff(angles, axis=0)).max()
    assert jumps < 2 * DEG


def test_previous_selects_other_branch():
    g = p3dof.PlatformGeometry(motor_limit=math.pi / 2)
    platform = p3dof.Platform(g)
    t = Target(0.088)
    legs = platform._solve_scalar(t.heave, 0.0, 0.0)[-1]  # per leg (t1 home, t1 alt, t2 home, t2 alt)
    alt_t1, alt_t2 = np.array([leg[1] for leg in legs]), np.array([leg[3] for leg in legs])
    assert np.all(np.abs(alt_t1) <= g.motor_limit)
    sol = platform.inverse(t, previous=alt_t1 + 0.01)
    np.testing.assert_allclose(sol.motor_angles, alt_t1, atol=1e-12)
    np.testing.assert_allclose(sol.knee_angles, alt_t2, atol=1e-12)
    assert sol.branches == ("alt", "alt", "alt")
    assert platform.inverse(t).branches == ("home", "home", "home")


def test_unreachable_motor_limit(platform):
    with pytest.raises(UnreachableError) as ei:
        platform.inverse(Target(heave=-0.08))
    e = ei.value
    assert e.reason == "motor_limit" and e.leg == 1
    assert e.value < -e.limit and e.limit == pytest.approx(45 * DEG)
    assert "leg 1" in str(e) and "motor limit" in str(e)


def test_unreachable_rod():
    platform = p3dof.Platform(p3dof.PlatformGeometry(motor_limit=math.pi / 2))
    with pytest.raises(UnreachableError) as ei:
        platform.inverse(Target(heave=0.2))
    assert ei.value.reason == "rod" and ei.value.value > 1
    assert "rod cannot reach" in str(ei.value)


def test_unreachable_is_p3dof_error():
    assert issubclass(UnreachableError, p3dof.P3dofError)


@given(targets(max_heave=0.15, max_angle_deg=40))
def test_saturate_stays_within_limits_on_the_ray(target):
    platform = p3dof.Platform()
    sol = platform.inverse(target, saturate=True)
    lim = platform.geometry.motor_limit
    assert np.all(np.abs(sol.motor_angles) <= lim)
    assert sol.requested == target
    if sol.saturated:
        # reached target is s * requested, s in [0, 1)
        a, b = sol.target.as_array(), target.as_array()
        s = a @ b / (b @ b)
        assert 0 <= s < 1
        np.testing.assert_allclose(a, s * b, atol=1e-12)
        # on the boundary: a little further along the ray is unreachable
        with pytest.raises(UnreachableError):
            platform.inverse(target.scaled(min(1.0, s + 1e-6)))
    else:
        assert sol.target == target


def test_saturate_heave_reaches_the_limit(platform):
    sol = platform.inverse(Target(heave=-0.2), saturate=True)
    assert sol.saturated
    assert np.max(np.abs(sol.motor_angles)) == pytest.approx(45 * DEG, abs=1e-7)


@pytest.mark.parametrize("field", ["heave", "roll", "pitch"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_target_names_field(field, bad):
    with pytest.raises(ValueError, match=field) as ei:
        Target(**{field: bad})
    assert isinstance(ei.value, InvalidInputError) and ei.value.field == field


def test_non_finite_motor_angles(platform):
    with pytest.raises(InvalidInputError, match=r"motor_angles\[1\]"):
        platform.forward([0.0, float("nan"), 0.0])
    with pytest.raises(InvalidInputError, match="3 elements"):
        platform.forward([0.0, 0.0])


def test_forward_limits_and_assembly_errors(platform):
    with pytest.raises(UnreachableError) as ei:
        platform.forward([0, 0, 50 * DEG])
    assert ei.value.leg == 3 and ei.value.reason == "motor_limit"
    # short rods and cranks turned outwards: the B_n are too far apart to hold the plate
    short = p3dof.Platform(p3dof.PlatformGeometry(l2=0.05))
    with pytest.raises(p3dof.AssemblyError) as ei:
        short.forward([math.pi] * 3, check_limits=False)
    assert ei.value.iterations > 0 and ei.value.residual > 1e-3
    np.testing.assert_allclose(ei.value.motor_angles, math.pi)


def test_forward_warm_start_follows_previous(platform):
    prev = platform.forward([0.1, 0.2, -0.1])
    nxt = platform.forward([0.11, 0.2, -0.1], previous=prev)
    assert nxt.iterations <= 4
    assert np.abs(nxt.knee_angles - prev.knee_angles).max() < 0.05


@given(st.lists(targets(max_heave=0.1, max_angle_deg=30), min_size=1, max_size=30))
def test_batch_matches_scalar(ts):
    platform = p3dof.Platform()
    b = platform.inverse_batch([t.heave for t in ts], [t.roll for t in ts], [t.pitch for t in ts])
    assert b.motor_angles.shape == (len(ts), 3) and len(b) == len(ts)
    lean = platform.inverse_batch([t.heave for t in ts], [t.roll for t in ts], [t.pitch for t in ts], knees=False)
    assert lean.knee_angles is None
    np.testing.assert_array_equal(lean.motor_angles, b.motor_angles)
    assert lean.reason.tolist() == b.reason.tolist() and lean.leg.tolist() == b.leg.tolist()
    np.testing.assert_array_equal(lean.yaw, b.yaw)
    for i, t in enumerate(ts):
        try:
            sol = platform.inverse(t)
        except UnreachableError as e:
            assert not b.reachable[i]
            assert b.reason[i] == e.reason and b.leg[i] == e.leg  # the same first failing leg
            assert np.isnan(b.motor_angles[i]).all() and np.isnan(b.knee_angles[i]).all()
            assert np.isnan([b.x[i], b.y[i], b.z[i], b.yaw[i]]).all()
            continue
        assert b.reachable[i] and b.reason[i] == "" and b.leg[i] == 0
        np.testing.assert_allclose(b.motor_angles[i], sol.motor_angles, atol=1e-14)
        np.testing.assert_allclose(b.knee_angles[i], sol.knee_angles, atol=1e-14)
        assert b.yaw[i] == pytest.approx(sol.pose.yaw, abs=1e-15)
        assert (b.x[i], b.y[i], b.z[i]) == pytest.approx((sol.pose.x, sol.pose.y, sol.pose.z), abs=1e-15)


def test_batch_non_finite_rows_flagged(platform):
    b = platform.inverse_batch([0.0, float("nan"), 0.01], 0.0, [0.0, 0.0, float("inf")])
    assert b.reachable.tolist() == [True, False, False]
    assert b.reason.tolist() == ["", "nonfinite", "nonfinite"]


def test_rotation_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(100):
        r, p, y = rng.uniform(-1.5, 1.5, 3)
        R = p3dof.rotation_zyx(r, p, y)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(p3dof.euler_zyx(R), (r, p, y), atol=1e-12)


def test_rod_end_misalignment(platform):
    h = platform.inverse(Target())
    np.testing.assert_allclose(
        platform.rod_end_misalignment(h.motor_angles, h.knee_angles, h.pose.rotation), 0, atol=1e-7
    )
    # pure heave: the plate stays level, each rod end turns by the change of the rod's elevation
    s = platform.inverse(Target(heave=0.03))
    e0 = platform.geometry.home_knee_angle
    np.testing.assert_allclose(
        platform.rod_end_misalignment(s.motor_angles, s.knee_angles, s.pose.rotation),
        np.abs(s.motor_angles + s.knee_angles - e0),
        atol=1e-12,
    )
    # a tilt adds to it: the rod ends of the tilted legs see more than the heave alone
    t = platform.inverse(Target(0.0, 10 * DEG, 0.0))
    mis = platform.rod_end_misalignment(t.motor_angles, t.knee_angles, t.pose.rotation)
    assert np.all(mis > 0) and mis.max() < 45 * DEG


@given(st.lists(targets(max_heave=0.1, max_angle_deg=30), min_size=1, max_size=40))
def test_lean_reachable_matches_batch(ts):
    platform = p3dof.Platform()
    h, r, p = ([getattr(t, k) for t in ts] for k in ("heave", "roll", "pitch"))
    np.testing.assert_array_equal(platform.reachable(h, r, p), platform.inverse_batch(h, r, p).reachable)


@pytest.mark.parametrize(
    "args",
    [(np.zeros((3, 3)), 0.0, 0.0), ([0.0, 0.0], [0.0, 0.0, 0.0], 0.0), (["a"], 0.0, 0.0)],
    ids=["2-D", "lengths", "text"],
)
def test_batch_bad_shapes_are_named(platform, args):
    with pytest.raises(p3dof.InvalidInputError, match="heave, roll, pitch"):
        platform.inverse_batch(*args)
    with pytest.raises(p3dof.InvalidInputError, match="heave, roll, pitch"):
        platform.reachable(*args)


def test_batch_edge_inputs(platform, recwarn):
    assert len(platform.inverse_batch([], [], [])) == 0
    b = platform.inverse_batch([1e308, -np.inf, np.nan, 0.0], [0.0, 1e300, 0.0, 0.0], 0.0)
    assert b.reason.tolist() == ["rod", "nonfinite", "nonfinite", ""]
    assert b.leg.tolist()[1:] == [0, 0, 0]
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]  # no numpy noise


@given(targets(max_heave=0.08, max_angle_deg=25))
@settings(max_examples=60)
def test_rod_end_misalignment_matches_the_rotation_it_defines(t):
    """The trace shortcut against the definition: the angle of D_n = Rz(az) Ry(e0 - e_n) Rz(-az) R_plate
    (a rotation by e0 - e_n about the leg-plane normal, then the plate's), built with scipy."""
    from scipy.spatial.transform import Rotation

    platform = p3dof.Platform()
    try:
        s = platform.inverse(t)
    except p3dof.UnreachableError:
        return
    g = platform.geometry
    want = []
    for n in range(3):
        az = g.azimuths[n]
        d = g.home_knee_angle - (s.motor_angles[n] + s.knee_angles[n])
        axis = np.array([-math.sin(az), math.cos(az), 0.0])
        D = Rotation.from_rotvec(d * axis).as_matrix() @ s.pose.rotation
        want.append(Rotation.from_matrix(D).magnitude())
    got = platform.rod_end_misalignment(s.motor_angles, s.knee_angles, s.pose.rotation)
    np.testing.assert_allclose(got, want, atol=1e-7)
