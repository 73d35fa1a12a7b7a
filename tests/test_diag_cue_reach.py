"""scripts/diag_cue_reach.py: the count of training samples whose visible history reaches the shell game's cue."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from streampi.data.sampler import SamplerConfig

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("diag_cue_reach", REPO / "scripts" / "diag_cue_reach.py")
diag = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(diag)

BOUNDS = np.array([[0, 60], [60, 100], [100, 190]])  # three episodes, 60, 40 and 90 frames
ALL = np.arange(3)


def shares(cfg: SamplerConfig, focus=None, samples: int = 20000) -> dict[str, float]:
    counts = diag.bucket_counts(BOUNDS, cfg, ALL, focus, samples, np.random.default_rng(0), batch=3000)
    return {k: c / n if n else float("nan") for k, (n, c) in counts.items()}


def test_fixed_gap_windows_reach_back_exactly_their_span():
    # T=5 at δ=7 spans 28 frames: every target up to 38 sees frame 10 or an index clipped to the episode start
    s = shares(SamplerConfig(frames=5, interval="fixed", delta=7, mask="none"))
    assert s["12-14"] == s["15-20"] == s["21-30"] == 1.0
    assert 0.0 < s[">=31"] < 1.0  # 31..38 reach, later ones only through the comb landing on 0..10
    # δ=1 spans 4 frames: targets 12-14 still hold frame 10 (14 − 4), none after
    s = shares(SamplerConfig(frames=5, interval="fixed", delta=1, mask="none"))
    assert s["12-14"] == 1.0 and s["15-20"] == s["21-30"] == s[">=31"] == 0.0


def test_single_frame_samples_never_reach_the_cue_after_it_is_covered():
    s = shares(SamplerConfig(frames=1, mask="none"))
    assert all(v == 0.0 for v in s.values())


def test_temporal_masking_hides_the_cue_from_some_samples():
    plain = shares(SamplerConfig(frames=5, interval="fixed", delta=5, mask="none"))
    masked = shares(SamplerConfig(frames=5, interval="fixed", delta=5, mask="sample"))
    assert plain["12-14"] == 1.0
    # k ~ U{0..4}: with k = 4 only the target (>= 12) stays visible; k <= 3 keeps a frame <= 14 − 5 = 9
    assert 0.75 < masked["12-14"] < 0.85


def test_counts_every_sample_once_and_follows_the_focus():
    cfg = SamplerConfig(frames=3, interval="random", mask="none")
    counts = diag.bucket_counts(BOUNDS, cfg, ALL, None, 5000, np.random.default_rng(1), batch=700)
    below = 5000 * 3 * 12 / 190  # targets 0-11 fall in no bucket (the cue is still in view)
    assert abs(5000 - sum(n for n, _ in counts.values()) - below) < 150
    focused = diag.bucket_counts(BOUNDS, cfg, ALL, (12, 15, 10.0), 5000, np.random.default_rng(1), batch=700)
    assert focused["12-14"][0] > 3 * counts["12-14"][0]
