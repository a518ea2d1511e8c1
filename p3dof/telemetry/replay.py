"""Recordings: the CSV format (optionally gzip), reading, writing, replaying, and recording a source.

The format (``docs/telemetry.md``): ``#`` comment lines, then a header with
:data:`~p3dof.telemetry.sample.CSV_COLUMNS` and one row per sample (SI units, ISO 8855 car axes).
"""

from __future__ import annotations

import csv
import gzip
import io
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlparse

from .base import Source
from .sample import CSV_COLUMNS, GameState, TelemetryError, TelemetrySample

__all__ = ["SAMPLE_PATH", "ReplaySource", "read_recording", "record", "write_recording"]

SAMPLE_PATH = Path(__file__).resolve().parent.parent / "data" / "sample_lap.csv.gz"
"""The bundled 50 s synthetic driving session."""


def _open_text(path: Path) -> IO[str]:
    if path.suffix == ".gz":
        return io.TextIOWrapper(gzip.open(path, "rb"), encoding="utf-8")
    return open(path, encoding="utf-8")


def read_recording(path: str | Path) -> tuple[list[TelemetrySample], Counter]:
    """Read a recording; rows that do not parse are skipped and counted by reason.

    Raises:
        TelemetryError: The file lacks a column (``missing_column``, named in the message).
    """
    path = Path(path)
    if not path.exists():
        raise TelemetryError("missing_file", f"no such recording: {path}")
    rejected: Counter = Counter()
    out = []
    with _open_text(path) as f:
        lines = (ln for ln in f if not ln.startswith("#"))
        reader = csv.DictReader(lines)
        cols = reader.fieldnames or []
        for c in CSV_COLUMNS:
            if c not in cols:
                raise TelemetryError(
                    "missing_column", f"{path}: column {c!r} missing; the header must have {', '.join(CSV_COLUMNS)}"
                )
        for row in reader:
            try:
                v = [float(row[c]) for c in CSV_COLUMNS]
                state = GameState(int(v[11]))
            except (TypeError, ValueError):
                rejected["malformed_row"] += 1
                continue
            out.append(TelemetrySample(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6]), (v[7], v[8], v[9]), v[10], state))
    return out, rejected


def write_recording(path: str | Path, samples: Iterable[TelemetrySample], comment: str = "") -> int:
    """Write samples as a recording CSV (``.gz`` compresses). Returns the number of rows."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f: IO[str]
    if path.suffix == ".gz":
        f = io.TextIOWrapper(gzip.GzipFile(path, "wb", mtime=0), encoding="utf-8", newline="")
    else:
        f = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115 - closed by the with below
    n = 0
    with f:
        f.write("# p3dof telemetry recording v1. Car axes ISO 8855: x forward, y left, z up.\n")
        f.write("# accel: car acceleration without gravity; w: roll/pitch/yaw rates; roll>0 right side down,\n")
        f.write("# pitch>0 nose down. state: 0 driving, 1 paused, 2 in pit, 3 menu.\n")
        if comment:
            for line in comment.splitlines():
                f.write(f"# {line}\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for s in samples:
            w.writerow([f"{x:.6g}" for x in s.as_row()[:-1]] + [int(s.state)])
            n += 1
    return n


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


def record(source: Source, duration: float | None = None, poll_interval: float = 0.001) -> list[TelemetrySample]:
    """Collect the samples a source yields until ``duration`` [s] passes, a replay is exhausted, or
    Ctrl-C (KeyboardInterrupt ends the recording; the samples so far are returned).

    The source is opened and closed here.
    """
    import time

    samples: list[TelemetrySample] = []
    t0 = time.monotonic()
    try:
        with source:
            while duration is None or time.monotonic() - t0 < duration:
                samples.extend(source.poll(time.monotonic() - t0))
                if source.replay and source.exhausted:
                    break
                time.sleep(poll_interval)
    except KeyboardInterrupt:
        pass
    return samples
