"""Files a run writes: output paths checked before the run starts, and CSV streamed to disk.

:class:`CsvStream` writes rows as they arrive and flushes at least every ``flush_interval``
seconds, so a crash, SIGKILL or power cut loses about a second at most. A ``.gz`` file is written
as a series of complete gzip members, one per flush (RFC 1952 allows any number; ``gzip`` and
Python read them as one stream), so the file is valid gzip up to the last flush even when the
process is killed mid-run. Floats are written with ``repr`` (shortest round-trip: exact float64).
"""

from __future__ import annotations

import gzip
import io
import numbers
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from p3dof.exceptions import OutputError

__all__ = ["CsvStream", "check_output_dir", "check_output_file", "fmt"]


def _probe(folder: Path, what: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create {what} {folder}: {e.strerror or e}; choose another output folder") from None
    if not folder.is_dir():
        raise OutputError(f"{what} {folder} exists and is not a folder; choose another output folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".p3dof-write-test-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as e:
        raise OutputError(f"cannot write in {what} {folder}: {e.strerror or e}; choose another output folder") from None


def check_output_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and prove it is writable, before a run starts.

    Raises:
        OutputError: (an ``OSError``) naming the folder and why.
    """
    p = Path(path)
    _probe(p, "output folder")
    return p


def check_output_file(path: str | Path) -> Path:
    """Prove the file ``path`` can be created (its folder exists or can be made, and is writable).

    Raises:
        OutputError: (an ``OSError``) naming the path and why.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"output file {p} is a folder; give a file name (e.g. {p / 'lap.csv.gz'})")
    _probe(p.parent if str(p.parent) else Path("."), "folder of the output file")
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f"output file {p} is not writable")
    return p


def fmt(v: Any) -> str:
    """A CSV field: floats (numpy's too) round-trip exactly (``repr`` of the float), booleans and
    integers as digits."""
    if isinstance(v, (bool, np.bool_, numbers.Integral)):
        return str(int(v))
    if isinstance(v, numbers.Real):
        return repr(float(v))
    return str(v)


class CsvStream:
    """CSV rows streamed to ``path`` (``.gz`` compresses), flushed at least every ``flush_interval`` s.

    Args:
        path: Output file; ``.gz`` writes gzip members.
        columns: Header row.
        comments: Lines written first, each prefixed with "# ".
        flush_interval: Longest time between flushes [s].

    Raises:
        OutputError: The file cannot be created.
    """

    def __init__(
        self, path: str | Path, columns: Sequence[str], comments: Sequence[str] = (), flush_interval: float = 1.0
    ) -> None:
        self.path = check_output_file(path)
        self.gz = self.path.suffix == ".gz"
        self.flush_interval = float(flush_interval)
        self.rows = 0
        try:
            self._f: IO[bytes] | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise OutputError(f"cannot create {self.path}: {e.strerror or e}") from None
        self._buf = io.StringIO()
        for c in comments:
            for line in str(c).splitlines() or [""]:
                self._buf.write(f"# {line}\n")
        self._buf.write(",".join(columns) + "\n")
        self._last_flush = time.monotonic()
        self.flush()

    def __enter__(self) -> CsvStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, row: Sequence[Any]) -> None:
        """Append one row; flushes when ``flush_interval`` has passed since the last flush."""
        self._buf.write(",".join(fmt(v) for v in row) + "\n")
        self.rows += 1
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write what is buffered to the OS (a complete gzip member for ``.gz``)."""
        if self._f is None:
            return
        text = self._buf.getvalue()
        if text:
            data = text.encode("utf-8")
            self._f.write(gzip.compress(data, mtime=0) if self.gz else data)
            self._buf = io.StringIO()
        self._f.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._f is not None:
            self.flush()
            self._f.close()
            self._f = None
