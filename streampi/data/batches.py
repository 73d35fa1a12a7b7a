"""Turning sampled indices into the training batch of ``streampi/model/batch.py``.

Per-frame prompt tokens and normalized actions are computed once for the whole dataset (they do
not depend on the sample), so building a batch is gathers plus image scaling.
"""
from __future__ import annotations

import operator
import re

import numpy as np
import torch

from streampi.data.framecache import FrameCache
from streampi.data.lerobot import LeRobotDataset
from streampi.data.sampler import SampleIndices
from streampi.model.normalize import with_min_range
from streampi.types import CAMERAS

_OPS = {"<=": operator.le, ">=": operator.ge, "==": operator.eq, "!=": operator.ne, "<": operator.lt, ">": operator.gt}


def select_episodes(ds: LeRobotDataset, where: str | None) -> np.ndarray:
    """Episode indices whose recorded metadata satisfies ``where`` (e.g. ``"swaps<=1"``); all if None."""
    if not where:
        return np.arange(ds.num_episodes)
    m = re.fullmatch(r"\s*(\w+)\s*(<=|>=|==|!=|<|>)\s*(\S+)\s*", where)
    if not m:
        raise ValueError(f"cannot parse episode filter {where!r}; expected e.g. 'swaps<=1'")
    key, op, value = m.groups()
    col = f"extra/{key}"
    if col not in ds.episodes[0]:
        known = sorted(k[6:] for k in ds.episodes[0] if k.startswith("extra/"))
        raise ValueError(f"episodes have no recorded {key!r}; they have {known}")
    target = type(ds.episodes[0][col])(value) if not isinstance(ds.episodes[0][col], bool) else value.lower() == "true"
    chosen = [i for i, e in enumerate(ds.episodes) if _OPS[op](e[col], target)]
    if not chosen:
        raise ValueError(f"no episode satisfies {where!r}")
    return np.asarray(chosen, np.int64)


def images_to_model(images: np.ndarray, size: int) -> torch.Tensor:
    """(..., H, W, 3) uint8 -> (..., 3, S, S) float32 in [-1, 1] (resized if H != S)."""
    x = torch.from_numpy(np.ascontiguousarray(images)).movedim(-1, -3).float().div_(127.5).sub_(1.0)
    if x.shape[-1] != size or x.shape[-2] != size:
        lead = x.shape[:-3]
        x = torch.nn.functional.interpolate(x.reshape(-1, *x.shape[-3:]), size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        x = x.reshape(*lead, 3, size, size)
    return x


def norm_stats_from_dataset(ds: LeRobotDataset) -> dict:
    """The model's normalization stats (``streampi.model.normalize``) from the dataset's stats.json,
    with every quantile range at least ``normalize.MIN_RANGE`` wide."""
    pick = ("q01", "q99", "mean", "std")
    return {
        "state": with_min_range({k: ds.stats["observation.state"][k] for k in pick}),
        "actions": with_min_range({k: ds.stats["action"][k] for k in pick}),
    }


def color_jitter(images: torch.Tensor, g: torch.Generator, n: int, rows: slice) -> torch.Tensor:
    """Per-sample brightness, contrast and per-channel gain jitter plus pixel noise on images
    (B, T, V, 3, S, S) in [-1, 1]; the same draw for every frame and view of a sample (a camera's
    colour does not flicker). Why: with a few deterministic demonstrations a model can key on the
    exact colours of the decoded training video, which the live renders (or a camera) do not have.
    The pixel noise is drawn per rank, so a DDP run with augmentation is not bit-equal to one process."""
    shape = (n, 1, 1, 3, 1, 1)
    gain = (1 + 0.08 * (2 * torch.rand(shape, generator=g) - 1))[rows]
    bright = (0.10 * (2 * torch.rand((n, 1, 1, 1, 1, 1), generator=g) - 1))[rows]
    contrast = (1 + 0.15 * (2 * torch.rand((n, 1, 1, 1, 1, 1), generator=g) - 1))[rows]
    mean = images.mean(dim=(-1, -2, -3), keepdim=True)  # (B, T, V, 1, 1, 1)
    # ((x - mean) * contrast + mean) * gain + bright as one scale and one shift per image and channel, and the rest
    # in place: a T=5 batch's images are 4.4 M floats, and each temporary of that size cost about 10 ms here
    scale = contrast * gain
    shift = (1 - contrast) * gain * mean + bright
    noise = torch.randn(images.shape, generator=g)
    return noise.mul_(0.03).addcmul_(images, scale).add_(shift).clamp_(-1.0, 1.0)


class BatchBuilder:
    """Builds batches for one dataset and one model config."""

    def __init__(self, ds: LeRobotDataset, cache: FrameCache, config, norm_stats: dict | None = None, time_alpha: float = 1.5):
        self.ds, self.cache, self.config = ds, cache, config
        self.time_alpha = time_alpha  # flow-matching time ~ Beta(time_alpha, 1), see model.flow.sample_time
        self.cameras = CAMERAS[: config.num_views]
        # a frozen tower's outputs per frame (streampi.data.towercache): batches then carry vision_features, not images
        self.tower_cache = None
        missing = [c for c in self.cameras if c not in cache.cameras]
        if missing:
            raise ValueError(f"frame cache lacks cameras {missing}")
        self.set_norm_stats(norm_stats if norm_stats is not None else norm_stats_from_dataset(ds))

    def set_norm_stats(self, norm_stats: dict) -> None:
        from streampi.model.normalize import normalize
        from streampi.model.prompt import PromptBuilder

        self.norm_stats = norm_stats
        prompts = PromptBuilder(self.config)
        c = self.config
        # (N, L) tokens of every frame: its episode's instruction + its discretized state
        tokens = np.zeros((self.ds.num_frames, c.max_prompt_len), np.int64)
        valid = np.zeros((self.ds.num_frames, c.max_prompt_len), bool)
        state = normalize(self.ds.state, norm_stats["state"])
        for ep in range(self.ds.num_episodes):
            a, b = self.ds.bounds[ep]
            tokens[a:b], valid[a:b] = prompts.many(self.ds.task(ep), state[a:b])
        self.tokens, self.token_valid = torch.from_numpy(tokens), torch.from_numpy(valid)
        self._state_tokens = None  # (N, L) bool, built on the first build() that hides the state
        self._tokenizer = prompts.tokenizer
        actions = normalize(self.ds.action, norm_stats["actions"])  # (N, 14)
        padded = np.zeros((self.ds.num_frames, c.action_dim), np.float32)
        padded[:, : actions.shape[1]] = actions
        self.actions = torch.from_numpy(padded)

    @property
    def state_tokens(self) -> torch.Tensor:
        """(N, L) bool: which prompt tokens of each frame spell its state."""
        from streampi.model.prompt import state_token_mask

        if self._state_tokens is None:
            self._state_tokens = torch.from_numpy(state_token_mask(self.tokens.numpy(), self._tokenizer))
        return self._state_tokens

    def build(self, idx: SampleIndices, rng: np.random.Generator, rows: slice = slice(None), device: torch.device | str = "cpu",
              augment: bool = False, state_dropout: float = 0.0) -> dict[str, torch.Tensor]:
        """The batch for ``idx[rows]``; noise and time are drawn for the whole of ``idx`` from ``rng``
        first, so any split of the rows sees the same draws as the unsplit batch. ``augment``:
        ``color_jitter`` the images (training batches only; held-out losses stay comparable).
        ``state_dropout``: each sample's state tokens (in all its units) are hidden with this
        probability, so the model has to read the arms from the images (drawn after noise and time:
        0 leaves every other draw as it was)."""
        from streampi.model.flow import sample_time

        c = self.config
        n = idx.frames.shape[0]
        g = torch.Generator().manual_seed(int(rng.integers(0, 2**62)))
        noise = torch.randn(n, c.action_horizon, c.action_dim, generator=g)[rows]
        time = sample_time(n, g, alpha=self.time_alpha)[rows]
        if not 0.0 <= state_dropout <= 1.0:
            raise ValueError(f"state_dropout must be in [0, 1], got {state_dropout}")
        hide = (torch.rand(n, generator=g) < state_dropout)[rows] if state_dropout > 0 else None
        frames = idx.frames[rows]  # (B, T)
        f = torch.from_numpy(frames)
        if self.tower_cache is not None:
            if augment:
                raise ValueError("cached tower outputs are of the decoded frames: colour augmentation cannot reach them")
            pixels = {"vision_features": self.tower_cache.gather(frames)}
        else:
            images = images_to_model(self.cache.gather(frames, self.cameras), c.vision.image_size)  # (B, T, V, 3, S, S)
            pixels = {"images": color_jitter(images, g, n, rows) if augment else images}
        batch = {
            **pixels,
            "image_valid": torch.ones(*frames.shape, len(self.cameras), dtype=torch.bool),
            "unit_valid": torch.from_numpy(idx.unit_valid[rows].copy()),
            "tokens": self.tokens[f],
            "token_valid": self.token_valid[f] if hide is None else self.token_valid[f] & ~(hide[:, None, None] & self.state_tokens[f]),
            "actions": self.actions[torch.from_numpy(idx.actions[rows])],
            "action_valid": torch.from_numpy(idx.action_valid[rows].copy()),
            "noise": noise,
            "time": time,
        }
        return {k: v.to(device) for k, v in batch.items()}
