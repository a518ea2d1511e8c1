"""IK solvers: agreement with the closed form, hard closures, limits, rate limits, errors."""

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings

import p3dof
import solvers
from p3dof.model.description import MOTOR_Q
from tests.strategies import targets

NAMES = solvers.available()
PLATFORM = p3dof.Platform()
LIM = PLATFORM.geometry.motor_limit
_CACHE: dict[str, solvers.Solver] = {}


def solver(name, **kw):
    if kw:
        return solvers.create(name, **kw)
    if name not in _CACHE:
        _CACHE[name] = solvers.create(name)
    s = _CACHE[name]
    s.reset()
    return s


def test_registry_lists_all_backends():
    assert NAMES == ["closed-form", "mink", "newton", "pinocchio-qp"]


def test_unknown_solver_lists_available():
    with pytest.raises(p3dof.UnknownSolverError, match="available: closed-form, mink, newton, pinocchio-qp") as ei:
        solvers.create("nope")
    assert ei.value.available == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_unknown_option_lists_valid(name):
    with pytest.raises(p3dof.InvalidOptionError, match=r"valid options:.*max_rate") as ei:
        solvers.create(name, bogus=1)
    assert ei.value.option == "bogus"


@pytest.mark.parametrize("bad", [{"max_rate": 0.0}, {"max_rate": float("nan")}, {"tol": -1.0}, {"max_accel": -1.0}])
def test_bad_option_values(bad):
    with pytest.raises(p3dof.InvalidOptionError):
        solvers.create("newton", **bad)


def test_mink_unknown_qp_solver():
    with pytest.raises(p3dof.InvalidOptionError, match="qp_solver"):
        solvers.create("mink", qp_solver="nope")


@pytest.mark.parametrize("name", NAMES)
def test_bad_inputs(name):
    s = solver(name)
    for dt in (0.0, -0.01, float("nan"), float("inf")):
        with pytest.raises(p3dof.InvalidInputError, match="dt"):
            s.step(p3dof.Target(), dt)
    with pytest.raises(p3dof.InvalidInputError, match="roll"):
        s.step((0.0, float("nan"), 0.0), 0.01)
    with pytest.raises(p3dof.InvalidInputError, match="target"):
        s.step("up", 0.01)
    with pytest.raises(p3dof.InvalidInputError, match="motor_angles"):
        s.reset([0.0, 2.0, 0.0])
    # nothing moved
    np.testing.assert_allclose(s.motor_angles, 0.0, atol=1e-15)


@pytest.mark.parametrize("name", NAMES)
@given(target=targets())
@settings(max_examples=25)
def test_solve_agrees_with_closed_form(name, target):
    try:
        ref = PLATFORM.inverse(target)
    except p3dof.UnreachableError:
        assume(False)
        return
    r = solver(name).solve(target)
    assert r.converged, (name, r)
    np.testing.assert_allclose(r.motor_angles, ref.motor_angles, atol=1e-6)
    np.testing.assert_allclose(r.knee_angles, ref.knee_angles, atol=1e-6)
    assert r.closure_residual < 1e-9
    assert r.pose.yaw == pytest.approx(ref.pose.yaw, abs=1e-6)
    assert r.limited == () and r.passive_ok and r.warnings == ()


@pytest.mark.parametrize("name", NAMES)
def test_step_target_converges_monotonically(name):
    s = solver(name)
    target = p3dof.Target(0.03, math.radians(6), math.radians(-5))
    errs = []
    for _ in range(300):
        r = s.step(target, 0.01)
        errs.append(r.task_error_norm)
        assert r.closure_residual < 1e-9
        if r.converged:
            break
    assert r.converged, f"{name} did not converge in 300 steps, error {errs[-1]:.3e}"
    assert all(b < a for a, b in itertools.pairwise(errs)), errs
    np.testing.assert_allclose(r.motor_angles, PLATFORM.inverse(target).motor_angles, atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_fast_trajectory_respects_limits_every_step(name):
    rate = math.radians(120)
    s = solvers.create(name, max_rate=rate)
    dt = 0.005
    rng = np.random.default_rng(5)
    prev = s.motor_angles
    saturated = 0
    for i in range(300):
        t = i * dt
        # 3 Hz, far beyond reach, plus random jumps every 50 steps
        target = p3dof.Target(
            0.09 * math.sin(2 * math.pi * 3 * t),
            0.5 * math.sin(2 * math.pi * 2 * t),
            0.4 * math.cos(2 * math.pi * 3 * t),
        )
        if i % 50 == 25:
            target = p3dof.Target(*rng.uniform([-0.2, -1, -1], [0.2, 1, 1]))
        r = s.step(target, dt)
        assert np.all(np.abs(r.motor_angles) <= LIM), (i, r.motor_angles)
        assert np.all(np.abs(r.motor_angles - prev) <= rate * dt * (1 + 1e-12) + 1e-15), (i, r.motor_angles - prev)
        assert r.closure_residual < 1e-9, (i, r.closure_residual)
        prev = r.motor_angles
        saturated += any(a.kind in (solvers.LimitKind.RATE, solvers.LimitKind.POSITION) for a in r.limited)
    assert saturated > 100  # the trajectory really pushed against the limits


@pytest.mark.parametrize("name", NAMES)
def test_rate_limit_is_reported(name):
    s = solver(name)
    r = s.step(p3dof.Target(heave=0.05), 0.01)
    assert r.limited_kinds(solvers.LimitKind.RATE) == (1, 2, 3)
    assert {"motor1:rate", "motor2:rate", "motor3:rate"} <= {str(a) for a in r.limited}
    np.testing.assert_allclose(np.abs(r.motor_angles), s.max_rate * 0.01, rtol=1e-9)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("heave", [-0.2, 0.2])
def test_unreachable_saturates_exactly_at_limits(name, heave):
    s = solver(name)
    r = s.solve(p3dof.Target(heave=heave))
    assert not r.converged
    np.testing.assert_array_equal(r.motor_angles, np.full(3, math.copysign(LIM, heave)))
    assert set(r.limited) == {solvers.ActiveLimit(n, solvers.LimitKind.POSITION) for n in (1, 2, 3)}
    assert any("out of reach" in w for w in r.warnings)
    assert r.closure_residual < 1e-9
    s.reset()
    for _ in range(200):
        r = s.step(p3dof.Target(heave=heave), 0.01)
    np.testing.assert_array_equal(r.motor_angles, np.full(3, math.copysign(LIM, heave)))


@pytest.mark.parametrize("name", NAMES)
def test_acceleration_limit(name):
    amax, dt = 20.0, 0.01
    s = solvers.create(name, max_accel=amax)
    v_prev = np.zeros(3)
    m_prev = s.motor_angles
    for i in range(60):
        target = p3dof.Target(heave=0.04 if i < 30 else -0.04)
        r = s.step(target, dt)
        v = (r.motor_angles - m_prev) / dt
        assert np.all(np.abs(v - v_prev) <= amax * dt * (1 + 1e-9) + 1e-12), (i, v - v_prev)
        v_prev, m_prev = v, r.motor_angles


@pytest.mark.parametrize("name", NAMES)
def test_passive_joint_ranges_reported(name):
    target = p3dof.Target(0.04, 0.0, 0.0)
    s = solvers.create(name, knee_range=(math.radians(90), math.radians(100)), passive="warn")
    r = s.solve(target)
    assert not r.passive_ok and any(w.startswith("knee") for w in r.warnings)
    # the default policy never enters such a pose: it stops where the knee reaches its range
    s = solvers.create(name, knee_range=(math.radians(90), math.radians(100)))
    r = s.solve(target)
    assert r.passive_ok and not r.converged
    assert math.radians(90) <= r.knee_angles.min() and r.knee_angles.max() <= math.radians(100)
    strict = solvers.create(name, max_misalignment=math.radians(1), strict_passive=True)
    with pytest.raises(p3dof.PassiveJointError) as ei:
        strict.solve(p3dof.Target(0.0, 0.2, 0.0))
    assert ei.value.joint.startswith("rod_end")


def test_passive_policy_and_fallback_are_enums_equal_to_their_strings():
    """``passive=`` takes a :class:`solvers.PassivePolicy` or its string; ``Result.fallback`` is a
    :class:`solvers.Fallback` that still compares equal to ``""``, ``"shortened"``, ``"held"``."""
    assert solvers.create("closed-form", passive="warn").passive is solvers.PassivePolicy.WARN
    assert solvers.create("closed-form", passive=solvers.PassivePolicy.RAISE).passive is solvers.PassivePolicy.RAISE
    assert solvers.create("closed-form", strict_passive=True).passive is solvers.PassivePolicy.RAISE
    for bad in ("Reject", "", 3, None):
        with pytest.raises(p3dof.InvalidOptionError, match=r"passive.*reject, warn, raise"):
            solvers.create("closed-form", passive=bad)
    r = solver("closed-form").step(p3dof.Target(0.01, 0.0, 0.0), 0.01)
    assert r.fallback is solvers.Fallback.NONE and r.fallback == "" and str(r.fallback) == ""
    assert solvers.Fallback("held") is solvers.Fallback.HELD and f"{solvers.Fallback.SHORTENED}" == "shortened"


def test_previous_warm_start():
    s = solver("newton")
    a = s.solve(p3dof.Target(0.01, 0.05, 0.0))
    b = s.solve(p3dof.Target(0.011, 0.05, 0.0), previous=a)
    assert b.converged and b.iterations <= 4


def _fd_task_jacobian(evaluate, q, target, proj=lambda q: q):
    eps = 1e-7
    e0 = evaluate(q, target)[0]
    J = np.zeros((3, len(q)))
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = eps
        J[:, i] = (evaluate(q + dq, target)[0] - evaluate(q - dq, target)[0]) / (2 * eps)
    return e0, J


def test_pinocchio_task_jacobian_finite_differences():
    from solvers.task import PinocchioTask

    task = PinocchioTask(solver("newton")._referee)
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = rng.uniform(-0.7, 0.7, 9)
        _, Jt, _, _ = task.evaluate(q, p3dof.Target(0.01, 0.1, -0.1))
        _, Jfd = _fd_task_jacobian(task.evaluate, q, p3dof.Target(0.01, 0.1, -0.1))
        np.testing.assert_allclose(Jt, Jfd, atol=1e-6)


def test_mink_task_jacobian_finite_differences():
    s = solver("mink")
    task, cfg = s.task, s.cfg
    rng = np.random.default_rng(12)

    task.clip = False  # the exact error (the solver clips it for far targets)

    def evaluate(q, target):
        cfg.update(q)
        return (task.compute_error(cfg),)

    try:
        for _ in range(10):
            q = rng.uniform(-0.7, 0.7, 9)
            cfg.update(q)
            J = task.compute_jacobian(cfg).copy()
            _, Jfd = _fd_task_jacobian(evaluate, q, None)
            np.testing.assert_allclose(J, Jfd, atol=1e-6)
    finally:
        task.clip = True
        s.reset()


def test_mink_and_pinocchio_tasks_agree():
    from solvers.task import PinocchioTask, clip_task_error

    s = solver("mink")
    pt = PinocchioTask(s._referee)
    rng = np.random.default_rng(2)
    t = p3dof.Target(0.02, -0.1, 0.05)
    s.task.set_target(t)
    for _ in range(5):
        q = rng.uniform(-0.5, 0.5, 9)
        s.cfg.update(q)
        e, J, _, _ = pt.evaluate(q, t)
        np.testing.assert_allclose(s.task.compute_error(s.cfg), clip_task_error(e), atol=1e-12)
        np.testing.assert_allclose(s.task.compute_jacobian(s.cfg), J, atol=1e-10)
    s.reset()


def test_daqp_backend_for_mink():
    pytest.importorskip("daqp")
    s = solvers.create("mink", qp_solver="daqp")
    r = s.solve(p3dof.Target(0.02, 0.05, -0.05))
    assert r.converged
    np.testing.assert_allclose(
        r.motor_angles, PLATFORM.inverse(p3dof.Target(0.02, 0.05, -0.05)).motor_angles, atol=1e-6
    )


@pytest.mark.parametrize("name", NAMES)
def test_cli_ik_solver(name, capsys):
    from p3dof.cli import main

    assert main(["ik", "--heave", "20", "--roll", "5", "--pitch", "-4", "--solver", name, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    ref = PLATFORM.inverse(p3dof.Target(0.02, math.radians(5), math.radians(-4)))
    np.testing.assert_allclose(d["motor_angles_deg"], np.degrees(ref.motor_angles), atol=1e-6)
    assert d["converged"] is True and d["iterations"] >= 1 and d["closure_residual_m"] < 1e-9
    assert main(["ik", "--heave", "-90", "--solver", name]) == 2
    assert "unreachable" in capsys.readouterr().err


def test_result_motor_indices():
    r = solver("closed-form").solve(p3dof.Target(0.01))
    np.testing.assert_array_equal(r.q[MOTOR_Q], r.motor_angles)
    assert r.joint_names[MOTOR_Q[1]] == "motor2"


@given(target=targets())
@settings(max_examples=30)
def test_reduced_jacobian_inverts_the_closed_form_motor_jacobian(target):
    """Two independent Jacobians: Pinocchio's analytic one reduced over the closures, and central
    differences of the paper's closed form."""
    from p3dof.model.description import PASSIVE_Q
    from solvers.task import reduced_task_jacobian

    try:
        sol = PLATFORM.inverse(target)
        Jm = PLATFORM.motor_jacobian(target)
    except p3dof.UnreachableError:
        assume(False)
        return
    s = solver("newton")
    q = s._referee.assemble(sol.motor_angles)
    Jr = reduced_task_jacobian(s._referee, q, MOTOR_Q, PASSIVE_Q)
    np.testing.assert_allclose(Jr @ Jm, np.eye(3), atol=1e-6)


def test_pinocchio_qp_interior_and_osqp_paths():
    """A free step takes the exact unconstrained optimum (no OSQP iterations) and lands on the
    closed form's answer; a rate-limited one goes through OSQP and sits exactly on the rate bound;
    the passive joints follow the motors (the loops are closed after every step)."""
    s = solvers.create("pinocchio-qp", max_rate=1.0)
    t = p3dof.Target(0.002, 0.004, -0.003)
    exact = PLATFORM.inverse(t).motor_angles
    for _ in range(60):
        r = s.step(t, 0.01)
    assert s.last_qp_iterations == 0
    np.testing.assert_allclose(r.motor_angles, exact, atol=1e-9)
    assert r.closure_residual < 1e-12
    m0 = r.motor_angles
    r = s.step(p3dof.Target(0.05, -0.1, 0.1), 0.01)
    assert s.last_qp_iterations > 0
    step = np.abs(r.motor_angles - m0)
    assert np.max(step) == pytest.approx(0.01, abs=1e-15)
    assert np.all(step <= 0.01)
    assert r.closure_residual < 1e-12 and r.passive_ok


@given(st_targets=targets(max_heave=0.05, max_angle_deg=15))
@settings(max_examples=25, deadline=None)
def test_closed_form_fast_step_matches_the_generic_step(st_targets):
    """The closed form's fast path (plain-float checks) and the generic safety layer (the engine's
    evaluation, used with passive="raise") give the same state, limits and closure."""
    fast = solver("closed-form")
    slow = solvers.create("closed-form", passive="raise")
    for frac in (0.25, 0.5, 1.0, 1.0):
        t = p3dof.Target(st_targets.heave * frac, st_targets.roll * frac, st_targets.pitch * frac)
        a, b = fast.step(t, 0.01), slow.step(t, 0.01)
        np.testing.assert_allclose(a.motor_angles, b.motor_angles, atol=1e-12)
        np.testing.assert_allclose(a.q, b.q, atol=1e-9)
        assert {str(x) for x in a.limited} == {str(x) for x in b.limited}
        assert a.closure_residual < 1e-9 and b.closure_residual < 1e-9


def test_closed_form_closure_check_sees_a_wrong_knee():
    s = solver("closed-form")
    sol = PLATFORM.inverse(p3dof.Target(0.01, 0.03, -0.02))
    m, k, C = sol.motor_angles.tolist(), sol.knee_angles.tolist(), sol.ball_points.tolist()
    assert s._closure(m, k, C) < 1e-12
    k[1] += 1e-3
    assert s._closure(m, k, C) > 1e-4


@pytest.mark.parametrize("accel", [None, 50.0])
@pytest.mark.parametrize("name", NAMES)
def test_every_backend_recovers_from_jumping_targets(name, accel):
    """Jumping targets (a new one every 10 ms tick, many out of reach) with and without an acceleration
    limit: a failed step leaves the state as it was and the next one works; the rig then comes home.
    (mink with max_accel used to lock up for good after three legal steps: its velocity and
    acceleration limits contradicted each other near a position limit, and a failed step kept the
    velocity that made the QP infeasible.)"""
    s = solvers.create(name, **({} if accel is None else {"max_accel": accel}))
    rng = np.random.default_rng(7)
    fails = 0
    for _ in range(120):
        t = p3dof.Target(rng.uniform(-0.08, 0.08), rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4))
        try:
            r = s.step(t, 0.01)
        except p3dof.P3dofError:
            fails += 1
            continue
        assert np.all(np.abs(r.motor_angles) <= s.limit + 1e-12)
    assert fails <= 12, fails  # an odd refused step is allowed; a lock-up is not
    for _ in range(300):
        s.step(p3dof.Target(), 0.01)
    np.testing.assert_allclose(s.motor_angles, 0.0, atol=1e-6)


@pytest.mark.parametrize("bad", [b"abc", "abc", bytearray(b"xyz"), (True, 0.0, 0.0), ("0", 0, 0), (None, 0, 0)])
def test_step_refuses_targets_that_are_not_three_numbers(bad):
    s = solver("closed-form")
    with pytest.raises(p3dof.InvalidInputError, match="target"):
        s.step(bad, 0.01)
    np.testing.assert_allclose(s.motor_angles, 0.0, atol=1e-15)


@pytest.mark.parametrize(
    ("name", "options", "key"),
    [
        ("newton", {"tol": float("nan")}, "tol"),
        ("mink", {"eps": 0.0}, "eps"),
        ("mink", {"damping": float("inf")}, "damping"),
        ("pinocchio-qp", {"weights": (1.0, -1.0, 1.0)}, "weights"),
        ("pinocchio-qp", {"max_qp_iter": 0}, "max_qp_iter"),
        ("newton", {"max_iterations": True}, "max_iterations"),
        ("newton", {"knee_range": (2.0, 1.0)}, "knee_range"),
        ("closed-form", {"passive": "sometimes"}, "passive"),
    ],
)
def test_options_are_checked_without_building_the_solver(name, options, key):
    with pytest.raises(p3dof.InvalidOptionError) as ei:
        solvers.check_options(name, **options)
    assert ei.value.option == key
    with pytest.raises(p3dof.InvalidOptionError):  # and the constructor applies the same rule
        solvers.create(name, **options)
    solvers.check_options(name)  # the defaults pass
