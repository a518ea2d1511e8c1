"""Windows named shared memory, the base of the ``*-shm://`` and ``iracing://`` sources.

The games (Assetto Corsa / ACC, rFactor 2 / Le Mans Ultimate with the shared-memory plugin,
RaceRoom, iRacing) publish their telemetry in named file mappings that exist only on Windows, next
to the game. A source maps them read-only by name (``mmap`` with ``tagname``) and decodes the bytes
at each poll. Elsewhere ``open()`` raises a clear ``unsupported_platform`` error.

The decoding never depends on where the bytes come from: ``views`` (name -> any buffer: an
``mmap``, a ``bytearray``) can be given instead of the Windows names, and ``?dir=DIR`` in the URL
maps files instead (one per mapping, named by :func:`mapping_file`) on any OS. ``p3dof fake-game
iracing --dir DIR`` (and ``acc-shm``, ``rf2-shm``, ``r3e-shm``) writes the bundled session into such
files in the game's own layout, so ``p3dof run --source 'iracing://?dir=DIR'`` can be tried
anywhere; the tests drive every shared-memory source the same way.
"""

from __future__ import annotations

import mmap
import os
import re
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlparse

from p3dof.telemetry.base import Source
from p3dof.telemetry.sample import TelemetryError, TelemetrySample

__all__ = ["SharedMemorySource", "mapping_file", "shm_settings"]


def mapping_file(directory: str | Path, name: str) -> Path:
    """The file that stands for mapping ``name`` under ``?dir=DIR`` (``Local\\IRSDKMemMapFileName``
    -> ``DIR/Local_IRSDKMemMapFileName``)."""
    return Path(directory) / re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_")


def shm_settings(url: str, allowed: tuple[str, ...] = ()) -> dict[str, str]:
    """The query settings of a shared-memory URL (``dir`` and ``allowed``), last value wins.

    Raises:
        InvalidInputError: An unknown setting.
    """
    from p3dof.exceptions import InvalidInputError

    q = parse_qs(urlparse(url).query, keep_blank_values=True)
    unknown = set(q) - {"dir", *allowed}
    if unknown:
        known = ", ".join(f"?{k}=" for k in ("dir", *allowed))
        raise InvalidInputError("source URL", url, f"unknown setting(s) {', '.join(sorted(unknown))}; known: {known}")
    return {k: v[-1] for k, v in q.items()}


class SharedMemorySource(Source):
    """A source reading named mappings (``mappings``: name -> bytes to map).

    Subclasses set ``game``, ``url``, ``mappings``, ``elsewhere`` (what to use off Windows) and
    implement :meth:`read` (the samples of one poll, from :meth:`view`).
    """

    game = "a game"
    mappings: Mapping[str, int] = {}
    elsewhere = ""

    def __init__(self, url: str = "", views: Mapping[str, Any] | None = None, directory: str | None = None) -> None:
        super().__init__()
        self.url = url or self.url
        self._given = dict(views) if views is not None else None
        self.directory = directory
        self._views: dict[str, Any] | None = None
        self._files: list[Any] = []
        self._backing: dict[str, tuple[Any, Path]] = {}  # file-backed maps: name -> (file, path)
        self._t0 = time.monotonic()

    @classmethod
    def from_url(cls, url: str, **kw: Any) -> Source:
        """``scheme://`` (the game's Windows mappings) or ``scheme://?dir=DIR`` (files, any OS)."""
        st = shm_settings(url)
        return cls(url, directory=st.get("dir") or None, **kw)

    @property
    def description(self) -> str:
        return f"{self.game} (shared memory {', '.join(self.mappings)})"

    def open(self) -> None:
        """Map the game's named memory.

        Raises:
            TelemetryError: ``unsupported_platform`` off Windows (the mappings exist only there).
        """
        if self._given is not None:
            self._views = self._given
            return
        if self.directory is not None:
            self._views = {name: self._map_file(name, size) for name, size in self.mappings.items()}
            return
        if sys.platform != "win32":
            raise TelemetryError(
                "unsupported_platform",
                f"{self.url} reads Windows named shared memory and works only on Windows next to the game"
                + (f"; elsewhere use {self.elsewhere}" if self.elsewhere else ""),
            )
        import mmap  # pragma: no cover - Windows only

        try:  # pragma: no cover - Windows only
            self._views = {
                name: mmap.mmap(-1, size, tagname=name, access=mmap.ACCESS_READ) for name, size in self.mappings.items()
            }
        except OSError as e:  # pragma: no cover - Windows only
            raise TelemetryError("unavailable", f"{self.url}: cannot map the game's shared memory: {e}") from None

    def _map_file(self, name: str, size: int) -> mmap.mmap:
        path = mapping_file(self.directory or ".", name)
        try:
            f = open(path, "rb")  # noqa: SIM115 - kept open with the mapping, closed in close()
        except OSError as e:
            raise TelemetryError(
                "unavailable",
                f"{self.url}: cannot open {path} ({e.strerror or e}); is 'p3dof fake-game' writing there?",
            ) from None
        try:
            m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as e:
            f.close()
            raise TelemetryError("unavailable", f"{self.url}: cannot map {path}: {e}") from None
        n = len(m)
        if n < min(size, 4096):  # (a game may map more than it fills: iRacing's 1.2 MB; its readers bound-check)
            m.close()
            f.close()
            raise TelemetryError(
                "unavailable", f"{self.url}: {path} is {n} bytes, too small for {name} ({size} bytes): truncated?"
            )
        self._files.append(f)
        self._backing[name] = (f, path)
        return m

    def close(self) -> None:
        if self._views is not None and self._given is None:
            for m in self._views.values():
                m.close()
        for f in self._files:
            f.close()
        self._files = []
        self._backing = {}
        self._views = None

    def view(self, name: str, offset: int = 0, size: int | None = None) -> bytes:
        """A copy of ``size`` bytes at ``offset`` of mapping ``name`` (all of it by default)."""
        assert self._views is not None
        v = self._views[name]
        end = len(v) if size is None else offset + size
        backing = self._backing.get(name)
        if backing is not None:  # a file that shrank under its mapping would kill us with SIGBUS on access
            f, path = backing
            now = os.fstat(f.fileno()).st_size
            if now < end:
                self.close()
                raise TelemetryError(
                    "unavailable", f"{self.url}: {path} shrank to {now} bytes while mapped (needs {end}): truncated?"
                )
        try:
            return bytes(v[offset:end])
        except ValueError as e:  # closed under us
            raise TelemetryError("unavailable", f"{self.url}: the mapping {name} is gone: {e}") from None

    def read(self, now: float) -> list[TelemetrySample]:
        raise NotImplementedError

    def poll(self, now: float) -> list[TelemetrySample]:
        if self._views is None:
            self.open()
        return self.read(now)

    def clock(self) -> float:
        """Seconds since the source was created (for games without a time stamp)."""
        return time.monotonic() - self._t0
