"""The CAD check: CadQuery's assembly constraint solver places the rig from mates only, and the
plate pose it reaches is compared with p3dof's forward kinematics; clearances in CAD.

The mates (``cq.Assembly.constrain``; CadQuery's solver minimises their squared residuals with
IPOPT, ``cadquery/occ_impl/solver.py``):

* base: ``Fixed``.
* motor n (a revolute joint driven to the motor angle theta_n): ``Point`` crank datum "motor" on
  A_n, ``Axis`` crank axis parallel to the motor axis (the leg-plane normal), and ``Axis`` crank arm
  parallel to the motor's *dial* — the direction the shaft's key points at theta_n (in the leg plane,
  theta_n above the horizontal towards O). The motor angle is the only input.
* knee n (revolute): ``Point`` rod datum "knee" on crank datum "knee", ``Axis`` rod axis parallel to
  the crank axis.
* ball joint n: ``Point`` rod datum "ball" on plate datum C_n.

That is 24 equations for the 24 freedoms of three rods and the plate: the solver assembles the
mechanism; nothing from p3dof's kinematics goes in. The initial guess is every part at its home
placement (motors at 0, the knees at the home knee angle, the plate at the home height — figures of
the geometry alone); from there CadQuery's solver moves the parts to satisfy the mates.

The solver's own stopping rule (``tol`` 1e-14 on an objective scaled by the assembly's bounding-box
diagonal, ``acceptable_iter`` 1) can stop early; :func:`solve_pose` calls it again from its own
result (at most ``passes`` times) until the largest mate residual, measured on the located datums,
is below ``tol_mm``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.cad.parts import Parts, leg_location
from p3dof.model.kinematics import Platform
from p3dof.model.values import Pose, euler_zyx

__all__ = [
    "CLEARANCE_PAIRS",
    "EXACT_WITHIN_MM",
    "Clearance",
    "PoseCheck",
    "SolvedAssembly",
    "clearances",
    "compare",
    "edge_poses",
    "fk_locations",
    "home_locations",
    "leg_matrix",
    "matrix_location",
    "solve_pose",
]


def _cq() -> Any:
    import cadquery as cq

    return cq


def _loc_matrix(loc: Any) -> np.ndarray:
    """A CadQuery Location as a 4x4 matrix [mm]."""
    tr = loc.wrapped.Transformation()
    T = np.eye(4)
    for i in range(3):
        for j in range(4):
            T[i, j] = tr.Value(i + 1, j + 1)
    return T


def matrix_location(T: np.ndarray) -> Any:
    """A 4x4 matrix [mm] as a CadQuery Location."""
    cq = _cq()
    from OCP.gp import gp_Trsf

    tr = gp_Trsf()
    tr.SetValues(*[float(v) for v in T[:3, :].reshape(-1)])
    return cq.Location(tr)


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def leg_matrix(parts: Parts, n: int) -> np.ndarray:
    """The leg frame of motor n (0-based) as a 4x4 matrix [mm]."""
    return _loc_matrix(leg_location(parts.geometry, n))


def home_locations(parts: Parts) -> dict[str, np.ndarray]:
    """Every moving part at its home placement (4x4, mm): the initial guess of the solver."""
    g = parts.geometry
    out: dict[str, np.ndarray] = {}
    for n in range(3):
        L = leg_matrix(parts, n)
        out[f"crank{n + 1}"] = L.copy()
        K = np.eye(4)
        K[:3, :3] = _rot_y(g.home_knee_angle)
        K[0, 3] = -g.l1 * 1e3
        out[f"rod{n + 1}"] = L @ K
    P = np.eye(4)
    P[2, 3] = g.home_height * 1e3
    out["plate"] = P
    return out


def fk_locations(parts: Parts, motor_angles: ArrayLike, knee_angles: ArrayLike, pose: Pose) -> dict[str, np.ndarray]:
    """Every moving part placed from joint angles and a plate pose (4x4, mm) — the URDF's chain."""
    m = np.asarray(motor_angles, float)
    k = np.asarray(knee_angles, float)
    out: dict[str, np.ndarray] = {}
    for n in range(3):
        L = leg_matrix(parts, n)
        M = np.eye(4)
        M[:3, :3] = _rot_y(m[n])
        C = L @ M
        out[f"crank{n + 1}"] = C
        K = np.eye(4)
        K[:3, :3] = _rot_y(k[n])
        K[0, 3] = -parts.geometry.l1 * 1e3
        out[f"rod{n + 1}"] = C @ K
    P = pose.homogeneous()
    P[:3, 3] *= 1e3
    out["plate"] = P
    return out


@dataclass(frozen=True)
class SolvedAssembly:
    """What CadQuery's solver reached for one set of motor angles.

    Attributes:
        motor_angles: The input [rad].
        locations: Part name -> 4x4 placement [mm] (``base`` is the identity).
        pose: The plate pose read from the solved plate location (SI).
        residual_mm: Largest mate residual on the located datums (points [mm]; axes as the sine of
            their angle times 1000 mm).
        passes: Solver calls made; iterations: IPOPT iterations in all; seconds: wall time.
        status: IPOPT's return status of the last call.
    """

    motor_angles: np.ndarray
    locations: dict[str, np.ndarray]
    pose: Pose
    residual_mm: float
    passes: int
    iterations: int
    seconds: float
    status: str


def _point(cq: Any, p: ArrayLike) -> Any:
    v = np.asarray(p, float)
    return cq.Vertex.makeVertex(float(v[0]), float(v[1]), float(v[2]))


def _line(cq: Any, p: ArrayLike, d: ArrayLike, length: float = 50.0) -> Any:
    a = np.asarray(p, float)
    b = a + length * np.asarray(d, float)
    return cq.Edge.makeLine(cq.Vector(*a.tolist()), cq.Vector(*b.tolist()))


def _dial(parts: Parts, n: int, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """Motor n's dial in the base frame: the point A_n and the direction of the crank arm at theta
    (towards O, theta above the horizontal) [mm, unit]."""
    az = parts.geometry.azimuths[n]
    A = parts.geometry.motor_points()[n] * 1e3
    d = np.array([-math.cos(theta) * math.cos(az), -math.cos(theta) * math.sin(az), math.sin(theta)])
    return A, d


def _build(parts: Parts, motor_angles: np.ndarray, start: dict[str, np.ndarray]) -> tuple[Any, list[Any]]:
    cq = _cq()
    g = parts.geometry
    assy = cq.Assembly(name="rig")
    assy.add(parts["base_plate"].shape, name="base")
    for name in ("crank1", "crank2", "crank3", "rod1", "rod2", "rod3"):
        assy.add(parts[name[:-1]].shape, name=name, loc=matrix_location(start[name]))
    assy.add(parts["plate"].shape, name="plate", loc=matrix_location(start["plate"]))
    cr, rd, pl = parts["crank"], parts["rod"], parts["plate"]
    mates: list[Any] = []  # (kind, name1, datum1 in its frame, name2, datum2)
    assy.constrain("base", "Fixed")
    for n in range(3):
        A, d = _dial(parts, n, float(motor_angles[n]))
        az = g.azimuths[n]
        axis = np.array([-math.sin(az), math.cos(az), 0.0])
        c, r = f"crank{n + 1}", f"rod{n + 1}"
        mates += [
            ("Point", c, cr.points["motor"], "base", A),
            ("Axis", c, (cr.points["motor"], cr.axes["axis"]), "base", (A, axis)),
            ("Axis", c, (cr.points["motor"], cr.axes["arm"]), "base", (A, d)),
            ("Point", r, rd.points["knee"], c, cr.points["knee"]),
            ("Axis", r, (rd.points["knee"], rd.axes["axis"]), c, (cr.points["knee"], cr.axes["axis"])),
            ("Point", r, rd.points["ball"], "plate", pl.points[f"C{n + 1}"]),
        ]
    for kind, a, da, b, db in mates:
        if kind == "Point":
            assy.constrain(a, _point(cq, da), b, _point(cq, db), "Point")
        else:
            assy.constrain(a, _line(cq, *da), b, _line(cq, *db), "Axis", 0)
    return assy, mates


def _residual(mates: list[Any], locs: dict[str, np.ndarray]) -> float:
    worst = 0.0
    for kind, a, da, b, db in mates:
        Ta, Tb = locs[a], locs[b]
        if kind == "Point":
            pa = Ta[:3, :3] @ np.asarray(da) + Ta[:3, 3]
            pb = Tb[:3, :3] @ np.asarray(db) + Tb[:3, 3]
            worst = max(worst, float(np.linalg.norm(pa - pb)))
        else:
            ua, ub = Ta[:3, :3] @ np.asarray(da[1]), Tb[:3, :3] @ np.asarray(db[1])
            worst = max(worst, 1000.0 * float(np.linalg.norm(np.cross(ua, ub))))
    return worst


def solve_pose(
    parts: Parts,
    motor_angles: ArrayLike,
    start: dict[str, np.ndarray] | None = None,
    tol_mm: float = 1e-7,
    passes: int = 4,
) -> SolvedAssembly:
    """Assemble the rig for ``motor_angles`` [rad] with CadQuery's constraint solver (mates only).

    Args:
        parts: The rig's parts.
        motor_angles: theta_n1 [rad], shape (3,).
        start: Initial placements (default :func:`home_locations`).
        tol_mm: Stop calling the solver again once the largest mate residual is below this [mm].
        passes: At most this many solver calls, each from the last one's result.
    """
    m = np.asarray(motor_angles, float).reshape(3)
    locs = dict(start if start is not None else home_locations(parts))
    t0 = time.perf_counter()
    iters, status, k, res = 0, "", 0, math.inf
    for k in range(1, passes + 1):  # noqa: B007
        assy, mates = _build(parts, m, locs)
        assy.solve()
        stats = getattr(assy, "_solve_result", {}) or {}
        iters += int(stats.get("iter_count", 0))
        status = str(stats.get("return_status", ""))
        locs = {name: _loc_matrix(assy.objects[name].loc) for name in (*locs.keys(), "base")}
        res = _residual(mates, locs)
        if res <= tol_mm:
            break
    P = locs["plate"]
    roll, pitch, yaw = euler_zyx(P[:3, :3])
    g = parts.geometry
    z = float(P[2, 3]) * 1e-3
    pose = Pose(float(P[0, 3]) * 1e-3, float(P[1, 3]) * 1e-3, z, roll, pitch, yaw, z - g.home_height)
    return SolvedAssembly(m, locs, pose, res, k, iters, time.perf_counter() - t0, status)


@dataclass(frozen=True)
class PoseCheck:
    """One pose of the CAD check: the CAD-solved plate pose against p3dof's FK.

    Attributes:
        name: The reference pose's name.
        motor_angles_deg: The input [deg].
        d_position_mm: ``|p_CAD - p_FK|`` [mm]; d_angle_deg: the angle of ``R_CAD^T R_FK`` [deg].
        d_ball_mm: Largest ``|C_n(CAD) - C_n(FK)|`` [mm].
        residual_mm, passes, iterations, seconds, status: as :class:`SolvedAssembly`.
    """

    name: str
    motor_angles_deg: tuple[float, float, float]
    d_position_mm: float
    d_angle_deg: float
    d_ball_mm: float
    residual_mm: float
    passes: int
    iterations: int
    seconds: float
    status: str
    cad_pose: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "motor_angles_deg": list(self.motor_angles_deg),
            "d_position_mm": self.d_position_mm,
            "d_angle_deg": self.d_angle_deg,
            "d_ball_mm": self.d_ball_mm,
            "mate_residual_mm": self.residual_mm,
            "solver_passes": self.passes,
            "ipopt_iterations": self.iterations,
            "seconds": self.seconds,
            "ipopt_status": self.status,
            "cad_pose": self.cad_pose,
        }


def compare(name: str, solved: SolvedAssembly, platform: Platform) -> PoseCheck:
    """Compare a solved assembly's plate with p3dof's FK of the same motor angles."""
    fk = platform.forward(solved.motor_angles)
    P = solved.locations["plate"]
    dp = float(np.linalg.norm(P[:3, 3] * 1e-3 - fk.pose.position)) * 1e3
    Rd = P[:3, :3].T @ fk.pose.rotation
    w = np.array([Rd[2, 1] - Rd[1, 2], Rd[0, 2] - Rd[2, 0], Rd[1, 0] - Rd[0, 1]]) / 2.0
    ang = math.degrees(math.atan2(float(np.linalg.norm(w)), (float(np.trace(Rd)) - 1.0) / 2.0))
    C_cad = (P[:3, :3] @ (platform.geometry.plate_points() * 1e3).T).T + P[:3, 3]
    db = float(np.max(np.linalg.norm(C_cad * 1e-3 - fk.ball_points, axis=1))) * 1e3
    pj = solved.pose
    cad_pose = {
        "x_mm": pj.x * 1e3,
        "y_mm": pj.y * 1e3,
        "z_mm": pj.z * 1e3,
        "roll_deg": math.degrees(pj.roll),
        "pitch_deg": math.degrees(pj.pitch),
        "yaw_deg": math.degrees(pj.yaw),
    }
    deg = tuple(float(math.degrees(v)) for v in solved.motor_angles)
    return PoseCheck(
        name,
        (deg[0], deg[1], deg[2]),
        dp,
        ang,
        db,
        solved.residual_mm,
        solved.passes,
        solved.iterations,
        solved.seconds,
        solved.status,
        cad_pose,
    )


# ------------------------------------------------------------------------------ clearances
CLEARANCE_PAIRS = (
    ("rod", "rod"),
    ("rod", "crank"),
    ("rod", "plate"),
    ("rod", "motor"),
    ("rod", "bracket"),
    ("rod", "base_plate"),
    ("crank", "plate"),
    ("crank", "base_plate"),
    ("plate", "motor"),
    ("plate", "bracket"),
)
"""Which kinds of part are checked against each other (every instance pair, except a part and
itself; a rod against its own crank uses its fork's bridge, bar and housing — not the cheeks that
hug the crank at the knee, 2 mm (``side_gap``) from it by design —; against the plate
the whole rod: the plate part is the flat plate, the ball studs that join them are not in it)."""


@dataclass(frozen=True)
class Clearance:
    """The smallest distance between two parts in one pose [mm] (0: they touch or interfere).

    ``lower_bound`` is True when the parts' bounding boxes are farther apart than
    :data:`EXACT_WITHIN_MM`: the figure is then that gap, which the clearance exceeds."""

    pose: str
    a: str
    b: str
    clearance_mm: float
    lower_bound: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "pose": self.pose,
            "a": self.a,
            "b": self.b,
            "clearance_mm": self.clearance_mm,
            "lower_bound": self.lower_bound,
        }


EXACT_WITHIN_MM = 40.0
"""Pairs whose bounding boxes are closer than this get OCCT's exact distance [mm]."""


def edge_poses(platform: Platform) -> list[tuple[str, np.ndarray]]:
    """The workspace edge for the clearance check: each motor alone at -limit and +limit, all three
    at -limit and at +limit (where p3dof's FK assembles them)."""
    lim = platform.geometry.motor_limit
    out: list[tuple[str, np.ndarray]] = []
    d = math.degrees(lim)
    for sign in (-1, 1):
        out.append((f"all_{sign * d:+.0f}deg", np.full(3, sign * lim)))
        for n in range(3):
            m = np.zeros(3)
            m[n] = sign * lim
            out.append((f"motor{n + 1}_{sign * d:+.0f}deg", m))
    return out


def _instances(parts: Parts, locs: dict[str, np.ndarray]) -> dict[str, Any]:
    """Located solids per instance name (``rod1``, ``motor2``, ...) and their sub-bodies."""
    from p3dof.cad.parts import located

    out: dict[str, Any] = {"base_plate": parts["base_plate"].shape}
    for n in range(3):
        L = leg_matrix(parts, n)
        out[f"bracket{n + 1}"] = located(parts["bracket"].shape, L)
        out[f"motor{n + 1}"] = located(parts["motor"].shape, L)
        out[f"crank{n + 1}"] = located(parts["crank"].shape, locs[f"crank{n + 1}"])
        rod = parts["rod"]
        out[f"rod{n + 1}"] = located(rod.shape, locs[f"rod{n + 1}"])
        out[f"rod{n + 1}:beyond_knee"] = located(rod.bodies["beyond_knee"], locs[f"rod{n + 1}"])
    out["plate"] = located(parts["plate"].shape, locs["plate"])
    return out


def clearances(parts: Parts, pose_name: str, locs: dict[str, np.ndarray]) -> list[Clearance]:
    """Minimum distance between every pair of :data:`CLEARANCE_PAIRS` in one placement (OCCT's
    ``BRepExtrema_DistShapeShape`` through ``Shape.distance``) [mm]."""
    inst = _instances(parts, locs)
    kinds = {"rod": 3, "crank": 3, "motor": 3, "bracket": 3, "plate": 0, "base_plate": 0}

    def names(kind: str) -> list[str]:
        return [kind] if kinds[kind] == 0 else [f"{kind}{n}" for n in (1, 2, 3)]

    out: list[Clearance] = []
    seen: set[tuple[str, str]] = set()
    for ka, kb in CLEARANCE_PAIRS:
        for a in names(ka):
            for b in names(kb):
                if a == b or (b, a) in seen:
                    continue
                seen.add((a, b))
                sa, sb = inst[a], inst[b]
                if ka == "rod" and kb == "crank" and a[-1] == b[-1]:
                    sa = inst[f"{a}:beyond_knee"]
                ba, bb = sa.BoundingBox(), sb.BoundingBox()
                lo = np.maximum(np.array([ba.xmin, ba.ymin, ba.zmin]), np.array([bb.xmin, bb.ymin, bb.zmin]))
                hi = np.minimum(np.array([ba.xmax, ba.ymax, ba.zmax]), np.array([bb.xmax, bb.ymax, bb.zmax]))
                gap = float(np.linalg.norm(np.maximum(lo - hi, 0.0)))
                if gap > EXACT_WITHIN_MM:
                    out.append(Clearance(pose_name, a, b, gap, lower_bound=True))
                else:
                    out.append(Clearance(pose_name, a, b, float(sa.distance(sb))))
    return out
