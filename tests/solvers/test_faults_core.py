"""Faults at the core: solvers under random dt, jumping and huge targets (exact rate invariant,
recovery after any failure); decoders and the frame parser under random bytes, bit flips and
NaN/inf in every field. Bounded example counts keep this in the CI budget; ``slow`` soaks more."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import p3dof
import solvers
from p3dof.driver import protocol as P
from p3dof.telemetry import assetto_corsa as ac
from p3dof.telemetry import forza, outsim
from p3dof.telemetry.sample import TelemetryError, TelemetrySample, validate

NAMES = solvers.available()
LIM = math.radians(45)
_SOLVERS: dict[str, solvers.Solver] = {}


def _solver(name: str) -> solvers.Solver:
    if name not in _SOLVERS:
        _SOLVERS[name] = solvers.create(name, max_rate=math.pi, max_accel=None)
    s = _SOLVERS[name]
    s.reset()
    return s


huge = st.sampled_from([1.7e308, -1.7e308, 1e30, -1e30, 1e6])
component = st.one_of(st.floats(-0.3, 0.3), st.floats(-2.0, 2.0), huge)
targets = st.builds(p3dof.Target, heave=component, roll=component, pitch=component)
dts = st.one_of(st.floats(1e-4, 0.02), st.floats(0.02, 5.0), st.sampled_from([3.0, 5.0, 1e-4]))


def _check_step(s: solvers.Solver, prev: np.ndarray, r, dt: float) -> None:
    m = r.motor_angles
    assert np.isfinite(r.q).all()
    assert np.all(np.abs(m) <= LIM), m  # exact, no epsilon
    assert np.all(np.abs(m - prev) <= s.max_rate * dt), (m - prev, s.max_rate * dt)  # exact
    assert r.closure_residual < 1e-9
    assert r.passive_ok, r.passive  # the default policy never enters a folded pose


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seq=st.lists(st.tuples(targets, dts), min_size=3, max_size=8))
def test_steps_hold_limits_exactly_and_recover(name, seq):
    s = _solver(name)
    prev = s.motor_angles
    for target, dt in seq:
        try:
            r = s.step(target, dt)
        except p3dof.P3dofError:
            assert np.array_equal(s.motor_angles, prev)  # a failed step leaves the state untouched
            continue
        _check_step(s, prev, r, dt)
        prev = r.motor_angles
    # whatever came before, the solver still works: it walks home
    for _ in range(400):
        r = s.step(p3dof.Target(), 0.01)
        _check_step(s, prev, r, 0.01)
        prev = r.motor_angles
        if np.max(np.abs(prev)) < 1e-6:
            break
    assert np.max(np.abs(prev)) < 1e-6, prev


def test_closed_form_big_dt_with_jumping_targets_never_folds():
    """The reported case: one legal dt of 3 s between far-apart targets."""
    s = solvers.create("closed-form")
    rng = np.random.default_rng(7)
    prev = s.motor_angles
    for _ in range(40):
        t = p3dof.Target(*rng.uniform([-0.1, -0.6, -0.6], [0.1, 0.6, 0.6]))
        r = s.step(t, 3.0)
        _check_step(s, prev, r, 3.0)
        knees = np.degrees(r.knee_angles)
        assert np.all((knees > 20) & (knees < 160)), knees
        prev = r.motor_angles
    r = s.step(p3dof.Target(0.01, 0.0, 0.0), 0.01)
    assert r.fallback == "" or np.isfinite(r.motor_angles).all()


@pytest.mark.parametrize("name", NAMES)
def test_after_a_huge_target_the_next_steps_work(name, capfd):
    s = _solver(name)
    for t in (p3dof.Target(1.7e308, 0, 0), p3dof.Target(0, -1.7e308, 1.7e308), p3dof.Target(1e300, 1e300, 1e300)):
        r = s.step(t, 0.01)
        assert np.isfinite(r.motor_angles).all()
    target = p3dof.Target(0.02, 0.05, -0.03)
    for _ in range(300):
        r = s.step(target, 0.01)
        if r.converged:
            break
    assert r.converged, (name, r.task_error)
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)  # no solver library prints


@pytest.mark.parametrize("name", NAMES)
def test_backend_failures_are_p3dof_errors_and_the_state_survives(name, monkeypatch):
    s = _solver(name)
    s.step(p3dof.Target(0.01), 0.01)
    before = s.q

    def boom(*a, **k):
        raise ValueError("library exploded")  # what osqp/numpy raise

    monkeypatch.setattr(s, "_propose", boom)
    if hasattr(s, "_clamped_step"):  # the closed form's own paths fail the same way
        monkeypatch.setattr(s, "_clamped_step", boom)
        monkeypatch.setattr(s.platform, "inverse", boom)
    with pytest.raises(p3dof.SolverError, match="library exploded"):
        s.step(p3dof.Target(0.02), 0.01)
    np.testing.assert_array_equal(s.q, before)
    monkeypatch.undo()
    r = s.step(p3dof.Target(0.02), 0.01)
    assert np.isfinite(r.motor_angles).all()


def test_newton_on_jumping_targets_does_not_raise():
    s = solvers.create("newton")
    rng = np.random.default_rng(3)
    failures = 0
    for _ in range(150):
        t = p3dof.Target(*rng.uniform([-0.06, -0.3, -0.3], [0.06, 0.3, 0.3]))
        try:
            s.step(t, 0.05)
        except p3dof.AssemblyError:
            failures += 1
    assert failures == 0


# --------------------------------------------------------------------------- decoders

nasty = st.sampled_from([math.nan, math.inf, -math.inf, 1e39, -1e39, 0.0])


def _assert_decodes_or_rejects(fn, data: bytes) -> None:
    try:
        s = fn(data)
    except TelemetryError:
        return
    if not isinstance(s, TelemetrySample):  # the AC handshake decodes to session info
        assert isinstance(s, dict)
        return
    # a decoded sample either validates or is rejected by validate with a reason
    try:
        validate(s)
    except TelemetryError as e:
        assert e.reason in ("nonfinite", "out_of_range", "time_backwards", "bad_state", "malformed")


DECODERS = {
    "forza": (forza.decode_forza, forza.encode_forza(ts_ms=1000, accel_xyz=(1.0, 2.0, 3.0))),
    "outsim": (outsim.decode_outsim, outsim.encode_outsim(1000, accel=(1.0, 2.0, 3.0))),
    "ac-carinfo": (lambda d: ac.decode_ac_carinfo(d, 1.0), ac.encode_ac_carinfo(20.0, (0.1, 0.2, 0.3))),
    "ac-physics": (lambda d: ac.decode_ac_physics(d, 1.0), bytes(ac.AC_PHYSICS.size)),
    "ac-handshake": (ac.decode_ac_handshake, ac.encode_ac_handshake()),
}


@pytest.mark.parametrize("kind", DECODERS)
@settings(max_examples=150, deadline=None)
@given(data=st.binary(max_size=700))
def test_decoders_on_random_bytes(kind, data):
    fn, _ = DECODERS[kind]
    _assert_decodes_or_rejects(fn, data)  # anything else (struct.error, ValueError) fails the test


@pytest.mark.parametrize("kind", DECODERS)
@settings(max_examples=150, deadline=None)
@given(flips=st.lists(st.integers(0, 10_000), min_size=1, max_size=8))
def test_decoders_on_bit_flips(kind, flips):
    fn, good = DECODERS[kind]
    b = bytearray(good)
    for f in flips:
        b[(f // 8) % len(b)] ^= 1 << (f % 8)
    _assert_decodes_or_rejects(fn, bytes(b))


@pytest.mark.parametrize("kind", ["forza", "outsim", "ac-carinfo", "ac-physics"])
@settings(max_examples=200, deadline=None)
@given(offset=st.integers(0, 700), value=nasty)
def test_decoders_with_nan_inf_in_every_float_field(kind, offset, value):
    fn, good = DECODERS[kind]
    b = bytearray(good)
    off = (offset // 4) * 4 % max(4, len(b) - 3)
    struct.pack_into("<f", b, off, value) if abs(value) < 3.4e38 or not math.isfinite(value) else None
    _assert_decodes_or_rejects(fn, bytes(b))


def test_outsim_infinite_heading_is_a_counted_rejection():
    pkt = outsim.encode_outsim(1000, hpr=(math.inf, 0.0, 0.0))
    with pytest.raises(TelemetryError) as ei:
        outsim.decode_outsim(pkt)
    assert ei.value.reason == "nonfinite"


# ------------------------------------------------------------------------- frame parser


@settings(max_examples=300, deadline=None)
@given(chunks=st.lists(st.binary(max_size=80), max_size=12))
def test_parser_on_random_bytes_never_raises(chunks):
    p = P.Parser()
    for c in chunks:
        for f in p.feed(c):
            assert 0 <= f.seq <= 255 and len(f.payload) <= P.MAX_PAYLOAD


@settings(max_examples=200, deadline=None)
@given(pre=st.binary(max_size=60), post=st.binary(max_size=60), seq=st.integers(0, 255))
def test_parser_finds_a_frame_between_garbage(pre, post, seq):
    frame = P.encode_setpoint(seq, (1, -2, 3))
    got = P.Parser().feed(pre + frame + post)
    assert any(f.type == P.MsgType.SETPOINT and f.seq == seq and f.payload == frame[5:-2] for f in got)


@pytest.mark.parametrize(
    "call",
    [
        lambda: P.encode_setpoint(1, (float("nan"), 0, 0)),
        lambda: P.encode_setpoint(1, (40000, 0, 0)),
        lambda: P.Config(max_speed=float("nan")).payload(),
        lambda: P.Config(steps_per_rev=0).payload(),
        lambda: P.Config(microsteps=3).payload(),
        lambda: P.HelloReply(1, (0, 1, 0), 70000, 3).encode(1),
        lambda: P.encode_frame(P.MsgType.ACK, 300, b""),
        lambda: P.decode_ack(b""),
        lambda: P.decode_nack(b"\x01"),
        lambda: P.decode_nack(b"\x01\x02\x63"),
    ],
)
def test_encoders_and_decoders_raise_protocol_error(call):
    with pytest.raises(P.ProtocolError):
        call()


# ---------------------------------------------------------------------------- recordings


def test_recordings_round_trip_exactly_for_long_sessions(tmp_path):
    from p3dof.telemetry import read_recording, write_recording
    from p3dof.telemetry.sample import TelemetrySample as S

    t0 = 4.0e6 + 1.0 / 3.0  # a long session: 6 significant digits would collapse these
    samples = [
        S(t0 + i * 0.001, (0.1 + i * 1e-9, -2.0 / 3.0, 9.81), (1e-7, 0.0, 0.0), (0.0, 0.0, 3.0), 12.3) for i in range(5)
    ]
    for name in ("r.csv", "r.csv.gz"):
        write_recording(tmp_path / name, samples)
        back, rej = read_recording(tmp_path / name)
        assert not rej and [s.as_row() for s in back] == [s.as_row() for s in samples]


def test_recordings_keep_the_optional_fields_and_read_old_files(tmp_path):
    from p3dof.telemetry import read_recording, write_recording
    from p3dof.telemetry.sample import TelemetrySample as S

    samples = [
        S(0.0, speed=10.0, rpm=6500.5, gear=3, suspension=(0.01, -0.002, 0.0, 1e-5), surface=1),
        S(0.01, speed=10.0),  # a game that sends none of them
        S(0.02, speed=10.0, gear=-1),
    ]
    write_recording(tmp_path / "r.csv", samples)
    back, rej = read_recording(tmp_path / "r.csv")
    assert not rej and back == samples
    # a recording from before the optional columns (or another tool): the fields are None
    lines = (tmp_path / "r.csv").read_text().splitlines()
    header = next(ln for ln in lines if not ln.startswith("#"))
    keep = len(header.split(",")) - 7
    old = [ln if ln.startswith("#") else ",".join(ln.split(",")[:keep]) for ln in lines]
    (tmp_path / "old.csv").write_text("\n".join(old) + "\n")
    back, rej = read_recording(tmp_path / "old.csv")
    assert not rej and [b.rpm for b in back] == [None] * 3 and back[0].as_row() == samples[0].as_row()
    # a garbled optional cell rejects that row, counted; the others read
    bad = [ln.replace("6500.5", "fast") for ln in lines]
    (tmp_path / "bad.csv").write_text("\n".join(bad) + "\n")
    back, rej = read_recording(tmp_path / "bad.csv")
    assert rej == {"malformed_row": 1} and back == samples[1:]


def test_a_live_source_that_stays_silent_is_announced():
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.telemetry import open_source

    notes: list[str] = []
    src = open_source("forza://127.0.0.1:0")
    pipe = Pipeline(src, notice=notes.append, notice_interval=0.4)
    rep = pipe.run_realtime(duration=1.3)
    assert len(notes) >= 2 and all(n.startswith("waiting for Forza (Data Out) on UDP 127.0.0.1:") for n in notes)
    assert rep.summary.telemetry["accepted"] == 0 and rep.summary.limit_violations == 0


def test_allow_empty_accepts_a_run_without_telemetry(capsys):
    from p3dof.cli import main

    assert main(["run", "--source", "forza://127.0.0.1:0", "--duration", "0.3"]) == 5
    assert "no telemetry received" in capsys.readouterr().err
    assert main(["run", "--source", "forza://127.0.0.1:0", "--duration", "0.3", "--allow-empty"]) == 0


def test_csv_fields_are_plain_numbers_for_numpy_values():
    from p3dof.outputs import fmt

    assert fmt(np.float64(-0.1)) == "-0.1" and fmt(np.int64(3)) == "3" and fmt(np.bool_(True)) == "1"
    assert float(fmt(np.float32(0.1))) == float(np.float32(0.1)) and fmt(True) == "1" and fmt("x") == "x"
