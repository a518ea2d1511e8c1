"""Game telemetry: one sample type in SI / ISO 8855 car axes, one module per game family, and one
registry of URL schemes (:data:`SOURCES`) that :func:`open_source` uses.

==============================  =====================================================================
``sample``                      the bundled 50 s synthetic driving session (replay)
``file://PATH``                 replay of a recording (CSV, optionally .gz; see ``docs/telemetry.md``)
``ac-udp://HOST:9996``          Assetto Corsa remote telemetry (UDP client: handshake, subscribe, dismiss)
``ac-shm://``                   Assetto Corsa shared memory (Windows only)
``acc-shm://``                  Assetto Corsa Competizione shared memory (Windows only)
``rf2-shm://[?id=N]``           rFactor 2 / Le Mans Ultimate, rF2 shared memory plugin (Windows only)
``r3e-shm://``                  RaceRoom shared memory (Windows only)
``iracing://``                  iRacing SDK memory map (Windows only)
``ibt://PATH``                  replay of an iRacing ``.ibt`` telemetry file (any OS)
``forza://[HOST]:PORT``         Forza Data Out listener (Sled / Dash / FH4-5), default port 5300
``outsim://[HOST]:PORT``        LFS / BeamNG OutSim listener, default port 4123
``f1://[HOST]:PORT``            EA Sports F1 23 / 24 / 25 UDP telemetry, default port 20777
``pcars2://[HOST]:PORT``        Project CARS 2 / Automobilista 2 UDP (patch 5), default port 5606
``codemasters://[HOST]:PORT``   DiRT Rally 2.0 / DiRT 4 / GRID ``extradata=3`` UDP, default port 20777
``eawrc://[HOST]:PORT``         EA SPORTS WRC UDP (``?telemetry=DIR``: the layout from the game's JSON), port 20777
``gt7://[CONSOLE]``             Gran Turismo 7 (PlayStation): heartbeat to CONSOLE:33739, listens on 33740
``scs-shm://``                  Euro Truck Simulator 2 / American Truck Simulator, scs-sdk-plugin (Windows)
``xplane://[HOST]:PORT``        X-Plane 11 / 12 Data Output (rows 1, 3, 16, 17, 21), default port 49000
``dcs://[HOST]:PORT``           DCS World through the bundled ``p3dof_export.lua``, default port 7788
``generic-udp://...``           a datagram layout given in the URL (``?fields=t,ax,ay,az&scale=...``)
``auto``                        every game above at its default port / mapping: the first that sends wins
==============================  =====================================================================

The shared-memory sources also read files on any OS with ``?dir=DIR`` (``p3dof fake-game``);
``auto://?dir=DIR`` looks there for each of them.
"""

from __future__ import annotations

from typing import Any

from p3dof.registry import Registry
from p3dof.telemetry.base import Source, SourceStats
from p3dof.telemetry.replay import (
    SAMPLE_PATH,
    ReplaySource,
    open_recording,
    read_recording,
    record,
    sample_row,
    write_recording,
)
from p3dof.telemetry.sample import CSV_COLUMNS, GameState, TelemetryError, TelemetrySample, validate

__all__ = [
    "CSV_COLUMNS",
    "SAMPLE_PATH",
    "SOURCES",
    "GameState",
    "ReplaySource",
    "Source",
    "SourceStats",
    "TelemetryError",
    "TelemetrySample",
    "open_recording",
    "open_source",
    "read_recording",
    "record",
    "sample_row",
    "scheme_of",
    "validate",
    "write_recording",
]

SOURCES: Registry[type[Source]] = Registry("telemetry source")
SOURCES.add("sample", "p3dof.telemetry.replay:ReplaySource", help="the bundled 50 s synthetic session")
SOURCES.add("file", "p3dof.telemetry.replay:ReplaySource", help="file://PATH: a recording (.csv, .csv.gz)")
SOURCES.add("ac-udp", "p3dof.telemetry.assetto_corsa:ACUdpSource", help="ac-udp://HOST:9996 Assetto Corsa UDP")
SOURCES.add("ac-shm", "p3dof.telemetry.assetto_corsa:ACSharedMemorySource", help="ac-shm:// Assetto Corsa (Windows)")
SOURCES.add(
    "acc-shm",
    "p3dof.telemetry.assetto_corsa:ACCSharedMemorySource",
    help="acc-shm:// Assetto Corsa Competizione (Windows)",
)
SOURCES.add(
    "rf2-shm", "p3dof.telemetry.rfactor2:RF2SharedMemorySource", help="rf2-shm:// rFactor 2 / LMU plugin (Windows)"
)
SOURCES.add("r3e-shm", "p3dof.telemetry.raceroom:R3ESharedMemorySource", help="r3e-shm:// RaceRoom (Windows)")
SOURCES.add("iracing", "p3dof.telemetry.iracing:IRacingSource", help="iracing:// iRacing SDK memory map (Windows)")
SOURCES.add("ibt", "p3dof.telemetry.iracing:IbtSource", help="ibt://PATH replay of an iRacing .ibt file")
SOURCES.add("forza", "p3dof.telemetry.forza:ForzaSource", help="forza://[HOST]:5300 Forza Data Out")
SOURCES.add("outsim", "p3dof.telemetry.outsim:OutSimSource", help="outsim://[HOST]:4123 LFS / BeamNG OutSim")
SOURCES.add("f1", "p3dof.telemetry.f1:F1Source", help="f1://[HOST]:20777 EA F1 23 / 24 / 25 UDP")
SOURCES.add("pcars2", "p3dof.telemetry.pcars2:PCars2Source", help="pcars2://[HOST]:5606 Project CARS 2 / AMS2 UDP")
SOURCES.add(
    "codemasters",
    "p3dof.telemetry.codemasters:CodemastersSource",
    help="codemasters://[HOST]:20777 DiRT / GRID extradata=3",
)
SOURCES.add(
    "eawrc", "p3dof.telemetry.eawrc:EAWrcSource", help="eawrc://[HOST]:20777 EA SPORTS WRC UDP (?telemetry=DIR)"
)
SOURCES.add(
    "gt7", "p3dof.telemetry.gt7:GT7Source", help="gt7://[CONSOLE] Gran Turismo 7 (heartbeat 33739, listen 33740)"
)
SOURCES.add(
    "scs-shm", "p3dof.telemetry.scs:SCSSharedMemorySource", help="scs-shm:// ETS2 / ATS via scs-sdk-plugin (Windows)"
)
SOURCES.add("xplane", "p3dof.telemetry.xplane:XPlaneSource", help="xplane://[HOST]:49000 X-Plane 11/12 Data Output")
SOURCES.add("dcs", "p3dof.telemetry.dcs:DcsSource", help="dcs://[HOST]:7788 DCS World (bundled p3dof_export.lua)")
SOURCES.add(
    "generic-udp",
    "p3dof.telemetry.generic:GenericUdpSource",
    help="generic-udp://[HOST]:4444?fields=t,ax,ay,az,... any layout (SimHub/FlyPT custom output, scripts)",
)
SOURCES.add(
    "auto",
    "p3dof.telemetry.auto:AutoSource",
    help="auto: every known game's default port (and shared memory); the first that sends wins",
)


def scheme_of(url: str) -> str:
    """The registry name of a source URL: ``"sample"`` or the part before ``://``."""
    return url if "://" not in url else url.split("://", 1)[0]


def open_source(url: str, **kw: Any) -> Source:
    """Create a source from its URL (see the module docstring). The source is not opened yet.

    Raises:
        UnknownNameError: Unknown scheme (a ValueError; the message lists the supported ones).
        TelemetryError: A recording that is missing or lacks a column.
    """
    return SOURCES.get(scheme_of(url)).from_url(url, **kw)
