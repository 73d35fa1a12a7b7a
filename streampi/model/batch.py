"""The training batch contract between the data pipeline and ``StreamPI.loss``.

A batch is a plain ``dict[str, torch.Tensor]`` with these keys (B batch, T units, V views,
L = config.max_prompt_len, H = config.action_horizon, A = config.action_dim):

| key            | shape           | dtype   | meaning |
|----------------|-----------------|---------|---------|
| images         | (B,T,V,3,S,S)   | float32 | views in [-1, 1], S = config.vision.image_size, view order = ``streampi.types.CAMERAS`` (see ``streampi.model.image.preprocess_image``) |
| image_valid    | (B,T,V)         | bool    | False for a missing camera (its tokens are masked, its slots stay) |
| unit_valid     | (B,T)           | bool    | temporal masking: the earliest k units False (units are oldest first; the last unit is the current step and must be valid) |
| tokens         | (B,T,L)         | int64   | each unit's prompt: instruction + that step's discretized state (``streampi.model.prompt.PromptBuilder``) |
| token_valid    | (B,T,L)         | bool    | False on padding |
| actions        | (B,H,A)         | float32 | future actions from the current (last) unit, quantile-normalized (``streampi.model.normalize``), zero-padded to A |
| action_valid   | (B,H)           | bool    | False past the episode end (excluded from the loss) |

Optional: ``noise`` (B,H,A) and ``time`` (B,) fix the flow-matching draw (tests, evaluation of
the loss); otherwise ``loss`` samples them.

Instead of ``images`` a batch may carry ``vision_features`` (B,T,V,P,Dv) float32: the vision tower's output for
each view (P = config.vision.tokens_per_view, Dv = config.vision.width), computed before by a frozen tower
(``streampi.data.towercache``). Exactly one of the two is given.

T may differ between batches (it is not a model parameter); all units of one batch have the
same T. The state enters only through the prompt tokens (pi0.5 style), never as a float input.
"""
from __future__ import annotations

import torch

from .config import ModelConfig

REQUIRED_KEYS = ("image_valid", "unit_valid", "tokens", "token_valid", "actions", "action_valid")


def validate_batch(batch: dict[str, torch.Tensor], config: ModelConfig) -> tuple[int, int]:
    """Check shapes and dtypes against the contract; returns (B, T). Raises ValueError naming the key."""
    missing = [k for k in REQUIRED_KEYS if k not in batch]
    if missing:
        raise ValueError(f"batch is missing keys {missing}; required: {list(REQUIRED_KEYS)} and images or vision_features")
    pixels = [k for k in ("images", "vision_features") if k in batch]
    if len(pixels) != 1:
        raise ValueError(f"a batch carries exactly one of images and vision_features, this one {pixels or 'neither'}")
    if batch["unit_valid"].dim() != 2:
        raise ValueError(f"unit_valid must be (B,T), got shape {tuple(batch['unit_valid'].shape)}")
    B, T = batch["unit_valid"].shape
    V, S, L = config.num_views, config.vision.image_size, config.max_prompt_len
    H, A = config.action_horizon, config.action_dim
    views = {"images": (3, S, S), "vision_features": (config.vision.tokens_per_view, config.vision.width)}
    expected = {
        pixels[0]: ((B, T, V, *views[pixels[0]]), torch.float32),
        "image_valid": ((B, T, V), torch.bool),
        "unit_valid": ((B, T), torch.bool),
        "tokens": ((B, T, L), torch.int64),
        "token_valid": ((B, T, L), torch.bool),
        "actions": ((B, H, A), torch.float32),
        "action_valid": ((B, H), torch.bool),
    }
    if "noise" in batch:
        expected["noise"] = ((B, H, A), torch.float32)
    if "time" in batch:
        expected["time"] = ((B,), torch.float32)
    for key, (shape, dtype) in expected.items():
        t = batch[key]
        if tuple(t.shape) != shape or t.dtype != dtype:
            raise ValueError(f"batch[{key!r}]: expected {shape} {dtype}, got {tuple(t.shape)} {t.dtype}")
    if not bool(batch["unit_valid"][:, -1].all()):
        raise ValueError("batch['unit_valid'][:, -1] must be True: the last unit is the current observation")
    return B, T


def trim_prompt_padding(tokens: torch.Tensor, token_valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Drop the prompt columns that are padding in every unit of the batch: (B,T,L) -> (B,T,L'),
    L' = 1 + the last column any unit uses. Padding is masked as a key and does not advance the
    positions, so the loss is the same; the batch just costs what its longest real prompt costs
    instead of max_prompt_len."""
    used = token_valid.flatten(0, -2).any(0).nonzero()
    length = int(used[-1]) + 1 if used.numel() else 1
    return tokens[..., :length], token_valid[..., :length]


def random_batch(config: ModelConfig, batch_size: int, frames: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """A batch of random content that satisfies the contract (for tests and benchmarks)."""
    g = generator
    B, T, V, S = batch_size, frames, config.num_views, config.vision.image_size
    L, H, A = config.max_prompt_len, config.action_horizon, config.action_dim
    lengths = torch.randint(L // 2, L + 1, (B, T), generator=g)
    token_valid = torch.arange(L)[None, None, :] < lengths[..., None]
    tokens = torch.randint(3, min(config.vocab_size, 259), (B, T, L), generator=g) * token_valid
    k = int(torch.randint(0, T, (1,), generator=g))  # one masking count per batch, like the release
    unit_valid = torch.arange(T)[None, :].expand(B, T) >= k
    return {
        "images": torch.rand(B, T, V, 3, S, S, generator=g) * 2 - 1,
        "image_valid": torch.ones(B, T, V, dtype=torch.bool),
        "unit_valid": unit_valid.clone(),
        "tokens": tokens.long(),
        "token_valid": token_valid,
        "actions": torch.randn(B, H, A, generator=g).clamp(-1, 1),
        "action_valid": torch.ones(B, H, dtype=torch.bool),
    }
