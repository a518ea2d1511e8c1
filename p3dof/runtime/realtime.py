"""Real-time scheduling: the process's CPU and priority (``run --realtime``) and the drift-free
wait for a tick that is due on the monotonic clock."""

from __future__ import annotations

import os
import time

__all__ = ["realtime_priority", "sleep_until"]


def realtime_priority(cpu: int | None = None) -> list[str]:
    """Pin this process to one CPU (``cpu``, default the last one it may use) and raise its
    scheduling priority, as far as the OS allows (off by default). Returns what was done, one line
    each; what the OS refuses is said, never raised (SCHED_FIFO needs root or CAP_SYS_NICE on Linux)."""
    done: list[str] = []
    if hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        want = cpus[-1] if cpu is None else cpu
        try:
            os.sched_setaffinity(0, {want})
            done.append(f"pinned to CPU {want}")
        except OSError as e:
            done.append(f"could not pin to CPU {want}: {e.strerror}")
    if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            done.append("SCHED_FIFO priority 50")
            return done
        except OSError as e:
            done.append(f"no SCHED_FIFO ({e.strerror}; needs root or CAP_SYS_NICE)")
    try:
        os.nice(-10)
        done.append("nice -10")
    except (OSError, AttributeError) as e:
        done.append(f"priority unchanged ({getattr(e, 'strerror', e)})")
    return done


def sleep_until(due: float) -> float:
    """Sleep until ``due`` on :func:`time.monotonic` [s] if it is still ahead; returns the time
    read before sleeping (a caller compares it with ``due`` to count a late tick)."""
    now = time.monotonic()
    if now < due:
        time.sleep(due - now)
    return now
