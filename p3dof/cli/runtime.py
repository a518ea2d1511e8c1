"""Runtime tools: ``view`` (a recorded run in the live view), ``record``, ``fake-game``,
``dcs-export``, ``fake-ac``; and what the run commands share: the RECORDING argument of ``assess``,
``size`` and ``tune`` (:func:`open_recording_source`), the view's address and hosts."""

from __future__ import annotations

import argparse
import math
import os
import time
from typing import TYPE_CHECKING, Any

from p3dof.cli._common import EXIT_NO_TELEMETRY, EXIT_OK, add_rig_arg, port, positive, ranged, rig_from_args, say
from p3dof.exceptions import InvalidInputError, OutputError, P3dofError
from p3dof.model.kinematics import Platform

if TYPE_CHECKING:
    from collections.abc import Callable

    from p3dof.telemetry.fake import FakeUdpSender
    from p3dof.telemetry.fake_gt7 import FakeGT7Console
    from p3dof.telemetry.fake_shm import FakeSharedMemoryGame
    from p3dof.telemetry.replay import ReplaySource
    from p3dof.view.policy import ViewAddress


def view_address(text: str) -> ViewAddress:
    """argparse type of ``--view``: ``PORT`` or ``HOST:PORT``."""
    from p3dof.view.policy import parse_view_address

    try:
        return parse_view_address(text)
    except InvalidInputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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


def open_recording_source(text: str) -> ReplaySource:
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


def add_view_host_arg(p: argparse.ArgumentParser) -> None:
    """``--view-host`` (repeatable) of the commands that serve the view."""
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
    return _serve(
        sender,
        args.duration,
        lambda: say(f"sent {sender.sent} packets" + (f", {sender.send_errors} not sent" if sender.send_errors else "")),
    )


def _serve(
    fake: FakeUdpSender | FakeGT7Console | FakeSharedMemoryGame, duration: float | None, report: Callable[[], None]
) -> int:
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


def add_parsers(sub: Any) -> None:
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
    add_view_host_arg(p)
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
