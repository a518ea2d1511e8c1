"""``mink``: QP differential IK on the MuJoCo model with mink.

* task: :class:`HeaveRollPitchTask`, a custom ``mink.Task`` whose error is exactly heave, roll,
  pitch as p3dof defines them (mink's ``FrameTask`` per-axis costs would act along the plate's own
  tilted axes);
* loop closures: ``mink.EqualityConstraintTask`` passed as ``constraints=`` (hard equalities);
* +-45 deg: ``mink.ConfigurationLimit`` (also the knees' and ball's URDF ranges);
* step-rate and the optional acceleration: :class:`_MotorBoxLimit`, a ``mink.Limit`` holding the
  motors' change inside the bounds :meth:`~p3dof.model.limits.MotorLimits.bounds` gives for this step
  (MuJoCo does not import the URDF velocity). One box from the one rule, not a velocity limit and an
  acceleration limit side by side: those two can contradict each other (a motor moving fast
  towards its position limit cannot both stay within ``max_accel`` and stop in time), the QP is then
  infeasible, and since a failed step leaves the velocity unchanged it stayed infeasible for good.
  ``MotorLimits.bounds`` lets position and rate take precedence, so the box is never empty.

QP solver OSQP by default (through qpsolvers); ``qp_solver="daqp"`` selects daqp.
After each step the passive joints are projected back onto the closures with MuJoCo's own
``efc_pos``/``efc_J`` (Gauss-Newton, motors fixed).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from p3dof.engines.mujoco import MujocoModel
from p3dof.exceptions import InvalidOptionError, QPError
from p3dof.model.description import JOINT_NAMES, MOTOR_Q
from p3dof.model.values import Target

from .base import Solver
from .task import clip_task_error, task_error, task_jacobian

_FILTERS_SET = False


def _mink() -> Any:
    """The mink module, with the two warnings it would print on every call silenced once (at the
    first solver set-up, not per tick)."""
    global _FILTERS_SET
    import mink

    if not _FILTERS_SET:
        import warnings

        from qpsolvers.warnings import SparseConversionWarning

        # mink hands dense matrices to qpsolvers, which converts them for OSQP and warns every call.
        warnings.filterwarnings("ignore", category=SparseConversionWarning)
        # qpsolvers calls osqp.solve() without raise_error; OSQP announces a future default change.
        warnings.filterwarnings(
            "ignore", message="The default value of raise_error", category=PendingDeprecationWarning
        )
        # qpsolvers warns on OSQP's "solved inaccurate"; the step's own checks judge the result
        warnings.filterwarnings("ignore", message="OSQP exited with status", category=UserWarning)
        _FILTERS_SET = True
    return mink


def _make_task_class() -> tuple[Any, Any]:
    mink = _mink()
    import mujoco

    class _HeaveRollPitchTask(mink.Task):  # type: ignore[misc, name-defined]
        """Exact heave/roll/pitch of body ``plate`` (world z and Z-Y-X Euler roll, pitch)."""

        def __init__(
            self, model: Any, home_height: float, cost: tuple[float, ...] = (1.0, 1.0, 1.0), gain: float = 1.0
        ) -> None:
            super().__init__(cost=np.asarray(cost, float), gain=gain)
            self.body = model.body("plate").id
            self.home_height = home_height
            self.target = Target()
            self.clip = True  # bounded error for far targets (False: the exact error, for checks)
            self._jp = np.zeros((3, model.nv))
            self._jr = np.zeros((3, model.nv))

        def set_target(self, target: Target) -> None:
            self.target = target

        def compute_error(self, configuration: Any) -> np.ndarray:
            d = configuration.data
            R = d.xmat[self.body].reshape(3, 3)
            e = task_error(R, d.xpos[self.body][2], self.home_height, self.target)
            return clip_task_error(e) if self.clip else e

        def compute_jacobian(self, configuration: Any) -> np.ndarray:
            m, d = configuration.model, configuration.data
            mujoco.mj_jacBody(m, d, self._jp, self._jr, self.body)
            return task_jacobian(d.xmat[self.body].reshape(3, 3), self._jp, self._jr)

    class _MotorBoxLimit(mink.Limit):  # type: ignore[misc, name-defined]
        """lo <= dq_motor <= hi (relative bounds of this step [rad]), as G dq <= h."""

        def __init__(self, model: Any, indices: np.ndarray) -> None:
            P = np.eye(model.nv)[np.asarray(indices)]
            self.G = np.vstack([P, -P])
            self.lo = np.zeros(len(indices))
            self.hi = np.zeros(len(indices))

        def compute_qp_inequalities(self, configuration: Any, dt: float) -> Any:
            return mink.limits.Constraint(G=self.G, h=np.r_[self.hi, -self.lo])

    return _HeaveRollPitchTask, _MotorBoxLimit


class MinkSolver(Solver):
    name = "mink"
    OPTIONS = {"qp_solver": "osqp", "damping": 1e-10, "eps": 1e-9}

    @classmethod
    def _check_backend_options(cls, options: dict[str, Any]) -> None:
        cls._require_number(options, "damping")
        cls._require_number(options, "eps", strict=True)
        qp = options["qp_solver"]
        import qpsolvers

        if qp not in qpsolvers.available_solvers:
            raise InvalidOptionError(
                cls.name, "qp_solver", list(qpsolvers.available_solvers), f"QP solver {qp!r} not installed for"
            )

    def _setup(self) -> None:
        mink = self._mink = _mink()
        import mujoco

        self._mj = mujoco
        g = self.platform.geometry
        self.mjm = MujocoModel.from_geometry(g)
        model = self.mjm.model
        model.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
        if tuple(self.mjm.joint_names) != JOINT_NAMES:
            raise RuntimeError("MuJoCo joint order differs from JOINT_NAMES")
        self.cfg = mink.Configuration(model)
        TaskCls, BoxCls = _make_task_class()
        self.task = TaskCls(model, g.home_height)
        self.closure = mink.EqualityConstraintTask(model, cost=1.0)
        self.config_limit = mink.ConfigurationLimit(model, gain=1.0)
        self.motor_box = BoxCls(model, MOTOR_Q)
        self._kw = {}
        if self.options["qp_solver"] == "osqp":
            eps = float(self.options["eps"])
            self._kw = {"eps_abs": eps, "eps_rel": eps, "polishing": True, "max_iter": 20000}

    def _on_reset(self) -> None:
        self.cfg.update(self._q)

    def _propose(self, target: Target, dt: float, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
        mink = self._mink
        self.task.set_target(target)
        limits = [self.config_limit]
        step_dt = dt
        if math.isfinite(dt):
            self.motor_box.lo, self.motor_box.hi = np.minimum(lo, hi), np.maximum(lo, hi)
            limits.append(self.motor_box)
        else:
            step_dt = 1.0
        try:
            v = mink.solve_ik(
                self.cfg,
                [self.task],
                step_dt,
                self.options["qp_solver"],
                damping=float(self.options["damping"]),
                limits=limits,
                constraints=[self.closure],
                **self._kw,
            )
        except mink.NoSolutionFound as e:
            raise QPError(f"mink/{self.options['qp_solver']}", str(e)) from None
        except Exception as e:  # osqp / qpsolvers / mink errors stay inside the error tree
            raise QPError(f"mink/{self.options['qp_solver']}", f"{type(e).__name__}: {e}") from None
        if not np.isfinite(v).all():
            raise QPError(f"mink/{self.options['qp_solver']}", "non-finite velocity")
        return self.cfg.integrate(v, step_dt), 1

    def _project(self, q: np.ndarray) -> np.ndarray:
        """Close the loops with MuJoCo's efc_pos/efc_J, passive joints only."""
        return self.mjm.close_loops(q)
