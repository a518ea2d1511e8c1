"""Model-predictive motion cueing (``algorithm = "mpc"`` in the profile's top level).

Each control tick a linear MPC plans the platform's heave, roll and pitch over a short horizon (the
profile's ``[mpc]`` ``horizon_steps`` x ``step_s``, 12 x 0.08 s by default) so that the driver's
*perceived* specific force on the seat matches the car's, using the workspace as a constraint
instead of conservative filters:

* model, per channel: the seat's specific force is ``-g pitch`` (longitudinal), ``+g roll``
  (lateral; tilt coordination) and the heave acceleration (vertical); the error to the car's passes
  through the otolith model of :mod:`p3dof.cueing.perception` (Telban & Cardullo) and is weighted by
  ``weight_force``; the roll / pitch rate error to the car's rates is weighted directly by
  ``weight_rate`` (the canals' gain is 0.98-1.0 over a 1 s horizon above 0.2 rad/s); ``weight_return``
  pulls the platform home (the washout), ``weight_effort`` keeps the inputs (angle rates, heave
  acceleration) small. The car's signals are held constant over the horizon.
* constraints, refreshed every tick: the motor angles, linearised at the current target through the
  closed-form motor Jacobian, within ``1 - margin`` of the motor limit at every horizon step; the roll
  and pitch rates within ``rate_limit_deg_s`` and the heave acceleration within ``heave_accel_mps2``.
* solver: OSQP, set up once (the sparsity pattern is fixed), then ``update()`` of the linear term,
  the constraint matrix and bounds, warm-started from the previous solution.
* fallback: the classical washout runs alongside; when a solve fails (not solved, or a non-finite
  result) its target is used for that tick and the MPC restarts from it. The pipeline's soft limit
  still applies to whatever comes out.

:attr:`MpcCueing.stats` counts solves, fallbacks and solve times (``p3dof demo`` prints them).
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np

from p3dof.cueing.perception import OTOLITH
from p3dof.cueing.profile import Profile
from p3dof.cueing.washout import MotionCueing
from p3dof.exceptions import InvalidInputError, P3dofError
from p3dof.model.kinematics import Platform
from p3dof.model.values import STANDARD_GRAVITY, Target
from p3dof.telemetry.sample import TelemetrySample

__all__ = ["MpcCueing"]


def _otolith_ss() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = OTOLITH
    a2, a1 = p["tau_L"] * p["tau_S"], p["tau_L"] + p["tau_S"]
    A = np.array([[0.0, 1.0], [-1.0 / a2, -a1 / a2]])
    B = np.array([0.0, 1.0])
    C = np.array([p["K"] / a2, p["K"] * p["tau_a"] / a2])
    return A, B, C


def _discretise(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold of x' = A x + B u (B may have several columns) over ``h``."""
    from scipy.linalg import expm

    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


class _Channel:
    """One channel's discrete model: state x, input u, disturbance d (the car's signal)."""

    def __init__(self, A: np.ndarray, B: np.ndarray, h: float, dt: float) -> None:
        self.A, self.B = A, B  # B: columns (u, d)
        self.Ad, self.Bd = _discretise(A, B, h)
        self.dt = dt
        self.At, self.Bt = _discretise(A, B, dt)
        self.x = np.zeros(A.shape[0])

    def predict(self, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """X_k = Sx[k] x0 + Su[k] U + Sd[k] d for k = 1..N: (Sx (N,n,n), Su (N,n,N), Sd (N,n))."""
        n = self.A.shape[0]
        Sx = np.zeros((N, n, n))
        Su = np.zeros((N, n, N))
        Sd = np.zeros((N, n))
        P = np.eye(n)
        for k in range(N):
            P = self.Ad @ P
            Sx[k] = P
        bu, bd = self.Bd[:, 0], self.Bd[:, 1]
        for k in range(N):
            for j in range(k + 1):
                Su[k, :, j] = np.linalg.matrix_power(self.Ad, k - j) @ bu
            Sd[k] = sum(np.linalg.matrix_power(self.Ad, k - j) @ bd for j in range(k + 1))
        return Sx, Su, Sd

    def advance(self, u: float, d: float, dt: float) -> None:
        if abs(dt - self.dt) > 1e-12:
            self.dt = dt
            self.At, self.Bt = _discretise(self.A, self.B, dt)
        self.x = self.At @ self.x + self.Bt @ np.array([u, d])


class MpcCueing:
    """Linear MPC on the perceived-motion model with the workspace as a constraint.

    Args:
        profile: The profile (its ``[mpc]`` settings; the classical sections drive the fallback).
        platform: For the motor Jacobian and the motor limit.
        dt: The control step the cueing is called with [s] (re-discretised if it changes).
    """

    def __init__(self, profile: Profile, platform: Platform, dt: float = 0.01) -> None:
        import osqp
        from scipy import sparse

        self.profile = profile
        self.platform = platform
        self.settings = m = profile.mpc
        self.fallback = MotionCueing(profile)
        self.live = (1.0, 1.0, 1.0, 1.0)
        self.last: dict[str, float] = {}
        self.N = N = int(m.horizon_steps)
        h = m.step_s
        Ao, Bo, Co = _otolith_ss()

        # tilt channels: x = [angle, oto1, oto2], inputs (u = angle rate, d = car specific force)
        # e = sign*G*angle - d drives the otolith: x_oto' = Ao x_oto + Bo e
        def tilt(sign: float) -> _Channel:
            A = np.zeros((3, 3))
            A[1:, 1:] = Ao
            A[1:, 0] = Bo * sign * STANDARD_GRAVITY
            B = np.zeros((3, 2))
            B[0, 0] = 1.0
            B[1:, 1] = -Bo
            return _Channel(A, B, h, dt)

        # heave: x = [z, z', oto1, oto2], u = z'' (seat vertical acceleration), d = car vertical accel
        A = np.zeros((4, 4))
        A[0, 1] = 1.0
        A[2:, 2:] = Ao
        B = np.zeros((4, 2))
        B[1, 0] = 1.0
        B[2:, 0] = Bo
        B[2:, 1] = -Bo
        self.ch = {"heave": _Channel(A, B, h, dt), "roll": tilt(+1.0), "pitch": tilt(-1.0)}
        self.Co = Co
        self.pred = {k: c.predict(N) for k, c in self.ch.items()}
        # cost 1/2 U'HU + q'U: assembled per channel (block diagonal), constant in time
        self._H = np.zeros((3 * N, 3 * N))
        self._lin: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        for i, name in enumerate(("heave", "roll", "pitch")):
            Sx, Su, Sd = self.pred[name]
            oto = slice(2, 4) if name == "heave" else slice(1, 3)
            Y = np.einsum("j,kjn->kn", Co, Su[:, oto, :])  # perceived error rows (N, N)
            Yx = np.einsum("j,kjn->kn", Co, Sx[:, oto, :])
            Yd = np.einsum("j,kj->k", Co, Sd[:, oto])
            pos = Su[:, 0, :]  # angle / z rows (N, N)
            H = m.weight_force * Y.T @ Y + m.weight_return * pos.T @ pos + m.weight_effort * np.eye(N)
            if name == "heave":
                vel = Su[:, 1, :]
                H += m.weight_return * vel.T @ vel
            else:
                H += m.weight_rate * np.eye(N)
            self._H[i * N : (i + 1) * N, i * N : (i + 1) * N] = H
            self._lin[name] = (Y, Yx, Yd, pos, Sx[:, 0, :])
        self._pos_blocks = [self._lin[n][3] for n in ("heave", "roll", "pitch")]
        P = sparse.csc_matrix(np.triu(self._H))
        # constraints: input bounds (3N rows), motor angles at each step (3N rows, dense in U)
        self._A_dense = np.zeros((6 * N, 3 * N))
        self._A_dense[: 3 * N, : 3 * N] = np.eye(3 * N)
        self._A_dense[3 * N :, :] = 1.0  # the pattern: every motor row depends on every input
        A0 = sparse.csc_matrix(self._A_dense)
        coo = A0.tocoo()  # a CSC matrix's COO lists its entries in CSC data order
        self._A_rows, self._A_cols = coo.row.copy(), coo.col.copy()
        self._A_dense[3 * N :, :] = 0.0
        self.solver = osqp.OSQP()
        lo, up = -np.ones(6 * N), np.ones(6 * N)
        self.solver.setup(
            P,
            np.zeros(3 * N),
            A0,
            lo,
            up,
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=400,
        )
        self._x_warm: np.ndarray | None = None
        # solve times of the last ~17 min at 100 Hz: bounded, a live run can last for hours
        self.stats: dict[str, Any] = {"solves": 0, "fallbacks": 0, "solve_ms": deque(maxlen=100_000)}

    # ------------------------------------------------------------------ helpers
    def reset(self) -> None:
        for c in self.ch.values():
            c.x[:] = 0.0
        self.fallback.reset()
        self._x_warm = None

    def _target(self) -> Target:
        return Target(float(self.ch["heave"].x[0]), float(self.ch["roll"].x[0]), float(self.ch["pitch"].x[0]))

    def _solve(self, d: dict[str, float], d_rate: dict[str, float]) -> np.ndarray | None:
        """The first inputs (heave accel, roll rate, pitch rate), or None if the QP failed."""
        m, N = self.settings, self.N
        q = np.zeros(3 * N)
        angle_now = []
        for i, name in enumerate(("heave", "roll", "pitch")):
            Y, Yx, Yd, pos, posx = self._lin[name]
            x0 = self.ch[name].x
            free_y = Yx @ x0 + Yd * d[name]  # perceived error with U = 0
            free_pos = posx @ x0
            qi = m.weight_force * Y.T @ free_y + m.weight_return * pos.T @ free_pos
            if name == "heave":
                Sx, Su, _Sd = self.pred[name]
                qi += m.weight_return * Su[:, 1, :].T @ (Sx[:, 1, :] @ x0)
            else:
                qi -= m.weight_rate * d_rate[name] * np.ones(N)
            q[i * N : (i + 1) * N] = qi
            angle_now.append(free_pos)
        tgt = self._target()
        try:
            J = self.platform.motor_jacobian(tgt)
            m0 = self.platform.inverse(tgt).motor_angles
        except P3dofError:
            return None
        lim = self.platform.geometry.motor_limit * (1.0 - m.margin)
        # motor k-step prediction: m0 + J (q_k - q0); q_k = free_k + pos_i U_i
        A = self._A_dense.copy()
        lo = np.empty(6 * N)
        up = np.empty(6 * N)
        rate = math.radians(m.rate_limit_deg_s)
        lo[:N], up[:N] = -m.heave_accel_mps2, m.heave_accel_mps2
        lo[N : 3 * N], up[N : 3 * N] = -rate, rate
        q0 = tgt.as_array()
        free = np.stack(angle_now, axis=1)  # (N, 3)
        P = self._pos_blocks
        for j in range(3):  # motor j rows: J[j] applied to the predicted (heave, roll, pitch)
            rows = slice(3 * N + j * N, 3 * N + (j + 1) * N)
            A[rows] = np.hstack([J[j, 0] * P[0], J[j, 1] * P[1], J[j, 2] * P[2]])
            base = m0[j] + (free - q0) @ J[j]
            lo[rows], up[rows] = -lim - base, lim - base
        if not (np.isfinite(A).all() and np.isfinite(q).all() and np.isfinite(lo).all() and np.isfinite(up).all()):
            return None
        # OSQP keeps the pattern set up once: the new values in its CSC data order
        self.solver.update(q=q, l=lo, u=up, Ax=A[self._A_rows, self._A_cols])
        if self._x_warm is not None:
            self.solver.warm_start(x=self._x_warm)
        res = self.solver.solve(raise_error=False)
        ok = res.info.status_val in (1, 2)  # solved, solved inaccurate
        if not ok or res.x is None or not np.all(np.isfinite(res.x)):
            self._x_warm = None
            return None
        self._x_warm = res.x
        return np.array([res.x[0], res.x[N], res.x[2 * N]])

    # ------------------------------------------------------------------ the cueing interface
    def update(self, s: TelemetrySample, dt: float) -> Target:
        """Advance by ``dt`` [s] with sample ``s``; return the (unlimited) target."""
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidInputError("dt", dt, "must be a positive finite time step [s]")
        classical = self.fallback.update(s, dt)
        gm, gh, gt, _gr = self.live
        ax, ay, az = s.accel
        d = {"heave": gm * gh * az, "roll": gm * gt * ay, "pitch": gm * gt * ax}
        d_rate = {"roll": gm * s.angular_velocity[0], "pitch": gm * s.angular_velocity[1]}
        t0 = time.perf_counter()
        u = self._solve(d, d_rate)
        self.stats["solves"] += 1
        self.stats["solve_ms"].append((time.perf_counter() - t0) * 1e3)
        if u is None:
            self.stats["fallbacks"] += 1
            # restart from the classical target: positions from it, velocities zero
            self.ch["heave"].x[:] = [classical.heave, 0.0, *self.ch["heave"].x[2:]]
            self.ch["roll"].x[0] = classical.roll
            self.ch["pitch"].x[0] = classical.pitch
            self._x_warm = None
            self.last = {"heave": classical.heave, "fallback": 1.0}
            return classical
        for name, ui in zip(("heave", "roll", "pitch"), u):
            self.ch[name].advance(float(ui), d[name], dt)
        out = self._target()
        if self.fallback.effects is not None:  # the [effects] offsets, computed by the washout's layer
            eh, er, ep = self.fallback.last_effects
            out = Target(out.heave + eh, out.roll + er, out.pitch + ep)
        self.last = {"heave": out.heave, "roll_tilt": out.roll, "pitch_tilt": out.pitch, "fallback": 0.0}
        return out

    def timing(self) -> dict[str, float]:
        """Solve time median and p99 [ms], solves and fallbacks."""
        t = np.fromiter(self.stats["solve_ms"], float) if self.stats["solve_ms"] else np.zeros(1)
        return {
            "solves": float(self.stats["solves"]),
            "fallbacks": float(self.stats["fallbacks"]),
            "solve_ms_p50": float(np.percentile(t, 50)),
            "solve_ms_p99": float(np.percentile(t, 99)),
        }
