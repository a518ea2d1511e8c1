"""Pinocchio and MuJoCo models from the URDF, against the closed form and each other."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings

import p3dof
from p3dof.engines.mujoco import MujocoModel
from p3dof.engines.pinocchio import PinocchioModel
from tests.strategies import targets


@pytest.fixture(scope="module")
def pin_model():
    return PinocchioModel.from_geometry(p3dof.TABLE_I)


@pytest.fixture(scope="module")
def mj_model():
    return MujocoModel.from_geometry(p3dof.TABLE_I)


PLATFORM = p3dof.Platform()
# module-level engines for the hypothesis tests (function-scoped fixtures do not mix with @given)
_PM = PinocchioModel.from_geometry(p3dof.TABLE_I)
_MJ = MujocoModel.from_geometry(p3dof.TABLE_I)


def _sol(target):
    try:
        return PLATFORM.inverse(target)
    except p3dof.UnreachableError:
        assume(False)


def _ball_angles(pm, sol):
    """Ball angles from the closed form: plate orientation relative to the ball's zero frame."""
    q = pm.configuration(sol.motor_angles, sol.knee_angles)
    T0 = pm.frame_placement(q, "ball1_z_link")  # joint frame with ball angles 0
    Rrel = T0[:3, :3].T @ sol.pose.rotation
    # Rrel = Rz(a) Ry(b) Rx(c)
    roll, pitch, yaw = p3dof.euler_zyx(Rrel)
    return np.array([yaw, pitch, roll])


@given(targets())
@settings(max_examples=60)
def test_closed_form_closes_the_pinocchio_loops(target):
    pm = _PM
    sol = _sol(target)
    q = pm.configuration(sol.motor_angles, sol.knee_angles, _ball_angles(pm, sol))
    assert np.max(np.abs(pm.closure_residual(q))) < 1e-9
    assert np.max(np.abs(pm.closure_residual(q, world=False))) < 1e-9
    np.testing.assert_allclose(pm.frame_placement(q, "plate")[:3, 3], sol.pose.position, atol=1e-9)
    np.testing.assert_allclose(pm.ball_points(q), sol.ball_points, atol=1e-9)


@given(targets())
@settings(max_examples=40)
def test_assembly_matches_closed_form(target):
    sol = _sol(target)
    for eng in (_PM, _MJ):
        q = eng.assemble(sol.motor_angles)
        pose = eng.plate_pose(q)
        np.testing.assert_allclose(q[eng.knee_idx], sol.knee_angles, atol=1e-9)
        np.testing.assert_allclose(
            [pose.x, pose.y, pose.z, pose.roll, pose.pitch, pose.yaw],
            [sol.pose.x, sol.pose.y, sol.pose.z, sol.pose.roll, sol.pose.pitch, sol.pose.yaw],
            atol=1e-9,
        )
        assert np.max(np.abs(eng.closure_residual(q))) < 1e-9


def test_pinocchio_and_mujoco_residuals_agree_at_random_configurations(pin_model, mj_model):
    assert pin_model.joint_names == mj_model.joint_names
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(-1.2, 1.2, pin_model.model.nq)
        np.testing.assert_allclose(pin_model.closure_residual(q), mj_model.closure_residual(q), atol=1e-12)
        # and the residual really is non-zero there (the check is not vacuous)
        assert np.max(np.abs(mj_model.closure_residual(q))) > 1e-3


def test_closure_jacobian_finite_differences(pin_model):
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.uniform(-1, 1, pin_model.model.nq)
        J = pin_model.closure_jacobian(q)
        assert J.shape == (6, pin_model.model.nv)
        eps = 1e-7
        Jfd = np.zeros_like(J)
        for i in range(pin_model.model.nv):
            dq = np.zeros(pin_model.model.nv)
            dq[i] = eps
            Jfd[:, i] = (
                pin_model.closure_residual(q + dq, world=False) - pin_model.closure_residual(q - dq, world=False)
            ) / (2 * eps)
        np.testing.assert_allclose(J, Jfd, atol=1e-7)
        np.testing.assert_allclose(pin_model.closure_jacobian_stacked(q), J, atol=1e-12)


def test_motor_limits_from_urdf(pin_model, mj_model):
    lo = pin_model.model.lowerPositionLimit[pin_model.motor_idx]
    np.testing.assert_allclose(lo, -math.pi / 4)
    np.testing.assert_allclose(
        mj_model.model.jnt_range[[mj_model.model.joint(f"motor{n}").id for n in (1, 2, 3)]],
        [[-math.pi / 4, math.pi / 4]] * 3,
    )


def test_mujoco_keeps_dummy_links_and_equalities(mj_model):
    m = mj_model.model
    names = {m.body(i).name for i in range(m.nbody)}
    assert {"rod2_tip", "plate_c2", "rod3_tip", "plate_c3", "seat", "plate_center"} <= names
    assert m.neq == 2
    assert m.ngeom > 20  # visuals kept


def test_other_geometry_builds_consistent_models():
    g = p3dof.PlatformGeometry(R=0.3, r=0.21, l1=0.1, l2=0.26)
    pm, mm, plat = PinocchioModel.from_geometry(g), MujocoModel.from_geometry(g), p3dof.Platform(g)
    sol = plat.inverse(p3dof.Target(0.01, 0.05, 0.04))
    for eng in (pm, mm):
        pose = eng.plate_pose(eng.assemble(sol.motor_angles))
        assert pose.heave == pytest.approx(0.01, abs=1e-9)
        assert pose.roll == pytest.approx(0.05, abs=1e-9)


def test_assembly_error_for_impossible_motors():
    g = p3dof.PlatformGeometry(l2=0.05)
    with pytest.raises(p3dof.AssemblyError):
        PinocchioModel.from_geometry(g).assemble(np.full(3, math.pi), max_iterations=30)
    with pytest.raises(p3dof.AssemblyError):
        MujocoModel.from_geometry(g).assemble(np.full(3, math.pi), max_iterations=30)


def test_missing_frame_lists_frames(pin_model):
    with pytest.raises(p3dof.DescriptionError, match="frames: universe"):
        pin_model.frame_id("nope")


@pytest.mark.parametrize("engine", ["paper", "pinocchio", "mujoco"])
def test_cli_fk_engines_agree(engine, capsys):
    import json

    from p3dof.cli import main

    assert main(["fk", "--motors", "10", "-5", "15", "--engine", engine, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    fk = PLATFORM.forward(np.radians([10, -5, 15]))
    assert d["engine"] == engine
    assert d["pose"]["x_mm"] == pytest.approx(fk.pose.x * 1e3, abs=1e-6)
    assert d["pose"]["yaw_deg"] == pytest.approx(math.degrees(fk.pose.yaw), abs=1e-6)
    assert d["pose"]["heave_mm"] == pytest.approx(fk.pose.heave * 1e3, abs=1e-6)
    assert d["closure_residual_m"] < 1e-9


@pytest.mark.parametrize("cls", [PinocchioModel, MujocoModel], ids=["pinocchio", "mujoco"])
def test_from_urdf_path_text_and_errors(cls, tmp_path):
    from p3dof.model.description import URDF_PATH, generate_urdf

    g = p3dof.PlatformGeometry(R=0.3, r=0.22, l1=0.095, l2=0.25)
    f = tmp_path / "rig.urdf"
    f.write_text(generate_urdf(g))
    a, b = cls.from_urdf(f, g), cls.from_urdf(generate_urdf(g), g)
    m = np.radians([10.0, -5.0, 15.0])
    np.testing.assert_allclose(a.plate_pose(a.assemble(m)).position, b.plate_pose(b.assemble(m)).position, atol=1e-12)
    ref = p3dof.Platform(g).forward(m).pose
    np.testing.assert_allclose(a.plate_pose(a.assemble(m)).position, ref.position, atol=1e-9)
    assert cls.from_urdf(URDF_PATH, p3dof.TABLE_I).nq == 9
    with pytest.raises(p3dof.DescriptionError, match="cannot read URDF"):
        cls.from_urdf(tmp_path / "missing.urdf", g)
    with pytest.raises(TypeError, match="PlatformGeometry"):
        cls(generate_urdf(g), "not a geometry")
