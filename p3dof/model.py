"""Engines built from the generated URDF: Pinocchio (point-anchor closures) and MuJoCo (connects).

Both read the same URDF text (:func:`p3dof.description.generate_urdf`). The loop closures are
declared by robot-level ``<constraint>`` elements, which stock parsers ignore; they are parsed here
(:func:`parse_constraints`) and turned into each engine's own constraint objects.

Units: SI (m, rad). Joint coordinates ``q`` are in each engine's own order; use
:attr:`PinocchioModel.joint_names` / :meth:`PinocchioModel.q_index` (or the MuJoCo equivalents).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .description import generate_urdf
from .exceptions import AssemblyError, DescriptionError, InvalidInputError
from .geometry import TABLE_I, PlatformGeometry
from .kinematics import Pose, euler_zyx

__all__ = [
    "BALL_JOINTS",
    "JOINT_NAMES",
    "KNEE_JOINTS",
    "MOTOR_JOINTS",
    "PASSIVE_JOINTS",
    "LoopConstraint",
    "MujocoModel",
    "PinocchioModel",
    "joint_configuration",
    "parse_constraints",
]

MOTOR_JOINTS = ("motor1", "motor2", "motor3")
KNEE_JOINTS = ("knee1", "knee2", "knee3")
BALL_JOINTS = ("ball1_z", "ball1_y", "ball1_x")
PASSIVE_JOINTS = KNEE_JOINTS + BALL_JOINTS
SUPPORTED_CONSTRAINT_TYPES = ("position",)
JOINT_NAMES = ("motor1", "knee1", "ball1_z", "ball1_y", "ball1_x", "motor2", "knee2", "motor3", "knee3")
"""Joint order of q in both engines (depth-first over the generated URDF)."""


def joint_configuration(geometry: PlatformGeometry, motor_angles, knee_angles, plate_rotation) -> np.ndarray:
    """Full joint vector q (order :data:`JOINT_NAMES`) from motor and knee angles and the plate
    orientation, with the ball angles computed analytically (no engine needed).

    The ball's zero frame is Rz(azimuth_1) Ry(theta_11 + theta_12 - home elevation); the ball
    angles (z, y, x) are the Z-Y-X Euler angles of the plate relative to it.
    """
    m = np.asarray(motor_angles, float)
    k = np.asarray(knee_angles, float)
    from .kinematics import rotation_zyx

    R0 = rotation_zyx(0.0, m[0] + k[0] - geometry.home_knee_angle, geometry.azimuths[0])
    c, b, a = euler_zyx(R0.T @ np.asarray(plate_rotation, float))
    q = np.empty(9)
    q[[0, 5, 7]] = m
    q[[1, 6, 8]] = k
    q[2:5] = (a, b, c)
    return q


@dataclass(frozen=True)
class LoopConstraint:
    """One loop-closure point constraint read from a URDF ``<constraint>`` element.

    Attributes:
        name: Constraint name (e.g. ``"loop2"``).
        type: Constraint type; only ``"position"`` (a 3-D point coincidence) is supported.
        predecessor: Link on the tree side (e.g. ``"rod2_tip"``).
        successor: Link on the other side (e.g. ``"plate_c2"``).
        predecessor_xyz / successor_xyz: Point offsets in the respective link frames [m].
    """

    name: str
    type: str
    predecessor: str
    successor: str
    predecessor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    successor_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _xyz(el: ET.Element, name: str, side: str) -> tuple[float, float, float]:
    o = el.find("origin")
    if o is None:
        return (0.0, 0.0, 0.0)
    msg = f"constraint {name!r} {side}: origin xyz must be three finite numbers [m], got {o.get('xyz')!r}"
    try:
        v = tuple(float(x) for x in o.get("xyz", "0 0 0").split())
    except ValueError:
        raise DescriptionError(msg, name) from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise DescriptionError(msg, name)
    return v  # type: ignore[return-value]


def _read_urdf(urdf) -> str:
    if urdf is None:
        return generate_urdf(TABLE_I)
    if isinstance(urdf, PlatformGeometry):
        return generate_urdf(urdf)
    if isinstance(urdf, Path) or (isinstance(urdf, str) and not urdf.lstrip().startswith("<")):
        return Path(urdf).read_text()
    return urdf


def parse_constraints(urdf_text: str) -> list[LoopConstraint]:
    """Read the robot-level ``<constraint>`` elements of a URDF.

    Raises:
        DescriptionError: Unsupported type, a missing predecessor/successor, or a link that is not
            in the URDF (the message lists the links that exist).
    """
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as e:
        raise DescriptionError(f"URDF is not well-formed XML: {e}") from None
    links = [el.get("name") for el in root.findall("link")]
    out = []
    for el in root.findall("constraint"):
        name = el.get("name") or f"constraint{len(out)}"
        ctype = el.get("type", "position")
        if ctype not in SUPPORTED_CONSTRAINT_TYPES:
            raise DescriptionError(
                f"constraint {name!r}: unsupported type {ctype!r}; supported: {', '.join(SUPPORTED_CONSTRAINT_TYPES)}",
                name,
            )
        sides = {}
        for side in ("predecessor", "successor"):
            s = el.find(side)
            if s is None or not s.get("link"):
                raise DescriptionError(f"constraint {name!r}: missing <{side} link=...>", name)
            link = s.get("link")
            if link not in links:
                raise DescriptionError(
                    f"constraint {name!r}: {side} link {link!r} is not in the URDF; links: {', '.join(links)}", name
                )
            sides[side] = (link, _xyz(s, name, side))
        out.append(
            LoopConstraint(
                name,
                ctype,
                sides["predecessor"][0],
                sides["successor"][0],
                sides["predecessor"][1],
                sides["successor"][1],
            )
        )
    return out


def _pose_from_homogeneous(T: np.ndarray, home_height: float) -> Pose:
    roll, pitch, yaw = euler_zyx(T[:3, :3])
    p = T[:3, 3]
    return Pose(float(p[0]), float(p[1]), float(p[2]), roll, pitch, yaw, float(p[2] - home_height))


def gauss_newton(
    evaluate, q: np.ndarray, free, tol: float, max_iterations: int, engine: str, motor_angles, max_step: float = 0.5
) -> np.ndarray:
    """Drive a closure residual to zero by moving the joints ``free`` (Gauss-Newton, least squares).

    Args:
        evaluate: ``q -> (residual (k,), Jacobian (k, nv))``.
        q: Start (modified copy returned).
        free: Indices of q (= of v, all joints are 1-DoF) that may move.
        max_step: Largest joint change per iteration [rad].

    Raises:
        AssemblyError: Not below ``tol`` [m] within ``max_iterations``.
    """
    q = np.array(q, float)
    err = float("inf")
    for it in range(max_iterations + 1):
        r, J = evaluate(q)
        err = float(np.max(np.abs(r))) if len(r) else 0.0
        if err <= tol:
            return q
        if it == max_iterations:
            break
        dq = np.linalg.lstsq(J[:, free], -r, rcond=None)[0]
        q[free] += min(1.0, max_step / max(1e-12, float(np.max(np.abs(dq))))) * dq
    raise AssemblyError(
        f"{engine} assembly did not converge in {max_iterations} iterations (residual {err:.3e} m)",
        motor_angles,
        err,
        max_iterations,
    )


def equality_residual(model, data, q) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's equality-constraint residual ``efc_pos`` and Jacobian ``efc_J`` rows at q (dense
    Jacobian required: ``model.opt.jacobian = mjJAC_DENSE``)."""
    import mujoco as mj

    data.qpos[:] = q
    mj.mj_kinematics(model, data)
    mj.mj_comPos(model, data)
    mj.mj_makeConstraint(model, data)
    rows = data.efc_type[: data.nefc] == mj.mjtConstraint.mjCNSTR_EQUALITY
    r = data.efc_pos[: data.nefc][rows]
    J = data.efc_J[: data.nefc * model.nv].reshape(data.nefc, model.nv)[rows]
    return r, J


def _homotopy(assemble_from, motor_angles: np.ndarray, q0, home: np.ndarray, max_substep: float = 0.15):
    """Assemble along a path of motor angles from home (when no warm start is given), so that
    Newton stays on the home assembly mode instead of jumping to another one."""
    if q0 is not None:
        return assemble_from(motor_angles, np.array(q0, float))
    n = max(1, math.ceil(float(np.max(np.abs(motor_angles))) / max_substep))
    q = home.copy()
    for k in range(1, n + 1):
        q = assemble_from(motor_angles * (k / n), q)
    return q


class _JointLayout:
    """Joint bookkeeping shared by the engines (subclasses define ``q_index`` and ``geometry``)."""

    geometry: PlatformGeometry

    def _index_joints(self, names: list[str], nq: int) -> None:
        self.joint_names = list(names)
        for j in MOTOR_JOINTS + PASSIVE_JOINTS:
            if j not in self.joint_names:
                raise DescriptionError(f"joint {j!r} missing; joints: {', '.join(self.joint_names)}", j)
        self.nq = nq
        self.motor_idx = np.array([self.q_index(j) for j in MOTOR_JOINTS])
        self.knee_idx = np.array([self.q_index(j) for j in KNEE_JOINTS])
        self.ball_idx = np.array([self.q_index(j) for j in BALL_JOINTS])
        self.passive_idx = np.r_[self.knee_idx, self.ball_idx]
        self.home_height = self.geometry.home_height

    def configuration(self, motor_angles, knee_angles, ball_angles=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Joint vector q from motor, knee and ball (z, y, x) angles [rad]."""
        q = np.zeros(self.nq)
        q[self.motor_idx] = motor_angles
        q[self.knee_idx] = knee_angles
        q[self.ball_idx] = ball_angles
        return q

    def home_configuration(self) -> np.ndarray:
        """q at home: motors 0, knees at the home knee angle, ball 0."""
        return self.configuration(np.zeros(3), np.full(3, self.geometry.home_knee_angle))


# ============================================================================ Pinocchio
@dataclass
class PinocchioModel(_JointLayout):
    """Pinocchio model of the platform with its loop closures.

    Args:
        urdf: URDF text, a path to a URDF file, a :class:`PlatformGeometry` (generated), or
            ``None`` for Table I.
        geometry: The geometry the URDF was made from (for the home height); default Table I or
            the geometry passed as ``urdf``.

    Attributes:
        model, data: ``pinocchio.Model`` / ``pinocchio.Data``.
        loops: Parsed :class:`LoopConstraint` list.
        constraint_models / constraint_datas: ``pin.StdVec_ConstraintModel`` of
            ``PointAnchorConstraintModel`` (one per loop) and their data.
    """

    urdf: object = None
    geometry: PlatformGeometry | None = None
    model: object = field(init=False, repr=False)
    data: object = field(init=False, repr=False)

    def __post_init__(self) -> None:
        import pinocchio as pin

        if self.geometry is None:
            self.geometry = self.urdf if isinstance(self.urdf, PlatformGeometry) else TABLE_I
        self.urdf_text = _read_urdf(self.urdf)
        self.loops = parse_constraints(self.urdf_text)
        self.model = pin.buildModelFromXML(self.urdf_text)
        self.data = self.model.createData()
        self.constraint_models = pin.StdVec_ConstraintModel()
        self.constraint_datas = pin.StdVec_ConstraintData()
        # Typed copies for per-constraint residuals (the StdVec holds type-erased wrappers).
        self._cms: list = []
        self._cds: list = []
        self._pin = pin
        for lp in self.loops:
            fa = self.model.frames[self.frame_id(lp.predecessor)]
            fb = self.model.frames[self.frame_id(lp.successor)]
            pa = fa.placement * pin.SE3(np.eye(3), np.asarray(lp.predecessor_xyz))
            pb = fb.placement * pin.SE3(np.eye(3), np.asarray(lp.successor_xyz))
            cm = pin.PointAnchorConstraintModel(self.model, fa.parentJoint, pa, fb.parentJoint, pb)
            cm.name = lp.name
            self._cms.append(cm)
            self._cds.append(cm.createData())
            self.constraint_models.append(cm)
            self.constraint_datas.append(cm.createData())
        self._index_joints([self.model.names[i] for i in range(1, self.model.njoints)], self.model.nq)
        self.plate_frame = self.frame_id("plate")

    # ------------------------------------------------------------------------ helpers
    def frame_id(self, name: str) -> int:
        """Frame index of ``name``; the error lists the frames that exist."""
        if not self.model.existFrame(name):
            names = [f.name for f in self.model.frames]
            raise DescriptionError(f"frame {name!r} not in the model; frames: {', '.join(names)}", name)
        return self.model.getFrameId(name)

    def q_index(self, joint: str) -> int:
        """Index in q (and v: all joints are 1-DoF revolute) of a joint."""
        return self.model.joints[self.model.getJointId(joint)].idx_q

    def _update(self, q: np.ndarray, jacobians: bool = True) -> None:
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, q)
        for cm, cd in zip(self._cms, self._cds):
            cm.calc(self.model, self.data, cd)

    # ------------------------------------------------------------------ closures
    def closure_residual(self, q, *, world: bool = True) -> np.ndarray:
        """Stacked closure residuals (3 per loop) [m].

        ``world=True`` gives p_successor - p_predecessor in world axes (as MuJoCo's connect);
        ``world=False`` gives Pinocchio's native residual, expressed in the predecessor frame.
        """
        self._update(np.asarray(q, float), jacobians=False)
        out = []
        for cd in self._cds:
            e = np.array(cd.constraint_position_error)
            out.append(cd.oMc1.rotation @ e if world else e)
        return np.concatenate(out)

    def closure_jacobian(self, q) -> np.ndarray:
        """Jacobian of the native (predecessor-frame) closure residual, shape (3 * loops, nv)."""
        return self.closure_and_jacobian(q)[1]

    def closure_jacobian_stacked(self, q) -> np.ndarray:
        """The same Jacobian through ``pin.getConstraintsJacobian`` on the StdVec containers."""
        self._update(np.asarray(q, float))
        for cm, cd in zip(self.constraint_models, self.constraint_datas):
            cm.calc(self.model, self.data, cd)
        return np.array(
            self._pin.getConstraintsJacobian(self.model, self.data, self.constraint_models, self.constraint_datas)
        )

    def closure_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Native residual and its Jacobian from one kinematics pass."""
        self._update(np.asarray(q, float))
        r = np.concatenate([np.array(cd.constraint_position_error) for cd in self._cds])
        J = np.vstack([cm.jacobian(self.model, self.data, cd) for cm, cd in zip(self._cms, self._cds)])
        return r, J

    # ---------------------------------------------------------------- frames / pose
    def frame_placement(self, q, frame: str) -> np.ndarray:
        """4x4 world placement of a frame."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        fid = self.frame_id(frame)
        return pin.updateFramePlacement(self.model, self.data, fid).homogeneous.copy()

    def plate_pose(self, q) -> Pose:
        """Plate pose (frame ``plate``) for joint vector q."""
        return _pose_from_homogeneous(self.frame_placement(q, "plate"), self.home_height)

    def evaluate(self, q) -> tuple[Pose, np.ndarray]:
        """Plate pose and world-frame closure residual [m] from one kinematics pass."""
        pin = self._pin
        q = np.asarray(q, float)
        pin.forwardKinematics(self.model, self.data, q)
        out = []
        for cm, cd in zip(self._cms, self._cds):
            cm.calc(self.model, self.data, cd)
            out.append(cd.oMc1.rotation @ np.array(cd.constraint_position_error))
        T = pin.updateFramePlacement(self.model, self.data, self.plate_frame).homogeneous
        return _pose_from_homogeneous(T, self.home_height), np.concatenate(out)

    def ball_points(self, q) -> np.ndarray:
        """C_n from the plate side (frames ``plate_c1..3``), shape (3, 3) [m]."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return np.array(
            [
                pin.updateFramePlacement(self.model, self.data, self.frame_id(f"plate_c{n}")).translation
                for n in (1, 2, 3)
            ]
        )

    def assemble(self, motor_angles, q0=None, *, tol: float = 1e-12, max_iterations: int = 50) -> np.ndarray:
        """All joint coordinates that close the loops for given motor angles.

        Newton on the closure residual with Pinocchio's constraint Jacobian restricted to the
        passive joints (knees and ball), warm-started from ``q0`` (default home). Independent
        of the paper's equations.

        Raises:
            AssemblyError: No convergence within ``max_iterations`` or a singular Jacobian.
        """
        m = np.asarray(motor_angles, float)
        if m.shape != (3,) or not np.isfinite(m).all():
            raise InvalidInputError("motor_angles", motor_angles, "must be 3 finite angles [rad]")
        return _homotopy(lambda mm, q: self._newton(mm, q, tol, max_iterations), m, q0, self.home_configuration())

    def _newton(self, m: np.ndarray, q: np.ndarray, tol: float, max_iterations: int) -> np.ndarray:
        q = q.copy()
        q[self.motor_idx] = m
        return gauss_newton(self.closure_and_jacobian, q, self.passive_idx, tol, max_iterations, "Pinocchio", m)

    def forward(self, motor_angles, q0=None) -> tuple[Pose, np.ndarray]:
        """Plate pose and full q for given motor angles (via :meth:`assemble`)."""
        q = self.assemble(motor_angles, q0)
        return self.plate_pose(q), q


# ============================================================================== MuJoCo
class MujocoModel(_JointLayout):
    """MuJoCo model of the platform: the URDF through ``MjSpec``, sites at the closure points and
    site-to-site connect equalities.

    Args:
        urdf: As for :class:`PinocchioModel`.
        geometry: The geometry the URDF came from (for the home height).

    Attributes:
        spec: The ``mujoco.MjSpec`` (before compilation edits are possible via :meth:`recompile`).
        model, data: ``mujoco.MjModel`` / ``mujoco.MjData``.
    """

    def __init__(self, urdf=None, geometry: PlatformGeometry | None = None) -> None:
        import mujoco

        self._mj = mujoco
        if geometry is None:
            geometry = urdf if isinstance(urdf, PlatformGeometry) else TABLE_I
        self.geometry = geometry
        self.urdf_text = _read_urdf(urdf)
        self.loops = parse_constraints(self.urdf_text)
        spec = mujoco.MjSpec.from_string(self.urdf_text)
        for lp in self.loops:
            for side, link, xyz in (
                ("a", lp.predecessor, lp.predecessor_xyz),
                ("b", lp.successor, lp.successor_xyz),
            ):
                body = spec.body(link)
                if body is None:
                    raise DescriptionError(f"MuJoCo dropped link {link!r} (is fusestatic disabled?)", link)
                body.add_site(name=f"{lp.name}_{side}", pos=list(xyz), size=[0.005, 0.005, 0.005])
            spec.add_equality(
                type=mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                name1=f"{lp.name}_a",
                name2=f"{lp.name}_b",
                name=lp.name,
            )
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._index_joints([self.model.joint(i).name for i in range(self.model.njnt)], self.model.nq)
        self._site_pairs = [
            (self.model.site(f"{lp.name}_a").id, self.model.site(f"{lp.name}_b").id) for lp in self.loops
        ]

    def q_index(self, joint: str) -> int:
        return int(self.model.jnt_qposadr[self.model.joint(joint).id])

    def _kinematics(self, q) -> None:
        self.data.qpos[:] = q
        self._mj.mj_kinematics(self.model, self.data)

    def closure_residual(self, q) -> np.ndarray:
        """p_successor - p_predecessor per loop, world axes [m] (sign as Pinocchio's world form)."""
        self._kinematics(np.asarray(q, float))
        return np.concatenate([self.data.site_xpos[b] - self.data.site_xpos[a] for a, b in self._site_pairs])

    def plate_pose(self, q) -> Pose:
        self._kinematics(np.asarray(q, float))
        b = self.model.body("plate").id
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[b].reshape(3, 3)
        T[:3, 3] = self.data.xpos[b]
        return _pose_from_homogeneous(T, self.home_height)

    def ball_points(self, q) -> np.ndarray:
        self._kinematics(np.asarray(q, float))
        return np.array([self.data.xpos[self.model.body(f"plate_c{n}").id] for n in (1, 2, 3)])

    def _assembly_model(self, motor_angles: np.ndarray):
        """A copy of the model with the motors held by joint equalities and contacts disabled."""
        mj = self._mj
        spec = self.spec.copy()
        spec.option.disableflags |= mj.mjtDisableBit.mjDSBL_CONTACT
        spec.option.jacobian = mj.mjtJacobian.mjJAC_DENSE
        for n, jname in enumerate(MOTOR_JOINTS):
            spec.add_equality(type=mj.mjtEq.mjEQ_JOINT, name1=jname, data=[motor_angles[n]] + [0.0] * 11)
        return spec.compile()

    def assemble(self, motor_angles, q0=None, *, tol: float = 1e-12, max_iterations: int = 50) -> np.ndarray:
        """Assemble the mechanism with MuJoCo's own constraint equations.

        The motors are held by joint equalities; ``mj_forward`` then gives MuJoCo's equality
        residuals ``efc_pos`` (connects and joint equalities) and their Jacobian ``efc_J``, and
        Gauss-Newton drives them to zero. Nothing of p3dof's IK or of Pinocchio is used, so the
        result is an independent reference. (A dynamic relaxation with ``mj_step`` also closes the
        loops, but its soft constraints stall around 1e-3 m with a 95 kg seat on massless gimbal
        links, far from the 1e-9 m needed for a reference.)

        Raises:
            AssemblyError: No convergence within ``max_iterations``.
        """
        m = np.asarray(motor_angles, float)
        if m.shape != (3,) or not np.isfinite(m).all():
            raise InvalidInputError("motor_angles", motor_angles, "must be 3 finite angles [rad]")
        return _homotopy(lambda mm, q: self._newton(mm, q, tol, max_iterations), m, q0, self.home_configuration())

    def _newton(self, m: np.ndarray, q: np.ndarray, tol: float, max_iterations: int) -> np.ndarray:
        model = self._assembly_model(m)
        data = self._mj.MjData(model)
        # all joints move: the motors are pulled onto their targets by the joint equalities
        return gauss_newton(
            lambda q: equality_residual(model, data, q),
            np.array(q, float),
            np.arange(model.nv),
            tol,
            max_iterations,
            "MuJoCo",
            m,
        )

    def forward(self, motor_angles, q0=None) -> tuple[Pose, np.ndarray]:
        q = self.assemble(motor_angles, q0)
        return self.plate_pose(q), q
