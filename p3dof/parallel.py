"""Run independent pieces of a study on every core, or on a Dask cluster (issue 27, part 4).

:func:`run_map` applies a picklable function to a list of items and returns the results **in the
items' order**, whatever ran where, so a parallel run gives the serial run's results (each item
carries its own seed; nothing depends on which worker took it):

* ``workers=1`` (and no scheduler): in this process, one item after the other;
* ``workers=N``: N processes (:class:`concurrent.futures.ProcessPoolExecutor`, ``spawn``: no
  inherited threads or open devices);
* ``scheduler="tcp://HOST:PORT"``: an existing Dask distributed cluster
  (``pip install 'p3dof[cluster]'``; each worker needs p3dof installed, same version).

A cluster pays only for big studies: a design sweep of 10^6 candidates (~10 min per core here) or
``tune``/``assess`` over hours of recordings; below a few seconds of work the start-up of the
processes costs more than it saves, and :func:`run_map` runs a single item in-process.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from p3dof.exceptions import InvalidInputError, P3dofError

__all__ = ["CONNECT_TIMEOUT", "ClusterError", "default_workers", "run_map", "validate_scheduler"]

CONNECT_TIMEOUT = 10.0
"""How long to try to reach a Dask scheduler [s]."""

T = TypeVar("T")
R = TypeVar("R")


class ClusterError(P3dofError):
    """The Dask scheduler could not be reached or a task failed on the cluster (the message says
    which, one line)."""


def default_workers() -> int:
    """The cores this process may use (the ``--workers`` default)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def validate_scheduler(address: str) -> str:
    """``tcp://HOST:PORT`` (or ``tls://``), else InvalidInputError."""
    import re

    m = re.fullmatch(r"(tcp|tls)://[A-Za-z0-9.\-_\[\]:]+:(\d{1,5})", address or "")
    if not m:
        raise InvalidInputError("scheduler", address, "must be tcp://HOST:PORT (a Dask distributed scheduler)")
    if not 1 <= int(m.group(2)) <= 65535:
        raise InvalidInputError("scheduler", address, "its port must be in 1..65535 (Dask's default is 8786)")
    return address


def run_map(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``[fn(x) for x in items]``, in order, serially, in ``workers`` processes or on the Dask
    cluster at ``scheduler``; ``progress(done, total)`` as results arrive.

    Raises:
        InvalidInputError: ``workers`` < 1 or a malformed ``scheduler``.
        ClusterError: The scheduler is unreachable, dask.distributed is missing, or a task failed
            on the cluster with an error that is not p3dof's own.
        P3dofError: Whatever ``fn`` raises (the first failing item's, as in a serial run).
    """
    n = len(items)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InvalidInputError("workers", workers, "must be a whole number >= 1")
    say = progress or (lambda done, total: None)
    if scheduler is not None:
        return _dask_map(fn, items, validate_scheduler(scheduler), say)
    if workers == 1 or n <= 1:
        out = []
        for i, x in enumerate(items):
            out.append(fn(x))
            say(i + 1, n)
        return out
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[Any] = [None] * n
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, n), mp_context=ctx) as pool:
        futures = {pool.submit(fn, x): i for i, x in enumerate(items)}
        done = 0
        try:
            for f in as_completed(futures):
                results[futures[f]] = f.result()
                done += 1
                say(done, n)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return results


def _connect(client_class: Any, address: str) -> Any:
    """A Dask client of ``address``, made on a thread with a hard deadline: whatever listens there
    (a silent listener that never finishes the handshake, a web server whose reply Dask reads as a
    3 EiB frame) is one ClusterError after :data:`CONNECT_TIMEOUT` + 5 s, never a hang or a crash."""
    import threading

    class _Client(client_class):  # type: ignore[misc]
        def __del__(self) -> None:
            """Nothing at collection: a client is closed by :func:`_dask_map`; one half made by a
            failed connection would otherwise wait 20 s (and print a traceback) to close nothing."""

    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = _Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except BaseException as e:  # MemoryError from a garbage frame included: reported below
            # only the words leave this thread: the half-made client is collected here (its
            # __del__ waits 20 s to close a connection that never was, on this daemon thread)
            box["error"] = (type(e).__name__, str(e), isinstance(e, (OSError, TimeoutError)))

    t = threading.Thread(target=connect, name="p3dof-dask-connect", daemon=True)
    t.start()
    t.join(CONNECT_TIMEOUT + 5.0)
    if t.is_alive():
        raise ClusterError(
            f"no Dask scheduler answers at {address} (something listens there but did not complete "
            f"Dask's handshake within {CONNECT_TIMEOUT + 5:g} s): is it the scheduler's port (default 8786)?"
        )
    if "error" in box:
        name, text, network = box["error"]
        raise ClusterError(
            f"cannot reach the Dask scheduler at {address}: {name}; {text if network else 'is it a Dask scheduler?'}"
        )
    return box["client"]


def _dask_map(fn: Callable[[T], R], items: Sequence[T], address: str, say: Callable[[int, int], None]) -> list[R]:
    try:
        from distributed import Client
    except ImportError:
        raise ClusterError(
            "a Dask scheduler needs dask distributed: pip install 'p3dof[cluster]' (on this machine and the workers)"
        ) from None
    client = _connect(Client, address)
    try:
        futures = client.map(fn, list(items), pure=False)
        results: list[Any] = []
        for done, f in enumerate(futures, start=1):  # in order: progress as the head of the queue lands
            try:
                results.append(f.result())
            except P3dofError:
                raise
            except Exception as e:
                raise ClusterError(f"a task failed on the cluster at {address}: {type(e).__name__}: {e}") from None
            say(done, len(futures))
        return results
    finally:
        client.close()
