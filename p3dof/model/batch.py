"""The closed form over N poses at once (numpy): :meth:`p3dof.model.kinematics.Platform.inverse_batch`
and :meth:`~p3dof.model.kinematics.Platform.reachable` run here.

The same two steps as the one-pose closed form of :mod:`p3dof.model.kinematics` (the parasitic
motion from the leg-plane conditions, then a planar two-link problem per leg), home branch only,
with the arrays legs-major (3, N): broadcasting along the long axis is several times faster than
along a length-3 one. No exception per pose: unreachable poses are marked, with a reason.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from p3dof.exceptions import InvalidInputError
from p3dof.model.forward import wrap_angles as _wrap
from p3dof.model.geometry import PlatformGeometry
from p3dof.model.values import BatchIKSolution

__all__ = ["LIMIT_TOLERANCE", "BatchClosedForm"]

LIMIT_TOLERANCE = 1e-9
"""Motor angles within this much beyond the limit [rad] count as at the limit (rounding)."""


class BatchClosedForm:
    """The vectorised closed form of one (symmetric) geometry, its constants computed once.

    Args:
        geometry: The platform geometry.
    """

    def __init__(self, geometry: PlatformGeometry) -> None:
        self.geometry = geometry
        a = np.asarray(geometry.azimuths)
        c = geometry.plate_points()  # C_n in P
        # Columns (3, 1) for the legs-major arrays.
        self._cx, self._cy = c[:, :1].copy(), c[:, 1:2].copy()
        self._ux, self._uy = np.cos(a)[:, None], np.sin(a)[:, None]
        self.home_height = geometry.home_height

    def plate(self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike) -> tuple[np.ndarray, ...]:
        """Step 1 of the closed form, vectorised: parasitic x, y, yaw (N,) and the C_n components,
        legs-major (3, N) (broadcasting along the long axis is several times faster than along a
        length-3 one)."""
        try:
            heave, roll, pitch = np.broadcast_arrays(
                *(np.atleast_1d(np.asarray(v, dtype=float)) for v in (heave, roll, pitch))
            )
        except ValueError as e:  # lengths that do not broadcast, or values that are not numbers
            raise InvalidInputError("heave, roll, pitch", "...", f"cannot be read as N poses ({e})") from None
        if heave.ndim != 1:
            raise InvalidInputError("heave, roll, pitch", heave.shape, "must be scalars or 1-D arrays of poses")
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        cx, cy, ux, uy = self._cx, self._cy, self._ux, self._uy  # (3, 1)
        # q_n = Ry(pitch) Rx(roll) c_n, each (3 legs, N)
        srsp, srcp = sr * sp, sr * cp
        qx = cx * cp + cy * srsp
        qy = cy * cr
        qz = cy * srcp - cx * sp
        alpha = (ux * qx + uy * qy).sum(axis=0)  # radial parts
        beta = (ux * qy - uy * qx).sum(axis=0)  # tangential parts
        yaw = np.arctan2(-beta, alpha)
        cyw, syw = np.cos(yaw), np.sin(yaw)
        Qx = cyw * qx - syw * qy
        Qy = syw * qx + cyw * qy
        t = ux * Qy - uy * Qx  # v_n . Q_n with v_n = (-uy, ux)
        x = (2.0 / 3.0) * (uy * t).sum(axis=0)
        y = -(2.0 / 3.0) * (ux * t).sum(axis=0)
        z = heave + self.home_height
        return x, y, z, yaw, x + Qx, y + Qy, z + qz

    def legs(self, Cx: np.ndarray, Cy: np.ndarray, Cz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step 2, vectorised over legs-major (3, N) C_n components: reach ratio, home-branch motor
        angles (unwrapped) and the inward distances from A_n, each (3, N)."""
        g = self.geometry
        din = g.R - (self._ux * Cx + self._uy * Cy)
        D = np.hypot(din, Cz)
        ratio = (D * D + g.l1**2 - g.l2**2) / (2.0 * g.l1 * D)
        t1 = np.arctan2(Cz, din) - np.arccos(np.clip(ratio, -1.0, 1.0))
        return ratio, t1, din

    def reachable(self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike) -> np.ndarray:
        """Vectorised reachability only (home branch, motor limits), (N,) bool.

        A lean form of :meth:`inverse` for searches (the soft workspace limit): the same
        closed form, without knee angles, poses or reasons.
        """
        with np.errstate(invalid="ignore", over="ignore"):
            _, _, _, _, Cx, Cy, Cz = self.plate(heave, roll, pitch)
            ratio, t1, _ = self.legs(Cx, Cy, Cz)
            ok = (np.abs(ratio) <= 1.0) & (np.abs(_wrap(t1)) <= self.geometry.motor_limit + LIMIT_TOLERANCE)
        return np.asarray(ok[0] & ok[1] & ok[2])

    def inverse(self, heave: ArrayLike, roll: ArrayLike, pitch: ArrayLike, *, knees: bool = True) -> BatchIKSolution:
        """Vectorised closed-form IK over N poses (home branch), no exception per pose.

        Args:
            heave: (N,) [m]; roll, pitch: (N,) [rad] (scalars broadcast).
            knees: Also compute the knee angles (about 30 % of the time); False leaves
                ``knee_angles`` None, for sweeps that need motor angles and reachability only.

        Returns:
            A :class:`BatchIKSolution`; non-finite inputs are marked unreachable with reason
            ``"nonfinite"``.
        """
        g = self.geometry
        lim = g.motor_limit
        with np.errstate(invalid="ignore", over="ignore"):
            # Only the home branch is returned, so only it is computed.
            x, y, z, yaw, Cx, Cy, Cz = self.plate(heave, roll, pitch)
            ratio, a1, din = self.legs(Cx, Cy, Cz)
            t2 = _wrap(np.arctan2(Cz - g.l1 * np.sin(a1), din - g.l1 * np.cos(a1)) - a1) if knees else None
            t1 = _wrap(a1)
            rod_bad = ~(np.abs(ratio) <= 1.0)
            lim_bad = ~rod_bad & ~(np.abs(t1) <= lim + LIMIT_TOLERANCE)
        N = t1.shape[1]
        rod_any = rod_bad[0] | rod_bad[1] | rod_bad[2]
        lim_any = lim_bad[0] | lim_bad[1] | lim_bad[2]
        nonfinite = ~(np.isfinite(x) & np.isfinite(z))  # a non-finite input reaches x (angles) or z (heave)
        notok = rod_any | lim_any | nonfinite
        reason = np.full(N, "", dtype="<U11")
        leg = np.zeros(N, dtype=int)
        np.clip(t1, -lim, lim, out=t1)
        if notok.any():
            # Report the first failing leg; rod failures take precedence over limit failures.
            for bad, anyb, name in ((lim_bad, lim_any, "motor_limit"), (rod_bad, rod_any, "rod")):
                reason[anyb] = name
                np.copyto(leg, np.where(bad[0], 1, np.where(bad[1], 2, 3)), where=anyb)
            reason[nonfinite] = "nonfinite"
            leg[nonfinite] = 0
            for arr in (t1, t2, x, y, z, yaw):
                if arr is not None:
                    np.copyto(arr, np.nan, where=notok)
        return BatchIKSolution(
            motor_angles=np.ascontiguousarray(t1.T),
            knee_angles=None if t2 is None else np.ascontiguousarray(t2.T),
            x=x,
            y=y,
            z=z,
            yaw=yaw,
            reachable=~notok,
            reason=reason,
            leg=leg,
        )
