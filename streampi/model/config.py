"""Frozen model configs and the presets ``tiny``, ``small`` and ``pi05``.

The number of frames T is deliberately *not* in the config: it is not a model parameter. One
checkpoint runs with any T (``StreamPolicy(frames=T)``, or a training batch of T units).

Presets (``preset(name, **overrides)``; nested fields with a double underscore,
e.g. ``preset("tiny", vision__pool=1, action_horizon=16)``):

- ``tiny``: ~3.4 M parameters, trains in minutes on 2 CPU cores. 96 px views, patch 16 (6x6 = 36
  patches) average-pooled 2x2 to 9 tokens per view; 3 views + a 112-token prompt = 139 tokens per
  unit (the byte prompt is 40 tokens + one per instruction byte: the longest sim instruction,
  68 bytes, needs 108). Action horizon 30 (1 s at 30 Hz), action dim 14 (the robot's own layout, no padding).
- ``small``: ~54 M parameters for a GPU (224 px, patch 16, 196 tokens per view pooled to 49).
- ``pi05``: the published pi0.5 sizes: SigLIP So400m/14 at 224 px, Gemma 2B backbone, Gemma 300M
  action expert, horizon 50, action/state dim 32 (zero-padded), 200-token prompt, SentencePiece
  vocabulary (257 152). 3 353 433 872 parameters (no LM heads; the tied embedding counted once).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal


@dataclass(frozen=True)
class VisionConfig:
    """SigLIP-style ViT applied to each camera view separately."""

    image_size: int = 96
    patch_size: int = 16
    width: int = 128
    depth: int = 4
    mlp_dim: int = 256
    heads: int = 4
    pool: int = 1  # average-pool the patch grid by this factor (1 = no pooling)
    # add a spatial-softmax keypoint code to every output token (vision.py): where each channel peaks on the
    # patch grid, which average pooling blurs away for small objects; off in every preset (pi0.5 has none)
    keypoints: bool = False

    @property
    def grid(self) -> int:
        return self.image_size // self.patch_size

    @property
    def tokens_per_view(self) -> int:
        return (self.grid // self.pool) ** 2

    def __post_init__(self) -> None:
        if self.image_size % self.patch_size:
            raise ValueError(f"image_size {self.image_size} is not a multiple of patch_size {self.patch_size}")
        if self.grid % self.pool:
            raise ValueError(f"patch grid {self.grid} is not divisible by pool {self.pool}")
        if self.width % self.heads:
            raise ValueError(f"vision width {self.width} is not divisible by heads {self.heads}")


@dataclass(frozen=True)
class GemmaConfig:
    """One Gemma-style decoder stack (backbone or action expert)."""

    width: int
    depth: int
    mlp_dim: int
    heads: int
    kv_heads: int
    head_dim: int

    def __post_init__(self) -> None:
        if self.heads % self.kv_heads:
            raise ValueError(f"heads {self.heads} is not a multiple of kv_heads {self.kv_heads}")


@dataclass(frozen=True)
class ModelConfig:
    vision: VisionConfig = field(default_factory=VisionConfig)
    backbone: GemmaConfig = field(default_factory=lambda: GemmaConfig(192, 4, 512, 4, 1, 48))
    expert: GemmaConfig = field(default_factory=lambda: GemmaConfig(128, 4, 256, 4, 1, 48))
    num_views: int = 3  # camera views per unit (missing views are masked but keep their slots)
    vocab_size: int = 515  # byte tokenizer: 3 specials + 256 bytes + 256 state-bin symbols
    tokenizer: Literal["bytes", "bytes_compact", "sentencepiece"] = "bytes"  # bytes_compact needs vocab_size 518
    max_prompt_len: int = 112  # prompt tokens per unit (instruction + discretized state), padded
    state_dim: int = 14  # state is zero-padded to this many dims before discretization
    action_dim: int = 14  # actions are zero-padded to this many dims
    action_horizon: int = 30
    state_bins: int = 256
    rope_max_wavelength: float = 10_000.0
    time_min_period: float = 4e-3
    time_max_period: float = 4.0
    num_denoise_steps: int = 10
    intra_unit: Literal["bidirectional", "causal"] = "bidirectional"  # ablation switch

    def __post_init__(self) -> None:
        b, e = self.backbone, self.expert
        # Mixture of transformers: both stacks share every layer's attention, so the attention
        # geometry must agree; widths and MLPs may differ.
        for name in ("depth", "heads", "kv_heads", "head_dim"):
            if getattr(b, name) != getattr(e, name):
                raise ValueError(f"backbone.{name}={getattr(b, name)} != expert.{name}={getattr(e, name)}")
        if self.intra_unit not in ("bidirectional", "causal"):
            raise ValueError(f"intra_unit must be 'bidirectional' or 'causal', got {self.intra_unit!r}")
        if self.tokenizer not in ("bytes", "bytes_compact", "sentencepiece"):
            raise ValueError(f"tokenizer must be 'bytes', 'bytes_compact' or 'sentencepiece', got {self.tokenizer!r}")

    @property
    def unit_len(self) -> int:
        """Tokens per atomic unit: all views' image tokens, then the prompt tokens."""
        return self.num_views * self.vision.tokens_per_view + self.max_prompt_len

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> "ModelConfig":
        d = dict(d)
        known = {f.name for f in dataclasses.fields(ModelConfig)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown model config keys: {sorted(unknown)}")
        vision = VisionConfig(**d.pop("vision", {}))
        backbone = GemmaConfig(**d.pop("backbone"))
        expert = GemmaConfig(**d.pop("expert"))
        return ModelConfig(vision=vision, backbone=backbone, expert=expert, **d)


def _tiny() -> ModelConfig:
    return ModelConfig(
        vision=VisionConfig(image_size=96, patch_size=16, width=128, depth=4, mlp_dim=256, heads=4, pool=2),
        backbone=GemmaConfig(width=192, depth=4, mlp_dim=512, heads=4, kv_heads=1, head_dim=48),
        expert=GemmaConfig(width=128, depth=4, mlp_dim=256, heads=4, kv_heads=1, head_dim=48),
    )


def _small() -> ModelConfig:
    return ModelConfig(
        vision=VisionConfig(image_size=224, patch_size=16, width=384, depth=6, mlp_dim=1536, heads=6, pool=2),
        backbone=GemmaConfig(width=512, depth=8, mlp_dim=2048, heads=8, kv_heads=1, head_dim=64),
        expert=GemmaConfig(width=256, depth=8, mlp_dim=1024, heads=8, kv_heads=1, head_dim=64),
        max_prompt_len=96,
        action_horizon=50,
    )


def _pi05() -> ModelConfig:
    return ModelConfig(
        vision=VisionConfig(image_size=224, patch_size=14, width=1152, depth=27, mlp_dim=4304, heads=16, pool=1),
        backbone=GemmaConfig(width=2048, depth=18, mlp_dim=16_384, heads=8, kv_heads=1, head_dim=256),
        expert=GemmaConfig(width=1024, depth=18, mlp_dim=4096, heads=8, kv_heads=1, head_dim=256),
        vocab_size=257_152,
        tokenizer="sentencepiece",
        max_prompt_len=200,
        state_dim=32,
        action_dim=32,
        action_horizon=50,
    )


PRESETS = {"tiny": _tiny, "small": _small, "pi05": _pi05}


def preset(name: str, **overrides: Any) -> ModelConfig:
    """A preset config with overrides; ``vision__pool=1`` overrides a nested field."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    cfg = PRESETS[name]()
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        if "__" in key:
            outer, inner = key.split("__", 1)
            nested.setdefault(outer, {})[inner] = value
        else:
            top[key] = value
    for outer, fields_ in nested.items():
        sub = getattr(cfg, outer, None)
        if not dataclasses.is_dataclass(sub):
            raise ValueError(f"{outer!r} is not a nested config of ModelConfig")
        top[outer] = dataclasses.replace(sub, **fields_)
    return dataclasses.replace(cfg, **top)
