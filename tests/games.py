"""Helpers shared by the game tests (tests/telemetry/, tests/controllers/): live runs over UDP from
a fake game, the brake-then-turn check of a run, runs side by side on threads."""

import math
import socket

import numpy as np

from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import GameState, TelemetrySample, open_source


def _udp_run(url, sender, duration=3.0, **kw):
    src = open_source(url)
    pipe = Pipeline(src, rate=100, **kw)
    sender.start()
    try:
        rep = pipe.run_realtime(duration=duration)
    finally:
        sender.stop()
    return rep


def _free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _constant(accel, state=GameState.DRIVING, T=6.0, dt=0.01):
    return [TelemetrySample(i * dt, accel, (0, 0, 0), (0, 0, 0), 20.0, state) for i in range(int(T / dt))]


def _check_brake_then_turn(game, rep, min_accepted=250, min_rejected=8):
    """The checks of one brake-then-turn run; a list of what failed (empty: all good).

    The phases are found by what the seat was given (the telemetry in use at each tick: ax -7 is
    braking, ay +7 the left turn), never by wall-clock windows: the sender and the pipeline start at
    different moments, and on a loaded machine the offset is large. Counts are of messages and only
    need to show the traffic got through (``min_accepted`` / ``min_rejected`` cap the demand: at most
    30 samples and one counted rejection are required)."""
    s = rep.summary
    bad = []
    if s.telemetry["accepted"] < min(min_accepted, 30):
        bad.append(f"{game}: accepted {s.telemetry}")
    if min_rejected and sum(s.telemetry["rejected"].values()) < 1:
        bad.append(f"{game}: garbage not counted {s.telemetry}")
    if s.limit_violations or s.rate_violations:
        bad.append(f"{game}: violations {s.limit_violations} {s.rate_violations}")
    act = rep.active
    for name, sel, check in (
        ("braking", act & (rep.telemetry[:, 0] < -6.0), lambda r, p: p > math.radians(2) and abs(r) < 0.5 * p),
        ("left turn", act & (rep.telemetry[:, 1] > 6.0), lambda r, p: r > math.radians(2)),
    ):
        idx = np.flatnonzero(sel)
        if len(idx) < 10:
            bad.append(f"{game}: {name}: only {len(idx)} driven ticks saw it")
            continue
        late = idx[len(idx) // 2 :]  # the settled half of the phase (the tilt is rate-limited)
        roll, pitch = rep.target[late, 1].mean(), rep.target[late, 2].mean()
        if not check(roll, pitch):  # braking: + pitch (nose down); left turn: + roll (right side down)
            bad.append(f"{game}: {name} roll {roll:.4f} pitch {pitch:.4f}")
    return bad


def run_concurrently(runs):
    """Run ``{name: callable -> RunReport}`` on threads at once (the runs mostly sleep between ticks,
    so side by side they take the time of one); the reports by name (an exception: re-raised)."""
    import threading

    out, errors = {}, {}

    def work(name, fn):
        try:
            out[name] = fn()
        except BaseException as e:  # reported below with the game's name
            errors[name] = e

    threads = [threading.Thread(target=work, args=kv) for kv in runs.items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        name, e = next(iter(errors.items()))
        raise AssertionError(f"{name}: {e!r}") from e
    return out
