"""Run commands: ``demo``, ``run`` and ``assess`` (a run assembled by
:class:`p3dof.runtime.session.Session`, then its files, reports and summary)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from p3dof.cli._common import (
    EXIT_DEVICE,
    EXIT_LIMITS,
    EXIT_NO_TELEMETRY,
    EXIT_OK,
    add_rig_arg,
    positive,
    ranged,
    rig_from_args,
    say,
)
from p3dof.cli.runtime import _recording_url, add_view_host_arg, open_recording_source, view_address
from p3dof.exceptions import InvalidInputError
from p3dof.runtime.report import RunSummary
from p3dof.telemetry.auto import AutoSource

if TYPE_CHECKING:
    from p3dof.cueing import Profile
    from p3dof.cueing.perception import CueingQuality
    from p3dof.model.rig import Rig
    from p3dof.runtime.controls import Controls
    from p3dof.runtime.pipeline import Observer, Pipeline
    from p3dof.runtime.report import RunReport
    from p3dof.sizing.report import TorqueReport
    from p3dof.telemetry.base import Source
    from p3dof.view.hub import ViewHub
    from p3dof.view.server import ViewServer

__all__ = ["add_parsers", "cmd_assess", "cmd_demo", "cmd_run", "print_summary", "run_story"]


_ENDED = {
    "end of recording": "at the end of the recording",
    "duration": "after the requested duration",
    "signal": "by a signal (Ctrl-C / SIGTERM / SIGHUP): parked and written",
    "device lost": "because the device was lost",
    "stopped": "on request",
}


def run_story(s: RunSummary, most: int = 12) -> list[str]:
    """How the run went, in a few lines: why it ended, how long the telemetry drove the seat, an
    e-stop that stayed latched, and the events (e-stops, pauses, parks, telemetry lost) with times."""
    out = [
        f"ended {_ENDED.get(s.ended_by, s.ended_by)} at {s.sim_time_s:.1f} s; the telemetry drove the seat for "
        f"{s.driven_s:.1f} s"
    ]
    if s.estop_latched_at_s is not None:
        out.append(
            f"E-STOP latched at {s.estop_latched_at_s:.1f} s and never reset: the motors held there, nothing was "
            "commanded after it and the seat was not parked"
        )
    if s.device_lost_at_s is not None:
        out.append(f"DEVICE LOST at {s.device_lost_at_s:.2f} s: the state of the platform is unknown")
    shown = [e for e in s.events if not (e["event"] == "telemetry driving" and e["t_s"] == 0.0)]
    if shown:
        items = [f"{e['t_s']:.2f} s {e['event']}" for e in shown[:most]]
        more = f" (+{len(shown) - most} more in the JSON summary)" if len(shown) > most else ""
        out.append("events: " + "; ".join(items) + more)
    return out


def print_summary(
    s: RunSummary,
    title: str = "p3dof run summary",
    quality: CueingQuality | None = None,
    torque: TorqueReport | None = None,
) -> None:
    """The run summary for people (``--json`` prints :meth:`RunSummary.as_dict` instead)."""
    print(title)
    print(f"  source {s.source} -> solver {s.solver} -> {s.sink} at {s.rate_hz:g} Hz")
    if s.game:
        print(f"  game: {s.game}")
    for line in run_story(s):
        print("  " + line)
    print(f"  samples: {s.samples} control ticks ({s.active_samples} driven by telemetry)")
    tel = s.telemetry
    rej = ", ".join(f"{k} {v}" for k, v in tel["rejected"].items()) or "none"
    print(f"  telemetry: {tel['accepted']} accepted of {tel['received']} received; rejected: {rej}")
    for name, mm in s.motors_deg.items():
        print(f"  {name}: min {mm['min']:+7.2f} deg  max {mm['max']:+7.2f} deg")
    dt = 1.0 / s.rate_hz if s.rate_hz else 0.0
    print(
        f"  time in the soft-limit zone: {s.soft_limit_ticks * dt:.1f} s ({s.soft_limit_ticks} ticks: near the "
        f"workspace edge, compressed smoothly); beyond the edge (compressed inside): {s.beyond_edge_ticks * dt:.1f} s"
    )
    if s.cueing:
        c = s.cueing
        print(
            f"  MPC cueing: {c['solves']:.0f} solves, solve time p50 {c['solve_ms_p50']:.2f} ms, p99 "
            f"{c['solve_ms_p99']:.2f} ms; {c['fallbacks']:.0f} fallbacks to the classical washout"
        )
    print(f"  limit violations: {s.limit_violations}   rate violations: {s.rate_violations}")
    print(f"  watchdog trips: {s.watchdog_trips}   overruns: {s.overruns}   solver failures: {s.solver_failures}")
    print(
        f"  loop latency p50 {s.latency_ms_p50:.3f} ms, p99 {s.latency_ms_p99:.3f} ms, max {s.latency_ms_max:.3f} ms; "
        f"real-time factor {s.real_time_factor:.1f}x ({s.sim_time_s:.2f} s in {s.wall_time_s:.2f} s)"
    )
    if s.datagram_latency:
        d = s.datagram_latency
        print(
            f"  latency datagram -> {d['to']}: p50 {d['p50_ms']:.2f} ms, p99 {d['p99_ms']:.2f} ms, "
            f"max {d['max_ms']:.2f} ms ({d['n']} datagrams; arrival stamped by the "
            f"{'kernel' if d['clock'] == 'kernel' else 'reader'})"
        )
    if s.tracking_rms_deg is not None:
        if s.sink == "simulated":
            print("  what the simulated steppers did (an ideal stepper model: it never misses a step):")
        print(f"  stepper tracking RMS error {s.tracking_rms_deg:.3f} deg with gain k = {s.motor_gain_k:g}")
    if s.gain_k_rms_deg:
        study = ", ".join(f"k={k}: {v:.3f}" for k, v in s.gain_k_rms_deg.items())
        print(f"  gain k study (RMS tracking error, deg): {study}")
    dev = s.device
    if dev and "setpoints_sent" not in dev:  # a controller sink (SMC3, output strings): its own counters
        print(f"  {s.sink}: " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in dev.items() if v is not None))
    elif dev:
        print(
            f"  device: {dev.get('setpoints_sent')} setpoints sent, {dev.get('device_accepted')} accepted, "
            f"{dev.get('device_rejected')} rejected, {dev.get('device_lost')} frames lost, "
            f"{dev.get('device_crc_errors')} CRC errors, {dev.get('superseded')} superseded, "
            f"{dev.get('reconnects')} reconnects, {dev.get('retries')} command retries"
        )
    if quality is not None:
        for line in quality.lines():
            print("  " + line)
    if torque is not None:
        print("  what the real motor would do (its torque demand against the motor's curve, p3dof.sizing.torque):")
        for line in torque.lines():
            print("  " + line)
    for f in s.files:
        print(f"  wrote {f}")


def _run_pipeline(args: argparse.Namespace, source_url: str, offline: bool, title: str | None = None) -> int:
    from p3dof.outputs import check_output_dir
    from p3dof.runtime.session import Session

    out = check_output_dir(args.out) if args.out else None  # before anything runs
    if getattr(args, "realtime", False):
        from p3dof.runtime.realtime import realtime_priority

        for line in realtime_priority():
            say(f"realtime: {line}")
    rig = rig_from_args(args)
    device = rig.link.port if args.device == "rig" else args.device
    if args.device == "rig" and not device:
        raise InvalidInputError("--device", "rig", "the rig file has no [link] port; give --device URL")
    view_addr = getattr(args, "view", None)
    controls: Controls | None = None
    hub = status_line = server = None
    observers: list[Observer] = []
    if view_addr is not None:
        from p3dof.runtime.controls import Controls
        from p3dof.view.hub import ViewHub

        controls, hub = Controls(), ViewHub()
        observers.append(hub)
    elif not offline and not args.json:
        from p3dof.view.terminal import TerminalStatus

        status_line = TerminalStatus()
        observers.append(status_line)
    session = Session.from_rig(
        rig,
        source_url,
        device or None,
        profile=args.profile,
        solver=args.solver,
        rate=args.rate,
        watchdog_timeout=args.watchdog,
        ramp_time=args.ramp,
        grace=args.device_grace,
        out=out,
        pose_out=getattr(args, "pose_out", None),
        controls=controls,
        observers=observers,
        notice=say,
    )
    pipe, source, pose_out = session.pipeline, session.source, session.pose_out
    if hub is not None and pose_out is not None:
        hub.status_parts["pose_out"] = pose_out.status
    try:
        if hub is not None and controls is not None:
            server = _start_view(args, pipe, hub, controls, rig, source_url)
        if isinstance(source, AutoSource) and session.game_profiles is not None:
            _on_detect(source, pipe, session.game_profiles, args, rig, server)
        report = session.run(
            args.duration, offline=offline and server is None, progress=not args.json and sys.stderr.isatty()
        )
    except BaseException:
        if server is not None:
            server.stop()
        raise
    finally:
        session.close()
        if status_line is not None:
            status_line.close()
        if pose_out is not None and not args.json:
            say(pose_out.describe())
    quality: CueingQuality | None = None
    torque: TorqueReport | None = None
    try:
        code, quality, torque = _report_run(args, report, pipe, rig, out, offline, source, source_url, title)
    except BaseException:  # a signal while the figures are written, or an error: no lingering
        if server is not None:
            server.stop()
        raise
    if server is not None:
        _close_view(server, args, report.summary, offline, quality, torque)
    return code


def _close_view(
    server: ViewServer,
    args: argparse.Namespace,
    summary: RunSummary,
    offline: bool,
    quality: CueingQuality | None,
    torque: TorqueReport | None,
) -> None:
    """Tell the page the run has finished (why, how it went, the files), then keep serving it until
    Ctrl-C with ``--view-linger`` (``demo --view`` does by default), else stop after a moment (the
    page gets the "finished" frame first)."""
    import time

    story = run_story(summary)
    if quality is not None:
        story.append(
            f"cueing score {quality.score:+.3f}" + (f" (PARTIAL: {quality.partial})" if quality.partial else "")
        )
    if torque is not None and torque.verdict:
        story.append(f"the real motor: {torque.verdict}")
    reason = "e-stop" if summary.estop_latched_at_s is not None else summary.ended_by
    try:
        server.finish(reason, story, summary.as_dict(), summary.files)
        linger = args.view_linger if getattr(args, "view_linger", None) is not None else offline
        if linger and summary.ended_by != "signal":  # Ctrl-C / SIGTERM ends the command, not only the run
            say(f"the run has finished; the view stays at {server.url} until Ctrl-C")
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                pass
        else:
            time.sleep(3.0 / server.fps + 0.3)  # the page's last frames say "finished"
    finally:
        server.stop()


def _report_run(
    args: argparse.Namespace,
    report: RunReport,
    pipe: Pipeline,
    rig: Rig,
    out: Path | None,
    offline: bool,
    source: Source,
    source_url: str,
    title: str | None,
) -> tuple[int, CueingQuality | None, TorqueReport | None]:
    """After a run: the files, the gain study, the cueing and torque reports, the summary printed;
    (exit status, quality report, torque report)."""
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.studies.gains import gain_study
    from p3dof.view.plots import write_outputs

    summary = report.summary
    if isinstance(source, AutoSource) and source.chosen_url:  # --source auto: the game it found
        summary.source = f"auto -> {source.chosen_url}"
    if out is not None:
        files = write_outputs(report, out, pipe.limit, pipe.k, motors_csv=False)
        if len(report.t):
            from p3dof.view.replay import write_replay_html

            html_title = f"p3dof {'demo' if offline else 'run'}: {source_url} -> {pipe.solver_name}"
            files.append(
                write_replay_html(
                    Path(out, "replay.html"), report.t, report.actual, report.target, pipe.platform, title=html_title
                )
            )
        from p3dof.view.replay import write_run_record

        info = {"source": source_url, "solver": pipe.solver_name, "rate_hz": pipe.rate, "sink": pipe.sink.name}
        files += write_run_record(out, report, rig, pipe.platform, info)
        summary.files = [str(f) for f in files]
    if offline:
        settings = pipe.sink.settings if isinstance(pipe.sink, SimulatedMotors) else None
        summary.gain_k_rms_deg = {f"{g.k:g}": g.rms_deg for g in gain_study(report, pipe.limits, settings=settings)}
    quality = torque = None
    if (offline or out is not None) and report.active.any() and len(report.t) >= 3:
        quality = _quality(report, pipe, out, summary)
        torque = _torque(
            report,
            rig,
            out,
            summary,
            getattr(args, "payload_kg", None),
            getattr(args, "com_height_m", None),
            getattr(getattr(pipe.sink, "device", None), "max_step_rate", None),
        )
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2, default=float))
    else:
        print_summary(summary, title or ("p3dof demo summary" if offline else "p3dof run summary"), quality, torque)
    if summary.device_lost_at_s is not None:
        say(f"error: device lost at t = {summary.device_lost_at_s:.2f} s; platform state unknown")
        return EXIT_DEVICE, quality, torque
    if summary.limit_violations + summary.rate_violations:
        return EXIT_LIMITS, quality, torque
    if summary.telemetry["accepted"] == 0 and not getattr(args, "allow_empty", False):
        tel = summary.telemetry
        what = (
            f"no usable telemetry from {source.description}: {tel['received']} received, all rejected "
            f"({', '.join(f'{k} {v}' for k, v in tel['rejected'].items())})"
            if tel.get("received")
            else f"no telemetry received from {source.description}"
        )
        say(f"warning: {what} (exit {EXIT_NO_TELEMETRY}; --allow-empty accepts it)")
        return EXIT_NO_TELEMETRY, quality, torque
    return EXIT_OK, quality, torque


def _quality(report: RunReport, pipe: Pipeline, out: str | Path | None, summary: RunSummary) -> CueingQuality:
    """The cueing-quality report of a run (into the summary; ``perception.png`` with ``out``)."""
    from p3dof.cueing.perception import assess_report, plot_perception

    q = assess_report(report, pipe.platform)
    summary.perception = q.as_dict()
    if out is not None:
        summary.files.append(str(plot_perception(q, Path(out, "perception.png"))))
    return q


def _torque(
    report: RunReport,
    rig: Rig,
    out: str | Path | None,
    summary: RunSummary,
    payload_kg: float | None = None,
    com_height_m: float | None = None,
    device_step_rate: int | None = None,
) -> TorqueReport:
    """The motor-torque report of a run's actual angles (into the summary; ``torque.png`` with ``out``),
    judged against the device's step rate from its HELLO when a device said one (protocol v2),
    else the rig's ``[motor] max_step_rate_hz``."""
    from p3dof.sizing.torque import assess_run, plot_torque

    if device_step_rate:
        tr = assess_run(
            report, rig, payload_kg, com_height_m, max_step_rate=device_step_rate, step_rate_source="the device's HELLO"
        )
    else:
        tr = assess_run(report, rig, payload_kg, com_height_m)
    summary.torque = tr.as_dict()
    if out is not None:
        summary.files.append(str(plot_torque(tr, Path(out, "torque.png"))))
    return tr


def _profile_target(args: argparse.Namespace, rig: Rig, source_url: str) -> tuple[str | Path | None, tuple[str, ...]]:
    """Where the view's "save to profile" writes: the --profile file, the rig's profile file, the
    rig file's own inline profile table (the source's ``[cueing.sources.SCHEME]`` or
    ``[cueing.profile]``), else None (./p3dof-profile.toml)."""
    from p3dof.telemetry import scheme_of

    chosen = args.profile or rig.profile_for(source_url)
    prof: str | Path | None = chosen if isinstance(chosen, (str, Path)) else None
    table: tuple[str, ...] = ()
    if isinstance(chosen, dict) and rig.path is not None:
        scheme = scheme_of(source_url)
        prof = rig.path
        table = ("cueing", "sources", scheme) if scheme in rig.cueing_by_source else ("cueing", "profile")
    return prof, table


def _on_detect(
    source: AutoSource,
    pipe: Pipeline,
    profiles: dict[str, Profile],
    args: argparse.Namespace,
    rig: Rig,
    server: ViewServer | None,
) -> None:
    """When ``--source auto`` finds the game: say which and where, apply the rig's
    ``[cueing.sources.SCHEME]`` profile of that game, and name it in the live view."""
    from p3dof.telemetry import scheme_of

    def found(src: AutoSource) -> None:
        assert src.chosen_url is not None  # it has found one
        scheme = scheme_of(src.chosen_url)
        say(f"auto: found {src.game} on {src.where} ({src.chosen_url}); ignoring the other games until the run ends")
        if scheme in profiles:
            pipe.set_profile(profiles[scheme])
            say(f"auto: cueing profile [cueing.sources.{scheme}] of the rig")
        if server is not None:
            server.info["game"] = src.game
            server.info["source"] = f"auto -> {src.chosen_url}"
            prof, table = _profile_target(args, rig, src.chosen_url)
            if prof is not None:
                server.profile_path = Path(prof)
            server.profile_table = table

    source.on_detect.append(found)


def _start_view(
    args: argparse.Namespace, pipe: Pipeline, hub: ViewHub, controls: Controls, rig: Rig, source_url: str
) -> ViewServer:
    """Start the live view beside ``pipe`` and print its URL."""
    from p3dof.view.server import ViewServer

    hub.pipeline = pipe
    prof, table = _profile_target(args, rig, source_url)
    server = ViewServer(
        hub,
        controls,
        args.view,
        token=args.view_token,
        allowed_hosts=args.view_host,
        platform=pipe.platform,
        profile_path=prof,
        profile_table=table,
        info={
            "mode": "live",
            "source": source_url,
            "solver": pipe.solver_name,
            "sink": pipe.sink.name,
            "rate_hz": pipe.rate,
            "rig": str(rig.path) if rig.path is not None else "Table I (default)",
        },
    )
    url = server.start()
    say(f"live view: {url}  (open it in a browser; Esc or the red button there is an e-stop)")
    if server.token is not None and not args.view.loopback:
        say("the view is reachable from other machines: the token in the URL is needed for every control")
    return server


def cmd_demo(args: argparse.Namespace) -> int:
    return _run_pipeline(args, "sample", offline=True)


def cmd_run(args: argparse.Namespace) -> int:
    return _run_pipeline(args, args.source, offline=False)


def cmd_assess(args: argparse.Namespace) -> int:
    """A recording through the cueing, IK and motor model, offline, with the cueing-quality report."""
    open_recording_source(args.recording)  # the same refusal as size and tune for a recording without samples
    return _run_pipeline(args, _recording_url(args.recording), offline=True, title="p3dof assess summary")


def _add_run_args(p: argparse.ArgumentParser, with_source: bool) -> None:
    from p3dof.telemetry import SOURCES

    if with_source:
        p.add_argument(
            "--source",
            required=True,
            metavar="URL",
            help="telemetry source URL; schemes: " + ", ".join(SOURCES.names()),
        )
        p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
        p.add_argument(
            "--allow-empty", action="store_true", help=f"exit 0 even if no telemetry arrived (else {EXIT_NO_TELEMETRY})"
        )
    else:
        p.add_argument("--duration", type=positive, metavar="S", help="replay only the first S seconds")
    p.add_argument(
        "--device",
        metavar="URL",
        nargs="?",
        const="rig",
        help="send to a device (a serial port: COM3 on Windows, /dev/ttyACM0 on Linux, /dev/cu.usbmodem* on macOS; "
        "socket://HOST:PORT, loop://), or to a controller that reads output "
        "strings (serial-string://PORT?format=..., udp-string://HOST:PORT?format=...), an SMC3 board (smc3://PORT); "
        "--device alone: the rig's [link] port",
    )
    p.add_argument(
        "--device-grace",
        type=ranged(0.1, 3600.0, "s"),
        metavar="S",
        help="a device lost for longer than S seconds ends the run (exit 4; default: the rig's grace_s, 2)",
    )
    p.add_argument("--solver", metavar="NAME", help="IK backend (default: the rig's, else closed-form)")
    p.add_argument("--profile", metavar="FILE", help="cueing profile TOML (default: the rig's, else bundled)")
    p.add_argument(
        "--ramp",
        type=ranged(0.0, 60.0, "s"),
        default=2.0,
        metavar="S",
        help="soft start: ease from the park pose to the live cue over S seconds on start and resume (default 2)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pin the control loop to one CPU and raise its priority as far as the OS allows (off by default)",
    )
    add_rig_arg(p)
    p.add_argument(
        "--rate",
        type=ranged(1.0, 5000.0, "Hz"),
        default=100.0,
        metavar="HZ",
        help="control rate [Hz] (1..5000, default 100)",
    )
    p.add_argument(
        "--watchdog",
        type=ranged(0.001, 3600.0, "s"),
        default=0.5,
        metavar="S",
        help="no valid telemetry for S seconds (or the game paused) -> ease home (default 0.5)",
    )
    p.add_argument("--out", metavar="DIR", help="write motors.csv (streamed), the figures and replay.html here")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--view",
        type=view_address,
        metavar="[HOST:]PORT",
        help="serve the live view (3-D rig, plots, controls, e-stop) on PORT (0: any free port; host default "
        "127.0.0.1, another address needs the printed token); the run goes on the wall clock",
    )
    p.add_argument(
        "--view-token",
        metavar="TOKEN",
        help="token for the view's controls (default: generated and printed when not bound to loopback)",
    )
    add_view_host_arg(p)
    p.add_argument(
        "--view-linger",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="after the run, keep serving the view (it shows 'finished', the summary and the files) until Ctrl-C "
        "(default: on for demo, off for run)",
    )
    p.add_argument(
        "--pose-out",
        metavar="URL",
        help="the achieved plate pose every tick, for VR motion compensation: oxrmc://flypt or oxrmc://srs "
        "(OpenXR-MotionCompensation's tracker file, at the rig's [vr] centre of rotation; ?dir=DIR: a file, any "
        "OS; docs/vr.md), or udp://HOST:PORT (p3dof's datagram, SI; ?format=json; docs/controllers.md)",
    )


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("demo", help="replay the bundled 50 s session through the whole pipeline (simulated motors)")
    _add_run_args(p, with_source=False)
    p.set_defaults(func=cmd_demo, out_default="demo-out")

    p = sub.add_parser("run", help="live: telemetry source -> cueing -> IK -> motors (Ctrl-C parks)")
    _add_run_args(p, with_source=True)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "assess",
        help="how good is the motion: a recording through the cueing and the motor model, with the "
        "perceived-motion quality report (car vs seat) and perception.png (several recordings: one row each)",
    )
    from p3dof.cli.batch import add_recordings_arg, one_or_many

    add_recordings_arg(p)  # one or more, --workers, --scheduler
    _add_run_args(p, with_source=False)
    p.set_defaults(func=one_or_many(cmd_assess, "assess", _recording_url))
