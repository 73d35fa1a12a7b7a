"""Admission checks for incoming chunks: anything malformed is refused with a named reason."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from robot.executor.config import ExecutorConfig
from streampi.types import ACTION_DIM


class ChunkRejected(Exception):
    """A chunk the executor refuses; ``reason`` names the counter it is booked under."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def finite_number(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def check_timing(chunk: Any, now: float | None, cfg: ExecutorConfig) -> tuple[float, float]:
    """The chunk's (timestamp, dt) if they are usable relative to the executor's clock ``now``."""
    ts, dt = getattr(chunk, "timestamp", None), getattr(chunk, "dt", None)
    if not (finite_number(ts) and finite_number(dt)):
        raise ChunkRejected("timing", f"timestamp={ts!r} dt={dt!r} must be finite numbers")
    ts, dt = float(ts), float(dt)
    if not cfg.min_dt <= dt <= cfg.max_dt:
        raise ChunkRejected("timing", f"dt={dt} outside [{cfg.min_dt}, {cfg.max_dt}]")
    if now is not None and ts > now + cfg.max_future:
        raise ChunkRejected("timing", f"timestamp {ts:.3f} is {ts - now:.3f} s ahead of the executor clock")
    return ts, dt


def check_actions(
    chunk: Any, cfg: ExecutorConfig, lower: np.ndarray | None, upper: np.ndarray | None, tol: np.ndarray | None = None
) -> np.ndarray:
    """(H, 14) float64 copy of the chunk's actions, clamped where within ``tol`` (14,) of the
    limits; refused if malformed, non-finite or further out of range.
    ``lower``/``upper`` None skips the range check (Cartesian chunks are checked after IK)."""
    raw = getattr(chunk, "actions", None)
    try:
        a = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ChunkRejected("shape", f"actions are not numeric: {e}") from None
    if a.ndim != 2 or a.shape[1] != ACTION_DIM or not 1 <= a.shape[0] <= cfg.max_horizon:
        raise ChunkRejected("shape", f"actions shape {a.shape}, expected (H, {ACTION_DIM}) with 1 <= H <= {cfg.max_horizon}")
    if not np.all(np.isfinite(a)):
        raise ChunkRejected("nonfinite", f"{int(np.sum(~np.isfinite(a)))} NaN/inf values")
    if lower is not None and upper is not None:
        tol = np.zeros(ACTION_DIM) if tol is None else tol
        bad = (a < lower - tol) | (a > upper + tol)
        if np.any(bad):
            h, d = np.argwhere(bad)[0]
            raise ChunkRejected("range", f"action[{h}, {d}] = {a[h, d]:.4f} outside [{lower[d]:.4f}, {upper[d]:.4f}]")
        a = np.clip(a, lower, upper)
    return a
