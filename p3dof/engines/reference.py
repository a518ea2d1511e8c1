"""Reference ("CAD") poses: named motor-angle situations and the plate pose MuJoCo assembles.

The paper checks its equations against CAD positions. p3dof keeps a small set of named
situations (shipped as package data, ``p3dof/data/reference_poses.yaml``, with a copy in
``robot_description/`` kept identical by a test): motor angles, and the plate pose, knee
angles and C_n coordinates that MuJoCo's constraint equations give for them (an engine that shares
nothing with p3dof's IK). Regenerate with::

    p3dof reference-poses --out robot_description/reference_poses.yaml
    cp robot_description/reference_poses.yaml p3dof/data/

Units in the file: metres and radians (``motor_angles_deg`` is repeated for people).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from p3dof.files import DATA_DIR
from p3dof.model.geometry import TABLE_I, PlatformGeometry
from p3dof.model.kinematics import Platform
from p3dof.model.values import Pose, Target

__all__ = ["DEFAULT_PATH", "SITUATIONS", "ReferencePose", "dump", "generate", "load", "situation_motor_angles"]

DEFAULT_PATH = DATA_DIR / "reference_poses.yaml"
"""The reference poses as installed with the package (works from a wheel)."""

_D = math.radians

# name -> (description, how the motor angles are chosen)
SITUATIONS: dict[str, tuple[str, Target | tuple[float, float, float]]] = {
    "home": ("all motors at 0", (0.0, 0.0, 0.0)),
    "heave_up": ("all motors at +30 deg", (30.0, 30.0, 30.0)),
    "heave_down": ("all motors at -30 deg", (-30.0, -30.0, -30.0)),
    "max_roll": ("largest pure roll (+, right side down) within the +/-45 deg limits", Target(roll=_D(40))),
    "max_pitch": ("largest pure pitch (+, nose down) within the +/-45 deg limits", Target(pitch=_D(40))),
    "combined": ("heave +15 mm, roll +6 deg, pitch -5 deg", Target(0.015, _D(6), _D(-5))),
    "edge_up_left_nose_down": (
        "workspace edge towards heave +50 mm, roll -10, pitch +10 deg",
        Target(0.05, _D(-10), _D(10)),
    ),
    "edge_down_right_nose_up": (
        "workspace edge towards heave -60 mm, roll +8, pitch -12 deg",
        Target(-0.06, _D(8), _D(-12)),
    ),
}


@dataclass(frozen=True)
class ReferencePose:
    """One reference situation (SI units)."""

    name: str
    description: str
    motor_angles: np.ndarray  # (3,) rad
    knee_angles: np.ndarray  # (3,) rad
    pose: Pose
    ball_points: np.ndarray  # (3, 3) m


def situation_motor_angles(spec: Target | tuple[float, float, float], platform: Platform) -> np.ndarray:
    """Motor angles [rad] of a situation: given in degrees (rounded to 1e-4 deg) or, for a target,
    the motor angles at the edge of reach on the way from home (closed form, saturated)."""
    if isinstance(spec, Target):
        m = platform.inverse(spec, saturate=True).motor_angles
        deg = np.round(np.degrees(m), 4)
    else:
        deg = np.asarray(spec, float)
    return np.asarray(np.radians(deg))


def generate(geometry: PlatformGeometry | None = None) -> list[ReferencePose]:
    """Assemble every situation with MuJoCo (:meth:`p3dof.engines.mujoco.MujocoModel.assemble`)."""
    from p3dof.engines.mujoco import MujocoModel

    g = geometry if geometry is not None else TABLE_I
    platform = Platform(g)
    mj = MujocoModel.from_geometry(g)
    out = []
    for name, (desc, spec) in SITUATIONS.items():
        m = situation_motor_angles(spec, platform)
        q = mj.assemble(m)
        out.append(
            ReferencePose(
                name=name,
                description=desc,
                motor_angles=m,
                knee_angles=q[mj.knee_idx].copy(),
                pose=mj.plate_pose(q),
                ball_points=mj.ball_points(q),
            )
        )
    return out


def _floats(a: ArrayLike) -> list[float]:
    return [float(x) for x in np.asarray(a).reshape(-1)]


def dump(poses: list[ReferencePose], geometry: PlatformGeometry | None = None) -> str:
    """YAML text of the reference poses."""
    import mujoco
    import yaml

    g = geometry if geometry is not None else TABLE_I
    doc = {
        "units": "metres and radians (motor_angles_deg repeats the motor angles in degrees)",
        "engine": f"MuJoCo {mujoco.__version__}: connect + joint equalities, Gauss-Newton on efc_pos/efc_J",
        "geometry": {"R": g.R, "r": g.r, "l1": g.l1, "l2": g.l2, "motor_limit": g.motor_limit},
        "poses": [
            {
                "name": p.name,
                "description": p.description,
                "motor_angles_deg": [round(math.degrees(v), 6) for v in p.motor_angles],
                "motor_angles": _floats(p.motor_angles),
                "knee_angles": _floats(p.knee_angles),
                "plate": {k: float(v) for k, v in p.pose.as_dict().items()},
                "ball_points": [_floats(c) for c in p.ball_points],
            }
            for p in poses
        ],
    }
    header = (
        '# Reference ("CAD") poses of the p3dof platform, Table I geometry.\n'
        "# Generated by `p3dof reference-poses --out robot_description/reference_poses.yaml`;\n"
        "# do not edit by hand. Plate pose: P relative to O, R = Rz(yaw) Ry(pitch) Rx(roll).\n"
    )
    return header + yaml.safe_dump(doc, sort_keys=False, width=120, default_flow_style=None)


def load(path: str | Path = DEFAULT_PATH) -> list[ReferencePose]:
    """Read reference poses from YAML."""
    import yaml

    doc = yaml.safe_load(Path(path).read_text())
    out = []
    for p in doc["poses"]:
        pl = p["plate"]
        out.append(
            ReferencePose(
                name=p["name"],
                description=p["description"],
                motor_angles=np.array(p["motor_angles"], float),
                knee_angles=np.array(p["knee_angles"], float),
                pose=Pose(pl["x"], pl["y"], pl["z"], pl["roll"], pl["pitch"], pl["yaw"], pl["heave"]),
                ball_points=np.array(p["ball_points"], float),
            )
        )
    return out
