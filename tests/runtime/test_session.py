"""How a run is assembled: a sink URL picks its sink by the SINKS entries' schemes; a Session built
from a rig and URLs is the pipeline the CLI used to build by hand."""

import dataclasses
import math

import numpy as np
import pytest

import p3dof
from p3dof.exceptions import UnknownSolverError
from p3dof.model.kinematics import Platform
from p3dof.model.rig import Rig
from p3dof.runtime.pipeline import Pipeline
from p3dof.runtime.report import Counters, EndedBy
from p3dof.runtime.session import Session, open_pose_out, open_sink
from p3dof.runtime.sinks import SINKS, SimulatedMotors, sink_for_url
from p3dof.telemetry import open_source


@pytest.mark.parametrize(
    ("url", "name"),
    [
        ("COM3", "device"),
        ("/dev/ttyACM0", "device"),
        ("socket://127.0.0.1:5555", "device"),
        ("loop://", "device"),
        ("bogus://x", "device"),  # pyserial says what is wrong with it
        ("smc3:///dev/ttyUSB0", "smc3"),
        ("serial-string:///dev/ttyUSB0?format=<A{m1:0-1023}>", "serial-string"),
        ("udp-string://127.0.0.1:9?format=<A{m1:0-1023}>", "udp-string"),
    ],
)
def test_the_scheme_picks_the_sink_entry(url, name):
    assert sink_for_url(url).name == name


def test_every_scheme_is_declared_once_and_one_entry_is_the_fallback():
    schemes = [s for e in SINKS for s in e.meta.get("schemes", ())]
    assert len(schemes) == len(set(schemes))
    assert [e.name for e in SINKS if e.meta.get("fallback")] == ["device"]


def test_open_sink_builds_the_rigs_sinks_without_opening_them():
    rig = Rig()
    sim = open_sink(None, rig)
    assert isinstance(sim, SimulatedMotors) and sim.settings == SimulatedMotors.for_rig(rig).settings
    dev = open_sink("socket://127.0.0.1:1", rig)
    assert type(dev).__name__ == "DeviceSink" and dev.grace == rig.link.grace and dev.rig is rig
    assert open_sink("socket://127.0.0.1:1", rig, grace=7.5).grace == 7.5
    udp = open_sink("udp-string://127.0.0.1:9?format=<A{m1:0-1023}>", rig)
    assert type(udp).__name__ == "UdpStringSink"


def test_a_session_is_the_pipeline_built_by_hand():
    rig = Rig()
    rep = Session.from_rig(rig, "sample").run(2.0, offline=True)
    ref = Pipeline(
        open_source("sample"),
        SimulatedMotors.for_rig(rig),
        solver=rig.solver,
        platform=Platform(rig.geometry),
        limits=rig.limits,
        park=rig.park,
    ).run_offline(duration=2.0, progress=False)
    for name in ("t", "desired", "commanded", "actual", "target"):
        np.testing.assert_allclose(getattr(rep, name), getattr(ref, name), rtol=0, atol=1e-12)
    assert rep.summary.ended_by is EndedBy.DURATION and rep.summary.as_dict()["ended_by"] == "duration"
    assert rep.summary.samples == ref.summary.samples == 201


def test_counters_are_named_fields_reported_as_before():
    pipe = Session.from_rig(Rig(), "sample").pipeline
    rep = pipe.run_offline(duration=1.0, progress=False)
    assert isinstance(pipe.counters, Counters) and pipe.counters.ticks == rep.summary.samples == 101
    assert list(pipe.counters.as_dict()) == [f.name for f in dataclasses.fields(Counters)]
    assert pipe.counters.as_dict()["limit_violations"] == 0


def test_the_park_pose_is_the_reachable_one():
    rig = dataclasses.replace(Rig(), park=p3dof.Target(heave=0.02, roll=math.radians(2)))
    pipe = Session.from_rig(rig, "sample").pipeline
    sol = pipe.platform.inverse(rig.park, saturate=True)
    np.testing.assert_allclose(pipe.park_pose.as_array(), sol.target.as_array(), atol=1e-12)
    np.testing.assert_allclose(pipe._park_angles, sol.motor_angles, atol=1e-12)


def test_a_bad_input_leaves_nothing_open(tmp_path):
    with pytest.raises(UnknownSolverError):
        Session.from_rig(Rig(), "sample", solver="no-such-solver", out=tmp_path)
    assert (tmp_path / "motors.csv").read_text().startswith("t_s,")  # written, and closed
    with pytest.raises(p3dof.InvalidInputError):
        Session.from_rig(Rig(), "sample", pose_out="tcp://1.2.3.4:5")


def test_the_pose_output_observes_the_run():
    rig = Rig()
    session = Session.from_rig(rig, "sample", pose_out="udp://127.0.0.1:9")
    try:
        assert session.pose_out is not None and session.pose_out in session.pipeline.observers
        session.run(0.5, offline=True)
        assert isinstance(session.pose_out.status(), dict)
    finally:
        session.close()
    out = open_pose_out("udp://127.0.0.1:9", rig)
    out.close()
