"""Runtime commands: ``demo``, ``run``, ``record``, ``fake-ac``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from ..pipeline import RunSummary


def print_summary(s: RunSummary, title: str = "p3dof run summary") -> None:
    print(title)
    print(f"  source {s.source} -> solver {s.solver} -> {s.sink} at {s.rate_hz:g} Hz")
    print(f"  samples: {s.samples} control ticks ({s.active_samples} driven by telemetry)")
    tel = s.telemetry
    rej = ", ".join(f"{k} {v}" for k, v in tel["rejected"].items()) or "none"
    print(f"  telemetry: {tel['accepted']} accepted of {tel['received']} received; rejected: {rej}")
    for name, mm in s.motors_deg.items():
        print(f"  {name}: min {mm['min']:+7.2f} deg  max {mm['max']:+7.2f} deg")
    print(
        f"  saturated samples: {s.samples_saturated} "
        "(soft-limited: beyond the knee of the way to the workspace edge, compressed, never outside)"
    )
    print(f"  limit violations: {s.limit_violations}   rate violations: {s.rate_violations}")
    print(f"  watchdog trips: {s.watchdog_trips}   overruns: {s.overruns}")
    print(
        f"  loop latency p50 {s.latency_ms_p50:.3f} ms, p99 {s.latency_ms_p99:.3f} ms; "
        f"real-time factor {s.real_time_factor:.1f}x ({s.sim_time_s:.2f} s in {s.wall_time_s:.2f} s)"
    )
    if s.tracking_rms_deg is not None:
        print(f"  stepper tracking RMS error {s.tracking_rms_deg:.3f} deg with gain k = {s.motor_gain_k:g}")
    if s.gain_k_rms_deg:
        study = ", ".join(f"k={k}: {v:.3f}" for k, v in s.gain_k_rms_deg.items())
        print(f"  gain k study (RMS tracking error, deg): {study}")
    dev = s.device
    if dev:
        print(
            f"  device: {dev.get('setpoints_sent')} setpoints sent, {dev.get('device_accepted')} accepted, "
            f"{dev.get('device_rejected')} rejected, {dev.get('device_lost')} frames lost, "
            f"{dev.get('device_crc_errors')} CRC errors, {dev.get('superseded')} superseded, "
            f"{dev.get('reconnects')} reconnects"
        )
    for f in s.files:
        print(f"  wrote {f}")


def _run_pipeline(args: argparse.Namespace, source_url: str, offline: bool) -> int:
    from ..cueing import load_profile
    from ..pipeline import Pipeline, gain_study
    from ..sinks import SimulatedMotors, Sink, create_sink
    from ..telemetry import open_source
    from ..viz import write_outputs

    profile = load_profile(args.profile)
    source = open_source(source_url)
    sink: Sink = create_sink("device", args.device) if args.device else SimulatedMotors()
    pipe = Pipeline(source, sink, solver=args.solver, profile=profile, rate=args.rate, watchdog_timeout=args.watchdog)
    if offline and source.replay and not args.device:
        report = pipe.run_offline(duration=args.duration, progress=not args.json and sys.stderr.isatty())
    else:
        report = pipe.run_realtime(duration=args.duration)
    summary = report.summary
    if args.out:
        files = write_outputs(report, args.out, pipe.limit, pipe.k)
        summary.files = [str(f) for f in files]
    if offline:
        settings = sink.settings if isinstance(sink, SimulatedMotors) else None
        summary.gain_k_rms_deg = {f"{g.k:g}": g.rms_deg for g in gain_study(report, pipe.limits, settings=settings)}
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2, default=float))
    else:
        print_summary(summary, "p3dof demo summary" if offline else "p3dof run summary")
    return 3 if summary.limit_violations + summary.rate_violations else 0


def cmd_demo(args: argparse.Namespace) -> int:
    return _run_pipeline(args, "sample", offline=True)


def cmd_run(args: argparse.Namespace) -> int:
    return _run_pipeline(args, args.source, offline=False)


def cmd_record(args: argparse.Namespace) -> int:
    from ..telemetry import open_source, record, write_recording

    src = open_source(args.source)
    samples = record(src, args.duration)
    n = write_recording(args.out, samples, comment=f"recorded from {args.source}")
    print(f"wrote {args.out}: {n} samples ({src.stats.rejected_total} rejected)", file=sys.stderr)
    return 0


def cmd_fake_ac(args: argparse.Namespace) -> int:
    from ..telemetry.fake_ac import FakeACServer

    srv = FakeACServer(args.host, args.port, rate=args.rate)
    print(f"fake Assetto Corsa server replaying the bundled session at {args.rate:g} Hz; connect with:", flush=True)
    print(f"  p3dof run --source {srv.url}", flush=True)
    srv.start()
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    return 0


def _add_run_args(p: argparse.ArgumentParser, with_source: bool) -> None:
    from ..telemetry import SOURCES

    if with_source:
        p.add_argument(
            "--source",
            required=True,
            metavar="URL",
            help="telemetry source URL; schemes: " + ", ".join(SOURCES.names()),
        )
        p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    else:
        p.add_argument("--duration", type=float, metavar="S", help="replay only the first S seconds")
    p.add_argument("--device", metavar="URL", help="send to a device (serial path, socket://HOST:PORT, loop://)")
    p.add_argument("--solver", default="closed-form", metavar="NAME", help="IK backend (default closed-form)")
    p.add_argument("--profile", metavar="FILE", help="cueing profile TOML (default: bundled)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="control rate [Hz] (default 100)")
    p.add_argument(
        "--watchdog",
        type=float,
        default=0.5,
        metavar="S",
        help="no valid telemetry for S seconds (or the game paused) -> ease home (default 0.5)",
    )
    p.add_argument("--out", metavar="DIR", help="write motors.csv and the figures here")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("demo", help="replay the bundled 50 s session through the whole pipeline (simulated motors)")
    _add_run_args(p, with_source=False)
    p.set_defaults(func=cmd_demo, out_default="demo-out")

    p = sub.add_parser("run", help="live: telemetry source -> cueing -> IK -> motors (Ctrl-C parks)")
    _add_run_args(p, with_source=True)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("record", help="record a telemetry source to a CSV recording")
    p.add_argument("--source", required=True, metavar="URL", help="any source URL (see `p3dof run --help`)")
    p.add_argument("--out", required=True, metavar="FILE", help="output CSV (.csv or .csv.gz)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("fake-ac", help="a fake Assetto Corsa UDP telemetry server (replays the bundled session)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=9996, help="UDP port (default 9996)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="packet rate [Hz]")
    p.set_defaults(func=cmd_fake_ac)
