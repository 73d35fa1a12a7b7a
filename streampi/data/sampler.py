"""Which frames and actions make one training sample (the paper's random-interval streaming training).

For a target frame t of an episode, the T history frames are t, t−δ1, t−δ1−δ2, … (oldest first in
the output), each gap δ_i ~ U{δmin..δmax} drawn independently, and indices before the episode's
first frame are clipped to it. Temporal masking hides the earliest k ~ U{0..T−1} units, which is
what a tumbling cache looks like right after a reset. The H future actions t..t+H−1 are padded with
the last action past the episode end and marked invalid there.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INTERVAL_MODES = ("random", "fixed", "release")
MASK_MODES = ("sample", "batch", "none")


@dataclass(frozen=True)
class SamplerConfig:
    frames: int = 5  # T: units per sample
    horizon: int = 10  # H: future actions per sample
    interval: str = "random"  # random: per-gap δ ~ U{min..max}; fixed: δ = delta; release: one shared δ = delta + U{−2..2}
    delta_min: int = 3
    delta_max: int = 7
    delta: int = 5  # the fixed interval, and the release mode's base interval
    mask: str = "sample"  # temporal masking: k drawn per sample, once per batch, or never

    def __post_init__(self) -> None:
        if self.frames < 1 or self.horizon < 1:
            raise ValueError("frames and horizon must be >= 1")
        if self.interval not in INTERVAL_MODES:
            raise ValueError(f"interval must be one of {INTERVAL_MODES}")
        if self.mask not in MASK_MODES:
            raise ValueError(f"mask must be one of {MASK_MODES}")
        if not 1 <= self.delta_min <= self.delta_max:
            raise ValueError("need 1 <= delta_min <= delta_max")
        if self.delta < 1 or (self.interval == "release" and self.delta < 3):
            raise ValueError("delta must be >= 1 (>= 3 for the release mode)")


def draw_gaps(rng: np.random.Generator, batch: int, cfg: SamplerConfig) -> np.ndarray:
    """(B, T−1) gaps between consecutive history frames, newest gap first."""
    shape = (batch, cfg.frames - 1)
    if cfg.interval == "random":
        return rng.integers(cfg.delta_min, cfg.delta_max + 1, size=shape)
    if cfg.interval == "fixed":
        return np.full(shape, cfg.delta, dtype=np.int64)
    shared = cfg.delta + rng.integers(-2, 3, size=(batch, 1))
    return np.broadcast_to(shared, shape).copy()


def history_indices(targets: np.ndarray, starts: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """(B, T) global frame indices, oldest first, ending at ``targets``; clipped at ``starts``."""
    back = np.concatenate([np.zeros((gaps.shape[0], 1), np.int64), np.cumsum(gaps, axis=1)], axis=1)  # (B, T) newest first
    idx = np.maximum(targets[:, None] - back, starts[:, None])
    return idx[:, ::-1].copy()


def draw_mask_counts(rng: np.random.Generator, batch: int, cfg: SamplerConfig) -> np.ndarray:
    """(B,) how many of the earliest units each sample hides, k ∈ {0..T−1}."""
    if cfg.mask == "none":
        return np.zeros(batch, np.int64)
    if cfg.mask == "batch":
        return np.full(batch, rng.integers(0, cfg.frames), np.int64)
    return rng.integers(0, cfg.frames, size=batch)


def action_indices(targets: np.ndarray, ends: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(B, H) global indices of the future actions (clipped to the last frame) and their validity."""
    raw = targets[:, None] + np.arange(horizon)[None, :]
    valid = raw < ends[:, None]
    return np.minimum(raw, ends[:, None] - 1), valid


@dataclass
class SampleIndices:
    frames: np.ndarray  # (B, T) global frame index of each unit, oldest first
    unit_valid: np.ndarray  # (B, T) bool, earliest k False
    actions: np.ndarray  # (B, H) global frame index of each future action
    action_valid: np.ndarray  # (B, H) bool, False past the episode end
    episode: np.ndarray  # (B,) episode of each sample


class StreamSampler:
    """Draws sample indices uniformly over all frames of a dataset's episodes."""

    def __init__(self, bounds: np.ndarray, cfg: SamplerConfig, episodes: np.ndarray | None = None, focus: tuple[int, int, float] | None = None):
        """``bounds``: (E, 2) global [from, to) of each episode; ``episodes``: subset to sample from;
        ``focus`` = (a, b, w): targets with frame index a <= i < b within their episode are drawn w times
        as often (e.g. the frames where a memory task's decision is made)."""
        self.bounds = np.asarray(bounds, np.int64)
        self.cfg = cfg
        self.episodes = np.arange(len(self.bounds)) if episodes is None else np.asarray(episodes, np.int64)
        if len(self.episodes) == 0:
            raise ValueError("no episodes to sample from")
        lengths = self.bounds[self.episodes, 1] - self.bounds[self.episodes, 0]
        if np.any(lengths < 1):
            raise ValueError("empty episode in bounds")
        self._cum = np.cumsum(lengths)  # frame k of the subset lies in episode searchsorted(cum, k, 'right')
        self._p = None
        if focus is not None:
            a, b, w = focus
            within = np.concatenate([np.arange(n) for n in lengths])  # frame index inside its episode
            weight = np.where((within >= a) & (within < b), float(w), 1.0)
            self._p = weight / weight.sum()

    @property
    def num_frames(self) -> int:
        return int(self._cum[-1])

    def sample(self, rng: np.random.Generator, batch: int) -> SampleIndices:
        k = rng.integers(0, self.num_frames, size=batch) if self._p is None else rng.choice(self.num_frames, size=batch, p=self._p)
        pos = np.searchsorted(self._cum, k, side="right")
        ep = self.episodes[pos]
        offset = k - np.concatenate([[0], self._cum])[pos]
        starts, ends = self.bounds[ep, 0], self.bounds[ep, 1]
        targets = starts + offset
        frames = history_indices(targets, starts, draw_gaps(rng, batch, self.cfg))
        masked = draw_mask_counts(rng, batch, self.cfg)
        unit_valid = np.arange(self.cfg.frames)[None, :] >= masked[:, None]
        actions, action_valid = action_indices(targets, ends, self.cfg.horizon)
        return SampleIndices(frames, unit_valid, actions, action_valid, ep)
