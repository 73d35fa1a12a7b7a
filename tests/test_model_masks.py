"""The one mask rule and the position ids, against hand-written matrices."""
import torch

from streampi.model.masks import attention_mask, full_mask, position_ids, prefix_layout, unit_block_ids


def _prefix_mask(unit_valid, token_valid, intra="bidirectional"):
    block, valid, pos = prefix_layout(torch.tensor([unit_valid]), torch.tensor([token_valid]), intra)
    return attention_mask(block, block, valid, valid)[0].int().tolist(), pos[0].tolist()


def test_two_units_bidirectional_inside_causal_across():
    mask, pos = _prefix_mask([True, True], [[True, True], [True, True]])
    assert mask == [
        [1, 1, 0, 0],
        [1, 1, 0, 0],
        [1, 1, 1, 1],
        [1, 1, 1, 1],
    ]
    assert pos == [0, 1, 2, 3]


def test_padding_is_never_attended_and_does_not_advance_positions():
    # unit 0: tokens a, pad, b ; unit 1: c, d, pad
    mask, pos = _prefix_mask([True, True], [[True, False, True], [True, True, False]])
    assert mask == [
        [1, 0, 1, 0, 0, 0],
        [0, 0, 0, 0, 0, 0],
        [1, 0, 1, 0, 0, 0],
        [1, 0, 1, 1, 1, 0],
        [1, 0, 1, 1, 1, 0],
        [0, 0, 0, 0, 0, 0],
    ]
    assert pos == [0, 0, 1, 2, 3, 3]


def test_masked_earliest_unit_restarts_positions_at_zero():
    mask, pos = _prefix_mask([False, True, True], [[True, True], [True, True], [True, True]])
    assert mask == [
        [0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0],
        [0, 0, 1, 1, 0, 0],
        [0, 0, 1, 1, 0, 0],
        [0, 0, 1, 1, 1, 1],
        [0, 0, 1, 1, 1, 1],
    ]
    assert pos[2:] == [0, 1, 2, 3]


def test_causal_ablation_is_plain_causal():
    mask, _ = _prefix_mask([True, True], [[True, True], [True, True]], intra="causal")
    assert mask == [
        [1, 0, 0, 0],
        [1, 1, 0, 0],
        [1, 1, 1, 0],
        [1, 1, 1, 1],
    ]


def test_actions_see_all_valid_prefix_and_each_other_and_prefix_never_sees_actions():
    block, valid, _ = prefix_layout(torch.tensor([[True, True]]), torch.tensor([[[True, False], [True, True]]]), "bidirectional")
    mask, _ = full_mask(block, valid, horizon=2)
    assert mask[0].int().tolist() == [
        [1, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0],
        [1, 0, 1, 1, 0, 0],
        [1, 0, 1, 1, 0, 0],
        [1, 0, 1, 1, 1, 1],
        [1, 0, 1, 1, 1, 1],
    ]


def test_incremental_rows_equal_rows_of_the_full_mask():
    # A new unit attending to cached units uses the same rule on a slice of the ids.
    U = 3
    block = unit_block_ids(3, U, "bidirectional")[None]
    valid = torch.tensor([[True, False, True, True, True, False, True, True, True]])
    full = attention_mask(block, block, valid, valid)
    new_block = unit_block_ids(1, U, "bidirectional", first_unit=2)[None]
    rows = attention_mask(new_block, block, valid[:, 6:], valid)
    assert torch.equal(rows, full[:, 6:])


def test_position_ids_with_offset():
    v = torch.tensor([[True, False, True]])
    assert position_ids(v, torch.tensor([5])).tolist() == [[5, 5, 6]]
