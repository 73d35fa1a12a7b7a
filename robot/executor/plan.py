"""The merged target trajectory: knots in time, sampled by cubic Hermite interpolation.

Merging happens once per accepted chunk (on the new chunk's time grid), so a tick only samples.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Plan:
    times: np.ndarray  # (N,) strictly increasing [s]
    points: np.ndarray  # (N, 14) joint targets

    def tangents(self) -> np.ndarray:
        """(N, 14) finite-difference slopes (Catmull-Rom on a non-uniform grid)."""
        t, p = self.times, self.points
        if len(t) < 2:
            return np.zeros_like(p)
        m = np.empty_like(p)
        m[1:-1] = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
        m[0] = (p[1] - p[0]) / (t[1] - t[0])
        m[-1] = (p[-1] - p[-2]) / (t[-1] - t[-2])
        return m

    def sample(self, t: float, slopes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(14,) position, velocity and acceleration at time ``t``; outside the knots: at rest."""
        times, pts = self.times, self.points
        zero = np.zeros(pts.shape[1])
        if t <= times[0]:
            return pts[0].copy(), zero, zero.copy()
        if t >= times[-1]:
            return pts[-1].copy(), zero, zero.copy()
        m = self.tangents() if slopes is None else slopes
        i = int(np.searchsorted(times, t, side="right")) - 1
        h = times[i + 1] - times[i]
        s = (t - times[i]) / h
        s2, s3 = s * s, s * s * s
        p0, p1, m0, m1 = pts[i], pts[i + 1], m[i] * h, m[i + 1] * h
        pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
        vel = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * m1) / h
        acc = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (6 - 12 * s) * p1 + (6 * s - 2) * m1) / (h * h)
        return pos, vel, acc

    def sample_linear(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 14) piecewise-linear positions, held constant outside the knots (for merging)."""
        return np.stack([np.interp(t, self.times, self.points[:, d]) for d in range(self.points.shape[1])], axis=1)

    def covers(self, t: np.ndarray) -> np.ndarray:
        return (t >= self.times[0]) & (t <= self.times[-1])

    def ahead(self, t: float, n: int) -> "Plan":
        """The knots from the last one at or before ``t`` on, at most ``n`` of them."""
        i = max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)
        return Plan(self.times[i : i + n], self.points[i : i + n])


def merge_latest(times: np.ndarray, actions: np.ndarray) -> Plan:
    return Plan(times, actions)


def merge_linear(old: Plan | None, times: np.ndarray, actions: np.ndarray, now: float, k: int, dt: float) -> Plan:
    """Cross-fade from the old plan to the new chunk over ``k`` chunk steps starting at ``now``."""
    if old is None:
        return Plan(times, actions)
    w = np.clip((times - now) / (k * dt), 0.0, 1.0)
    w = np.where(old.covers(times), w, 1.0)[:, None]  # where the old plan has ended the new one rules
    return Plan(times, (1.0 - w) * old.sample_linear(times) + w * actions)


def merge_ensemble(chunks: list[Plan], times: np.ndarray, m: float) -> Plan:
    """ACT temporal ensembling: every chunk that predicts a time votes with weight exp(-m * i),
    i = 0 for the oldest chunk covering that time. ``chunks`` are oldest first, the newest last
    (the newest covers all of ``times``)."""
    num = np.zeros((len(times), chunks[-1].points.shape[1]))
    den = np.zeros((len(times), 1))
    rank = np.zeros(len(times))
    for c in chunks:
        cov = c.covers(times)
        w = (np.exp(-m * rank) * cov)[:, None]
        num += w * c.sample_linear(times)
        den += w
        rank += cov
    return Plan(times, num / den)
