"""Shared helpers for the executor tests: a closed loop with an ideal arm and the limit checks."""
from __future__ import annotations

import numpy as np

from robot.executor import ArmLimits, ChunkExecutor
from robot.piper import params
from streampi.types import ActionChunk

LIM = ArmLimits.piper()
LOWER, UPPER = np.tile(LIM.lower, 2), np.tile(LIM.upper, 2)
VMAX, AMAX = np.tile(LIM.velocity, 2), np.tile(LIM.acceleration, 2)
HOME = np.tile(np.append(params.HOME_QPOS, 0.03), 2)
PERIOD = 1.0 / 200.0


def chunk(actions: np.ndarray, timestamp: float, dt: float = 1 / 30, source: str = "test") -> ActionChunk:
    return ActionChunk(actions=np.asarray(actions, dtype=np.float32), timestamp=timestamp, dt=dt, source=source)


def stream(fn, ts: float, horizon: int = 50, dt: float = 1 / 30) -> ActionChunk:
    """A chunk sampling the reference ``fn(t) -> (14,)`` from ``ts`` on."""
    return chunk(np.stack([fn(ts + i * dt) for i in range(horizon)]), ts, dt)


class Recorder:
    """Ticks an executor, keeps (time, command) and whether a tick re-initialised from feedback."""

    def __init__(self, ex: ChunkExecutor) -> None:
        self.ex = ex
        self.t: list[float] = []
        self.q: list[np.ndarray] = []
        self.reinit: list[bool] = []

    def tick(self, now: float, measured: np.ndarray | None = None) -> np.ndarray:
        before = self.ex.counters["initialized"]
        meas = self.q[-1] if measured is None and self.q else measured
        q = self.ex.tick(now, meas)
        self.t.append(now)
        self.q.append(q)
        self.reinit.append(self.ex.counters["initialized"] != before)
        return q

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.t), np.asarray(self.q)


def limit_violations(t: np.ndarray, q: np.ndarray, reinit: list[bool] | None = None) -> dict[str, float]:
    """Worst excess over the position / velocity / acceleration limits (0 = none) of a command
    stream sampled at times ``t``. Velocity = first, acceleration = 2 x second divided difference,
    both exact bounds for a C2 trajectory sampled at arbitrary times. Samples at or after a
    re-initialisation from feedback start a new segment."""
    out = {"position": float(max(np.max(q - UPPER), np.max(LOWER - q), 0.0)), "velocity": 0.0, "acceleration": 0.0}
    starts = [0] + [i for i, r in enumerate(reinit or []) if r and i > 0]
    bounds = starts + [len(t)]
    for s, e in zip(bounds[:-1], bounds[1:]):
        ts, qs = t[s:e], q[s:e]
        if len(ts) < 2:
            continue
        dt = np.diff(ts)
        keep = dt > 0
        v = np.diff(qs, axis=0)[keep] / dt[keep, None]
        out["velocity"] = max(out["velocity"], float(np.max(np.abs(v) - VMAX * (1 + 1e-6) - 1e-9, initial=0.0)))
        if len(ts) < 3:
            continue
        t0, t1, t2 = ts[:-2], ts[1:-1], ts[2:]
        ok = (t1 > t0) & (t2 > t1)
        d1 = (qs[1:-1] - qs[:-2]) / np.where(ok, t1 - t0, 1.0)[:, None]
        d2 = (qs[2:] - qs[1:-1]) / np.where(ok, t2 - t1, 1.0)[:, None]
        acc = 2 * (d2 - d1) / np.where(ok, t2 - t0, 1.0)[:, None]
        out["acceleration"] = max(out["acceleration"], float(np.max(np.abs(acc[ok]) - AMAX * (1 + 1e-6) - 1e-6, initial=0.0)))
    return out
