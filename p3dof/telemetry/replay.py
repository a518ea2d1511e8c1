"""Recordings: the CSV format (optionally gzip), reading, writing, replaying, and recording a source.

The format (``docs/telemetry.md``): ``#`` comment lines, then a header with
:data:`~p3dof.telemetry.sample.CSV_COLUMNS` and one row per sample (SI units, ISO 8855 car axes).
"""

from __future__ import annotations

import csv
import gzip
import io
import zlib
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlparse

from p3dof.files import DATA_DIR
from p3dof.outputs import CsvStream
from p3dof.telemetry.base import Source
from p3dof.telemetry.sample import CSV_COLUMNS, EXTRA_COLUMNS, GameState, TelemetryError, TelemetrySample

__all__ = [
    "SAMPLE_PATH",
    "ReplaySource",
    "open_recording",
    "read_recording",
    "record",
    "sample_row",
    "write_recording",
]

SAMPLE_PATH = DATA_DIR / "sample_lap.csv.gz"
"""The bundled 50 s synthetic driving session."""


def _open_text(path: Path) -> IO[str]:
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8")
    return open(path, encoding="utf-8")


HEADER = (
    "p3dof telemetry recording v1. Car axes ISO 8855: x forward, y left, z up.",
    "accel: car acceleration without gravity; w: roll/pitch/yaw rates; roll>0 right side down,",
    "pitch>0 nose down. state: 0 driving, 1 paused, 2 in pit, 3 menu. Floats: exact (repr).",
    "Optional (empty = not sent): rpm [rev/min], gear (-1 reverse, 0 neutral), susp_*_m suspension",
    "travel per wheel [m, compression +], surface (0 road, 1 kerb, 2 off the road).",
)


def _extras(row: dict[str, str | None], present: tuple[str, ...]) -> dict:
    """The optional fields of a row (``ValueError`` on a cell that is not a number)."""
    if not present:
        return {}
    cell = {c: (row.get(c) or "").strip() for c in present}
    out: dict = {}
    if cell.get("rpm"):
        out["rpm"] = float(cell["rpm"])
    for name in ("gear", "surface"):
        if cell.get(name):
            out[name] = int(cell[name])
    travel = [cell.get(c, "") for c in EXTRA_COLUMNS[2:6]]
    if all(travel):
        out["suspension"] = tuple(float(x) for x in travel)
    return out


def read_recording(path: str | Path) -> tuple[list[TelemetrySample], Counter]:
    """Read a recording; rows that do not parse are skipped and counted by reason. A file cut short
    (a crash while recording, a truncated download) keeps the rows before the cut and counts
    ``truncated``.

    Raises:
        TelemetryError: The file is missing (``missing_file``), unreadable or not a recording
            (``unreadable``), or lacks a column (``missing_column``, named in the message).
    """
    path = Path(path)
    if not path.is_file():
        raise TelemetryError("missing_file", f"no such recording: {path}")
    rejected: Counter = Counter()
    out: list[TelemetrySample] = []
    try:
        with _open_text(path) as f:
            lines = (ln for ln in f if not ln.startswith("#"))
            reader = csv.DictReader(lines)
            cols = reader.fieldnames or []
            extra = tuple(c for c in EXTRA_COLUMNS if c in cols)
            for c in CSV_COLUMNS:
                if c not in cols:
                    raise TelemetryError(
                        "missing_column",
                        f"{path}: column {c!r} missing; the header must have {', '.join(CSV_COLUMNS)}",
                    )
            for row in reader:
                try:
                    v = [float(row[c]) for c in CSV_COLUMNS]
                    state = GameState(int(v[11]))
                    opt = _extras(row, extra)
                except (TypeError, ValueError, OverflowError):
                    rejected["malformed_row"] += 1
                    continue
                out.append(
                    TelemetrySample(
                        v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9]), v[10], state, **opt
                    )
                )
    except TelemetryError:
        raise
    except (OSError, EOFError, UnicodeDecodeError, csv.Error, zlib.error) as e:
        if not out:
            raise TelemetryError("unreadable", f"{path}: not a readable recording ({type(e).__name__}: {e})") from None
        rejected["truncated"] += 1
    return out, rejected


def sample_row(s: TelemetrySample) -> list[float | int | str]:
    """The CSV row of a sample (columns :data:`~p3dof.telemetry.sample.CSV_COLUMNS`, then
    :data:`~p3dof.telemetry.sample.EXTRA_COLUMNS` with empty cells for the fields not sent)."""
    travel: tuple[float | str, ...] = tuple(s.suspension) if s.suspension is not None else ("",) * 4
    return [
        *(float(x) for x in s.as_row()[:-1]),
        int(s.state),
        "" if s.rpm is None else float(s.rpm),
        "" if s.gear is None else int(s.gear),
        *(x if x == "" else float(x) for x in travel),
        "" if s.surface is None else int(s.surface),
    ]


def open_recording(path: str | Path, comment: str = "", flush_interval: float = 1.0) -> CsvStream:
    """A :class:`~p3dof.outputs.CsvStream` for a recording (header and columns written), to
    :meth:`~p3dof.outputs.CsvStream.write` ``sample_row(s)`` into as samples arrive."""
    return CsvStream(path, CSV_COLUMNS + EXTRA_COLUMNS, (*HEADER, *comment.splitlines()), flush_interval)


def write_recording(path: str | Path, samples: Iterable[TelemetrySample], comment: str = "") -> int:
    """Write samples as a recording CSV (``.gz`` compresses). Returns the number of rows."""
    with open_recording(path, comment) as w:
        for s in samples:
            w.write(sample_row(s))
        return w.rows


class ReplaySource(Source):
    """Replays a list of samples; ``poll(now)`` returns those with ``t - t0 <= now``."""

    replay = True

    def __init__(self, samples: list[TelemetrySample], url: str = "replay", pre_rejected: Counter | None = None):
        super().__init__()
        self.url = url
        self._samples = samples
        self._i = 0
        self._t0 = samples[0].t if samples else 0.0
        if pre_rejected:
            self.stats.rejected.update(pre_rejected)
            self.stats.received += sum(pre_rejected.values())

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> ReplaySource:
        """``sample`` (the bundled session) or ``file://PATH`` (a recording).

        Raises:
            TelemetryError: A recording that is missing, lacks a column, or has no valid rows.
        """
        if url == "sample":
            samples, rej = read_recording(SAMPLE_PATH)
            return cls(samples, "sample", rej)
        p = urlparse(url)
        path = (p.netloc + p.path) if p.netloc else p.path
        samples, rej = read_recording(path)
        if not samples:
            raise TelemetryError("empty_recording", f"{path}: no valid rows")
        return cls(samples, url, rej)

    @property
    def samples(self) -> list[TelemetrySample]:
        """The samples of the recording (valid ones, in order)."""
        return self._samples

    @property
    def duration(self) -> float:
        return (self._samples[-1].t - self._t0) if self._samples else 0.0

    @property
    def exhausted(self) -> bool:
        return self._i >= len(self._samples)

    def poll(self, now: float) -> list[TelemetrySample]:
        out = []
        while self._i < len(self._samples) and self._samples[self._i].t - self._t0 <= now + 1e-9:
            s = self._accept(self._samples[self._i])
            self._i += 1
            if s is not None:
                out.append(s)
        return out


def record(
    source: Source,
    sink: Callable[[TelemetrySample], None],
    duration: float | None = None,
    poll_interval: float = 0.001,
) -> int:
    """Pass every sample a source yields to ``sink`` until ``duration`` [s] passes, a replay is
    exhausted, or Ctrl-C / SIGTERM (a KeyboardInterrupt ends the recording cleanly). The source is
    opened and closed here. Returns the number of samples.

    Typical ``sink``: ``lambda s: stream.write(sample_row(s))`` on :func:`open_recording`.
    """
    import time

    n = 0
    t0 = time.monotonic()
    try:
        with source:
            while duration is None or time.monotonic() - t0 < duration:
                for s in source.poll(time.monotonic() - t0):
                    sink(s)
                    n += 1
                if source.replay and source.exhausted:
                    break
                time.sleep(poll_interval)
    except KeyboardInterrupt:
        pass
    return n
