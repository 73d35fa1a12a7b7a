"""Waiting for a control-loop deadline: sleep until close to it, then spin.

``time.sleep`` wakes a thread up to about a millisecond late (more on a loaded machine); busy-
waiting the last ``spin`` seconds absorbs that at the cost of that much CPU per period.
``streampi bench executor`` compares the two strategies.
"""
from __future__ import annotations

import os
import time


def sleep_until(deadline: float, spin: float = 0.0015) -> float:
    """Wait until ``time.monotonic() >= deadline``; returns the time it woke at."""
    dt = deadline - spin - time.monotonic()
    if dt > 0:
        time.sleep(dt)
    now = time.monotonic()
    while now < deadline:
        now = time.monotonic()
    return now


def request_realtime_priority(priority: int = 10) -> str:
    """Put the calling thread under SCHED_FIFO if the OS allows it; returns what it runs under.

    On a loaded machine the default scheduler wakes a 200 Hz loop many milliseconds late
    (``streampi bench executor``: p99 period error 8-46 ms here, 0.1-0.3 ms under SCHED_FIFO)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, PermissionError, OSError) as e:
        return f"default (SCHED_FIFO refused: {e.__class__.__name__})"
