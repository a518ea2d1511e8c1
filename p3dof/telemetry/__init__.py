"""Game telemetry: one sample type in SI / ISO 8855 car axes, decoders, and sources by URL."""

from .sample import CSV_COLUMNS, GameState, TelemetryError, TelemetrySample, validate
from .sources import ReplaySource, Source, open_source, read_recording, write_recording

__all__ = [
    "CSV_COLUMNS",
    "GameState",
    "ReplaySource",
    "Source",
    "TelemetryError",
    "TelemetrySample",
    "open_source",
    "read_recording",
    "validate",
    "write_recording",
]
