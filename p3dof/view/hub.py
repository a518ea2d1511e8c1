"""The bridge between the control loop and the web view.

The pipeline calls the hub after every tick (it is a pipeline *observer*) with the tick's row; the
hub appends it to a bounded queue (``collections.deque(maxlen=...)``: an O(1) append, no lock, no
allocation beyond the row the pipeline made anyway). The web server drains the queue at its own
rate (30 Hz) on its own thread; if it falls behind, the oldest rows are dropped and counted, the
control loop never waits.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from p3dof.runtime.pipeline import Pipeline
    from p3dof.view.replay import RunReplay

__all__ = ["ViewHub"]


class ViewHub:
    """Observer of a :class:`p3dof.runtime.pipeline.Pipeline` for the web view.

    Args:
        maxlen: Rows kept until the server takes them (2 s at 1 kHz by default).

    Attributes:
        pipeline: The pipeline seen last (for its counters and status; read-only from the server), or
            the :class:`~p3dof.view.replay.RunReplay` of a recorded run, which looks like one.
        published: Rows published so far.
        status_parts: Name -> a function returning a JSON-ready dict, added to the status snapshot
            under that name (e.g. ``pose_out``: what ``--pose-out`` writes); called off the loop.
    """

    def __init__(self, maxlen: int = 2048) -> None:
        self._rows: collections.deque[tuple[float, ...]] = collections.deque(maxlen=maxlen)
        self.pipeline: Pipeline | RunReplay | None = None
        self.published = 0
        self.taken = 0
        self.status_parts: dict[str, Callable[[], dict[str, Any]]] = {}

    def extra_status(self) -> dict[str, Any]:
        """The :attr:`status_parts`, each called now (an error is reported, never raised)."""
        out: dict[str, Any] = {}
        for name, part in list(self.status_parts.items()):
            try:
                out[name] = part()
            except Exception as e:  # a part must never stop the view
                out[name] = {"error": f"{type(e).__name__}: {e}"}
        return out

    def __call__(self, pipeline: Pipeline | RunReplay, row: tuple[float, ...]) -> None:
        self.pipeline = pipeline
        self._rows.append(row)
        self.published += 1

    def take(self) -> list[tuple[float, ...]]:
        """Every row published since the last call (oldest first; single consumer)."""
        out = []
        pop = self._rows.popleft
        while True:
            try:
                out.append(pop())
            except IndexError:
                break
        self.taken += len(out)
        return out

    @property
    def dropped(self) -> int:
        """Rows the queue dropped because nobody took them in time."""
        return max(0, self.published - self.taken - len(self._rows))
