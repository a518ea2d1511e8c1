"""Per-leg geometry: a built rig whose three legs each have their own errors, and its forward
kinematics, vectorised over poses.

:class:`p3dof.model.geometry.PlatformGeometry` is the design: one base radius, plate radius, crank and
rod for all three legs at exactly 0, 120, 240 deg, which the closed-form inverse kinematics of
:mod:`p3dof.model.kinematics` needs. A rig as built differs leg by leg: the motors are not exactly at
their azimuths, a rod is a millimetre long, a ball joint sits off its 120 deg. :class:`LegGeometry`
holds one value per leg for each of these, and :class:`LegPlatform` computes where the plate goes
for given crank angles (Newton's method on the three ball-joint distances, as
:meth:`p3dof.model.kinematics.Platform.forward` does, but for any triangle of ball joints and for N
poses at once). ``p3dof calibrate`` fits it to measured poses (:mod:`p3dof.calibration`); the
symmetric fast paths are untouched.

Frames and signs are those of ``docs/conventions.md``: leg n lies in the vertical plane through O at
the motor's azimuth phi_n; its crank (length l1_n, angle theta_n, 0 pointing horizontally at O,
positive raising it) turns about an axis A_n at radius R_n; the rod l2_n ends in the ball joint C_n,
which sits in the plate frame P at radius r_n and azimuth psi_n. The plate pose is the rigid motion
carrying the C_n from P to the world (exact, since the rods keep their mutual distances); roll and
pitch are its Z-Y-X Euler angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import GeometryError
from p3dof.model.geometry import PlatformGeometry

__all__ = ["LEG_PARAMETERS", "LegGeometry", "LegPlatform", "LegPoses"]

LEG_PARAMETERS = ("R", "r", "l1", "l2", "motor_azimuth", "joint_azimuth")
"""The per-leg quantities of :class:`LegGeometry`, in order (lengths [m], azimuths [rad])."""

Triple = tuple[float, float, float]


def _triple(name: str, v: Any) -> Triple:
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise GeometryError(name, v, "must be three numbers, one per leg") from None
    if len(t) != 3 or not all(math.isfinite(x) for x in t):
        raise GeometryError(name, v, "must be three finite numbers, one per leg")
    return (t[0], t[1], t[2])


@dataclass(frozen=True)
class LegGeometry:
    """Geometry of a 3-DOF 2-link platform with one value per leg (SI units).

    Attributes:
        R: Distance from O to each motor axis A_n [m], (3,).
        r: Distance from the plate frame's origin to each ball joint C_n [m], (3,).
        l1: Crank lengths A_nB_n [m], (3,).
        l2: Rod lengths B_nC_n [m], (3,).
        motor_azimuth: Azimuth of A_n (and of leg n's plane) around z, from x [rad], (3,).
        joint_azimuth: Azimuth of C_n in the plate frame P, from its x axis [rad], (3,).
        motor_limit: Symmetric crank angle limit [rad].
        home_height: The design's home height h0 [m]: heave is the plate origin's height minus it
            (so a built rig's heave is measured from the same datum as the design's).

    Raises:
        GeometryError: A value is non-finite, a length non-positive or over 100 m.
    """

    R: Triple
    r: Triple
    l1: Triple
    l2: Triple
    motor_azimuth: Triple
    joint_azimuth: Triple
    motor_limit: float
    home_height: float

    def __post_init__(self) -> None:
        for name in LEG_PARAMETERS:
            t = _triple(name, getattr(self, name))
            if name in ("R", "r", "l1", "l2") and not all(0.0 < x <= 100.0 for x in t):
                raise GeometryError(name, t, "lengths must be positive and at most 100 m (metres)")
            object.__setattr__(self, name, t)
        for name in ("motor_limit", "home_height"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v <= 0.0:
                raise GeometryError(name, v, "must be a positive finite number")
            object.__setattr__(self, name, v)

    @classmethod
    def from_design(cls, g: PlatformGeometry) -> LegGeometry:
        """The symmetric design, leg by leg (every leg alike, at its design azimuth)."""
        a = (g.azimuths[0], g.azimuths[1], g.azimuths[2])
        return cls(
            R=(g.R,) * 3,
            r=(g.r,) * 3,
            l1=(g.l1,) * 3,
            l2=(g.l2,) * 3,
            motor_azimuth=a,
            joint_azimuth=a,
            motor_limit=g.motor_limit,
            home_height=g.home_height,
        )

    def as_array(self) -> np.ndarray:
        """The per-leg values as a (6, 3) array, rows in :data:`LEG_PARAMETERS` order."""
        return np.array([getattr(self, n) for n in LEG_PARAMETERS], dtype=float)

    def with_array(self, a: ArrayLike) -> LegGeometry:
        """A copy with the per-leg values from a (6, 3) array (:meth:`as_array`'s layout)."""
        m = np.asarray(a, float).reshape(6, 3)
        t = {n: (float(m[i, 0]), float(m[i, 1]), float(m[i, 2])) for i, n in enumerate(LEG_PARAMETERS)}
        return replace(self, **t)  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, Any]:
        """Parameters as a plain dict (SI units)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class LegPoses:
    """Forward kinematics of N poses (:meth:`LegPlatform.forward_batch`).

    Attributes:
        roll, pitch: Plate attitude [rad], (N,).
        heave: Plate origin height minus the design home height [m], (N,).
        position: Plate origin in the world [m], (N, 3).
        rotation: Plate orientation, (N, 3, 3).
        knee_angles: theta_n2 [rad], (N, 3).
        ok: The pose assembled (Newton converged, plate right way up), (N,) bool; the other fields
            are NaN where it did not.
    """

    roll: np.ndarray
    pitch: np.ndarray
    heave: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    knee_angles: np.ndarray
    ok: np.ndarray


_PAIRS = ((0, 1), (0, 2), (2, 1))


class LegPlatform:
    """Forward kinematics of a rig with per-leg geometry (:class:`LegGeometry`), batched.

    Args:
        geometry: Per-leg geometry; a :class:`PlatformGeometry` is taken leg by leg.
    """

    def __init__(self, geometry: LegGeometry | PlatformGeometry) -> None:
        if isinstance(geometry, PlatformGeometry):
            geometry = LegGeometry.from_design(geometry)
        self.geometry = g = geometry
        phi = np.asarray(g.motor_azimuth)
        psi = np.asarray(g.joint_azimuth)
        self._R = np.asarray(g.R)
        self._l1 = np.asarray(g.l1)
        self._l2 = np.asarray(g.l2)
        self._cos_ij = np.array([math.cos(phi[i] - phi[j]) for i, j in _PAIRS])
        self._c = np.stack([np.asarray(g.r) * np.cos(psi), np.asarray(g.r) * np.sin(psi), np.zeros(3)], axis=1)
        self._d = np.array([float(np.linalg.norm(self._c[i] - self._c[j])) for i, j in _PAIRS])
        self._u = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=1)
        # the home knee of each leg for a plate at the design's home height (a warm start)
        gap = self._R - self._l1 - np.asarray(g.r)
        self._k0 = np.arctan2(np.sqrt(np.maximum(self._l2**2 - gap**2, 1e-12)), gap)

    def _residual(self, th: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, ...]:
        """Distance residuals (N, 3) [m] and the leg coordinates: radial rho, height z, angle e."""
        e = th + k
        rho = self._R - self._l1 * np.cos(th) - self._l2 * np.cos(e)
        z = self._l1 * np.sin(th) + self._l2 * np.sin(e)
        f = np.empty_like(th)
        for row, (i, j) in enumerate(_PAIRS):
            dist2 = rho[:, i] ** 2 + rho[:, j] ** 2 - 2.0 * rho[:, i] * rho[:, j] * self._cos_ij[row]
            dist2 = dist2 + (z[:, i] - z[:, j]) ** 2
            f[:, row] = (dist2 - self._d[row] ** 2) / (2.0 * self._d[row])
        return f, rho, z, e

    def forward_batch(
        self, crank_angles: ArrayLike, knees: ArrayLike | None = None, *, tol: float = 1e-12, max_iterations: int = 40
    ) -> LegPoses:
        """Plate poses for N sets of crank angles theta_n1 [rad], (N, 3) (or (3,)).

        Newton's method on the three ball-joint distances, from the home knee angles, with a
        step-halving line search per pose. Poses where it does not converge (a rod that cannot
        reach), or that assemble upside down or with a knee outside (0, pi) (the other branch), are
        flagged in ``ok`` (and NaN) rather than raised: callers check. ``knees`` (N, 3) [rad]
        warm-starts Newton (the knee angles of a nearby solution: a fit's previous evaluation).
        """
        th = np.atleast_2d(np.asarray(crank_angles, float))
        if th.ndim != 2 or th.shape[1] != 3:
            raise ValueError(f"crank angles must be (N, 3), got shape {th.shape}")
        n = th.shape[0]
        k = np.broadcast_to(self._k0 if knees is None else np.asarray(knees, float), (n, 3)).copy()
        with np.errstate(invalid="ignore", over="ignore"):
            f, rho, z, e = self._residual(th, k)
            err = np.max(np.abs(f), axis=1)
            dead = ~np.isfinite(err)  # poses given up on: no descent, or a singular Jacobian
            for _ in range(max_iterations):
                todo = (err > tol) & ~dead
                if not todo.any():
                    break
                J = np.zeros((n, 3, 3))
                drho = self._l2 * np.sin(e)
                dz = self._l2 * np.cos(e)
                for row, (i, j) in enumerate(_PAIRS):
                    c, d = self._cos_ij[row], self._d[row]
                    J[:, row, i] = ((rho[:, i] - rho[:, j] * c) * drho[:, i] + (z[:, i] - z[:, j]) * dz[:, i]) / d
                    J[:, row, j] = ((rho[:, j] - rho[:, i] * c) * drho[:, j] - (z[:, i] - z[:, j]) * dz[:, j]) / d
                J[~todo] = np.eye(3)
                bad = ~np.isfinite(J).all(axis=(1, 2))
                J[bad] = np.eye(3)
                bad |= np.abs(np.linalg.det(J)) < 1e-14  # singular: no unique assembly
                J[bad] = np.eye(3)
                dead |= bad & todo
                todo &= ~bad
                step = np.linalg.solve(J, -np.where(todo[:, None], f, 0.0)[:, :, None])[:, :, 0]
                step[~todo] = 0.0
                a = np.ones(n)
                worse = np.zeros(n, bool)
                for _ls in range(12):  # halve the step where the residual does not go down
                    kn = k + a[:, None] * step
                    fn, rn, zn, en = self._residual(th, kn)
                    en_err = np.max(np.abs(fn), axis=1)
                    worse = todo & ~(en_err < err)
                    if not worse.any():
                        break
                    a = np.where(worse, 0.5 * a, a)
                dead |= worse  # no descent along Newton's direction: a rod that cannot reach
                keep = ~todo | worse
                kn[keep], fn[keep], rn[keep], zn[keep], en[keep], en_err[keep] = (
                    k[keep],
                    f[keep],
                    rho[keep],
                    z[keep],
                    e[keep],
                    err[keep],
                )
                k, f, rho, z, e, err = kn, fn, rn, zn, en, en_err
            err = np.where(dead, np.inf, err)
        ok = err <= max(tol * 100, 1e-10)
        C = rho[:, :, None] * self._u[None, :, :]
        C[:, :, 2] = z
        Rm, p = _kabsch(self._c, C)
        roll = np.arctan2(Rm[:, 2, 1], Rm[:, 2, 2])
        pitch = np.arcsin(np.clip(-Rm[:, 2, 0], -1.0, 1.0))
        knee = np.mod(k + np.pi, 2 * np.pi) - np.pi
        ok &= (Rm[:, 2, 2] > 0.0) & ((knee > 0.0) & (knee < np.pi)).all(axis=1) & np.isfinite(th).all(axis=1)
        nan = ~ok
        roll[nan] = pitch[nan] = np.nan
        p[nan] = np.nan
        return LegPoses(roll, pitch, p[:, 2] - self.geometry.home_height, p, Rm, knee, ok)


def _kabsch(c: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotations (N, 3, 3) and translations (N, 3) carrying the plate points c (3, 3) onto
    C (N, 3, 3) (Kabsch's SVD solution; exact when the distances agree)."""
    cb = c.mean(axis=0)
    Cb = C.mean(axis=1)
    H = np.einsum("ki,nkj->nij", c - cb, C - Cb[:, None, :])
    H = np.where(np.isfinite(H), H, 0.0)
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, 1, 2)
    d = np.sign(np.linalg.det(V @ np.swapaxes(U, 1, 2)))
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    Rm = V @ D @ np.swapaxes(U, 1, 2)
    p = Cb - np.einsum("nij,j->ni", Rm, cb)
    return Rm, p
