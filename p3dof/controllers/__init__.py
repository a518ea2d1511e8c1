"""Sinks for controllers people already own (the same :data:`p3dof.runtime.sinks.SINKS` registry).

* :mod:`p3dof.controllers.strings` — ``serial-string://`` and ``udp-string://``: FlyPT Mover /
  SimTools-style output strings (``<A{m1:0-1023}><B{m2:0-1023}>``, decimal or binary), for
  Thanos/motion4sim-style boards and other firmwares.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def create_pose_out(url: str, platform: Any = None, cor: Sequence[float] = (0.0, 0.0, 0.0)) -> Any:
    """The ``--pose-out`` observer for ``url``: ``oxrmc://flypt|srs[?dir=DIR]`` or ``udp://HOST:PORT``.

    Args:
        url: Where the pose goes.
        platform: The rig's kinematics (default Table I).
        cor: The centre of rotation in the plate frame [m] (the rig file's ``[vr]``; oxrmc only).

    Raises:
        InvalidInputError: An unknown scheme or a malformed URL.
        OutputError: The file-backed mapping cannot be written.
    """
    from urllib.parse import urlparse

    from p3dof.exceptions import InvalidInputError

    scheme = urlparse(url).scheme
    if scheme == "oxrmc":
        from p3dof.controllers.oxrmc import OxrmcPoseOut

        return OxrmcPoseOut(url, platform, cor)
    if scheme == "udp":
        from p3dof.controllers.pose_out import PoseOut

        return PoseOut(url, platform)
    raise InvalidInputError("pose_out", url, "must be oxrmc://flypt, oxrmc://srs (?dir=DIR) or udp://HOST:PORT")
