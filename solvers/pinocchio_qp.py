"""``pinocchio-qp``: QP differential IK on the Pinocchio model, OSQP used directly.

Per step, over the joint displacement dq (all 9 joints)::

    min  || J_task dq + e ||^2_W + damping ||dq||^2
    s.t. J_loop dq = -r                       (loop closures, hard)
         lo <= dq_motor <= hi                 (+-45 deg and max_rate * dt)
         passive joints within their URDF limits

The OSQP problem is set up once with a fixed dense sparsity pattern; each step only calls
``update(Px=..., q=..., Ax=..., l=..., u=...)`` and solves warm-started (qpsolvers would re-run
OSQP's setup on every call, about ten times slower).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from p3dof.description import MOTOR_Q
from p3dof.exceptions import QPError
from p3dof.values import Target

from .base import Solver
from .task import PinocchioTask, clip_task_error


class PinocchioQPSolver(Solver):
    name = "pinocchio-qp"
    OPTIONS = {"damping": 1e-10, "weights": (1.0, 1.0, 1.0), "eps": 1e-9, "max_qp_iter": 4000}

    def _setup(self) -> None:
        import osqp
        import scipy.sparse as sp

        pm = self._referee
        self.task = PinocchioTask(pm)
        self.last_qp_iterations = 0
        nv = pm.model.nv
        self.nv = nv
        self.nc = 3 * len(pm.loops)
        # Fixed patterns: full upper triangle for P, full dense block + identity for A.
        iu = np.triu_indices(nv)
        self._P_rows, self._P_cols = iu[0], iu[1]
        P = sp.csc_matrix((np.ones(len(iu[0])), (iu[0], iu[1])), shape=(nv, nv))
        self._P_perm = _csc_order(P, iu[0], iu[1])
        rows = np.r_[np.repeat(np.arange(self.nc), nv), self.nc + np.arange(nv)]
        cols = np.r_[np.tile(np.arange(nv), self.nc), np.arange(nv)]
        A = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(self.nc + nv, nv))
        self._A_rows, self._A_cols = rows, cols
        self._A_perm = _csc_order(A, rows, cols)
        self._pos_lo = pm.model.lowerPositionLimit.copy()
        self._pos_hi = pm.model.upperPositionLimit.copy()
        self._W = np.diag(np.asarray(self.options["weights"], float))
        self.qp = osqp.OSQP()
        eps = float(self.options["eps"])
        self.qp.setup(
            P,
            np.zeros(nv),
            A,
            -np.ones(self.nc + nv),
            np.ones(self.nc + nv),
            verbose=False,
            eps_abs=eps,
            eps_rel=eps,
            polishing=True,
            warm_starting=True,
            max_iter=int(self.options["max_qp_iter"]),
        )
        self._osqp = osqp

    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        q = self._q
        e, Jt, r, Jc = self.task.evaluate(q, target)
        e = clip_task_error(e)  # a target far out of reach gives bounded, finite QP data
        H = Jt.T @ self._W @ Jt + self.options["damping"] * np.eye(self.nv)
        c = Jt.T @ self._W @ e
        Ad = np.vstack([Jc, np.eye(self.nv)])
        lb = np.maximum(self._pos_lo - q, -1.0)  # passive joints: URDF limits, 1 rad trust region
        ub = np.minimum(self._pos_hi - q, 1.0)
        lb[MOTOR_Q] = lo
        ub[MOTOR_Q] = hi
        data = (H, c, Ad, r, lb, ub)
        if not all(np.isfinite(x).all() for x in data):
            raise QPError("osqp", "non-finite QP data (the state or the target is not finite)")
        self.qp.update(
            Px=H[self._P_rows, self._P_cols][self._P_perm],
            Ax=Ad[self._A_rows, self._A_cols][self._A_perm],
            q=c,
            l=np.r_[-r, lb],
            u=np.r_[-r, ub],
        )
        res = self.qp.solve(raise_error=False)
        if res.info.status_val not in (1, 2) or not np.isfinite(res.x).all():  # solved, solved inaccurate
            self._cold_start()  # a failed solve must not poison the next warm start
            raise QPError("osqp", str(res.info.status))
        self.last_qp_iterations = res.info.iter
        return q + res.x, 1

    def _cold_start(self) -> None:
        self.qp.warm_start(x=np.zeros(self.nv), y=np.zeros(self.nc + self.nv))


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
