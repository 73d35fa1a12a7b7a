"""Random-interval history sampling, clipping, temporal masking and action padding."""
from __future__ import annotations

import numpy as np
import pytest

from streampi.data.sampler import SamplerConfig, StreamSampler, action_indices, draw_gaps, history_indices

BOUNDS = np.array([[0, 40], [40, 43], [43, 143]])  # includes a 3-frame episode


def draw(cfg: SamplerConfig, n: int = 4000, seed: int = 0):
    return StreamSampler(BOUNDS, cfg).sample(np.random.default_rng(seed), n)


def test_gaps_within_bounds_and_cover_the_range():
    cfg = SamplerConfig(frames=5, delta_min=3, delta_max=7)
    s = draw(cfg)
    starts = BOUNDS[s.episode, 0]
    gaps = np.diff(s.frames, axis=1)
    unclipped = s.frames[:, :1] > starts[:, None]  # oldest frame not at the start: no gap was clipped
    g = gaps[unclipped[:, 0]]
    assert g.min() == 3 and g.max() == 7 and set(np.unique(g)) == {3, 4, 5, 6, 7}
    # per-gap draws: within one sample the gaps differ (not one shared offset)
    assert np.mean(np.all(g == g[:, :1], axis=1)) < 0.05
    assert np.all(gaps >= 0)
    assert np.all(s.frames[:, -1] - starts >= 0)


def test_history_clipped_at_episode_start_and_never_crosses_episodes():
    s = draw(SamplerConfig(frames=5))
    starts, ends = BOUNDS[s.episode, 0], BOUNDS[s.episode, 1]
    assert np.all(s.frames >= starts[:, None]) and np.all(s.frames < ends[:, None])
    idx = history_indices(np.array([41]), np.array([40]), np.array([[3, 3, 3, 3]]))
    np.testing.assert_array_equal(idx, [[40, 40, 40, 40, 41]])  # oldest first, clipped to the start


def test_fixed_and_release_intervals():
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(draw_gaps(rng, 3, SamplerConfig(frames=4, interval="fixed", delta=1)), np.ones((3, 3)))
    g = draw_gaps(rng, 2000, SamplerConfig(frames=4, interval="release", delta=5))
    assert np.all(g == g[:, :1]) and set(np.unique(g)) == {3, 4, 5, 6, 7}


@pytest.mark.parametrize("frames", [1, 3, 5])
def test_masking_counts_per_sample(frames):
    s = draw(SamplerConfig(frames=frames))
    k = (~s.unit_valid).sum(1)
    assert k.min() == 0 and k.max() == frames - 1  # k ∈ {0..T−1}: the newest unit is always visible
    assert np.all(s.unit_valid[:, -1])
    # the hidden units are the earliest ones
    assert np.all(np.diff(s.unit_valid.astype(int), axis=1) >= 0)
    counts = np.bincount(k, minlength=frames) / len(k)
    np.testing.assert_allclose(counts, 1 / frames, atol=0.03)


def test_masking_per_batch_and_none():
    for seed in range(5):
        s = draw(SamplerConfig(frames=5, mask="batch"), n=64, seed=seed)
        k = (~s.unit_valid).sum(1)
        assert np.all(k == k[0])
    assert draw(SamplerConfig(frames=5, mask="none")).unit_valid.all()


def test_action_padding_past_episode_end():
    idx, valid = action_indices(np.array([38, 0]), np.array([40, 40]), 5)
    np.testing.assert_array_equal(idx, [[38, 39, 39, 39, 39], [0, 1, 2, 3, 4]])
    np.testing.assert_array_equal(valid, [[1, 1, 0, 0, 0], [1, 1, 1, 1, 1]])
    s = draw(SamplerConfig(frames=3, horizon=10))
    ends = BOUNDS[s.episode, 1]
    assert np.all(s.actions < ends[:, None]) and np.all(s.action_valid[:, 0])
    targets = s.frames[:, -1]
    np.testing.assert_array_equal(s.action_valid.sum(1), np.minimum(10, ends - targets))


def test_targets_uniform_over_frames_and_episode_subset():
    s = draw(SamplerConfig(frames=1), n=20000)
    share = np.bincount(s.episode, minlength=3) / 20000
    np.testing.assert_allclose(share, [40 / 143, 3 / 143, 100 / 143], atol=0.02)
    sub = StreamSampler(BOUNDS, SamplerConfig(), episodes=[1]).sample(np.random.default_rng(1), 100)
    assert set(sub.episode) == {1} and sub.frames.min() >= 40 and sub.frames.max() < 43


def test_config_errors():
    with pytest.raises(ValueError):
        SamplerConfig(delta_min=5, delta_max=3)
    with pytest.raises(ValueError):
        SamplerConfig(interval="weird")


def test_focus_oversamples_a_frame_range():
    s = StreamSampler(BOUNDS, SamplerConfig(frames=1), focus=(10, 20, 9.0)).sample(np.random.default_rng(0), 20000)
    within = s.frames[:, -1] - BOUNDS[s.episode, 0]
    # episodes 0 (40 frames) and 2 (100) have 10 focus frames each: weight 2*10*9 of 2*10*9 + 123 - 20
    share = np.mean((within >= 10) & (within < 20))
    assert abs(share - 180 / (180 + 123)) < 0.02
