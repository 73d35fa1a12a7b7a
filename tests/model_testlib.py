"""Shared helpers for the model/policy/checkpoint tests (not a test module)."""
from __future__ import annotations

import numpy as np
import torch

from streampi.model import StreamPI, preset
from streampi.model.config import GemmaConfig, ModelConfig, VisionConfig
from streampi.types import CAMERAS, STATE_DIM, Observation


def micro_config(**overrides) -> ModelConfig:
    """A model small enough that thousands of policy steps take seconds."""
    base = dict(
        vision=VisionConfig(image_size=32, patch_size=16, width=32, depth=1, mlp_dim=64, heads=2, pool=1),
        backbone=GemmaConfig(width=32, depth=2, mlp_dim=64, heads=2, kv_heads=1, head_dim=16),
        expert=GemmaConfig(width=16, depth=2, mlp_dim=32, heads=2, kv_heads=1, head_dim=16),
        max_prompt_len=56,
        action_horizon=4,
    )
    base.update(overrides)
    return ModelConfig(**base)


def random_model(config: ModelConfig, seed: int = 0, std: float = 0.1) -> StreamPI:
    """Random weights everywhere, including the zero-initialized adaRMS layers (otherwise the
    expert starts as an identity and actions would not depend on the prefix at all)."""
    torch.manual_seed(seed)
    model = StreamPI(config)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, std)
    return model.eval()


class ObsStream:
    """Random observations of the model's image size; deterministic per seed."""

    def __init__(self, size: int, seed: int = 0, instruction: str = "find the ball"):
        self.rng = np.random.default_rng(seed)
        self.size = size
        self.instruction = instruction
        self.t = 0.0

    def __call__(self, instruction: str | None = None) -> Observation:
        self.t += 1 / 30
        imgs = {c: self.rng.integers(0, 256, (self.size, self.size, 3), dtype=np.uint8) for c in CAMERAS}
        state = self.rng.uniform(-1, 1, STATE_DIM).astype(np.float32)
        return Observation(images=imgs, state=state, instruction=instruction or self.instruction, timestamp=self.t)

    def noise(self, config: ModelConfig) -> np.ndarray:
        return self.rng.standard_normal((config.action_horizon, config.action_dim)).astype(np.float32)


def tiny():
    return preset("tiny")
