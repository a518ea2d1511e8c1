"""Runtime commands: ``demo``, ``run``, ``view``, ``record``, ``fake-game``, ``fake-ac``."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from p3dof.cli._common import (
    EXIT_DEVICE,
    EXIT_LIMITS,
    EXIT_NO_TELEMETRY,
    EXIT_OK,
    add_rig_arg,
    port,
    positive,
    ranged,
    rig_from_args,
    say,
)
from p3dof.exceptions import InvalidInputError, OutputError, P3dofError
from p3dof.model.kinematics import Platform
from p3dof.runtime.pipeline import RunSummary


def view_address(text: str) -> Any:
    """argparse type of ``--view``: ``PORT`` or ``HOST:PORT``."""
    from p3dof.view.policy import parse_view_address

    try:
        return parse_view_address(text)
    except InvalidInputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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


def print_summary(s: RunSummary, title: str = "p3dof run summary", quality: Any = None, torque: Any = None) -> None:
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
    from p3dof.cueing.washout import load_profile
    from p3dof.outputs import CsvStream, check_output_dir
    from p3dof.runtime.pipeline import MOTORS_COLUMNS, Pipeline
    from p3dof.runtime.sinks import SimulatedMotors, Sink, create_sink
    from p3dof.telemetry import open_source

    out = check_output_dir(args.out) if args.out else None  # before anything runs
    if getattr(args, "realtime", False):
        from p3dof.runtime.pipeline import realtime_priority

        for line in realtime_priority():
            say(f"realtime: {line}")
    rig = rig_from_args(args)
    profile = load_profile(args.profile if args.profile else rig.profile_for(source_url))
    source = open_source(source_url)
    auto = _auto_profiles(args, rig, source)  # per-game profiles loaded (and checked) before the run
    device = rig.link.port if args.device == "rig" else args.device
    if args.device == "rig" and not device:
        raise InvalidInputError("--device", "rig", "the rig file has no [link] port; give --device URL")
    sink: Sink
    scheme = device.split("://", 1)[0] if device and "://" in device else ""
    if scheme in ("serial-string", "udp-string", "smc3"):  # controllers that read output strings
        sink = create_sink(scheme, device, rig=rig)
    elif device:
        grace = args.device_grace if args.device_grace is not None else rig.link.grace
        sink = create_sink("device", device, grace=grace, rig=rig)
    else:
        sink = SimulatedMotors.for_rig(rig)
    stream = CsvStream(Path(out, "motors.csv"), MOTORS_COLUMNS) if out else None
    view_addr = getattr(args, "view", None)
    controls = hub = status_line = server = None
    observers: list[Any] = []
    if view_addr is not None:
        from p3dof.runtime.controls import Controls
        from p3dof.view.hub import ViewHub

        controls, hub = Controls(), ViewHub()
        observers.append(hub)
    elif not offline and not args.json:
        from p3dof.view.terminal import TerminalStatus

        status_line = TerminalStatus()
        observers.append(status_line)
    pose_out = None
    if getattr(args, "pose_out", None):
        from p3dof.controllers import create_pose_out

        pose_out = create_pose_out(args.pose_out, Platform(rig.geometry), cor=rig.vr.cor)
        observers.append(pose_out)
        if hub is not None:
            hub.status_parts["pose_out"] = pose_out.status
    try:
        pipe = Pipeline(
            source,
            sink,
            solver=args.solver or rig.solver,
            profile=profile,
            platform=Platform(rig.geometry),
            limits=rig.limits,
            rate=args.rate,
            watchdog_timeout=args.watchdog,
            park=rig.park,
            ramp_time=args.ramp,
            notice=say,
            stream=stream,
            controls=controls,
            observers=observers,
        )
        if hub is not None and controls is not None:
            server = _start_view(args, pipe, hub, controls, rig, source_url)
        if auto is not None:
            _on_detect(source, pipe, auto, args, rig, server)
        if offline and source.replay and not args.device and server is None:
            report = pipe.run_offline(duration=args.duration, progress=not args.json and sys.stderr.isatty())
        else:
            report = pipe.run_realtime(duration=args.duration)
    except BaseException:
        if server is not None:
            server.stop()
        raise
    finally:
        if stream is not None:
            stream.close()
        if status_line is not None:
            status_line.close()
        if pose_out is not None:
            pose_out.close()
            if not args.json:
                say(pose_out.describe())
    quality: Any = None
    torque: Any = None
    try:
        code, quality, torque = _report_run(args, report, pipe, sink, rig, out, offline, source, source_url, title)
    except BaseException:  # a signal while the figures are written, or an error: no lingering
        if server is not None:
            server.stop()
        raise
    if server is not None:
        _close_view(server, args, report.summary, offline, quality, torque)
    return code


def _close_view(
    server: Any, args: argparse.Namespace, summary: RunSummary, offline: bool, quality: Any, torque: Any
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
    if torque is not None and getattr(torque, "verdict", None):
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
    report: Any,
    pipe: Any,
    sink: Any,
    rig: Any,
    out: Path | None,
    offline: bool,
    source: Any,
    source_url: str,
    title: str | None,
) -> tuple[int, Any, Any]:
    """After a run: the files, the gain study, the cueing and torque reports, the summary printed;
    (exit status, quality report, torque report)."""
    from p3dof.runtime.pipeline import gain_study
    from p3dof.runtime.sinks import SimulatedMotors
    from p3dof.view.plots import write_outputs

    summary = report.summary
    if getattr(source, "chosen_url", None):  # --source auto: the game it found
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
        settings = sink.settings if isinstance(sink, SimulatedMotors) else None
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
        say(
            f"warning: no telemetry received from {source.description} (exit {EXIT_NO_TELEMETRY}; --allow-empty accepts it)"
        )
        return EXIT_NO_TELEMETRY, quality, torque
    return EXIT_OK, quality, torque


def _quality(report: Any, pipe: Any, out: str | Path | None, summary: RunSummary) -> Any:
    """The cueing-quality report of a run (into the summary; ``perception.png`` with ``out``)."""
    from p3dof.cueing.perception import assess_report, plot_perception

    q = assess_report(report, pipe.platform)
    summary.perception = q.as_dict()
    if out is not None:
        summary.files.append(str(plot_perception(q, Path(out, "perception.png"))))
    return q


def _torque(
    report: Any,
    rig: Any,
    out: str | Path | None,
    summary: RunSummary,
    payload_kg: float | None = None,
    com_height_m: float | None = None,
    device_step_rate: int | None = None,
) -> Any:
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


def _profile_target(args: argparse.Namespace, rig: Any, source_url: str) -> tuple[Any, tuple[str, ...]]:
    """Where the view's "save to profile" writes: the --profile file, the rig's profile file, the
    rig file's own inline profile table (the source's ``[cueing.sources.SCHEME]`` or
    ``[cueing.profile]``), else None (./p3dof-profile.toml)."""
    from p3dof.telemetry import scheme_of

    chosen = args.profile or rig.profile_for(source_url)
    prof: Any = chosen if isinstance(chosen, (str, Path)) else None
    table: tuple[str, ...] = ()
    if isinstance(chosen, dict) and rig.path is not None:
        scheme = scheme_of(source_url)
        prof = rig.path
        table = ("cueing", "sources", scheme) if scheme in rig.cueing_by_source else ("cueing", "profile")
    return prof, table


def _auto_profiles(args: argparse.Namespace, rig: Any, source: Any) -> dict[str, Any] | None:
    """With ``--source auto``: the rig's per-game profiles, loaded now (a bad one fails before the
    run, not when its game is found); None for any other source. ``--profile`` wins over them."""
    from p3dof.cueing.washout import load_profile
    from p3dof.telemetry.auto import AutoSource

    if not isinstance(source, AutoSource):
        return None
    if args.profile:
        return {}
    return {scheme: load_profile(p) for scheme, p in rig.cueing_by_source.items()}


def _on_detect(
    source: Any, pipe: Any, profiles: dict[str, Any], args: argparse.Namespace, rig: Any, server: Any
) -> None:
    """When ``--source auto`` finds the game: say which and where, apply the rig's
    ``[cueing.sources.SCHEME]`` profile of that game, and name it in the live view."""
    from p3dof.telemetry import scheme_of

    def found(src: Any) -> None:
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


def _start_view(args: argparse.Namespace, pipe: Any, hub: Any, controls: Any, rig: Any, source_url: str) -> Any:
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


def cmd_tune(args: argparse.Namespace) -> int:
    """Search the cueing profile for the best perceived-motion score on a recording."""
    from p3dof.cli._common import parallel_kwargs
    from p3dof.cueing.washout import load_profile, save_profile
    from p3dof.studies.tuning import tune

    src = open_recording_source(args.recording)
    samples = list(src.samples)
    if args.duration:
        samples = [s for s in samples if s.t - samples[0].t <= args.duration]
    rig = rig_from_args(args)
    start = load_profile(args.profile if args.profile else rig.profile_for(src.url))
    if args.algorithm == "mpc" and not args.profile and start.algorithm != "mpc":
        start = load_profile("mpc")  # the rig's profile is classical: start from the bundled MPC one
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise OutputError(f"{out}: is a directory; --out takes the profile file to write")
    existed = out.exists()
    try:  # can it be written? (checked before the search, which takes minutes)
        with open(out, "a"):
            pass
    except OSError as e:
        raise OutputError(f"cannot write {out}: {e.strerror or e}") from None
    if not existed:
        out.unlink()
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=args.evaluations, desc="tune", unit="run", file=sys.stderr)

    def progress(n: int, cost: float, best: float) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"best score {-best:+.3f}")
        elif n == 1 or n % 5 == 0 or n == args.evaluations:
            say(f"tune: run {n}/{args.evaluations}, best cost {best:+.3f}")

    try:
        res = tune(
            samples,
            start,
            rig,
            evaluations=args.evaluations,
            seed=args.seed,
            margin=args.margin,
            progress=progress,
            algorithm=args.algorithm,
            **parallel_kwargs(args),
        )
    finally:
        if bar is not None:
            bar.close()
    path = save_profile(out, res.profile)
    head = [
        f"# tuned by `p3dof tune {args.recording} --algorithm {args.algorithm}` ({res.evaluations} runs, seed"
        f" {args.seed}, margin {args.margin:g}):",
        f"# perceived-motion score {res.before.score:+.3f} -> {res.after.score:+.3f} (p3dof.cueing.perception; higher is better)",
    ]
    head += [f"#   {k}: {a:.4g} -> {b:.4g}" for k, (a, b) in res.values.items()]
    text = path.read_text()
    path.write_text("\n".join(head) + "\n" + text)
    load_profile(path)  # it must load as written
    print(f"p3dof tune: {args.recording}, {len(samples)} samples, {res.evaluations} runs")
    print("before:")
    for line in res.before.lines():
        print("  " + line)
    print("after:")
    for line in res.after.lines():
        print("  " + line)
    print("changed:")
    for k, (a, b) in res.values.items():
        print(f"  {k:<26} {a:8.4g} -> {b:8.4g}")
    print(f"wrote {path} (try: p3dof demo --profile {path})")
    return EXIT_OK


def cmd_assess(args: argparse.Namespace) -> int:
    """A recording through the cueing, IK and motor model, offline, with the cueing-quality report."""
    open_recording_source(args.recording)  # the same refusal as size and tune for a recording without samples
    return _run_pipeline(args, _recording_url(args.recording), offline=True, title="p3dof assess summary")


def add_recording_arg(p: argparse.ArgumentParser) -> None:
    """The RECORDING positional of assess, tune and size (read by :func:`_recording_url`)."""
    p.add_argument("recording", metavar="RECORDING", help="a telemetry recording (.csv, .csv.gz, .ibt) or 'sample'")


def _recording_url(text: str) -> str:
    """The source URL of a RECORDING argument: ``sample``, ``file://`` / ``ibt://`` URLs, or a path
    (``.ibt``: an iRacing file, else a CSV recording).

    Raises:
        InvalidInputError: A live source's URL.
    """
    from p3dof.telemetry import scheme_of

    url = text
    if "://" not in text and text != "sample":
        url = ("ibt://" if text.lower().endswith(".ibt") else "file://") + text
    if scheme_of(url) not in ("sample", "file", "ibt"):
        raise InvalidInputError("RECORDING", text, "must be a recording: a .csv / .csv.gz / .ibt file or sample")
    return url


class NoUsableSamplesError(P3dofError):
    """A recording whose every sample was rejected (or that has none): ``assess``, ``size`` and
    ``tune`` refuse it alike, with exit status 5 (:data:`EXIT_NO_TELEMETRY`)."""


def open_recording_source(text: str) -> Any:
    """The replay source of a RECORDING argument (:func:`_recording_url`), refused when it holds no
    usable sample: the one rule of ``assess``, ``size`` and ``tune``.

    Raises:
        NoUsableSamplesError: Nothing to run (the message says what was rejected, and why).
        InvalidInputError: Not a recording.
    """
    from collections import Counter

    from p3dof.exceptions import TelemetryError
    from p3dof.telemetry import ReplaySource, open_source
    from p3dof.telemetry.sample import validate

    try:
        src = open_source(_recording_url(text))
    except TelemetryError as e:
        if e.reason == "empty_recording":
            raise NoUsableSamplesError(f"{text}: no usable telemetry sample (it has no data rows)") from None
        raise
    assert isinstance(src, ReplaySource)  # sample, file:// and ibt:// are replays
    rej: Counter[str] = Counter(src.stats.rejected)
    last = None
    usable = 0
    for s in src.samples:  # the rule the source applies as it plays them (Source._accept)
        try:
            validate(s, last)
        except TelemetryError as e:
            rej[e.reason] += 1
            continue
        usable += 1
        last = s.t
    if usable == 0:
        why = ", ".join(f"{k} {v}" for k, v in rej.most_common()) + " rejected" if rej else "it has no data rows"
        raise NoUsableSamplesError(f"{text}: no usable telemetry sample ({why}); nothing to assess")
    return src


def _add_view_host(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--view-host",
        action="append",
        default=[],
        metavar="NAME",
        help="another name the view may be opened under (e.g. myrig.local; repeatable). Loopback names and the "
        "bound address always work; any other Host header is refused (421), which stops DNS-rebinding pages",
    )


def cmd_view(args: argparse.Namespace) -> int:
    """Replay a recorded run directory (its motors.csv) in the live view."""
    from p3dof.runtime.controls import Controls
    from p3dof.view.hub import ViewHub
    from p3dof.view.replay import RunReplay
    from p3dof.view.server import ViewServer

    explicit = getattr(args, "rig", None) is not None or any(
        getattr(args, k, None) is not None for k in ("R", "r", "l1", "l2", "motor_limit")
    )
    replay = RunReplay(args.recording, None, speed=args.speed, loop=not args.once)
    if explicit or replay.geometry is None:  # the run's own geometry (run.json) unless told otherwise
        rig = rig_from_args(args)
        replay = RunReplay(args.recording, Platform(rig.geometry), speed=args.speed, loop=not args.once)
    platform = replay.platform
    hub = ViewHub()
    hub.pipeline = replay
    info = {
        "mode": "replay",
        "source": str(args.recording),
        "solver": "recorded",
        "sink": "none",
        "rate_hz": replay.rate,
    }
    server = ViewServer(
        hub, Controls(), args.view, token=args.view_token, allowed_hosts=args.view_host, platform=platform, info=info
    )
    url = server.start()
    n = len(replay.cols["t_s"])
    say(
        f"replaying {args.recording} ({n} ticks, {replay.cols['t_s'][-1] - replay.cols['t_s'][0]:.1f} s) at {args.speed:g}x"
    )
    say(f"view: {url}  (Ctrl-C to stop)")
    try:
        played = replay.play(hub, duration=args.duration)
    except KeyboardInterrupt:
        played = replay.counters["ticks"]
    finally:
        server.stop()
    say(f"played {played} ticks")
    return EXIT_OK


def cmd_record(args: argparse.Namespace) -> int:
    from p3dof.telemetry import open_recording, open_source, record, sample_row

    src = open_source(args.source)
    from p3dof.telemetry.auto import AutoSource

    if isinstance(src, AutoSource):  # say what it found
        src.on_detect.append(lambda a: say(f"auto: found {a.game} on {a.where} ({a.chosen_url}); recording it"))
    with open_recording(args.out, comment=f"recorded from {args.source}") as stream:  # path checked first
        n = record(src, lambda s: stream.write(sample_row(s)), args.duration)
    say(f"wrote {args.out}: {n} samples ({src.stats.rejected_total} rejected)")
    if n == 0 and not args.allow_empty:
        say(f"warning: no telemetry received from {src.description} (exit {EXIT_NO_TELEMETRY})")
        return EXIT_NO_TELEMETRY
    return EXIT_OK


def cmd_fake_ac(args: argparse.Namespace) -> int:
    from p3dof.telemetry.fake_ac import FakeACServer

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
    return EXIT_OK


def cmd_dcs_export(args: argparse.Namespace) -> int:
    """Copy the bundled DCS exporter into DCS's Scripts folder (or say where it is)."""
    import shutil

    from p3dof.telemetry.dcs import DCS_EXPORT_LUA

    line = "dofile(lfs.writedir()..[[Scripts\\p3dof_export.lua]])"
    if args.to is None:
        print(f"the DCS exporter script: {DCS_EXPORT_LUA}")
        print(
            "copy it to <Saved Games>\\DCS\\Scripts\\ (or run: p3dof dcs-export --to DIR) and add to Export.lua there:"
        )
    else:
        if not os.path.isdir(args.to):
            raise OutputError(f"{args.to}: not a directory (DCS's Scripts folder is <Saved Games>\\DCS\\Scripts)")
        dest = os.path.join(args.to, "p3dof_export.lua")
        try:
            shutil.copyfile(DCS_EXPORT_LUA, dest)
        except OSError as e:
            raise OutputError(f"cannot write {dest}: {e.strerror or e}") from None
        print(f"wrote {dest}; now add this line to Export.lua in the same folder (create it if missing):")
    print(f"  {line}")
    print("then run: p3dof run --source dcs://0.0.0.0:7788 (edit P3DOF_HOST in the script for another computer)")
    return EXIT_OK


def cmd_fake_game(args: argparse.Namespace) -> int:
    """Stream the bundled session in a game's UDP format (``ac``: the fake AC server)."""
    from p3dof.telemetry.fake import FAKE_GAMES, FakeUdpSender

    if args.game == "ac":
        args.port = 9996 if args.port is None else args.port
        args.rate = args.rate or 100.0
        return cmd_fake_ac(args)
    if args.game == "gt7":  # a console: it answers the heartbeat, then streams
        from p3dof.telemetry.fake_gt7 import FakeGT7Console
        from p3dof.telemetry.gt7 import CONSOLE_PORT

        if args.rate is not None or args.layout is not None or args.dir is not None:
            raise InvalidInputError(
                "fake-game gt7",
                "--rate/--layout/--dir",
                "the console sends 60 Hz packets to whoever sends the heartbeat",
            )
        try:
            console = FakeGT7Console(args.host, CONSOLE_PORT if args.port is None else args.port)
        except OSError as e:
            raise OutputError(
                f"cannot listen on UDP {args.host}:{args.port or CONSOLE_PORT}: {e.strerror or e}"
            ) from None
        print(
            f"fake Gran Turismo 7 console on UDP {console.address[0]}:{console.address[1]}: the bundled session at 60 Hz "
            "to whoever sends the heartbeat; receive it with:",
            flush=True,
        )
        print(f"  p3dof run --source '{console.url}'   (or --source auto)", flush=True)
        return _serve(
            console, args.duration, lambda: say(f"{console.heartbeats} heartbeats, sent {console.sent} packets")
        )
    if args.layout is not None and args.game != "generic-udp":
        raise InvalidInputError("--layout", args.layout, "only for generic-udp")
    from p3dof.telemetry.fake_shm import SHM_GAMES, FakeSharedMemoryGame

    if args.game == "ibt":  # a file, not a stream: the bundled session as an iRacing .ibt file
        import tempfile

        from p3dof.telemetry.iracing import write_ibt
        from p3dof.telemetry.replay import SAMPLE_PATH, read_recording

        directory = args.dir or tempfile.gettempdir()
        if not os.path.isdir(directory):
            raise OutputError(f"{directory}: not a directory")
        path = write_ibt(os.path.join(directory, "p3dof-session.ibt"), read_recording(SAMPLE_PATH)[0])
        print(
            f"wrote the bundled session as an iRacing telemetry file; replay it with:\n  p3dof run --source 'ibt://{path}'"
        )
        return EXIT_OK
    if args.game in SHM_GAMES:
        import tempfile

        directory = args.dir or os.path.join(tempfile.gettempdir(), f"p3dof-fake-{args.game}")
        fake = FakeSharedMemoryGame(args.game, directory, rate=args.rate)  # None: the game's own rate
        print(
            f"fake {args.game} shared memory: the bundled session at {fake.rate:g} Hz into {directory}; read it with:"
        )
        print(f"  p3dof run --source '{fake.url}'", flush=True)
        return _serve(fake, args.duration, lambda: say(f"wrote {fake.sent} updates"))
    if args.dir is not None:
        raise InvalidInputError("--dir", args.dir, f"only for the shared-memory games ({', '.join(SHM_GAMES)}) and ibt")
    rate = args.rate or 100.0
    sender = FakeUdpSender(args.game, args.host, args.port, rate=rate, layout=args.layout)
    print(
        f"fake {FAKE_GAMES[args.game].what}: the bundled session at {rate:g} Hz to UDP "
        f"{sender.host}:{sender.port}; receive it with:",
        flush=True,
    )
    print(f"  p3dof run --source '{sender.url}'", flush=True)
    return _serve(sender, args.duration, lambda: say(f"sent {sender.sent} packets"))


def _serve(fake: Any, duration: float | None, report: Any) -> int:
    """Run a fake game until ``duration`` [s] or Ctrl-C / SIGTERM, then stop it and report."""
    fake.start()
    try:
        end = time.monotonic() + (duration if duration else math.inf)
        while time.monotonic() < end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        fake.stop()
    report()
    return EXIT_OK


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
    _add_view_host(p)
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
        "perceived-motion quality report (car vs seat) and perception.png",
    )
    add_recording_arg(p)
    _add_run_args(p, with_source=False)
    p.set_defaults(func=cmd_assess)

    p = sub.add_parser(
        "tune",
        help="search the cueing profile for the best perceived-motion score on a recording (writes a profile)",
    )
    add_recording_arg(p)
    p.add_argument("--out", required=True, metavar="PROFILE", help="the profile TOML to write")
    p.add_argument(
        "--algorithm",
        choices=["classical", "mpc"],
        default="classical",
        help="cueing to tune: the washout's gains, filters and tilt (classical, default) or the MPC's weights and"
        " bounds (mpc; starts from --profile if given, else the bundled MPC profile; ~5x slower per run)",
    )
    p.add_argument("--profile", metavar="FILE", help="start from this profile (default: the rig's, else bundled)")
    p.add_argument(
        "--evaluations", type=int, default=40, metavar="N", help="runs the search may make (default 40; each one pass)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the search (reproducible; default 0)")
    p.add_argument(
        "--margin",
        type=ranged(0.0, 0.5, ""),
        default=0.1,
        metavar="F",
        help="share of the motor range to keep unused (0.1)",
    )
    p.add_argument("--duration", type=positive, metavar="S", help="tune on the first S seconds only")
    from p3dof.cli._common import add_parallel_args

    add_parallel_args(p)
    add_rig_arg(p)
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("view", help="replay a recorded run (run/demo --out DIR) in the live view in a browser")
    p.add_argument("recording", metavar="DIR", help="a run directory with motors.csv (or the motors.csv itself)")
    p.add_argument(
        "--view",
        type=view_address,
        default=view_address("127.0.0.1:8050"),
        metavar="[HOST:]PORT",
        help="where to serve (default 127.0.0.1:8050; another address needs the printed token)",
    )
    p.add_argument("--view-token", metavar="TOKEN", help="token (default: generated when not bound to loopback)")
    _add_view_host(p)
    p.add_argument("--speed", type=ranged(0.01, 100.0, "x"), default=1.0, metavar="X", help="replay speed (default 1)")
    p.add_argument("--once", action="store_true", help="play once (default: loop until Ctrl-C)")
    p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds of wall time")
    add_rig_arg(p)
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("record", help="record a telemetry source to a CSV recording (streamed, flushed every second)")
    p.add_argument("--source", required=True, metavar="URL", help="any source URL (see `p3dof run --help`)")
    p.add_argument("--out", required=True, metavar="FILE", help="output CSV (.csv or .csv.gz)")
    p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.add_argument(
        "--allow-empty", action="store_true", help=f"exit 0 even if nothing arrived (else {EXIT_NO_TELEMETRY})"
    )
    p.set_defaults(func=cmd_record)

    from p3dof.telemetry.fake import FAKE_GAMES

    p = sub.add_parser(
        "fake-game", help="stream the bundled session in a game's own UDP format (try run --source without the game)"
    )
    from p3dof.telemetry.fake_shm import SHM_GAMES

    p.add_argument("game", choices=["ac", "gt7", *FAKE_GAMES, *SHM_GAMES, "ibt"], help="which game's format")
    p.add_argument("--host", default="127.0.0.1", help="where to send (ac, gt7: where to listen); default 127.0.0.1")
    p.add_argument("--port", type=port, metavar="PORT", help="UDP port (default: the game's own)")
    p.add_argument(
        "--rate",
        type=ranged(1.0, 1000.0, "Hz"),
        metavar="HZ",
        help="packet / update rate [Hz] (default 100; shared memory: the game's own, e.g. iRacing 60)",
    )
    p.add_argument(
        "--dir", metavar="DIR", help="shared-memory games and ibt: where to write the files (default: a temp folder)"
    )
    p.add_argument(
        "--layout", metavar="QUERY", help="generic-udp only: the layout, e.g. 'fields=t,ax,ay&scale=1,0.102,0.102'"
    )
    p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds (default: Ctrl-C)")
    p.set_defaults(func=cmd_fake_game)

    p = sub.add_parser("dcs-export", help="install the bundled DCS World exporter script (dcs:// source)")
    p.add_argument(
        "--to", metavar="DIR", help="DCS's Scripts folder to copy p3dof_export.lua into (default: print its path)"
    )
    p.set_defaults(func=cmd_dcs_export)

    p = sub.add_parser("fake-ac", help="a fake Assetto Corsa UDP telemetry server (replays the bundled session)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=port, default=9996, help="UDP port (default 9996)")
    p.add_argument("--rate", type=ranged(1.0, 1000.0, "Hz"), default=100.0, metavar="HZ", help="packet rate [Hz]")
    p.set_defaults(func=cmd_fake_ac)
