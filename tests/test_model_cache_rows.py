"""The additive mask built once per pass, and attention reading only the cache rows in use."""
import numpy as np
import pytest
import torch

import streampi.model.expert as expert
from model_testlib import ObsStream, micro_config, random_model
from streampi.model.gemma import attention
from streampi.model.masks import action_mask, additive_mask, full_mask, prefix_layout
from streampi.policy import StreamPolicy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def micro():
    cfg = micro_config()
    return cfg, random_model(cfg)


def test_additive_mask_is_zero_where_allowed_and_fixes_up_empty_rows():
    mask = torch.tensor([[[True, False, True], [False, False, False]]])
    add = additive_mask(mask)
    assert add.dtype == torch.float32
    assert add[0, 0].tolist() == [0.0, float("-inf"), 0.0]
    assert add[0, 1].tolist() == [0.0, 0.0, 0.0]  # no allowed key: attends everywhere (finite)


def test_attention_with_a_bool_mask_equals_the_prebuilt_additive_mask():
    g = torch.Generator().manual_seed(0)
    q, k, v = torch.randn(2, 5, 4, 8, generator=g), torch.randn(2, 7, 2, 8, generator=g), torch.randn(2, 7, 2, 8, generator=g)
    mask = torch.rand(2, 5, 7, generator=g) > 0.5
    mask[0, 1] = False
    a, b = attention(q, k, v, mask), attention(q, k, v, additive_mask(mask))
    assert torch.isfinite(a).all() and torch.equal(a, b)


def test_action_mask_is_the_action_rows_of_the_full_mask():
    unit_valid = torch.tensor([[False, True, True]])
    token_valid = torch.tensor([[[True, True, False]] * 3])
    block, valid, _ = prefix_layout(unit_valid, token_valid, "bidirectional")
    full, _ = full_mask(block, valid, horizon=2)
    assert torch.equal(action_mask(block, valid, 2), full[:, -2:])


def _key_counts(monkeypatch) -> list[int]:
    seen: list[int] = []

    def counting(q, k, v, mask):
        seen.append(k.shape[1])
        return attention(q, k, v, mask)

    monkeypatch.setattr(expert, "attention", counting)
    return seen


def test_a_filling_cache_attends_only_the_rows_that_hold_units(micro, monkeypatch):
    cfg, model = micro
    H, T = cfg.action_horizon, 3
    seen = _key_counts(monkeypatch)
    for cache_policy in ("tumbling", "sliding"):
        policy = StreamPolicy(model, frames=T, cache=cache_policy, num_steps=2)
        obs = ObsStream(cfg.vision.image_size, seed=1)
        for step in range(2 * T):
            seen.clear()
            policy.step(obs(), obs.noise(cfg))
            U = policy._cache.unit_len  # packed prompt: fewer rows than cfg.unit_len
            held = len(policy.cache_status()["entries"])
            assert policy._cache.used_rows == held * U
            encode, denoise = seen[: cfg.backbone.depth - 1], seen[cfg.backbone.depth - 1:]
            assert set(encode) == {held * U} and set(denoise) == {held * U + H}
            if cache_policy == "tumbling":
                assert held == step % T + 1
            else:
                assert held == min(step + 1, T)


def test_reading_only_used_rows_equals_attending_every_masked_row(micro):
    """The old layout (actions at the tail, all T*U rows attended and masked) gives the same chunk."""
    cfg, model = micro
    policy = StreamPolicy(model, frames=4, cache="tumbling")
    obs = ObsStream(cfg.vision.image_size, seed=2)
    for _ in range(2):
        policy.step(obs())
    cache = policy._cache
    U = cache.unit_len
    held = [cache.k[:, :, : 2 * U].clone(), cache.v[:, :, : 2 * U].clone(), cache.k_raw.clone()]
    noise = torch.from_numpy(obs.noise(cfg))[None]
    used = model.denoise(cache, noise)
    assert all(torch.equal(a, b) for a, b in zip(held, (cache.k[:, :, : 2 * U], cache.v[:, :, : 2 * U], cache.k_raw)))
    cache.used_units = cache.units  # every slot "in use": empty ones are masked, actions at [P, P+H)
    every = model.denoise(cache, noise)
    assert np.abs((used - every).numpy()).max() < 1e-5


def test_use_slots_refuses_slots_outside_the_cache(micro):
    _, model = micro
    cache = model.new_cache(1, 2)
    with pytest.raises(ValueError):
        cache.use_slots(1, 2)
    cache.use_slots(0, 2)
    assert cache.used_units == 2
    cache.clear()
    assert cache.used_units == 0
