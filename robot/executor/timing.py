"""Waiting for a control-loop deadline: sleep until close to it, then spin.

``time.sleep`` wakes a thread up to about a millisecond late (more on a loaded machine); busy-
waiting the last ``spin`` seconds absorbs that at the cost of that much CPU per period.
``streampi bench executor`` compares the two strategies.
"""
from __future__ import annotations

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
