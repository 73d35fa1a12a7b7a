"""Small helpers shared by the benchmarks: summaries of timing samples, machine load, RSS."""
from __future__ import annotations

import os
import threading
from typing import Sequence

import numpy as np


def summary(seconds: Sequence[float], scale: float = 1e3) -> dict[str, float | int]:
    """mean/std/min/median/p90/p99/max of samples in seconds, returned in ms (``scale``)."""
    x = np.asarray(seconds, dtype=np.float64) * scale
    if x.size == 0:
        return {"n": 0, "mean": float("nan"), "std": float("nan"), "min": float("nan"), "median": float("nan"),
                "p90": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"n": int(x.size), "mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
            "min": float(x.min()), "median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def loadavg() -> list[float]:
    """1/5/15-minute load averages (the machine is shared: numbers are only comparable within a run)."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def rss_bytes() -> int:
    """Resident set size of this process now."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0


class RssPeak:
    """Samples this process's RSS in a thread while the ``with`` block runs (not during timed trials:
    the sampler competes for the GIL). ``peak`` and ``before`` are bytes."""

    def __init__(self, period: float = 0.001) -> None:
        self.period = period
        self.before = self.peak = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self.peak = max(self.peak, rss_bytes())

    def __enter__(self) -> "RssPeak":
        self.before = self.peak = rss_bytes()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.peak = max(self.peak, rss_bytes())
