"""The rig in meshcat: its URDF's visual geometry, posed by Pinocchio from the motor angles.

:class:`RigScene` reads the ``<visual>`` elements of the rig's URDF (boxes, cylinders, spheres, and
the generated parts' STL meshes, see :func:`p3dof.model.description.generate_urdf`)
into a Pinocchio ``GeometryModel``. For given motor angles it closes the loops with the paper's
forward kinematics (knee angles and plate pose, parasitic x/y/yaw included), builds the joint
vector and lets Pinocchio place every visual (``updateGeometryPlacements``). The plate's visuals
are drawn a second time, transparent, at the *target* pose: the ghost.

Everything meshcat needs is produced as its own commands (``set_object``, ``set_transform``) — packed
with msgpack for the initial scene, plain JSON-able dicts for the per-frame transforms — so the
browser's ``MeshCat.Viewer`` can be fed by our own server (no meshcat/ZMQ server process).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from p3dof.engines.base import joint_configuration
from p3dof.engines.pinocchio import PinocchioModel
from p3dof.exceptions import P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import FKSolution, IKSolution, Pose, Target

__all__ = ["RigScene"]

_ROOT = "/meshcat/rig"
_GHOST = "/meshcat/ghost"
_PLATE_FRAMES = ("plate", "plate_c1", "plate_c2", "plate_c3")  # the ghost: the plate and its ball joints
# meshcat's cylinder axis is +y, URDF/hpp-fcl's is +z: Rx(+90 deg) takes y to z
_CYL = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


class RigScene:
    """The URDF visuals of a rig, posed from motor angles.

    Args:
        platform: The rig's kinematics (its geometry generates the URDF unless ``urdf_text`` is given).
        urdf_text: The rig's URDF (with the same geometry), default the generated one.
    """

    def __init__(self, platform: Platform | None = None, urdf_text: str | None = None) -> None:
        import pinocchio as pin

        self._pin = pin
        self.platform = platform or Platform()
        g = self.platform.geometry
        self.pm = PinocchioModel.from_geometry(g) if urdf_text is None else PinocchioModel(urdf_text, g)
        from p3dof.model.description import MESH_DIR

        # mesh visuals (the generated parts) are named relative to the URDF's folder: the package data
        self.gm = pin.buildGeomFromUrdfString(
            self.pm.model, self.pm.urdf_text, pin.GeometryType.VISUAL, package_dirs=[str(MESH_DIR.parent)]
        )
        self.gd = pin.GeometryData(self.gm)
        self.names = [f"{i:02d}_{o.name}" for i, o in enumerate(self.gm.geometryObjects)]
        frames = self.pm.model.frames
        self.ghost = [i for i, o in enumerate(self.gm.geometryObjects) if frames[o.parentFrame].name in _PLATE_FRAMES]
        self._plate_fid = self.pm.frame_id("plate")
        self._cyl = [i for i, o in enumerate(self.gm.geometryObjects) if type(o.geometry).__name__ == "Cylinder"]

        self._fk: FKSolution | None = None
        self._last_key: tuple[object, ...] | None = None
        self._last_out: list[list[Any]] = []
        self._ik_prev: IKSolution | None = None

    @property
    def last_pose(self) -> Pose | None:
        """The plate pose of the last :meth:`transforms` call (a :class:`p3dof.Pose`), or None."""
        return None if self._fk is None else self._fk.pose

    # -------------------------------------------------------------------------- objects
    def _meshcat_geometry(self, obj: Any) -> tuple[Any, bool]:
        import meshcat.geometry as mg

        shape = obj.geometry
        kind = type(shape).__name__
        if str(obj.meshPath).lower().endswith(".stl"):  # a generated part (meshes/*.stl), scaled to metres
            from p3dof.model.description import read_stl

            v, f = read_stl(obj.meshPath, 1.0)
            return mg.TriangularMeshGeometry(v * np.asarray(obj.meshScale, float), f), False
        if kind == "Box":
            return mg.Box((2.0 * np.asarray(shape.halfSide)).tolist()), False
        if kind == "Cylinder":
            return mg.Cylinder(2.0 * float(shape.halfLength), float(shape.radius)), True
        if kind == "Sphere":
            return mg.Sphere(float(shape.radius)), False
        raise P3dofError(f"visual {obj.name!r}: geometry {kind} is not drawn (box, cylinder, sphere only)")

    def setup_commands(self) -> list[bytes]:
        """msgpack-packed meshcat commands that build the scene (rig, ghost plate, camera)."""
        import meshcat.commands as mc
        import meshcat.geometry as mg
        import meshcat.path as mp
        import umsgpack

        out = []
        for idx, (name, obj) in enumerate(zip(self.names, self.gm.geometryObjects)):
            geo, _ = self._meshcat_geometry(obj)
            rgba = np.asarray(obj.meshColor, float)
            color = int(rgba[0] * 255) << 16 | int(rgba[1] * 255) << 8 | int(rgba[2] * 255)
            mat = mg.MeshLambertMaterial(color=color, opacity=float(rgba[3]), transparent=bool(rgba[3] < 1))
            out.append(mc.SetObject(geo, mat, mp.Path(tuple(f"{_ROOT}/{name}".strip("/").split("/")))).lower())
            if idx in self.ghost:
                ghost = mg.MeshLambertMaterial(color=0x35C46A, opacity=0.28, transparent=True)
                out.append(mc.SetObject(geo, ghost, mp.Path(tuple(f"{_GHOST}/{name}".strip("/").split("/")))).lower())
        out.append({"type": "set_property", "path": "/Grid", "property": "visible", "value": False})
        out.append({"type": "set_property", "path": "/Axes", "property": "visible", "value": False})
        # meshcat's camera lives in a y-up frame: position (x, height, -y)
        out.append(
            {
                "type": "set_property",
                "path": "/Cameras/default/rotated/<object>",
                "property": "position",
                "value": [-1.25, 0.55, -1.45],
            }
        )
        return [umsgpack.packb(c) for c in out]

    # --------------------------------------------------------------------------- frames
    def configuration(self, motor_angles: np.ndarray) -> np.ndarray:
        """Joint vector for these motor angles, loops closed by the paper's FK (warm-started from the
        last frame; from home if that fails)."""
        m = np.clip(np.asarray(motor_angles, float), -math.pi / 2, math.pi / 2)
        try:
            fk = self.platform.forward(m, previous=self._fk)
        except P3dofError:
            fk = self.platform.forward(m)
        self._fk = fk
        return joint_configuration(self.platform.geometry, fk.motor_angles, fk.knee_angles, fk.pose.rotation)

    def transforms(
        self, motor_angles: np.ndarray, target: Target | None = None, *, ghost_pose: Pose | None = None
    ) -> list[list[Any]]:
        """``[path, matrix (16, column-major)]`` per visual for the motors at ``motor_angles`` [rad]
        and, for the ghost, the plate at the IK pose of ``target`` (saturated into reach) — or exactly
        at ``ghost_pose`` if it is given (a pose the rig may not reach: the rig explorer's target)."""
        key = (
            tuple(np.asarray(motor_angles, float).tolist()),
            None if target is None else target.as_array().tolist(),
            None if ghost_pose is None else tuple(ghost_pose.as_dict().values()),
        )
        if key == self._last_key:  # parked, paused or e-stopped: nothing moved since the last frame
            return self._last_out
        pin = self._pin
        q = self.configuration(motor_angles)
        pin.forwardKinematics(self.pm.model, self.pm.data, q)
        pin.updateGeometryPlacements(self.pm.model, self.pm.data, self.gm, self.gd)
        oMp = np.array(pin.updateFramePlacement(self.pm.model, self.pm.data, self._plate_fid).homogeneous)
        Ts = np.array([m.homogeneous for m in self.gd.oMg])
        Ts[self._cyl] = Ts[self._cyl] @ _CYL
        flat = np.round(np.transpose(Ts, (0, 2, 1)).reshape(-1, 16), 6).tolist()
        out: list[list[Any]] = [[f"{_ROOT}/{n}", f] for n, f in zip(self.names, flat)]
        if ghost_pose is not None and self.ghost:
            G = ghost_pose.homogeneous() @ np.linalg.inv(oMp)
            gT = np.round(np.transpose(G[None] @ Ts[self.ghost], (0, 2, 1)).reshape(-1, 16), 6).tolist()
            out += [[f"{_GHOST}/{self.names[i]}", f] for i, f in zip(self.ghost, gT)]
        elif target is not None and self.ghost:
            try:
                sol = self.platform.inverse(target, previous=self._ik_prev, saturate=True)
            except P3dofError:
                return out  # no ghost this frame
            self._ik_prev = sol
            G = sol.pose.homogeneous() @ np.linalg.inv(oMp)
            gT = np.round(np.transpose(G[None] @ Ts[self.ghost], (0, 2, 1)).reshape(-1, 16), 6).tolist()
            out += [[f"{_GHOST}/{self.names[i]}", f] for i, f in zip(self.ghost, gT)]
        self._last_key, self._last_out = key, out
        return out


def _col_major(T: np.ndarray) -> list[float]:
    return list(np.round(T.T.reshape(16), 6).tolist())
