"""Issue 27: the fast paths give today's results. The plain-float forward kinematics against the numpy
reference, and the closed form's rate-limited step (jumping targets) against the generic safety layer,
over many random states. Timings are printed by ``p3dof bench``, never asserted here."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import p3dof
import solvers
from solvers.base import Solver

PLATFORM = p3dof.Platform()
LIM = PLATFORM.geometry.motor_limit
POSE_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw", "heave")


def _pose(p: p3dof.Pose) -> np.ndarray:
    return np.array([getattr(p, k) for k in POSE_FIELDS])


angles = st.floats(-1.0, 1.0)


@given(m=st.tuples(angles, angles, angles), dk=st.tuples(angles, angles, angles), warm=st.booleans())
@settings(max_examples=300, deadline=None)
def test_forward_equals_the_numpy_reference(m, dk, warm):
    """Same iterations, same knees and pose to 1e-12, same errors, from warm and cold starts."""
    m = np.array(m) * LIM
    prev = None if not warm else PLATFORM.geometry.home_knee_angle + 0.3 * np.array(dk)
    try:
        ref = PLATFORM._forward_reference(m, previous=prev)
    except p3dof.P3dofError as e:
        with pytest.raises(type(e)):
            PLATFORM.forward(m, previous=prev)
        return
    got = PLATFORM.forward(m, previous=prev)
    assert got.iterations == ref.iterations
    np.testing.assert_allclose(got.knee_angles, ref.knee_angles, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_pose(got.pose), _pose(ref.pose), rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.ball_points, ref.ball_points, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.motor_angles, ref.motor_angles)
    assert got.residual <= 1e-12


@given(
    h=st.floats(-0.06, 0.06),
    r=st.floats(-0.3, 0.3),
    p=st.floats(-0.3, 0.3),
    prev=st.sampled_from(["none", "motors", "near", "random"]),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=300, deadline=None)
def test_fused_closed_form_equals_the_reference_bit_for_bit(h, r, p, prev, seed):
    """Platform.inverse's fused plain-float closed form (one branch per leg where the other cannot
    be nearer) against the reference through _solve_scalar (both branches, then the choice): the
    same motor and knee angles, ball points, pose and branches bit for bit, the same errors."""
    rng = np.random.default_rng(seed)
    t = p3dof.Target(h, r, p)
    home = PLATFORM.inverse_batch(h, r, p)
    p1 = p2 = None
    if prev == "motors":
        p1 = rng.uniform(-1.5, 1.5, 3).tolist()
    elif prev == "random":
        p1, p2 = rng.uniform(-1.5, 1.5, 3).tolist(), rng.uniform(-3.0, 3.0, 3).tolist()
    elif prev == "near" and home.reachable[0]:  # a real-time loop: the last state is close
        p1 = (home.motor_angles[0] + rng.normal(0.0, 0.02, 3)).tolist()
        p2 = (home.knee_angles[0] + rng.normal(0.0, 0.02, 3)).tolist()
    try:
        ref = PLATFORM._inverse_reference(t, p1, p2, t)
    except p3dof.UnreachableError as e:
        with pytest.raises(p3dof.UnreachableError) as ei:
            PLATFORM._inverse_exact(t, p1, p2, t)
        assert str(ei.value) == str(e)
        return
    got = PLATFORM._inverse_exact(t, p1, p2, t)
    np.testing.assert_array_equal(got.motor_angles, ref.motor_angles)
    np.testing.assert_array_equal(got.knee_angles, ref.knee_angles)
    np.testing.assert_array_equal(got.ball_points, ref.ball_points)
    assert got.pose == ref.pose and got.branches == ref.branches


def test_fused_closed_form_compares_both_branches_where_the_other_may_be_nearer():
    """A previous state between a leg's two branches, with knees that make the shortcut undecided,
    or on the other branch: the fused path compares both, as the reference does (the other branch
    needs +156 deg at home, beyond the limit: the same error)."""
    t = p3dof.Target()
    legs = PLATFORM._solve_scalar(0.0, 0.0, 0.0)[-1]  # per leg (t1 home, t1 alt, t2 home, t2 alt)
    (h1, a1, k1, ka1), (h2, _, k2, _), (h3, _, k3, _) = legs
    outcomes = set()
    for w in (0.1, 0.3, 0.45, 0.499):
        for p2 in (None, [k1, k2, k3], [ka1, k2, k3]):
            p1 = [h1 + w * (a1 - h1), h2, h3]
            try:
                ref = PLATFORM._inverse_reference(t, p1, p2, t)
            except p3dof.UnreachableError as e:
                with pytest.raises(p3dof.UnreachableError, match=re.escape(str(e))):
                    PLATFORM._inverse_exact(t, p1, p2, t)
                outcomes.add("alt")
                continue
            got = PLATFORM._inverse_exact(t, p1, p2, t)
            np.testing.assert_array_equal(got.motor_angles, ref.motor_angles)
            np.testing.assert_array_equal(got.knee_angles, ref.knee_angles)
            outcomes.add("home")
    assert outcomes == {"home", "alt"}
    p1 = [a1, h2, h3]
    with pytest.raises(p3dof.UnreachableError) as e_ref:
        PLATFORM._inverse_reference(t, p1, None, t)
    with pytest.raises(p3dof.UnreachableError) as e_got:
        PLATFORM._inverse_exact(t, p1, None, t)
    assert str(e_got.value) == str(e_ref.value) and "motor limit" in str(e_got.value)
    assert PLATFORM.inverse(p3dof.Target(0.5, 0.0, 0.0), saturate=True).saturated  # bisection, fused path


def test_plain_float_joint_vector_equals_joint_configuration():
    """The closed form's step builds q in plain floats: the same as joint_configuration to 1e-12."""
    from p3dof.engines.base import joint_configuration
    from solvers.closed_form import _rotation

    s = solvers.create("closed-form")
    rng = np.random.default_rng(5)
    for _ in range(200):
        sol = PLATFORM.inverse_batch(*rng.uniform([-0.04, -0.2, -0.2], [0.04, 0.2, 0.2]))
        if not sol.reachable[0]:
            continue
        m, k = sol.motor_angles[0], sol.knee_angles[0]
        pose = PLATFORM.inverse(p3dof.Target(sol.z[0] - PLATFORM.home_height, 0.0, 0.0)).pose
        R = _rotation(pose.roll + rng.normal(0, 0.1), pose.pitch + rng.normal(0, 0.1), sol.yaw[0])
        want = joint_configuration(PLATFORM.geometry, m, k, np.array(R))
        np.testing.assert_allclose(s._joints(m.tolist(), k.tolist(), R), want, rtol=0, atol=1e-12)


def test_forward_bad_input_is_still_a_clear_error():
    with pytest.raises(p3dof.InvalidInputError):
        PLATFORM.forward([0.0, math.nan, 0.0])
    with pytest.raises(p3dof.UnreachableError):
        PLATFORM.forward([0.0, 3.0, 0.0])
    with pytest.raises(p3dof.InvalidInputError):
        PLATFORM.forward([0.0, 0.0, 0.0], previous=[0.0, math.inf, 0.0])


def _same(a: solvers.Result, b: solvers.Result) -> None:
    np.testing.assert_array_equal(a.motor_angles, b.motor_angles)  # the same clamp: bit for bit
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_pose(a.pose), _pose(b.pose), rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.task_error, b.task_error, rtol=0, atol=1e-12)
    assert {str(x) for x in a.limited} == {str(x) for x in b.limited}
    assert a.fallback == b.fallback and a.passive == b.passive and a.warnings == b.warnings
    assert a.converged == b.converged
    assert a.closure_residual < 1e-9 and b.closure_residual < 1e-9


@given(
    seed=st.integers(0, 2**32 - 1),
    rate_deg=st.sampled_from([30.0, 120.0, 180.0]),
    span=st.sampled_from([1.0, 3.0]),
)
@settings(max_examples=25, deadline=None)
def test_jumping_step_equals_the_generic_step(seed, rate_deg, span):
    """Jumping targets (a new one every tick, +-20 mm / +-4.6 deg, wider with ``span``, so the rate
    limit binds and some are out of reach): the closed form's rate-limited path and the generic
    safety layer (forward kinematics of the clamp, the engine as referee) commit the same state."""
    rng = np.random.default_rng(seed)
    fast = solvers.create("closed-form", max_rate=math.radians(rate_deg))
    slow = solvers.create("closed-form", max_rate=math.radians(rate_deg))
    hi = np.array([0.02, math.radians(4.6), math.radians(4.6)]) * span
    clamped = 0
    for _ in range(30):
        t = p3dof.Target(*rng.uniform(-hi, hi))
        a = fast.step(t, 0.01)
        b = Solver.step(slow, t, 0.01)  # the generic path, whatever the closed form would do
        _same(a, b)
        clamped += bool(a.limited_kinds(solvers.LimitKind.RATE))
    assert clamped > 0  # the rate limit did bind


def test_jumping_step_keeps_every_check():
    """Where the fast path's checks fail (a knee out of its allowed range) the generic layer decides,
    so the result is the same as the generic step's: shortened or held, never a folded state."""
    kw = {"knee_range": (math.radians(80.0), math.radians(100.0)), "max_rate": math.radians(180.0)}
    fast, slow = solvers.create("closed-form", **kw), solvers.create("closed-form", **kw)
    rng = np.random.default_rng(3)
    notes = set()
    for _ in range(80):
        t = p3dof.Target(rng.uniform(-0.06, 0.06), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3))
        a, b = fast.step(t, 0.01), Solver.step(slow, t, 0.01)
        _same(a, b)
        notes.add(a.fallback)
        assert a.passive_ok
    assert notes - {""}  # the generic layer did shorten or hold somewhere


# ---------------------------------------------------------------- design: many candidates at once


def _candidates(n: int, seed: int) -> np.ndarray:
    """Around Table I (+-35 %, motor limit 30..70 deg): valid and invalid geometries, feasible and not."""
    from p3dof.model.geometry import TABLE_I

    g = TABLE_I
    mid = np.array([g.R, g.r, g.l1, g.l2, math.radians(50.0)])
    span = np.array([0.35 * g.R, 0.35 * g.r, 0.35 * g.l1, 0.35 * g.l2, math.radians(20.0)])
    return mid + span * np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 5))


def test_vectorised_design_equals_the_per_candidate_code():
    """evaluate_candidates (candidates x poses arrays, in chunks) = evaluate_candidate one by one, on
    a few hundred candidates, to 1e-9 relative (in practice bit for bit), NaN where that is NaN."""
    from p3dof.sizing.design import OBJECTIVES, _geometry, evaluate_candidate, evaluate_candidates, valid_geometries

    x = _candidates(200, 5)
    x[:3] = [[0.1, 0.5, 0.01, 0.05, 0.5], [0.28, -0.2, 0.09, 0.24, 0.7], [0.28, 0.23, 0.09, 0.24, 2.0]]  # invalid
    vec = evaluate_candidates(x, chunk=37)
    valid = valid_geometries(x)
    kinds = set()
    for i, xi in enumerate(x):
        g = _geometry(xi)
        assert valid[i] == (g is not None)
        ref = evaluate_candidate(g) if g is not None else dict.fromkeys([*OBJECTIVES, "feasible"], math.nan)
        if g is None:
            ref["feasible"] = 0.0
        kinds.add((g is not None, ref["feasible"]))
        for k in (*OBJECTIVES, "feasible"):
            if math.isnan(ref[k]):
                assert math.isnan(vec[k][i]), (i, k)
            else:
                assert vec[k][i] == pytest.approx(ref[k], rel=1e-9, abs=1e-12), (i, k)
    assert kinds == {(False, 0.0), (True, 0.0), (True, 1.0)}  # every case was exercised


@pytest.mark.parametrize("compiled", [True, False])
def test_pareto_front_of_many_equals_brute_force(compiled, monkeypatch):
    """The numpy blocks, the sieve and (where numba is installed) the compiled loop give the brute
    force's front, ties and duplicates included."""
    from p3dof.sizing import pareto
    from p3dof.sizing.pareto import pareto_front

    if not compiled:
        monkeypatch.setattr(pareto, "_KERNEL", [None])

    rng = np.random.default_rng(11)
    for n, k in ((1200, 3), (900, 5), (2500, 2)):
        v = rng.normal(size=(n, k))
        v[::7] = np.round(v[::7])  # ties
        v[5] = v[3]  # duplicates stay (neither dominates)
        v[9, 0] = np.nan
        senses = rng.choice([-1, 1], k)
        w = v * senses
        ok = np.isfinite(w).all(axis=1)
        brute = np.array(
            [ok[i] and not (((w[ok] >= w[i]).all(axis=1)) & ((w[ok] > w[i]).any(axis=1))).any() for i in range(n)]
        )
        np.testing.assert_array_equal(pareto_front(v, senses), brute)
        np.testing.assert_array_equal(pareto_front(v, senses, block=64), brute)


# ------------------------------------------------------------------- workers and a Dask cluster


def _square(x: int) -> int:
    return x * x


def test_run_map_keeps_the_order_and_checks_its_arguments():
    from p3dof.parallel import run_map

    seen = []
    assert run_map(_square, list(range(7)), workers=1, progress=lambda d, n: seen.append((d, n))) == [
        x * x for x in range(7)
    ]
    assert seen[-1] == (7, 7)
    with pytest.raises(p3dof.InvalidInputError):
        run_map(_square, [1], workers=0)
    with pytest.raises(p3dof.InvalidInputError, match="tcp://HOST:PORT"):
        run_map(_square, [1], scheduler="http://nowhere")


def test_design_sweep_on_workers_and_on_a_dask_cluster_equals_the_serial_sweep(monkeypatch):
    LocalCluster = pytest.importorskip("distributed").LocalCluster

    from p3dof.model.geometry import TABLE_I
    from p3dof.sizing import design
    from p3dof.sizing.design import Bounds, sweep

    monkeypatch.setattr(design, "_CHUNK", 40)  # small tasks: several per worker (cheap)
    b = Bounds.around(TABLE_I, 0.25)
    n = 4 * 40 * 3 + 17  # four tasks for the workers, the last one short
    serial = sweep(b, n, seed=4, objectives=("heave_mm", "roll_deg", "torque_Nm"))
    procs = sweep(b, n, seed=4, objectives=("heave_mm", "roll_deg", "torque_Nm"), workers=2)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", dashboard_address=None) as c:
        assert c.scheduler_address.startswith("tcp://")
        dask = sweep(b, n, seed=4, objectives=("heave_mm", "roll_deg", "torque_Nm"), scheduler=c.scheduler_address)
    for other in (procs, dask):
        np.testing.assert_array_equal(other.x, serial.x)
        np.testing.assert_array_equal(other.feasible, serial.feasible)
        np.testing.assert_array_equal(other.pareto, serial.pareto)
        assert other.ranked == serial.ranked
        for k, v in serial.values.items():
            np.testing.assert_array_equal(other.values[k], v)


def test_unreachable_scheduler_is_one_clear_error(monkeypatch):
    from p3dof import parallel
    from p3dof.parallel import ClusterError, run_map

    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 1.0)

    with pytest.raises(ClusterError, match="cannot reach the Dask scheduler"):
        run_map(_square, [1, 2], scheduler="tcp://127.0.0.1:9")


def test_tune_on_workers_equals_the_serial_tune():
    """The initial simplex runs in two processes; the search takes the runs in the serial order."""
    from p3dof.cueing import load_profile
    from p3dof.model.rig import Rig
    from p3dof.studies.tuning import tune
    from p3dof.telemetry.replay import SAMPLE_PATH, read_recording

    samples = [s for s in read_recording(SAMPLE_PATH)[0] if s.t <= 4.0]
    kw = {"evaluations": 6, "seed": 3, "parameters": ("tilt.gain_pitch", "tilt.gain_roll", "heave.gain")}
    serial = tune(samples, load_profile(), Rig(), **kw)
    par = tune(samples, load_profile(), Rig(), workers=2, **kw)
    assert par.history == serial.history and par.values == serial.values
    assert par.after.score == serial.after.score and par.evaluations == serial.evaluations
