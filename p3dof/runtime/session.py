"""How a run is assembled: a rig and two URLs -> source, cueing, solver, sink and pipeline.

:func:`open_sink` turns a sink URL into a :class:`~p3dof.runtime.sinks.Sink` (the scheme picks the
:data:`~p3dof.runtime.sinks.SINKS` entry: the device driver for a serial port or a pyserial URL, the
controllers for their output-string schemes, the stepper model when there is no URL);
:meth:`Session.from_rig` builds the whole run the way ``p3dof demo``, ``run``, ``assess``, ``size``
and ``vr-setup --session`` do::

    from p3dof.model.rig import Rig
    from p3dof.runtime.session import Session

    session = Session.from_rig(Rig.load("rig.toml"), "sample")
    report = session.run(offline=True)
    session.close()

The driver and the controllers are reached through the registries' ``"module:Class"`` strings only,
so this layer imports neither.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from p3dof.cueing import Profile, load_profile
from p3dof.model.kinematics import Platform
from p3dof.model.rig import Rig
from p3dof.outputs import CsvStream
from p3dof.runtime.controls import Controls
from p3dof.runtime.pipeline import Observer, Pipeline
from p3dof.runtime.report import MOTORS_COLUMNS, RunReport
from p3dof.runtime.sinks import POSE_OUTS, PoseOutput, SimulatedMotors, Sink, create_sink, sink_for_url
from p3dof.telemetry import open_source
from p3dof.telemetry.auto import AutoSource
from p3dof.telemetry.base import Source

__all__ = ["Session", "open_pose_out", "open_sink"]

ProfileChoice = Profile | str | Path | dict[str, Any] | None
"""A cueing profile, or what :func:`p3dof.cueing.washout.load_profile` reads one from; ``None``:
the rig's profile for the source."""


def open_sink(url: str | None, rig: Rig, *, grace: float | None = None) -> Sink:
    """The sink a URL names, set up for ``rig`` (not opened yet).

    Args:
        url: ``None``: the rig's stepper model (:meth:`SimulatedMotors.for_rig`); a serial port
            (``COM3``, ``/dev/ttyACM0``) or another pyserial URL (``socket://HOST:PORT``,
            ``loop://``): a p3dof device; ``serial-string://``, ``udp-string://``, ``smc3://``: the
            controllers reading output strings (:func:`p3dof.runtime.sinks.sink_for_url`).
        rig: Actuators, link settings and the device watchdog come from it.
        grace: For a device: a link down for longer than this [s] ends the run (default: the rig's
            ``[link] grace_s``).
    """
    if url is None:
        return SimulatedMotors.for_rig(rig)
    entry = sink_for_url(url)
    kw: dict[str, Any] = {"rig": rig}
    if "grace" in entry.meta.get("options", ()):
        kw["grace"] = grace if grace is not None else rig.link.grace
    return create_sink(entry.name, url, **kw)


def open_pose_out(url: str, rig: Rig, platform: Platform | None = None) -> PoseOutput:
    """The pose output for ``url`` (``oxrmc://flypt|srs[?dir=DIR]``, ``udp://HOST:PORT``), at the
    rig's ``[vr]`` centre of rotation.

    Raises:
        InvalidInputError: An unknown scheme or a malformed URL.
        OutputError: A file-backed mapping that cannot be written.
    """
    factory: Callable[..., PoseOutput] = POSE_OUTS.get("pose-out")
    return factory(url, platform if platform is not None else Platform(rig.geometry), cor=rig.vr.cor)


@dataclass
class Session:
    """One run, assembled: what :meth:`from_rig` built, ready for :meth:`run`.

    Attributes:
        rig: The rig the run is for.
        source: The telemetry source (not opened until the run).
        sink: Where the commands go.
        pipeline: The control loop.
        sink_url: The sink's URL (``None``: the simulated motors).
        stream: ``motors.csv`` streamed as the run goes, when an output folder was given.
        pose_out: The pose output, when one was asked for (also among the pipeline's observers).
        game_profiles: For ``auto`` sources: the rig's per-game profiles by source scheme, loaded
            before the run (empty when a profile was given explicitly); ``None`` for other sources.
    """

    rig: Rig
    source: Source
    sink: Sink
    pipeline: Pipeline
    sink_url: str | None = None
    stream: CsvStream | None = None
    pose_out: PoseOutput | None = None
    game_profiles: dict[str, Profile] | None = None

    @classmethod
    def from_rig(
        cls,
        rig: Rig,
        source: str | Source,
        sink_url: str | None = None,
        *,
        profile: ProfileChoice = None,
        solver: str | None = None,
        rate: float = 100.0,
        watchdog_timeout: float = 0.5,
        ramp_time: float = 2.0,
        grace: float | None = None,
        out: str | Path | None = None,
        pose_out: str | None = None,
        controls: Controls | None = None,
        observers: Sequence[Observer] = (),
        notice: Callable[[str], None] | None = None,
        record: bool = True,
    ) -> Session:
        """Build a run: the profile, the source, the sink, ``motors.csv``, the pose output, the pipeline
        (in this order: the first bad input fails before anything later is made).

        Args:
            rig: Geometry, limits, park pose, motors, link, profiles, solver.
            source: A source URL (:func:`p3dof.telemetry.open_source`) or a source already made.
            sink_url: See :func:`open_sink` (``None``: the rig's stepper model).
            profile: The cueing profile (default: the rig's for the source's scheme, else bundled).
            solver: Solver name (default: the rig's).
            rate, watchdog_timeout, ramp_time, notice, record: As :class:`Pipeline`.
            grace: As :func:`open_sink`.
            out: A folder: ``motors.csv`` is streamed into it.
            pose_out: A pose output URL (:func:`open_pose_out`); it observes after ``observers``.
            controls, observers: As :class:`Pipeline`.

        Raises:
            InvalidInputError, TelemetryError, OutputError, UnknownNameError: A bad input (nothing
                is left open).
        """
        url = source if isinstance(source, str) else source.url
        prof = profile if isinstance(profile, Profile) else load_profile(profile if profile else rig.profile_for(url))
        src = open_source(source) if isinstance(source, str) else source
        games: dict[str, Profile] | None = None
        if isinstance(src, AutoSource):  # per-game profiles checked now, not when the game is found
            games = {} if profile else {scheme: load_profile(p) for scheme, p in rig.cueing_by_source.items()}
        sink = open_sink(sink_url, rig, grace=grace)
        stream = CsvStream(Path(out, "motors.csv"), MOTORS_COLUMNS) if out is not None else None
        platform = Platform(rig.geometry)
        watchers = list(observers)
        pose: PoseOutput | None = None
        try:
            if pose_out:
                pose = open_pose_out(pose_out, rig, platform)
                watchers.append(pose)
            pipe = Pipeline(
                src,
                sink,
                solver=solver or rig.solver,
                profile=prof,
                platform=platform,
                limits=rig.limits,
                rate=rate,
                watchdog_timeout=watchdog_timeout,
                park=rig.park,
                ramp_time=ramp_time,
                notice=notice,
                stream=stream,
                controls=controls,
                observers=watchers,
                record=record,
            )
        except BaseException:
            if stream is not None:
                stream.close()
            if pose is not None:
                pose.close()
            raise
        return cls(rig, src, sink, pipe, sink_url, stream, pose, games)

    @property
    def platform(self) -> Platform:
        """The rig's kinematics, as the pipeline uses them."""
        return self.pipeline.platform

    def run(self, duration: float | None = None, *, offline: bool = False, progress: bool = False) -> RunReport:
        """Run the session: as fast as possible (``offline``, a replay source and the simulated motors;
        ``progress``: a progress bar), else on the wall clock (Ctrl-C parks). ``duration`` [s]: stop
        there (default: the end of the recording, or Ctrl-C)."""
        if offline and self.source.replay and self.sink_url is None:
            return self.pipeline.run_offline(duration=duration, progress=progress)
        return self.pipeline.run_realtime(duration=duration)

    def close(self) -> None:
        """Close what the session opened beside the run: ``motors.csv``, the pose output."""
        if self.stream is not None:
            self.stream.close()
        if self.pose_out is not None:
            self.pose_out.close()
