"""Model-predictive cueing: the profile, the workspace and rate limits on fuzzed telemetry, a clean
fallback when the QP fails, and a better perceived-motion score than the classical washout."""

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import p3dof
from p3dof.cueing import MotionCueing, MpcCueing, assess, load_profile
from p3dof.model.kinematics import Platform
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import ReplaySource, TelemetrySample, open_source


def test_profile_algorithm_and_mpc_settings_are_checked():
    p = load_profile("mpc")
    assert p.algorithm == "mpc" and p.mpc.horizon_steps == 12 and load_profile().algorithm == "classical"
    with pytest.raises(p3dof.InvalidInputError, match="classical, mpc"):
        load_profile({"algorithm": "fuzzy"})
    with pytest.raises(p3dof.InvalidInputError, match=r"mpc.margin"):
        load_profile({"algorithm": "mpc", "mpc": {"margin": 2.0}})
    with pytest.raises(p3dof.InvalidInputError, match="unknown key"):
        load_profile({"mpc": {"horizon": 5}})


segments = st.lists(
    st.tuples(
        st.floats(-12, 12),
        st.floats(-12, 12),
        st.floats(-6, 6),
        st.floats(-1.0, 1.0),
        st.floats(-1.0, 1.0),
        st.integers(5, 60),
    ),
    min_size=2,
    max_size=6,
)


@given(segments)
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_mpc_stays_in_the_workspace_and_the_rate_limits_on_fuzzed_telemetry(segs):
    samples, t = [], 0.0
    for ax, ay, az, wx, wy, n in segs:
        for _ in range(n):
            samples.append(TelemetrySample(t, (ax, ay, az), (wx, wy, 0.0), speed=20.0))
            t += 0.01
    prof = load_profile("mpc")
    # the MPC alone: its plan respects its rate bounds and (linearised) the workspace
    cue, plat = MpcCueing(prof, Platform(), 0.01), Platform()
    out, fb = [], []
    for smp in samples:
        before = cue.stats["fallbacks"]
        out.append(cue.update(smp, 0.01).as_array())
        fb.append(cue.stats["fallbacks"] > before)
    out, fb = np.array(out), np.array(fb)
    assert np.isfinite(out).all()
    rate = math.radians(prof.mpc.rate_limit_deg_s) * 0.01
    ok = ~(fb[1:] | fb[:-1])
    assert (np.abs(np.diff(out[:, 1:], axis=0))[ok] <= rate * 1.02 + 1e-9).all()
    assert plat.reachable(out[:, 0], out[:, 1], out[:, 2]).mean() >= 0.98
    # through the pipeline (soft limit, IK, limits): never a command outside the motor limits or rates
    rep = Pipeline(ReplaySource(samples), profile=prof, rate=100).run_offline(progress=False)
    assert rep.summary.limit_violations == 0 and rep.summary.rate_violations == 0
    assert plat.reachable(rep.target[:, 0], rep.target[:, 1], rep.target[:, 2]).all()


def test_a_failing_qp_falls_back_to_the_classical_washout_and_recovers():
    prof = load_profile("mpc")
    cue = MpcCueing(prof, Platform(), 0.01)
    ref = MotionCueing(prof)
    cue.solver.update_settings(max_iter=1, eps_abs=1e-15, eps_rel=1e-15)  # the real OSQP, stopped before it can solve
    s = TelemetrySample(0.0, (-6.0, 3.0, 0.0), (0.1, 0.0, 0.0), speed=20.0)
    for _ in range(20):
        out, want = cue.update(s, 0.01), ref.update(s, 0.01)
        assert out == want  # the classical target, exactly
    assert cue.stats["fallbacks"] == 20
    cue.solver.update_settings(max_iter=400, eps_abs=1e-4, eps_rel=1e-4)
    for _ in range(30):
        out = cue.update(s, 0.01)
    assert cue.stats["fallbacks"] < 25 and out != ref.update(s, 0.01)  # the MPC plans again
    assert all(math.isfinite(x) for x in out.as_array())


def test_mpc_beats_the_classical_washout_on_the_bundled_session():
    scores = {}
    for name, prof in (("classical", load_profile()), ("mpc", load_profile("mpc"))):
        pipe = Pipeline(open_source("sample"), profile=copy.deepcopy(prof), rate=100)
        rep = pipe.run_offline(duration=25.0, progress=False)
        q = assess(rep.t, rep.telemetry, rep.actual, rep.target, pipe.platform, rep.active)
        scores[name] = q
        assert rep.summary.limit_violations == rep.summary.rate_violations == 0
    c, m = scores["classical"], scores["mpc"]
    assert m.score > c.score + 0.02, (c.score, m.score)
    assert m.channels["longitudinal"].correlation > c.channels["longitudinal"].correlation
