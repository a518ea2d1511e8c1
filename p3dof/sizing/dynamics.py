"""Closed-loop inverse dynamics of the platform: the motor torques a motion needs.

Method (the reduced model of a closed chain: Nakamura & Ghodoussi, "Dynamics computation of
closed-link robot mechanisms with nonredundant and redundant actuators", IEEE T-RA 5(3), 1989; also
Featherstone, *Rigid Body Dynamics Algorithms*, 2008, ch. 8): open the two loops at the ball joints
C2 and C3 (the URDF's tree: plate carried by leg 1) and write the generalised coordinates of the
tree as q = (motors theta, passive joints p). The closures phi(q) = 0 (3 per loop, Pinocchio's
point anchors) give, with J = dphi/dq = [J_theta  J_p],

    p' = -J_p^-1 J_theta theta'            ->  q' = G theta',  G = [I; -J_p^-1 J_theta]
    p'' = -J_p^-1 (J_theta theta'' + (J' q'))

where J' q' is the relative classical acceleration of the two anchor points at q'' = 0. The tree's
inverse dynamics (Pinocchio's RNEA, gravity in) gives the generalised force tau_tree the *open*
tree needs for (q, q', q''); the closed chain gets it from the motors and the closure forces,
tau_tree = S^T tau + J^T lambda. Since J G = 0, premultiplying by G^T removes the unknown closure
forces: the motor torques are

    tau = G^T tau_tree(q, q', q'')       (virtual work: the passive joints do none).

External wrenches on the seat enter tau_tree as -J_seat^T F. Checked independently in
``tests/sizing/test_dynamics.py`` (figures in ``docs/sizing.md``):

- MuJoCo: p3dof's tau against MuJoCo's own *inverse* dynamics of the tree (``mj_rne`` with the
  accelerations) and its connect equalities' Jacobian (``efc_J``), S tau + J^T lambda = M a + c
  solved for (tau, lambda), at random states with velocity and acceleration;
- virtual work: a static wrench on the seat (no masses, no gravity) gives tau = -J^T F with J
  from the paper's closed-form kinematics (finite differences);
- potential energy: the holding torques are the gradient of the potential energy in theta;
- energy balance: over a motion, the work of the motor torques equals the change of kinetic
  plus potential energy.

A *forward* check (MuJoCo simulating the chain driven by these torques) is not among them:
MuJoCo's soft equality constraints with the URDF's near-massless gimbal links do not reach a
usable accuracy there, so the inverse form is compared instead.

Units: SI (rad, rad/s, rad/s^2, N m, N, kg, m). Torques are at the cranks (the motor joints); a
gearbox of ratio k divides them by k at the motor shaft, and :mod:`p3dof.sizing.torque` compares them
with the motor's datasheet curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import AssemblyError, InvalidInputError, UnreachableError
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.values import STANDARD_GRAVITY as GRAVITY
from p3dof.signals import SMOOTH_S, smooth

__all__ = ["DEFAULT_COM_HEIGHT_M", "DEFAULT_PAYLOAD_KG", "MotionState", "PlatformDynamics"]

DEFAULT_PAYLOAD_KG = 95.0
"""Seat and driver on the plate [kg] (15 kg seat + 80 kg driver, the URDF's default)."""
DEFAULT_COM_HEIGHT_M = 0.30
"""Their centre of mass above the seat pan [m]."""


@dataclass(frozen=True)
class MotionState:
    """A consistent state of the closed chain: q, q' and q'' of all tree joints (motor indices
    in :attr:`PlatformDynamics.motor_idx`) and G = dq'/dtheta' (nv, 3)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    G: np.ndarray


def _finite(name: str, x: ArrayLike, shape: tuple[int, ...] = (3,)) -> np.ndarray:
    a = np.asarray(x, float)
    if a.shape != shape or not np.isfinite(a).all():
        raise InvalidInputError(name, x, f"must be {shape[0]} finite numbers")
    return a


class PlatformDynamics:
    """Inverse dynamics of the closed chain (Pinocchio), for a geometry and a payload.

    Args:
        geometry: The platform (default Table I).
        payload_kg: Seat + driver mass on the plate [kg] (0 .. 1000).
        com_height_m: Their centre of mass above the seat pan [m] (-1 .. 3).
        gravity: [m/s^2] along -z.

    Raises:
        InvalidInputError: A payload or centre-of-mass height out of range or not finite.
    """

    def __init__(
        self,
        geometry: PlatformGeometry | None = None,
        payload_kg: float = DEFAULT_PAYLOAD_KG,
        com_height_m: float = DEFAULT_COM_HEIGHT_M,
        gravity: float = GRAVITY,
    ) -> None:
        import pinocchio as pin

        from p3dof.engines.pinocchio import PinocchioModel
        from p3dof.model.description import LinkMaterials, generate_urdf

        for name, v, lo, hi in (("payload_kg", payload_kg, 0.0, 1000.0), ("com_height_m", com_height_m, -1.0, 3.0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise InvalidInputError(name, v, f"must be a number in [{lo:g}, {hi:g}]")
        self.geometry = geometry if geometry is not None else TABLE_I
        self.payload_kg = float(payload_kg)
        self.com_height_m = float(com_height_m)
        mat = LinkMaterials(seat_mass=0.0, driver_mass=self.payload_kg, payload_com_height=self.com_height_m)
        self.urdf = generate_urdf(self.geometry, materials=mat)
        self.kin = PinocchioModel(self.urdf, self.geometry)
        self._pin = pin
        self.model: Any = self.kin.model
        self.model.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
        self.data: Any = self.model.createData()
        self.motor_idx = np.asarray(self.kin.motor_idx)
        self.passive_idx = np.asarray(self.kin.passive_idx)
        self._anchors = [(self.kin.frame_id(lp.predecessor), self.kin.frame_id(lp.successor)) for lp in self.kin.loops]
        self.seat_frame = self.kin.frame_id("seat")
        self._q: np.ndarray | None = None  # warm start of the assembly along a trajectory
        self._G: np.ndarray | None = None  # and the velocity map there (a first-order predictor)

    # ------------------------------------------------------------------ kinematics
    def configuration(self, theta: ArrayLike, q0: np.ndarray | None = None) -> np.ndarray:
        """All tree joints for motor angles theta [rad] (loops closed, home assembly mode).

        Raises:
            InvalidInputError: Not 3 finite angles.
            UnreachableError: An angle beyond the motor limit.
            AssemblyError: No assembly (out of reach).
        """
        th = _finite("theta", theta)
        lim = self.geometry.motor_limit
        for n in range(3):
            if abs(th[n]) > lim + 1e-9:
                raise UnreachableError(n + 1, "motor_limit", float(th[n]), lim)
        warm = q0
        if warm is None and self._q is not None and np.abs(self._q[self.motor_idx] - th).max() < 0.05:
            # along a trajectory: from the last assembly (a far one could switch modes), moved to
            # first order with the last velocity map, so one Gauss-Newton step closes the loops
            warm = self._q if self._G is None else self._q + self._G @ (th - self._q[self.motor_idx])
        q = self.kin.assemble(th, warm)
        self._q, self._G = q, None
        return q

    def _closure_terms(self, q: np.ndarray, v: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Without v: the world-frame closure Jacobian (6, nv). With v: the drift J' v (6,) (the
        anchors' relative classical acceleration at q'' = 0)."""
        pin = self._pin
        m, d = self.model, self.data
        zero = np.zeros(m.nv)
        pin.forwardKinematics(m, d, q, zero if v is None else v, zero)
        if v is None:
            pin.computeJointJacobians(m, d, q)
            pin.updateFramePlacements(m, d)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        rows, drift = [], []
        for fa, fb in self._anchors:
            if v is None:
                rows.append(pin.getFrameJacobian(m, d, fb, lwa)[:3] - pin.getFrameJacobian(m, d, fa, lwa)[:3])
            else:
                aa = pin.getFrameClassicalAcceleration(m, d, fa, lwa).linear
                ab = pin.getFrameClassicalAcceleration(m, d, fb, lwa).linear
                drift.append(ab - aa)
        return (np.vstack(rows) if rows else np.zeros((0, m.nv))), (np.concatenate(drift) if drift else np.zeros(0))

    def state(
        self, theta: ArrayLike, dtheta: ArrayLike, ddtheta: ArrayLike, q0: np.ndarray | None = None
    ) -> MotionState:
        """q, q', q'' of the tree for motor angles, rates and accelerations (closures held).

        Raises:
            InvalidInputError: Non-finite inputs.
            AssemblyError: Out of reach, or at a singularity (J_p not invertible).
        """
        q = self.configuration(theta, q0)
        dth, ddth = _finite("dtheta", dtheta), _finite("ddtheta", ddtheta)
        J = self._closure_terms(q, None)[0]
        Jm, Jp = J[:, self.motor_idx], J[:, self.passive_idx]
        try:
            H = -np.linalg.solve(Jp, Jm)  # dp'/dtheta'
        except np.linalg.LinAlgError:
            raise AssemblyError("the passive joints are singular here (a leg straight?)") from None
        if not np.isfinite(H).all() or np.abs(H).max() > 1e6:  # near-singular: velocities blow up
            raise AssemblyError("the passive joints are singular here (a leg straight?)")
        G = np.zeros((self.model.nv, 3))
        G[self.motor_idx] = np.eye(3)
        G[self.passive_idx] = H
        self._G = G
        v = G @ dth
        _, drift = self._closure_terms(q, v)
        a = np.zeros(self.model.nv)
        a[self.motor_idx] = ddth
        a[self.passive_idx] = np.linalg.solve(Jp, -(Jm @ ddth + drift))
        return MotionState(q, v, a, G)

    # -------------------------------------------------------------------- dynamics
    def tree_forces(self, st: MotionState, wrench: ArrayLike | None = None) -> np.ndarray:
        """Generalised forces the open tree needs (RNEA, gravity in), minus J_seat^T F for an
        external wrench F = (force, moment) [N, N m] on the seat frame, world axes."""
        pin = self._pin
        tau = np.array(pin.rnea(self.model, self.data, st.q, st.v, st.a))
        if wrench is not None:
            F = _finite("wrench", wrench, (6,))
            pin.computeJointJacobians(self.model, self.data, st.q)
            pin.updateFramePlacements(self.model, self.data)
            Js = pin.getFrameJacobian(self.model, self.data, self.seat_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            tau -= Js.T @ F
        return tau

    def torques(
        self,
        theta: ArrayLike,
        dtheta: ArrayLike = (0.0, 0.0, 0.0),
        ddtheta: ArrayLike = (0.0, 0.0, 0.0),
        wrench: ArrayLike | None = None,
        q0: np.ndarray | None = None,
    ) -> np.ndarray:
        """Motor torques [N m] (3,) for the motion (theta, theta', theta'') with the loops closed,
        gravity in, and optionally an external wrench on the seat (see :meth:`tree_forces`).

        Raises:
            InvalidInputError: Non-finite inputs.
            AssemblyError: Out of reach or singular.
        """
        st = self.state(theta, dtheta, ddtheta, q0)
        return np.asarray(st.G.T @ self.tree_forces(st, wrench))

    def holding_torques(self, theta: ArrayLike) -> np.ndarray:
        """Static torques [N m] that hold the payload still at motor angles theta."""
        return self.torques(theta)

    def holding_grid(self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike) -> np.ndarray:
        """Static holding torques [N m] (N, 3) over poses (heave [m], roll, pitch [rad]; arrays of
        N, scalars broadcast), links and payload included; NaN rows where a pose is out of reach."""
        from p3dof.model.kinematics import Platform

        sol = Platform(self.geometry).inverse_batch(heave, roll, pitch, knees=False)
        out = np.full((len(sol), 3), np.nan)
        for i in np.flatnonzero(sol.reachable):
            try:
                out[i] = self.holding_torques(sol.motor_angles[i])
            except (AssemblyError, UnreachableError):
                self._q = None
        return out

    def pose_trajectory(self, t: ArrayLike, poses: ArrayLike, smooth_s: float = 0.0) -> dict[str, np.ndarray]:
        """:meth:`trajectory` for a pose trajectory (N, 3) (heave [m], roll, pitch [rad]) through
        the closed-form IK; unreachable poses give ``ok`` False there."""
        from p3dof.model.kinematics import Platform

        P = np.asarray(poses, float)
        if P.ndim != 2 or P.shape[1] != 3:
            raise InvalidInputError("poses", P.shape, "must be (N, 3): heave [m], roll, pitch [rad]")
        sol = Platform(self.geometry).inverse_batch(P[:, 0], P[:, 1], P[:, 2], knees=False)
        return self.trajectory(t, sol.motor_angles, smooth_s)

    def energy(self, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """(kinetic, potential) energy [J] of the tree at (q, q') (potential: 0 at z = 0)."""
        pin = self._pin
        ke = float(pin.computeKineticEnergy(self.model, self.data, q, v))
        pe = float(pin.computePotentialEnergy(self.model, self.data, q))
        return ke, pe

    # ------------------------------------------------------------------ trajectories
    def trajectory(self, t: ArrayLike, theta: ArrayLike, smooth_s: float = SMOOTH_S) -> dict[str, np.ndarray]:
        """Motor torques along a sampled motor-angle trajectory.

        Rates and accelerations come from central differences of theta(t) after a centred moving
        average over ``smooth_s`` (:func:`p3dof.signals.smooth`, 50 ms as for the perception report:
        a stepper's microstep staircase would otherwise give acceleration spikes of no physical
        meaning; 0 turns it off).

        Args:
            t: (N,) times [s], increasing. theta: (N, 3) motor angles [rad].

        Returns:
            ``t``, ``theta``, ``omega`` [rad/s], ``alpha`` [rad/s^2], ``torque`` [N m], all (N, 3)
            but t; ``ok`` (N,) False where the chain could not be assembled (torque NaN there).

        Raises:
            InvalidInputError: Shapes, fewer than 3 samples, non-increasing or non-finite times.
        """
        tt = np.asarray(t, float)
        th = np.asarray(theta, float)
        if tt.ndim != 1 or th.shape != (len(tt), 3) or len(tt) < 3:
            raise InvalidInputError("trajectory", th.shape, "needs t (N,) and theta (N, 3) with N >= 3")
        if not np.isfinite(tt).all() or np.any(np.diff(tt) <= 0):
            raise InvalidInputError("t", "…", "times must be finite and increasing")
        sm = smooth(th, smooth_s, float(np.median(np.diff(tt)))) if smooth_s > 0 else th.copy()
        omega = np.gradient(sm, tt, axis=0)
        alpha = np.gradient(omega, tt, axis=0)
        tau = np.full_like(th, np.nan)
        ok = np.zeros(len(tt), bool)
        self._q = None
        for i in range(len(tt)):
            if not np.isfinite(sm[i]).all():
                continue
            try:
                tau[i] = self.torques(sm[i], omega[i], alpha[i])
                ok[i] = True
            except (AssemblyError, InvalidInputError, UnreachableError):
                self._q = None
        return {"t": tt, "theta": sm, "omega": omega, "alpha": alpha, "torque": tau, "ok": ok}
