"""Reference ("CAD") poses: every engine and the closed form reproduce them."""

import math

import numpy as np
import pytest

import p3dof
from p3dof.engines import reference
from p3dof.engines.mujoco import MujocoModel
from p3dof.engines.pinocchio import PinocchioModel

POSES = reference.load()
PLATFORM = p3dof.Platform()
TOL = 1e-6  # m / rad, as the issue asks


def _pose_vec(p):
    return np.array([p.x, p.y, p.z, p.roll, p.pitch, p.yaw, p.heave])


def test_the_set_is_complete_and_within_limits():
    names = [p.name for p in POSES]
    assert names == list(reference.SITUATIONS)
    for p in POSES:
        assert np.all(np.abs(p.motor_angles) <= math.pi / 4 + 1e-12), p.name
    by = {p.name: p for p in POSES}
    assert by["heave_up"].pose.heave > 0.03 and by["heave_down"].pose.heave < -0.03
    assert by["max_roll"].pose.roll > math.radians(15)
    assert by["max_pitch"].pose.pitch > math.radians(10)
    # edge poses really are at the edge: one motor at the limit
    for name in ("max_roll", "max_pitch", "edge_up_left_nose_down", "edge_down_right_nose_up"):
        assert np.max(np.abs(by[name].motor_angles)) == pytest.approx(math.pi / 4, abs=1e-5), name


@pytest.mark.parametrize("ref", POSES, ids=lambda p: p.name)
def test_paper_fk_reproduces(ref):
    fk = PLATFORM.forward(ref.motor_angles)
    np.testing.assert_allclose(_pose_vec(fk.pose), _pose_vec(ref.pose), atol=TOL)
    np.testing.assert_allclose(fk.ball_points, ref.ball_points, atol=TOL)
    np.testing.assert_allclose(fk.knee_angles, ref.knee_angles, atol=TOL)


@pytest.mark.parametrize("ref", POSES, ids=lambda p: p.name)
def test_closed_form_ik_reproduces(ref):
    sol = PLATFORM.inverse(ref.pose.target)
    np.testing.assert_allclose(sol.motor_angles, ref.motor_angles, atol=TOL)
    np.testing.assert_allclose(sol.knee_angles, ref.knee_angles, atol=TOL)
    np.testing.assert_allclose([sol.pose.x, sol.pose.y, sol.pose.yaw], [ref.pose.x, ref.pose.y, ref.pose.yaw], atol=TOL)
    np.testing.assert_allclose(sol.ball_points, ref.ball_points, atol=TOL)


@pytest.mark.parametrize("engine", [PinocchioModel, MujocoModel], ids=["pinocchio", "mujoco"])
def test_engines_reproduce(engine):
    eng = engine.from_geometry(p3dof.TABLE_I)
    for ref in POSES:
        q = eng.assemble(ref.motor_angles)
        np.testing.assert_allclose(_pose_vec(eng.plate_pose(q)), _pose_vec(ref.pose), atol=TOL, err_msg=ref.name)
        np.testing.assert_allclose(eng.ball_points(q), ref.ball_points, atol=TOL, err_msg=ref.name)


def test_checked_in_file_is_current():
    fresh = reference.generate()
    assert [p.name for p in fresh] == [p.name for p in POSES]
    for a, b in zip(fresh, POSES):
        np.testing.assert_allclose(a.motor_angles, b.motor_angles, atol=1e-12)
        np.testing.assert_allclose(_pose_vec(a.pose), _pose_vec(b.pose), atol=1e-9)


def test_dump_load_round_trip(tmp_path):
    f = tmp_path / "r.yaml"
    f.write_text(reference.dump(POSES))
    again = reference.load(f)
    for a, b in zip(again, POSES):
        assert a.name == b.name
        np.testing.assert_array_equal(a.ball_points, b.ball_points)
