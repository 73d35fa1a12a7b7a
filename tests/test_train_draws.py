"""Training draws: stats that never stretch a still joint to [-1, 1], and the flow-matching time."""
import numpy as np

from streampi.model.normalize import MIN_RANGE, compute_stats, normalize, with_min_range


def test_still_joint_is_not_stretched_and_moving_joint_is_untouched():
    rng = np.random.default_rng(0)
    x = np.stack([rng.uniform(-1.0, 1.0, 5000), 1e-4 * rng.standard_normal(5000)], axis=1)  # a moving and a still joint
    raw, widened = compute_stats(x), with_min_range(compute_stats(x))
    assert np.abs(normalize(x, raw)[:, 1]).max() > 0.9  # raw quantiles blow IK round-off up to full scale
    assert np.abs(normalize(x, widened)[:, 1]).max() < 0.1  # widened: it stays near the middle
    assert widened["q01"][0] == raw["q01"][0] and widened["q99"][0] == raw["q99"][0]
    assert np.isclose(widened["q99"][1] - widened["q01"][1], MIN_RANGE)
    assert np.isclose((widened["q99"][1] + widened["q01"][1]) / 2, (raw["q99"][1] + raw["q01"][1]) / 2)


def test_time_alpha_moves_the_flow_time_towards_pure_noise():
    import torch

    from streampi.model.flow import sample_time

    g = torch.Generator().manual_seed(0)
    default, high = sample_time(20000, g), sample_time(20000, g, alpha=20.0)
    assert abs(float(default.mean()) - (1.5 / 2.5 * 0.999 + 0.001)) < 0.01  # Beta(1.5, 1): pi0.5's draw
    assert float((high > 0.9).float().mean()) > 0.85 and float(high.max()) <= 1.0


def test_color_jitter_is_one_draw_per_sample_and_stays_in_range():
    import torch

    from streampi.data.batches import color_jitter

    x = torch.rand(6, 3, 2, 3, 16, 16) * 2 - 1  # (B, T, V, 3, S, S)
    a = color_jitter(x, torch.Generator().manual_seed(0), 6, slice(None))
    b = color_jitter(x, torch.Generator().manual_seed(0), 6, slice(None))
    assert torch.equal(a, b) and a.shape == x.shape and float(a.abs().max()) <= 1.0
    assert 0.01 < float((a - x).abs().mean()) < 0.3  # a real but mild change
    # the colour change (without the pixel noise) is shared by every frame and view of a sample:
    # a constant image stays constant across T and V up to the noise
    flat = torch.zeros(2, 3, 2, 3, 4, 4)
    j = color_jitter(flat, torch.Generator().manual_seed(1), 2, slice(None)).mean(dim=(-1, -2))  # (B, T, V, 3)
    assert float((j - j[:, :1, :1]).abs().max()) < 0.05


def test_color_jitter_is_the_contrast_gain_brightness_and_noise_it_documents():
    """The fused in-place arithmetic computes ((x - mean) * contrast + mean) * gain + bright + 0.03 * noise, clamped,
    from the draws in this order: gain, brightness, contrast, then the pixel noise; rows pick one rank's samples."""
    import torch

    from streampi.data.batches import color_jitter

    x = torch.rand(4, 2, 1, 3, 8, 8) * 2 - 1
    for n, rows in ((4, slice(None)), (8, slice(4, 8))):
        g = torch.Generator().manual_seed(7)
        gain = (1 + 0.08 * (2 * torch.rand((n, 1, 1, 3, 1, 1), generator=g) - 1))[rows]
        bright = (0.10 * (2 * torch.rand((n, 1, 1, 1, 1, 1), generator=g) - 1))[rows]
        contrast = (1 + 0.15 * (2 * torch.rand((n, 1, 1, 1, 1, 1), generator=g) - 1))[rows]
        mean = x.mean(dim=(-1, -2, -3), keepdim=True)
        expected = (((x - mean) * contrast + mean) * gain + bright + 0.03 * torch.randn(x.shape, generator=g)).clamp(-1, 1)
        got = color_jitter(x, torch.Generator().manual_seed(7), n, rows)
        assert torch.allclose(got, expected, atol=1e-6)
