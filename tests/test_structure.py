"""The structure the architecture promises: one registry pattern, one limits clamp, layers that
import downwards only, public names that exist, typed results, package data kept identical."""

from __future__ import annotations

import ast
import importlib
import math
import pkgutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import p3dof
import solvers
from p3dof.model.limits import MotorLimits
from p3dof.registry import Registry, UnavailableError, UnknownNameError

ROOT = Path(__file__).resolve().parent.parent

# ----------------------------------------------------------------------------- registry


def test_registry_declares_dependencies_and_lists_only_what_imports():
    r: Registry[object] = Registry("gadget")
    r.add("ok", "math:sqrt", ("math",), "always there")
    r.add("missing", "math:sqrt", ("no_such_module_p3dof",), "needs something absent")
    assert r.names() == ["missing", "ok"]
    assert r.available() == ["ok"]
    assert r.get("ok") is math.sqrt
    with pytest.raises(UnavailableError, match="no_such_module_p3dof") as ei:
        r.get("missing")
    assert ei.value.missing == ["no_such_module_p3dof"]
    with pytest.raises(UnknownNameError, match="available: ok") as eu:
        r.get("nope")
    assert isinstance(eu.value, ValueError) and eu.value.available == ["ok"]
    assert "always there" in r.describe() and "absent" not in r.describe()


def test_every_registry_entry_loads():
    from p3dof.engines import ENGINES
    from p3dof.runtime.sinks import SINKS
    from p3dof.telemetry import SOURCES

    for reg in (solvers.REGISTRY, ENGINES, SINKS, SOURCES):
        assert reg.available(), reg.kind
        for name in reg.available():
            assert isinstance(reg.get(name), type), (reg.kind, name)


def test_every_available_solver_can_be_created():
    for name in solvers.available():
        assert solvers.create(name).name == name
    # every backend uses the Pinocchio referee, so each declares it
    for e in solvers.REGISTRY:
        assert "pinocchio" in e.requires, e.name


def test_solvers_package_is_ours():
    from p3dof.solving import load_solvers

    assert load_solvers() is solvers and solvers.__p3dof__ is True


# ------------------------------------------------------------------------------ limits


@given(
    a=st.lists(st.one_of(st.floats(-10, 10), st.sampled_from([math.nan, math.inf, -math.inf])), min_size=3, max_size=3),
    prev=st.lists(st.floats(-math.pi / 4, math.pi / 4), min_size=3, max_size=3),
    dt=st.floats(1e-6, 5.0),
    rate=st.floats(1e-3, 50.0),
    accel=st.one_of(st.none(), st.floats(1e-2, 1e4)),
    v=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
)
def test_clamp_invariants_are_exact(a, prev, dt, rate, accel, v):
    lim = MotorLimits(math.pi / 4, rate, accel)
    c = lim.clamp(np.array(a), np.array(prev), dt, np.array(v))
    out = c.angles
    assert np.isfinite(out).all()
    assert np.all(np.abs(out) <= lim.position)  # no epsilon
    assert np.all(np.abs(out - np.array(prev)) <= rate * dt)  # no epsilon
    finite = np.isfinite(a)
    inside = finite & (np.abs(np.nan_to_num(a)) <= lim.position) & (np.abs(np.nan_to_num(a) - prev) < rate * dt * 0.5)
    if accel is None:
        np.testing.assert_array_equal(out[inside], np.array(a)[inside])  # untouched when inside


@given(
    a=st.lists(st.one_of(st.floats(-10, 10), st.sampled_from([math.nan, math.inf, -math.inf])), min_size=3, max_size=3),
    prev=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    dt=st.floats(1e-6, 5.0),
    rate=st.floats(1e-3, 50.0),
)
def test_the_plain_float_clamp_is_the_clamp(a, prev, dt, rate):
    """The solvers' fast paths clamp plain floats (no arrays): the same commands and rate flags as
    the one clamp, bit for bit (no acceleration limit: there the fast paths do not run)."""
    lim = MotorLimits(math.pi / 4, rate)
    out, held = lim.clamp_floats(a, prev, dt)
    c = lim.clamp(np.array(a), np.array(prev), dt)
    assert out == c.angles.tolist() and held == c.rate.tolist()


def test_clamp_flags_which_limit_acted():
    lim = MotorLimits(0.5, 1.0)
    c = lim.clamp([2.0, 0.001, -0.3], [0.49, 0.0, 0.0], 0.1)
    assert c.position.tolist() == [True, False, False]
    assert c.rate.tolist() == [False, False, True]
    np.testing.assert_allclose(c.angles, [0.5, 0.001, -0.1])
    assert lim.clamp([float("nan"), 0, 0], [0.2, 0, 0], 0.1).angles[0] == 0.2  # NaN never reaches a motor


@pytest.mark.parametrize(
    "bad", [{"position": 0.0}, {"position": 2.0}, {"rate": -1}, {"rate": float("nan")}, {"accel": 0}]
)
def test_limits_validate(bad):
    with pytest.raises(p3dof.InvalidInputError):
        MotorLimits(**bad)


def test_one_limits_configuration_reaches_every_layer():
    """The pipeline passes one MotorLimits to the solver and the sink (a DeviceSink gets it too)."""
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.runtime.sinks import Sink
    from p3dof.telemetry import open_source

    seen = {}

    class Probe(Sink):
        name = "probe"

        def open(self, limits):
            super().open(limits)
            seen["limits"] = limits

        def write(self, t, commanded, dt):
            return None

    lim = MotorLimits(math.radians(40), 2.0, 20.0)
    pipe = Pipeline(open_source("sample"), Probe(), limits=lim)
    assert pipe.limits is lim
    # the solver has the same position and rate; acceleration acts on the commands (it needs the target)
    assert (pipe.solver.limits.position, pipe.solver.limits.rate, pipe.solver.limits.accel) == (lim.position, 2.0, None)
    pipe.run_offline(duration=0.2, progress=False)
    assert seen["limits"] is lim
    from p3dof.driver import DeviceSink

    assert issubclass(DeviceSink, Sink)


def test_gain_study_agrees_with_the_run_summary():
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.studies.gains import gain_study
    from p3dof.telemetry import open_source

    pipe = Pipeline(open_source("sample"))
    rep = pipe.run_offline(duration=10.0, progress=False)
    (pt,) = gain_study(rep, pipe.limits, ks=(pipe.k,), settings=pipe.sink.settings)
    assert pt.rms_deg == pytest.approx(rep.summary.tracking_rms_deg, rel=1e-12)


def test_run_report_columns_by_name():
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import open_source

    rep = Pipeline(open_source("sample")).run_offline(duration=1.0, progress=False)
    n = len(rep.t)
    assert n == 101
    for name, shape in (("desired", (n, 3)), ("target", (n, 3)), ("telemetry", (n, 6)), ("active", (n,))):
        assert getattr(rep, name).shape == shape, name
    assert rep.active.dtype == bool and rep.active.all()
    np.testing.assert_allclose(np.diff(rep.t), 0.01, atol=1e-12)
    assert rep.summary.as_dict()["samples"] == n


# ------------------------------------------------------------------------------- layers

from tests.architecture import LAYERS, MAX_LINES, cycles, folder_of, graph, upward  # noqa: E402

# cycles and sizes left from before the re-layout, each with the work that removes it (issue 23);
# the tests fail on any other, and on an entry here that no longer occurs
KNOWN_CYCLES: list[list[str]] = []
KNOWN_LARGE: set[str] = set()


def test_every_folder_has_a_layer():
    """A new folder of p3dof/ gets a layer in tests/architecture.py's LAYERS (else its imports
    go unchecked); a module directly in p3dof/ is on the bottom layer unless TOP_LEVEL_OF says."""
    folders = {p.parent.name for p in (ROOT / "p3dof").glob("*/__init__.py")}
    assert folders - set(LAYERS) == set(), f"add to LAYERS in tests/architecture.py: {sorted(folders - set(LAYERS))}"
    assert folder_of("p3dof.model.kinematics") == "model" and folder_of("p3dof.solving") == "solvers"


def test_imports_point_downwards_only():
    edges, _ = graph()
    bad = upward(edges)
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    found = cycles(graph()[0])
    assert [c for c in found if c not in KNOWN_CYCLES] == [], found
    assert [c for c in KNOWN_CYCLES if c not in found] == [], "a known cycle is gone: delete it from KNOWN_CYCLES"


def test_no_module_is_too_large():
    _, lines = graph()
    big = {m for m, n in lines.items() if n > MAX_LINES}
    assert big - KNOWN_LARGE == set(), f"over {MAX_LINES} lines: {sorted(big - KNOWN_LARGE)}"
    assert KNOWN_LARGE - big == set(), f"now small enough, delete from KNOWN_LARGE: {sorted(KNOWN_LARGE - big)}"


def test_few_modules_directly_in_the_package():
    top = [p.stem for p in (ROOT / "p3dof").glob("*.py") if p.stem not in ("__init__", "__main__")]
    assert len(top) <= 12, sorted(top)


def test_public_names_exist():
    mods = ["p3dof", "solvers"]
    for pkg in (p3dof, solvers):
        mods += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
    for name in mods:
        if name.endswith("__main__"):
            continue
        m = importlib.import_module(name)
        for n in getattr(m, "__all__", ()):
            assert hasattr(m, n), f"{name}.__all__ lists {n!r}, which does not exist"


def test_cli_reads_no_private_attributes_of_other_modules():
    bad = []
    for path in (ROOT / "p3dof" / "cli").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            private = isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
            if private and not (isinstance(node.value, ast.Name) and node.value.id == "self"):
                bad.append(f"{path.name}:{node.lineno} .{node.attr}")
    assert not bad, bad


# -------------------------------------------------------------------------- package data


def test_shipped_description_files_match_the_repository_copies():
    from p3dof.engines import reference
    from p3dof.model.description import URDF_PATH, generate_urdf

    assert URDF_PATH.read_text() == (ROOT / "robot_description" / "p3dof.urdf").read_text() == generate_urdf()
    assert reference.DEFAULT_PATH.read_text() == (ROOT / "robot_description" / "reference_poses.yaml").read_text()
    assert reference.DEFAULT_PATH.is_relative_to(Path(p3dof.__file__).parent)


def test_acceleration_limited_commands_reach_a_fixed_target_without_ringing():
    lim = MotorLimits(math.pi / 4, math.pi, 30.0)
    prev, vel, dt = np.zeros(3), np.zeros(3), 0.001
    goal = np.array([0.5, -0.3, 0.0])
    overshoot = 0.0
    for k in range(3000):
        c = lim.clamp(goal, prev, dt, vel, braking=True).angles
        acc = np.abs((c - prev) / dt - vel) / dt
        assert np.all(np.abs(c - prev) <= lim.rate * dt)
        if k > 0:
            assert np.all(acc <= 30.0 * (1 + 1e-6) + np.abs(vel) / dt * (np.abs(goal - c) < 1e-12))
        vel = (c - prev) / dt
        prev = c
        overshoot = max(overshoot, float(np.max(np.sign(goal) * (prev - goal))))
        if np.array_equal(prev, goal):
            break
    assert np.array_equal(prev, goal), (k, prev)
    assert overshoot <= 0.0 and k < 600  # ~2 sqrt(d / a) = 0.26 s for the longest move, no ringing
