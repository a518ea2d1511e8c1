"""Files p3dof reads whole: read with a size cap, so an endless input cannot exhaust memory.

A rig file or a cueing profile is a few kB; ``/dev/zero``, a FIFO that never ends or a mistyped
path to a video is refused after :data:`TEXT_CAP` bytes instead of being read until memory runs out.
Callers keep their own error types: the helpers raise :class:`OSError` (``EFBIG`` for too large,
``EINVAL`` for a file that must be a regular one and is not), which every caller already turns into
its one-line error naming the file.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

__all__ = ["DATA_DIR", "TEXT_CAP", "read_capped", "read_text_capped", "require_regular_file"]

DATA_DIR = Path(__file__).resolve().parent / "data"
"""The package data shipped in the wheel (URDF, meshes, reference poses, profiles, sample session)."""

TEXT_CAP = 1 << 20
"""The largest rig file or cueing profile read [bytes] (1 MiB)."""


def read_capped(path: str | os.PathLike[str], cap: int = TEXT_CAP) -> bytes:
    """The bytes of ``path``, at most ``cap`` of them.

    Raises:
        OSError: Unreadable, or longer than ``cap`` bytes (``errno.EFBIG``).
    """
    with open(path, "rb") as f:
        data = f.read(cap + 1)
    if len(data) > cap:
        raise OSError(errno.EFBIG, f"longer than {cap // 1024} KiB: not a file of this kind", str(path))
    return data


def read_text_capped(path: str | os.PathLike[str], cap: int = TEXT_CAP) -> str:
    """:func:`read_capped` decoded as UTF-8 (``UnicodeDecodeError`` for other bytes)."""
    return read_capped(path, cap).decode("utf-8")


def require_regular_file(path: str | os.PathLike[str]) -> Path:
    """``path`` if it is a regular file (not a device, FIFO or directory).

    Raises:
        FileNotFoundError: It does not exist.
        OSError: It is not a regular file (``errno.EINVAL``).
    """
    p = Path(path)
    st = os.stat(p)
    if not stat.S_ISREG(st.st_mode):
        raise OSError(errno.EINVAL, "not a regular file (a device, FIFO or folder)", str(p))
    return p
