"""3-D scenes in meshcat: the mechanism as p3dof solves it, next to the reference ("CAD") poses.

``reference_scene()`` draws every reference situation of the shipped reference poses
side by side: the links from p3dof's closed-form IK of the reference plate pose (steel cranks,
aluminium rods, blue plate) and, as red spheres, the C_n points MuJoCo assembled. They coincide when
the kinematics agree; the returned report gives the largest distance. ``static_html`` writes a
self-contained page; ``screenshot`` renders it with headless Chromium.

meshcat needs its server (started and stopped here); Chromium is Debian's ``chromium``.
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.model.kinematics import Platform
from p3dof.model.values import Pose

__all__ = [
    "CHROMIUM_HEADLESS_FLAGS",
    "ReferenceCheck",
    "chromium_path",
    "draw_platform",
    "reference_scene",
    "screenshot",
]

_COLORS = {"steel": 0x9A9AA5, "rod": 0xD0D0D6, "plate": 0x3F5A8C, "base": 0x555555, "ref": 0xE0202A, "motor": 0x222222}


def _meshcat() -> tuple[Any, Any, Any]:
    try:
        import meshcat
        import meshcat.geometry as g
        import meshcat.transformations as tf
    except ImportError as e:  # pragma: no cover
        raise ImportError("3-D scenes need meshcat: pip install meshcat") from e
    return meshcat, g, tf


def _segment_transform(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Transform placing a meshcat cylinder (axis +y, centred) between p and q."""
    d = q - p
    L = float(np.linalg.norm(d))
    y = d / L
    a = np.cross([0.0, 1.0, 0.0], y)
    s, c = float(np.linalg.norm(a)), float(y[1])
    T = np.eye(4)
    if s > 1e-12:
        k = a / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        T[:3, :3] = np.eye(3) + s * K + (1 - c) * K @ K
    elif c < 0:
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (p + q) / 2
    return T


def draw_platform(
    vis: Any,
    platform: Platform,
    motor_angles: ArrayLike,
    knee_angles: ArrayLike,
    pose: Pose,
    offset: ArrayLike = (0.0, 0.0, 0.0),
) -> None:
    """Draw the mechanism for given joint angles and plate pose under ``vis`` (a meshcat path): the
    generated parts (:func:`p3dof.model.description.shipped_meshes`, the meshes ``p3dof cad`` made) when
    they fit the geometry, else boxes and cylinders."""
    _, g, tf = _meshcat()
    off = np.asarray(offset, float)
    geo = platform.geometry
    from p3dof.model.description import shipped_meshes

    meshes = shipped_meshes(geo)
    if meshes is not None:
        _draw_meshes(vis, platform, meshes, motor_angles, knee_angles, pose, off)
        return

    def mat(name: str, opacity: float = 1.0) -> Any:
        return g.MeshLambertMaterial(color=_COLORS[name], opacity=opacity, transparent=opacity < 1)

    base = tf.translation_matrix(off + np.array([0.0, 0.0, -0.11]))
    vis["base"].set_object(g.Cylinder(0.02, geo.R + 0.08), mat("base", 0.6))
    vis["base"].set_transform(base @ tf.rotation_matrix(math.pi / 2, [1, 0, 0]))
    B, C = platform.leg_points(motor_angles, knee_angles)
    A = geo.motor_points()
    for n in range(3):
        az = geo.azimuths[n]
        vis[f"motor{n + 1}"].set_object(g.Box([0.086, 0.14, 0.086]), mat("motor"))
        vis[f"motor{n + 1}"].set_transform(
            tf.translation_matrix(off + A[n] + 0.08 * np.array([-math.sin(az), math.cos(az), 0]))
            @ tf.rotation_matrix(az, [0, 0, 1])
        )
        vis[f"crank{n + 1}"].set_object(g.Cylinder(geo.l1, 0.012), mat("steel"))
        vis[f"crank{n + 1}"].set_transform(_segment_transform(off + A[n], off + B[n]))
        vis[f"rod{n + 1}"].set_object(g.Cylinder(geo.l2, 0.01), mat("rod"))
        vis[f"rod{n + 1}"].set_transform(_segment_transform(off + B[n], off + C[n]))
        vis[f"knee{n + 1}"].set_object(g.Sphere(0.016), mat("steel"))
        vis[f"knee{n + 1}"].set_transform(tf.translation_matrix(off + B[n]))
    T = pose.homogeneous()
    T[:3, 3] += off
    vis["plate"].set_object(g.Cylinder(0.012, geo.r + 0.04), mat("plate", 0.85))
    vis["plate"].set_transform(T @ tf.translation_matrix([0, 0, 0.006]) @ tf.rotation_matrix(math.pi / 2, [1, 0, 0]))
    vis["seat_back"].set_object(g.Box([0.04, 0.34, 0.30]), mat("motor", 0.5))
    vis["seat_back"].set_transform(T @ tf.translation_matrix([-0.18, 0, 0.17]))


def _draw_meshes(
    vis: Any,
    platform: Platform,
    meshes: dict[str, Path],
    motor_angles: ArrayLike,
    knee_angles: ArrayLike,
    pose: Pose,
    off: np.ndarray,
) -> None:
    """The generated parts placed as the URDF's chain places its links (meshes in mm)."""
    _, g, tf = _meshcat()

    from p3dof.model.description import read_stl

    geo = platform.geometry
    O = tf.translation_matrix(off)
    colors = {"base_link": "base", "crank": "steel", "rod": "rod", "plate": "plate"}
    objs = {k: g.TriangularMeshGeometry(*read_stl(v)) for k, v in meshes.items()}

    def put(name: str, kind: str, T: np.ndarray, opacity: float = 1.0) -> None:
        mat = g.MeshLambertMaterial(color=_COLORS[colors[kind]], opacity=opacity, transparent=opacity < 1)
        vis[name].set_object(objs[kind], mat)
        vis[name].set_transform(O @ T)

    put("base", "base_link", np.eye(4))
    m, k = np.asarray(motor_angles, float), np.asarray(knee_angles, float)
    for n in range(3):
        L = tf.translation_matrix(geo.motor_points()[n]) @ tf.rotation_matrix(geo.azimuths[n], [0, 0, 1])
        C = L @ tf.rotation_matrix(float(m[n]), [0, 1, 0])
        put(f"crank{n + 1}", "crank", C)
        put(
            f"rod{n + 1}",
            "rod",
            C @ tf.translation_matrix([-geo.l1, 0, 0]) @ tf.rotation_matrix(float(k[n]), [0, 1, 0]),
        )
    put("plate", "plate", pose.homogeneous(), 0.9)


@dataclass(frozen=True)
class ReferenceCheck:
    """One reference pose in the scene: its name, the largest distance [m] between p3dof's C_n
    (closed-form IK of the reference plate pose) and MuJoCo's reference C_n, and where it stands in
    the scene (``offset_m``, x, y, z [m])."""

    name: str
    max_dC_m: float
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "max_dC_m": self.max_dC_m, "offset_m": list(self.offset_m)}


def reference_scene(
    vis: Any = None, platform: Platform | None = None, spacing: float | None = None, refs: list[Any] | None = None
) -> tuple[Any, list[ReferenceCheck]]:
    """Draw reference poses side by side in one row, each labelled with its name and motor angles
    (default: the shipped Table I poses; for another geometry pass ``reference.generate(geometry)``);
    return (visualizer, one :class:`ReferenceCheck` each).

    The row runs along y with ``spacing`` [m] between rigs (default: the rig's footprint plus 15 cm,
    so no rig overlaps another) and the camera looks at it from the front and above: none hides
    another."""
    meshcat, g, tf = _meshcat()
    from p3dof.engines import reference

    platform = platform or Platform()
    geo = platform.geometry
    if spacing is None:
        spacing = 2.0 * (geo.R + geo.l1 + 0.08) + 0.15
    if vis is None:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat announces its URL on stdout
            vis = meshcat.Visualizer()
    refs = reference.load() if refs is None else refs
    rows: list[ReferenceCheck] = []
    n = len(refs)
    top = geo.home_height + 0.72  # above the seat back
    for i, ref in enumerate(refs):
        off = np.array([0.0, (i - (n - 1) / 2) * spacing, 0.0])  # left to right as the camera sees them
        sol = platform.inverse(ref.pose.target)
        node = vis["references"][ref.name]
        draw_platform(node["p3dof"], platform, sol.motor_angles, sol.knee_angles, sol.pose, off)
        for k in range(3):
            # drawn through the parts (no depth test): the ball joints and the plate would hide them
            node["cad"][f"C{k + 1}"].set_object(
                g.Sphere(0.03),
                g.MeshBasicMaterial(color=_COLORS["ref"], depthTest=False, transparent=True, opacity=1.0),
            )
            node["cad"][f"C{k + 1}"].set_transform(tf.translation_matrix(off + ref.ball_points[k]))
        motors = " ".join(f"{math.degrees(a):+.1f}" for a in sol.motor_angles)
        # square cards (the text texture is square) facing the camera (+x), above the seat
        for j, (text, size) in enumerate(((ref.name, 0.6), (f"motors {motors} deg", 0.6))):
            label = node["label"][str(j)]
            label.set_object(g.Box([0.002, size, size]), _text_material(g, text))
            # the canvas texture runs along the card's local z: turn the card so it reads horizontally
            label.set_transform(
                tf.translation_matrix(off + np.array([0.0, 0.0, top - j * 0.15]))
                @ tf.rotation_matrix(math.pi / 2, [1, 0, 0])
            )
        rows.append(
            ReferenceCheck(
                ref.name, float(np.max(np.linalg.norm(sol.ball_points - ref.ball_points, axis=1))), tuple(off.tolist())
            )
        )
    # meshcat's camera lives in a y-up frame: position (x, height, -y); from the front, above
    width = (n - 1) * spacing + spacing
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.42 * width + 0.2, 0.16 * width + 0.3, 0.0])
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    return vis, rows


def _text_material(g: Any, text: str) -> Any:
    """A material showing ``text`` (meshcat's canvas "_text" texture) on a light card."""
    tex = g.GenericTexture({"type": "_text", "text": text, "font_size": 40, "font_face": "sans-serif"})
    return g.MeshBasicMaterial(color=0xFFFFFF, map=tex, transparent=True, depthWrite=False, side=0)


def static_page(vis: Any, title: str) -> str:
    """The visualizer's scene as one self-contained HTML page with ``title``."""
    html = str(vis.static_html())
    safe = title.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    if "<title>" in html:
        head, rest = html.split("<title>", 1)
        html = head + f"<title>{safe}</title>" + rest.split("</title>", 1)[1]
    else:
        html = html.replace("<head>", f"<head><title>{safe}</title>", 1)
    return html


CHROMIUM_HEADLESS_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
)
"""How p3dof starts Chromium for screenshots and browser tests: headless, software WebGL, and none
of the background connections a closed network refuses."""


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def screenshot(html: str | Path, png: str | Path, size: tuple[int, int] = (1200, 800), budget_ms: int = 5000) -> Path:
    """Render a page with headless Chromium (software WebGL) to a PNG.

    Raises:
        FileNotFoundError: No Chromium on PATH (Debian: ``apt-get install chromium``).
    """
    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("headless Chromium not found (Debian package 'chromium')")
    png = Path(png).resolve()
    with tempfile.TemporaryDirectory() as prof:
        cmd = [
            exe,
            *CHROMIUM_HEADLESS_FLAGS,
            f"--user-data-dir={prof}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={png}",
            f"--window-size={size[0]},{size[1]}",
            Path(html).resolve().as_uri(),
        ]
        subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    return png


def close(vis: Any) -> None:
    """Stop the meshcat server a Visualizer started."""
    proc = getattr(getattr(vis, "window", None), "server_proc", None)
    if proc is not None:
        proc.kill()
        proc.wait(timeout=5)
