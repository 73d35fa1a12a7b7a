"""The shell-game memory probe's scoring: nearest expert reference per (swaps, offset)."""
import numpy as np

from streampi.experiments import nearest_reference_hits


def test_probe_scores_perfect_copying_fully_and_a_constant_guess_at_chance():
    rng = np.random.default_rng(0)
    refs = rng.standard_normal((3, 8, 2))  # three final slots' expert chunks (H=8, A=2)
    slot = np.array([0, 1, 2] * 4)
    keys = [(0, 3)] * 6 + [(1, 1)] * 6
    target = refs[slot] + 0.01 * rng.standard_normal((12, 8, 2))
    hits = nearest_reference_hits(target, target, keys, slot)
    assert all(all(h) for h in hits.values()) and sum(len(h) for h in hits.values()) == 12
    guess = np.repeat(refs[:1], 12, axis=0)  # always goes for slot 0
    hits = nearest_reference_hits(guess, target, keys, slot)
    assert np.mean([h for v in hits.values() for h in v]) == 1 / 3


def test_probe_never_picks_a_slot_without_reference():
    slot = np.array([0, 1])
    target = np.stack([np.zeros((4, 1)), np.ones((4, 1))])
    pred = np.full((2, 4, 1), 5.0)  # far from both; slot 2 has no reference
    hits = nearest_reference_hits(pred, target, [(0, 0), (0, 0)], slot)
    assert hits[(0, 0)] == [False, True]
