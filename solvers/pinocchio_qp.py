"""``pinocchio-qp``: QP differential IK on the Pinocchio model, in the three motor coordinates.

The loop closures tie the six passive joints to the three motors: at a closed configuration,
``J_c,p dq_p + J_c,m dq_m = -r`` gives ``dq_p = S dq_m + d0`` with ``S = -J_c,p^+ J_c,m`` and
``d0 = -J_c,p^+ r`` (the closure-reduced Jacobian, the one :func:`solvers.task.reduced_task_jacobian`
checks against the closed form). Per step, over the motor displacement ``dm`` only::

    min  || J_r dm + e_r ||^2_W + damping (||dm||^2 + ||S dm||^2)
    s.t. lo <= dm <= hi                              (+-45 deg and max_rate * dt)
         lo_p - d0 <= S dm <= hi_p - d0              (passive joints within their URDF limits)

with ``J_r = J_t,m + J_t,p S`` and ``e_r = e + J_t,p d0``. The loop closures are eliminated, not
dropped: the passive joints follow ``dm`` through S to first order and the safety layer closes the
loops exactly (Gauss-Newton) and checks the passive joints, as for every backend.

When the unconstrained optimum (a 3x3 solve) satisfies every bound it is the QP's optimum, exactly,
and is taken as it is (``last_qp_iterations`` is then 0). Otherwise OSQP solves the QP: set up once
(3 variables, 9 constraints, dense fixed pattern), each step only calls ``update(Px=..., q=..., Ax=...,
l=..., u=...)`` and solves warm-started (qpsolvers would re-run OSQP's setup on every call).

The loop projection of the safety layer is warm-started from the linear prediction and reuses this
step's closure Jacobian (a chord Newton iteration on residuals only), falling back to
the full Gauss-Newton of the referee if that does not converge.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from p3dof.exceptions import InvalidOptionError, QPError
from p3dof.model.values import Target

from .base import Solver
from .task import PinocchioTask, clip_task_error

_SNAP = 1e-7
"""A motor within this of its box [rad] is on it (ADMM's accuracy is ~eps, not 0)."""


class PinocchioQPSolver(Solver):
    name = "pinocchio-qp"
    OPTIONS = {"damping": 1e-10, "weights": (1.0, 1.0, 1.0), "eps": 1e-9, "max_qp_iter": 4000}

    @classmethod
    def _check_backend_options(cls, options: dict[str, Any]) -> None:
        cls._require_number(options, "damping")
        cls._require_number(options, "eps", strict=True)
        it = options["max_qp_iter"]
        if isinstance(it, bool) or not isinstance(it, int) or not 1 <= it <= 10**7:
            raise InvalidOptionError(
                cls.name, "max_qp_iter", sorted(cls.OPTIONS), f"must be an integer >= 1, got {it!r} for"
            )
        w = options["weights"]
        try:
            ws = [float(x) for x in w]
        except (TypeError, ValueError, OverflowError):
            ws = []
        if isinstance(w, (str, bytes)) or len(ws) != 3 or not all(math.isfinite(x) and x > 0 for x in ws):
            raise InvalidOptionError(
                cls.name, "weights", sorted(cls.OPTIONS), f"must be 3 positive numbers, got {w!r} for"
            )

    def _setup(self) -> None:
        import osqp
        import scipy.sparse as sp

        pm = self._referee
        self.task = PinocchioTask(pm)
        self.last_qp_iterations = 0
        self.nv = pm.model.nv
        self._m_idx = np.asarray(pm.motor_idx)
        self._p_idx = np.asarray(pm.passive_idx)
        npass = len(self._p_idx)
        self._nc = 3 + npass
        # Fixed dense patterns: upper triangle of the 3x3 P; A = [I3; S (npass x 3)].
        iu = np.triu_indices(3)
        self._P_rows, self._P_cols = iu
        P = sp.csc_matrix((np.ones(len(iu[0])), iu), shape=(3, 3))
        self._P_perm = _csc_order(P, iu[0], iu[1])
        rows = np.r_[np.arange(3), 3 + np.repeat(np.arange(npass), 3)]
        cols = np.r_[np.arange(3), np.tile(np.arange(3), npass)]
        A = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(self._nc, 3))
        self._A_rows, self._A_cols = rows, cols
        self._A_perm = _csc_order(A, rows, cols)
        self._A = np.zeros((self._nc, 3))
        self._A[:3] = np.eye(3)
        self._pos_lo = pm.model.lowerPositionLimit.copy()
        self._pos_hi = pm.model.upperPositionLimit.copy()
        self._w = np.asarray(self.options["weights"], float)
        self._interior: np.ndarray | None = None  # last optimum found without OSQP
        self._chord: np.ndarray | None = None  # this step's passive pseudo-inverse, for the projection
        self.qp = osqp.OSQP()
        eps = float(self.options["eps"])
        self.qp.setup(
            P,
            np.zeros(3),
            A,
            -np.ones(self._nc),
            np.ones(self._nc),
            verbose=False,
            eps_abs=eps,
            eps_rel=eps,
            polishing=False,  # OSQP 1.x prints "polishing not needed" even when not verbose
            warm_starting=True,
            max_iter=int(self.options["max_qp_iter"]),
            check_termination=5,  # 3 variables: checking every 5 iterations, not 25, halves the iterations
        )

    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        q = self._q
        e, Jt, r, Jc = self.task.evaluate(q, target)
        e = clip_task_error(e)  # a target far out of reach gives bounded, finite QP data
        mi, pi = self._m_idx, self._p_idx
        Jcp = Jc[:, pi]
        # passive pseudo-inverse through the normal equations (6x6, full rank away from singularity)
        pinv = np.linalg.solve(Jcp.T @ Jcp, Jcp.T)
        S = -pinv @ Jc[:, mi]
        d0 = -pinv @ r
        Jtp = Jt[:, pi]
        Jr = Jt[:, mi] + Jtp @ S
        er = e + Jtp @ d0
        WJ = Jr.T * self._w
        lam = float(self.options["damping"])
        H = WJ @ Jr + lam * (np.eye(3) + S.T @ S)
        c = WJ @ er
        A = self._A
        A[3:] = S
        lp = np.maximum(self._pos_lo[pi] - q[pi], -1.0) - d0  # passive joints: URDF limits, 1 rad trust region
        up = np.minimum(self._pos_hi[pi] - q[pi], 1.0) - d0
        if not (np.isfinite(H).all() and np.isfinite(c).all() and np.isfinite(S).all() and np.isfinite(d0).all()):
            raise QPError(
                "osqp", "non-finite QP data (the state or the target is not finite, or the legs are singular)"
            )
        lb, ub = np.concatenate((lo, lp)), np.concatenate((hi, up))
        # The unconstrained optimum, exactly (3x3): when it satisfies every bound it is the QP's
        # optimum (KKT with no active constraint) and OSQP is not needed; otherwise OSQP solves it.
        dm = np.linalg.solve(H, -c)
        Adm = A @ dm
        if np.all((Adm >= lb) & (Adm <= ub)):
            self.last_qp_iterations = 0
            self._interior = dm
        else:
            self.qp.update(
                Px=H[self._P_rows, self._P_cols][self._P_perm],
                Ax=A[self._A_rows, self._A_cols][self._A_perm],
                q=c,
                l=lb,
                u=ub,
            )
            if self._interior is not None:  # the last step did not use OSQP: start from its optimum
                self.qp.warm_start(x=self._interior, y=np.zeros(self._nc))
                self._interior = None
            res = self.qp.solve(raise_error=False)
            if res.info.status_val not in (1, 2) or not np.isfinite(res.x).all():  # solved, solved inaccurate
                self._cold_start()  # a failed solve must not poison the next warm start
                raise QPError("osqp", str(res.info.status))
            self.last_qp_iterations = res.info.iter
            # ADMM stops within eps of an active bound; put such motors on it (the active set, as
            # OSQP's polishing would), so a rate- or position-limited step is exactly at its limit.
            dm = np.array(res.x)
            dm = np.where(dm >= hi - _SNAP, hi, np.where(dm <= lo + _SNAP, lo, dm))
        out = q.copy()
        out[mi] += dm
        out[pi] += S @ dm + d0
        self._chord = pinv
        return out, 1

    def _project(self, q: np.ndarray) -> np.ndarray:
        """Close the loops for q's motors: chord Newton with this step's closure Jacobian (residual
        evaluations only) when q's motors are the ones the QP proposed or were clamped from them;
        the referee's Gauss-Newton otherwise or if that stalls."""
        chord = self._chord
        self._chord = None
        if chord is not None:
            pm = self._referee
            pinv = chord
            out = np.array(q, float)
            pi = self._p_idx
            for _ in range(6):
                r = pm.closure_residual(out, world=False)
                err = float(np.max(np.abs(r)))
                if err <= 1e-13:
                    return out
                if not np.isfinite(err) or err > 1e-3:
                    break
                out[pi] -= pinv @ r
        return self._referee.close_loops(q)

    def _on_reset(self) -> None:
        self._chord = None

    def _cold_start(self) -> None:
        self._interior = None
        self.qp.warm_start(x=np.zeros(3), y=np.zeros(self._nc))


def _csc_order(M: Any, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Permutation taking entries listed as (rows, cols) to the CSC data order of M."""
    M = M.tocsc()
    key = {}
    for j in range(M.shape[1]):
        for k in range(M.indptr[j], M.indptr[j + 1]):
            key[(M.indices[k], j)] = k
    order = np.array([key[(int(i), int(j))] for i, j in zip(rows, cols)])
    perm = np.empty_like(order)
    perm[order] = np.arange(len(order))
    return perm
