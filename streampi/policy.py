"""StreamPolicy: the streaming inference runtime around a StreamPI model.

Each ``step(obs)`` turns one Observation into one atomic unit (all camera views + the prompt
with the instruction and the discretized state), encodes it against the units already in the
KV cache, then runs N Euler denoising steps that read the cached keys/values without changing
them, and returns an unnormalized (H, 14) ActionChunk.

Cache policies (capacity T = ``frames`` units; ``cache_status()`` shows what is held):

- ``tumbling`` (Algorithm 1 of the paper, the official release): before encoding a step, if the
  cache already holds T units it is flushed, so the model sees windows of 1, 2, ..., T units and
  the first unit of a window restarts at position 0 -- exactly what training's earliest-k
  temporal masking shows it.
- ``sliding`` (ours): a ring of T per-unit K/V slots; when full, the oldest unit is dropped and
  the new one takes its slot. Kept units are never re-encoded, so their K/V still carry what
  they attended to before the eviction (this differs from re-encoding the window; see
  ``mode="recompute"``). Keys are cached before RoPE; after each eviction every kept key is
  rotated afresh to re-based positions (oldest kept unit at 0), so positions stay below
  T * unit_len + H forever and no rounding error accumulates. RoPE depends only on position
  differences and all positions shift by the same amount, so re-basing changes nothing else.

Modes: ``stream`` encodes only the new unit per step; ``recompute`` re-encodes the whole current
window (same window rule as the cache policy) from scratch every step -- the window baseline.
With the tumbling cache both give the same chunks (same noise).

Instruction changes: the effective instruction is the one given to ``set_instruction`` if any,
else ``obs.instruction``. Each unit's prompt carries the instruction it was encoded with. With
``on_instruction_change="flush"`` (default) a change empties the cache/window before the new
step, so the new task starts from a single unit at position 0 (training never mixes
instructions in a window). With ``"keep"`` old units stay, each with its own old prompt.

Prompt packing (``pack_prompt=True``, default): with the byte tokenizer a unit's prompt length
depends only on the instruction (one token per state bin), so the cache's units are sized to the
real prompt (``V * tokens_per_view + len(prompt)`` rows instead of ``config.unit_len``) and
reallocated when the instruction changes (which flushes anyway). Padding is masked and does not
advance positions, so the chunks are the same as with padded units, for less work: the tiny
preset's units shrink from 139 to 27 + 40 + len(instruction) rows. Tokenizers whose prompt length
varies with the state (SentencePiece) and ``on_instruction_change="keep"`` use padded units.
"""
from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .model import StreamPI
from .model.image import preprocess_image
from .model.masks import position_ids
from .model.normalize import identity_stats, normalize, unnormalize, validate_stats
from .model.prompt import PromptBuilder, state_token_mask
from .types import ACTION_DIM, CAMERAS, STATE_DIM, ActionChunk, CachedFrame, Observation

CACHES = ("tumbling", "sliding")
MODES = ("stream", "recompute")
ON_CHANGE = ("flush", "keep")


class StreamPolicy:
    def __init__(
        self,
        model: StreamPI,
        frames: int = 1,
        cache: str = "tumbling",
        mode: str = "stream",
        norm_stats: dict | None = None,
        num_steps: int | None = None,
        on_instruction_change: str = "flush",
        cameras: tuple[str, ...] | None = None,
        seed: int = 0,
        name: str | None = None,
        tokenizer=None,
        pack_prompt: bool = True,
        noise_scale: float = 1.0,
        fixed_noise: bool = False,
        hide_state: bool = False,
    ):
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        if not 0.0 <= noise_scale <= 1.0:
            raise ValueError(f"noise_scale must be in [0, 1], got {noise_scale}")
        for value, allowed, what in ((cache, CACHES, "cache"), (mode, MODES, "mode"), (on_instruction_change, ON_CHANGE, "on_instruction_change")):
            if value not in allowed:
                raise ValueError(f"{what} must be one of {allowed}, got {value!r}")
        cfg = model.config
        cameras = CAMERAS[: cfg.num_views] if cameras is None else tuple(cameras)  # fewer views: the first ones
        if len(cameras) != cfg.num_views:
            raise ValueError(f"model takes {cfg.num_views} views, got cameras {cameras}")
        if cfg.action_dim < ACTION_DIM or cfg.state_dim < STATE_DIM:
            raise ValueError(f"model action_dim/state_dim ({cfg.action_dim}/{cfg.state_dim}) < robot dims {ACTION_DIM}/{STATE_DIM}")
        self.model = model.eval()
        self.config = cfg
        self.frames = frames
        self.cache_policy = cache
        self.mode = mode
        self.on_instruction_change = on_instruction_change
        self.cameras = tuple(cameras)
        self.num_steps = num_steps or cfg.num_denoise_steps
        # The flow starts from N(0, noise_scale^2): 1 samples the learned action distribution, 0 always starts
        # from its centre (one deterministic chunk per input); in between trades spread for variety.
        self.noise_scale = float(noise_scale)
        # fixed_noise: one draw per reset(), reused by every step, so that successive chunks of an episode start
        # from the same point of the flow (a multi-modal policy then keeps to one mode instead of re-drawing it).
        self.fixed_noise = fixed_noise
        self._episode_noise: torch.Tensor | None = None
        self.name = name or f"StreamPI T={frames} {cache}/{mode}"
        if norm_stats is None:
            norm_stats = {"state": identity_stats(STATE_DIM), "actions": identity_stats(ACTION_DIM)}
        validate_stats(norm_stats, {"state": STATE_DIM, "actions": ACTION_DIM})
        self.norm_stats = norm_stats
        self.prompt = PromptBuilder(cfg, tokenizer)  # tokenizer: e.g. SentencePieceTokenizer(path) for pi05 weights
        # hide_state: the prompt's state tokens are masked, for a model trained without them (train --state-dropout 1)
        self.hide_state = bool(hide_state)
        if self.hide_state:
            state_token_mask(np.zeros(1, np.int64), self.prompt.tokenizer)  # fails now for a tokenizer that cannot
        self.device = model.vision_proj.weight.device
        self._gen = torch.Generator(device=self.device).manual_seed(seed)
        # Packing needs one prompt length per instruction: a state-independent length, and no
        # mixing of instructions in the cache.
        self.pack_prompt = (pack_prompt and on_instruction_change == "flush"
                            and bool(getattr(self.prompt.tokenizer, "fixed_length_state", False)))
        self._cache = model.new_cache(1, frames)  # preallocated; reallocated only for a new unit length
        self._override: str | None = None
        self.reset()

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu", **kw: Any) -> "StreamPolicy":
        from .checkpoint import load

        model, stats = load(path, device=device)
        return cls(model, norm_stats=stats, **kw)

    # ---- state -------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Forget all cached units and the step counter (keeps a set_instruction override); with ``seed``,
        restart the noise generator there, so an episode's chunks do not depend on the episodes before it."""
        self._flush()
        self._seq = 0
        self._episode_noise = None
        if seed is not None:
            self._gen.manual_seed(seed)

    def _flush(self) -> None:
        self._cache.clear()
        self._slots: list[CachedFrame | None] = [None] * self.frames
        self._window: deque = deque()  # recompute mode: preprocessed units, oldest first
        self._instruction: str | None = None

    def set_instruction(self, text: str | None) -> None:
        """Override obs.instruction from now on (None: use obs.instruction again).

        Raises ValueError (and keeps the old instruction) if the prompt would not fit.
        """
        if text is not None:
            self.prompt.ids(text, np.zeros(STATE_DIM, np.float32))
        self._override = text

    # ---- preprocessing -----------------------------------------------------------------------
    def _preprocess(self, obs: Observation) -> dict[str, torch.Tensor]:
        S = self.config.vision.image_size
        imgs = np.zeros((len(self.cameras), 3, S, S), np.float32)
        present = np.zeros(len(self.cameras), bool)
        for i, cam in enumerate(self.cameras):
            img = obs.images.get(cam)
            if img is not None:
                imgs[i] = preprocess_image(np.asarray(img), S)
                present[i] = True
        if not present.any():
            raise ValueError(f"observation has none of the cameras {self.cameras} (got {sorted(obs.images)})")
        state = np.asarray(obs.state, np.float32).reshape(-1)
        if state.shape != (STATE_DIM,) or not np.all(np.isfinite(state)):
            raise ValueError(f"state must be {STATE_DIM} finite numbers, got shape {state.shape}")
        instruction = self._override if self._override is not None else obs.instruction
        tokens, tok_valid = self.prompt(instruction, normalize(state, self.norm_stats["state"]))
        if self.pack_prompt:
            n = int(tok_valid.sum())  # the real prompt, left-aligned: the rest is padding
            tokens, tok_valid = tokens[:n], tok_valid[:n]
        if self.hide_state:  # the state's tokens stay in the unit, masked, as in training (state_dropout)
            tok_valid = tok_valid & ~state_token_mask(tokens, self.prompt.tokenizer)
        d = self.device
        return {
            "images": torch.from_numpy(imgs)[None, None].to(d),
            "image_valid": torch.from_numpy(present)[None, None].to(d),
            "tokens": torch.from_numpy(tokens)[None, None].to(d),
            "token_valid": torch.from_numpy(tok_valid)[None, None].to(d),
            "instruction": instruction,
        }

    def _noise(self, noise) -> torch.Tensor:
        H, A = self.config.action_horizon, self.config.action_dim
        if noise is None:  # an explicit noise argument is used as given, unscaled
            if self.fixed_noise and self._episode_noise is not None:
                return self._episode_noise
            drawn = self.noise_scale * torch.randn(1, H, A, generator=self._gen, device=self.device)
            if self.fixed_noise:
                self._episode_noise = drawn
            return drawn
        n = torch.as_tensor(np.asarray(noise, np.float32) if not isinstance(noise, torch.Tensor) else noise).float()
        if n.shape[-2:] != (H, A) or n.numel() != H * A:
            raise ValueError(f"noise must have shape ({H}, {A}), got {tuple(n.shape)}")
        return n.reshape(1, H, A).to(self.device)

    # ---- the step ------------------------------------------------------------------------------
    @torch.no_grad()
    def step(self, obs: Observation, noise=None) -> ActionChunk:
        t0 = time.perf_counter()
        x = self._preprocess(obs)  # validates everything before any state changes
        noise_t = self._noise(noise)
        if self._instruction is not None and x["instruction"] != self._instruction and self.on_instruction_change == "flush":
            self._flush()
        self._instruction = x["instruction"]
        self._size_cache(x["tokens"].shape[-1])
        frame = CachedFrame(seq=self._seq, timestamp=float(obs.timestamp))
        t1 = time.perf_counter()
        if self.mode == "stream":
            self._encode_stream(x, frame)
        else:
            self._encode_window(x, frame)
        self._sync()
        t2 = time.perf_counter()
        actions = self.model.denoise(self._cache, noise_t, self.num_steps)
        self._sync()
        t3 = time.perf_counter()
        self._seq += 1
        out = unnormalize(actions[0, :, :ACTION_DIM].cpu().numpy(), self.norm_stats["actions"])
        return ActionChunk(
            actions=out,
            timestamp=float(obs.timestamp),
            cache_frames=self._frames_held(),
            timings={"preprocess_s": t1 - t0, "encode_s": t2 - t1, "denoise_s": t3 - t2, "total_s": time.perf_counter() - t0},
            source="policy",
        )

    def _size_cache(self, prompt_len: int) -> None:
        """Units of this step have ``prompt_len`` prompt tokens: (re)allocate the cache to match.

        With packing this changes only with the instruction, i.e. right after a flush (the cache
        is empty then, nothing is lost)."""
        c = self.config
        unit_len = c.num_views * c.vision.tokens_per_view + prompt_len
        if unit_len != self._cache.unit_len:
            if self._cache.used_units and any(f is not None for f in self._slots):
                raise RuntimeError("unit length changed while the cache holds units")  # cannot happen: see pack_prompt
            self._cache = self.model.new_cache(1, self.frames, unit_len=unit_len)

    def _embed(self, x: dict) -> tuple[torch.Tensor, torch.Tensor]:
        return self.model.embed_units(x["images"], x["image_valid"], x["tokens"], x["token_valid"])

    def _encode_stream(self, x: dict, frame: CachedFrame) -> None:
        cache, T = self._cache, self.frames
        U = cache.unit_len
        held = [s for s in range(T) if self._slots[s] is not None]
        if len(held) == T:
            if self.cache_policy == "tumbling":
                self._flush()
                self._instruction = x["instruction"]
                slot = 0
            else:  # sliding: drop the oldest unit, re-base the rest, reuse its slot
                slot = min(held, key=lambda s: self._slots[s].seq)
                self._slots[slot] = None
                cache.valid[:, cache.unit_rows(slot)] = False
                self._rebase()
        else:
            # lowest free slot: held units stay at the front, so attention reads only their rows
            slot = next(s for s in range(T) if self._slots[s] is None)
        units, valid = self._embed(x)
        start = cache.valid[:, : cache.prefix_len].sum(-1)  # new positions continue after the held units
        pos = position_ids(valid.reshape(1, U), start)
        self.model.encode_units(cache, slot, units, valid, frame.seq, pos)
        self._slots[slot] = frame

    def _rebase(self) -> None:
        """Positions of the held units, oldest first from 0; re-rotate their cached keys."""
        cache = self._cache
        U = cache.unit_len
        order = sorted((f.seq, s) for s, f in enumerate(self._slots) if f is not None)
        if not order:
            return
        slots = torch.tensor([s for _, s in order], device=self.device)
        rows = (slots[:, None] * U + torch.arange(U, device=self.device)).reshape(-1)  # age order
        pos = cache.pos.clone()
        pos[:, rows] = position_ids(cache.valid[:, rows])
        cache.rotate(pos)

    def _encode_window(self, x: dict, frame: CachedFrame) -> None:
        if len(self._window) == self.frames:
            if self.cache_policy == "tumbling":
                self._window.clear()
            else:
                self._window.popleft()
        self._window.append((x, frame))
        keys = ("images", "image_valid", "tokens", "token_valid")
        batch = {k: torch.cat([w[0][k] for w in self._window], dim=1) for k in keys}  # (1, k, ...)
        cache = self._cache
        cache.clear()
        units, valid = self._embed(batch)
        pos = position_ids(valid.reshape(1, -1))
        self.model.encode_units(cache, 0, units, valid, 0, pos)

    def _frames_held(self) -> list[CachedFrame]:
        if self.mode == "recompute":
            return [f for _, f in self._window]
        return sorted((f for f in self._slots if f is not None), key=lambda f: f.seq)

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def cache_status(self) -> dict:
        """For the dashboard: what the policy holds now."""
        cache = self._cache
        valid = cache.valid[0, : cache.prefix_len]
        pos = cache.pos[0][valid]
        frames = self._frames_held()
        return {
            "policy": self.name,
            "frames": self.frames,
            "capacity": self.frames,
            "cache": self.cache_policy,
            "mode": self.mode,
            "entries": [{"seq": f.seq, "timestamp": f.timestamp} for f in frames],
            "tokens": int(valid.sum()),
            "positions": [int(pos.min()), int(pos.max())] if pos.numel() else None,
            "instruction": self._instruction,
            "steps": self._seq,
        }
