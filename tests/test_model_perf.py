"""Speed-only code paths of the model give the same numbers as the plain ones (no timings here)."""
import torch

import streampi.model.model as model_module
from model_testlib import micro_config, random_model
from streampi.model.batch import random_batch, trim_prompt_padding
from streampi.model.gemma import attention
from streampi.model.masks import additive_mask, attention_mask, block_mask

torch.set_num_threads(1)


def test_unmasked_folded_mqa_attention_equals_the_masked_gqa_path():
    g = torch.Generator().manual_seed(0)
    for hkv in (1, 2):
        q, k, v = torch.randn(2, 5, 4, 8, generator=g), torch.randn(2, 9, hkv, 8, generator=g), torch.randn(2, 9, hkv, 8, generator=g)
        zeros = torch.zeros(2, 5, 9)
        assert torch.allclose(attention(q, k, v, None), attention(q, k, v, zeros), atol=1e-6)


def test_trim_prompt_padding_keeps_every_used_column():
    valid = torch.zeros(2, 3, 10, dtype=torch.bool)
    valid[0, 1, :4] = True
    valid[1, 2, :6] = True
    tokens = torch.arange(60).reshape(2, 3, 10)
    t, v = trim_prompt_padding(tokens, valid)
    assert t.shape == (2, 3, 6) and torch.equal(v, valid[..., :6]) and torch.equal(t, tokens[..., :6])
    t, v = trim_prompt_padding(tokens, torch.zeros_like(valid))
    assert t.shape == (2, 3, 1)


def test_loss_on_trimmed_prompts_equals_the_loss_on_padded_prompts(monkeypatch):
    cfg = micro_config()
    model = random_model(cfg)
    g = torch.Generator().manual_seed(1)
    batch = random_batch(cfg, 3, 2, g)
    batch["token_valid"][..., cfg.max_prompt_len // 2 + 1:] = False  # every prompt at most half the slots
    batch["noise"] = torch.randn(3, cfg.action_horizon, cfg.action_dim, generator=g)
    batch["time"] = torch.rand(3, generator=g)
    with torch.no_grad():
        trimmed = model.loss(batch)
        monkeypatch.setattr(model_module, "trim_prompt_padding", lambda t, v: (t, v))
        padded = model.loss(batch)
    assert abs(float(trimmed) - float(padded)) < 1e-6, (float(trimmed), float(padded))


def test_block_mask_is_none_exactly_when_every_key_is_visible():
    g = torch.Generator().manual_seed(2)
    for _ in range(20):
        q_block = torch.randint(0, 3, (2, 4), generator=g).sort(-1).values + 2
        k_block = torch.randint(0, 5, (2, 6), generator=g).sort(-1).values
        q_valid = torch.rand(2, 4, generator=g) > 0.1
        k_valid = torch.rand(2, 6, generator=g) > 0.1
        mask = attention_mask(q_block, k_block, q_valid, k_valid)
        got = block_mask(q_block, k_block, q_valid, k_valid)
        assert (got is None) == bool(mask.all()) and (got is None or torch.equal(got, additive_mask(mask)))
    ones = torch.ones(1, 3, dtype=torch.bool)
    assert block_mask(torch.full((1, 3), 5), torch.tensor([[1, 2, 5]]), ones, ones) is None


def test_shipped_checkpoint_gives_the_same_chunks_packed_and_padded():
    """The shipped checkpoint (trained with padded prompts) through the packed runtime: same chunks."""
    from pathlib import Path

    import numpy as np
    import pytest

    from model_testlib import ObsStream
    from streampi.policy import StreamPolicy

    path = Path(__file__).resolve().parents[1] / "checkpoints" / "shell_game"
    if not (path / "model.safetensors").is_file():
        pytest.skip("no shipped checkpoint")
    for cache in ("tumbling", "sliding"):
        packed = StreamPolicy.from_checkpoint(path, frames=3, cache=cache)
        padded = StreamPolicy.from_checkpoint(path, frames=3, cache=cache, pack_prompt=False)
        assert packed._cache.unit_len == padded._cache.unit_len  # before the first step: padded size
        obs = ObsStream(packed.config.vision.image_size, seed=3)
        for _ in range(5):
            o, noise = obs(), obs.noise(packed.config)
            a, b = packed.step(o, noise), padded.step(o, noise)
            assert np.abs(a.actions - b.actions).max() < 1e-5
        assert packed._cache.unit_len < padded._cache.unit_len
