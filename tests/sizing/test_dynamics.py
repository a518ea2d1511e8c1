"""Closed-loop inverse dynamics (p3dof.sizing.dynamics) against independent computations: MuJoCo's own
inverse dynamics and equality-constraint Jacobian, the paper's closed-form kinematics (tau = -J^T F),
the potential energy's gradient, and the energy balance over a motion."""

import math

import numpy as np
import pytest

import p3dof
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.sizing.dynamics import PlatformDynamics

mujoco = pytest.importorskip("mujoco")

RNG = np.random.default_rng(7)


def _configs(n, spread=0.5):
    """Random motor states inside the limits (rad, rad/s, rad/s^2)."""
    return [(RNG.uniform(-spread, spread, 3), RNG.uniform(-2, 2, 3), RNG.uniform(-30, 30, 3)) for _ in range(n)]


@pytest.fixture(scope="module")
def dyn():
    return PlatformDynamics()


def _mujoco_torques(dyn, st):
    """The motor torques from MuJoCo alone: its inverse dynamics of the tree (mj_rne with the
    acceleration), its connect equalities' Jacobian (efc_J), and S tau + J^T lambda = M a + c
    solved for (tau, lambda). Only the state (q, q', q'') comes from p3dof."""
    from p3dof.engines.mujoco import MujocoModel

    mm = MujocoModel(dyn.urdf, dyn.geometry)
    spec = mm.spec.copy()
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    spec.option.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    spec.option.gravity = [0.0, 0.0, -9.80665]
    m = spec.compile()
    d = mujoco.MjData(m)
    names = [m.joint(i).name for i in range(m.njnt)]
    perm = [int(dyn.model.joints[dyn.model.getJointId(n)].idx_q) for n in names]  # MuJoCo order -> Pinocchio
    d.qpos[:], d.qvel[:] = st.q[perm], st.v[perm]
    mujoco.mj_forward(m, d)  # positions, velocities, constraints (it computes its own qacc ...)
    d.qacc[:] = st.a[perm]  # ... which is replaced by ours for the inverse dynamics
    rne = np.zeros(m.nv)
    mujoco.mj_rne(m, d, 1, rne)
    J = d.efc_J[: d.nefc * m.nv].reshape(d.nefc, m.nv)
    S = np.zeros((m.nv, 3))
    for k in range(3):
        S[m.jnt_dofadr[names.index(f"motor{k + 1}")], k] = 1.0
    sol, *_ = np.linalg.lstsq(np.hstack([S, J.T]), rne, rcond=None)
    return sol[:3], np.abs(np.hstack([S, J.T]) @ sol - rne).max()


def test_torques_match_mujoco_inverse_dynamics_with_its_equalities(dyn):
    for th, w, a in _configs(12):
        st = dyn.state(th, w, a)
        ours = st.G.T @ dyn.tree_forces(st)
        theirs, resid = _mujoco_torques(dyn, st)
        assert resid < 1e-6  # the closed chain balances in MuJoCo's terms too
        # MuJoCo gives the massless gimbal links 1e-6 kg: agreement to ~1e-5 N m
        np.testing.assert_allclose(ours, theirs, atol=1e-3, rtol=1e-5)


def _seat_jacobian(platform, theta, h):
    """d(seat point velocity, angular velocity)/d(theta') from the closed-form FK by differences."""

    def T(x):
        return platform.forward(x).pose.homogeneous()

    J = np.zeros((6, 3))
    e = 1e-6
    for j in range(3):
        d = np.zeros(3)
        d[j] = e
        Tp, Tm = T(theta + d), T(theta - d)
        J[:3, j] = ((Tp @ [0, 0, h, 1.0])[:3] - (Tm @ [0, 0, h, 1.0])[:3]) / (2 * e)
        dR = Tp[:3, :3] @ Tm[:3, :3].T
        J[3:, j] = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / 2 / (2 * e)
    return J


@pytest.mark.parametrize(
    "geometry", [None, PlatformGeometry(R=0.35, r=0.25, l1=0.12, l2=0.30)], ids=["table-I", "other"]
)
def test_static_wrench_torques_are_minus_J_transpose_F(geometry):
    """Massless, gravity-free: the motor torques that hold a wrench on the seat are -J^T F, with J
    from the paper's closed-form kinematics (no Pinocchio)."""
    from p3dof.model.description import SEAT_HEIGHT

    dyn = PlatformDynamics(geometry, payload_kg=0.0, gravity=0.0)
    for k in range(1, dyn.model.njoints):  # and the links' own masses off
        dyn.model.inertias[k] = type(dyn.model.inertias[k]).Zero()
    plat = Platform(dyn.geometry)
    for th, _, _ in _configs(8, 0.4):
        F = np.r_[RNG.normal(0, 100, 3), RNG.normal(0, 30, 3)]
        ours = dyn.torques(th, wrench=F)
        J = _seat_jacobian(plat, th, SEAT_HEIGHT)
        np.testing.assert_allclose(ours, -J.T @ F, rtol=1e-5, atol=1e-5)


def test_holding_torques_are_the_gradient_of_the_potential_energy(dyn):
    for th, _, _ in _configs(4):
        tau = dyn.holding_torques(th)
        grad = np.zeros(3)
        for j in range(3):
            d = np.zeros(3)
            d[j] = 1e-6
            up = dyn.energy(dyn.configuration(th + d), np.zeros(9))[1]
            down = dyn.energy(dyn.configuration(th - d), np.zeros(9))[1]
            grad[j] = (up - down) / 2e-6
        np.testing.assert_allclose(tau, grad, rtol=1e-4, atol=1e-3)
    # the payload is the load: no payload, a fraction of the torque
    light = PlatformDynamics(payload_kg=0.0).holding_torques(np.zeros(3))
    assert np.all(light < 0.2 * dyn.holding_torques(np.zeros(3)))


def test_work_of_the_motor_torques_equals_the_energy_change(dyn):
    """A 0.6 s motion of all three motors: the integral of tau . theta' equals the change of
    kinetic + potential energy (trapezoid integration at 1 kHz; the closures do no work)."""
    t = np.linspace(0.0, 0.6, 601)
    amp, f = np.array([0.3, -0.25, 0.2]), np.array([1.3, 1.7, 2.1])
    theta = amp * np.sin(2 * np.pi * f * t[:, None])
    omega = amp * 2 * np.pi * f * np.cos(2 * np.pi * f * t[:, None])
    alpha = -amp * (2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t[:, None])
    power, energy = [], []
    for i in range(len(t)):
        st = dyn.state(theta[i], omega[i], alpha[i])
        tau = st.G.T @ dyn.tree_forces(st)
        power.append(tau @ omega[i])
        energy.append(sum(dyn.energy(st.q, st.v)))
    work = np.trapezoid(power, t)
    change = energy[-1] - energy[0]
    swing = np.ptp(energy)
    assert swing > 10.0  # a real motion (tens of joules go in and out)
    assert work == pytest.approx(change, abs=1e-3 * swing)
    # and along the way, not just at the end
    cum = np.concatenate([[0.0], np.cumsum((np.array(power[1:]) + np.array(power[:-1])) / 2 * np.diff(t))])
    np.testing.assert_allclose(cum, np.array(energy) - energy[0], atol=2e-3 * swing)


def test_trajectory_torques_and_bad_input(dyn):
    t = np.arange(0, 1.0, 0.01)
    theta = np.stack([0.2 * np.sin(2 * np.pi * t)] * 3, 1)
    out = dyn.trajectory(t, theta)
    assert out["ok"].all() and out["torque"].shape == (100, 3) and np.isfinite(out["torque"]).all()
    # heave only: the three motors share the load equally
    np.testing.assert_allclose(out["torque"][:, 0], out["torque"][:, 1], rtol=1e-6)
    bad = theta.copy()
    bad[50] = np.nan
    out = dyn.trajectory(t, bad, smooth_s=0.0)
    # the bad sample and the derivatives that touch it (two either side) are marked, the rest run
    assert not out["ok"][48:53].any() and out["ok"].sum() == 95 and np.isnan(out["torque"][48:53]).all()
    # with the 50 ms smoothing the bad sample stays local too (its window, then the derivatives)
    out = dyn.trajectory(t, bad)
    assert not out["ok"][46:55].any() and out["ok"].sum() == 91
    with pytest.raises(p3dof.InvalidInputError, match="finite"):
        dyn.torques([0.0, math.nan, 0.0])
    with pytest.raises(p3dof.InvalidInputError, match="increasing"):
        dyn.trajectory(t[::-1], theta)
    with pytest.raises(p3dof.InvalidInputError, match="payload_kg"):
        PlatformDynamics(payload_kg=-5.0)
    with pytest.raises(p3dof.InvalidInputError, match="com_height_m"):
        PlatformDynamics(com_height_m=math.inf)
    with pytest.raises(p3dof.UnreachableError, match="motor"):
        dyn.torques([1.0, 0.0, 0.0])  # beyond the 45 deg motor limit


def test_pose_trajectories_and_the_holding_grid(dyn):
    t = np.arange(0, 1.0, 0.01)
    poses = np.stack([0.02 * np.sin(2 * np.pi * t), 0.1 * np.sin(2 * np.pi * t), np.zeros_like(t)], 1)
    out = dyn.pose_trajectory(t, poses)
    plat = Platform()
    want = plat.inverse_batch(poses[:, 0], poses[:, 1], poses[:, 2]).motor_angles
    assert out["ok"].all()
    np.testing.assert_allclose(out["torque"][10], dyn.torques(want[10], out["omega"][10], out["alpha"][10]), rtol=1e-9)
    grid = dyn.holding_grid(np.array([0.0, 0.02, 0.5]), 0.0, np.array([0.0, 0.05, 0.0]))
    np.testing.assert_allclose(grid[0], dyn.holding_torques(np.zeros(3)), rtol=1e-9)
    assert np.isfinite(grid[1]).all() and np.isnan(grid[2]).all()  # 0.5 m of heave is out of reach
    with pytest.raises(p3dof.InvalidInputError, match="poses"):
        dyn.pose_trajectory(t, poses[:, :2])
