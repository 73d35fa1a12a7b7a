"""The attention mask and the position ids: one rule, used by training, recompute and the cache.

Every token carries a *block id* (a non-decreasing integer along the sequence, the cumulative sum
of "this token starts a new block" flags) and a *valid* flag. The one rule:

    query i may attend key j  <=>  block[j] <= block[i]  and  valid[i]  and  valid[j]

Layout of a prefix of T units (U = tokens per unit = V views x P image tokens + L prompt tokens):

- ``intra_unit="bidirectional"`` (StreamPI): every unit is one block -> bidirectional inside a
  unit, causal across units;
- ``intra_unit="causal"`` (ablation): every prefix token starts its own block -> plain causal;
- the H action tokens of the expert form one last block: they see every valid prefix token and
  each other (bidirectionally), and no prefix token sees them.

Position ids are ``cumsum(valid) - 1`` over the whole prefix, so padding and masked units do not
advance RoPE and the first visible unit starts at 0; action tokens continue after the prefix
(``n_valid_prefix + arange(H)``). Because RoPE only depends on position differences, adding the
same constant to every position (the sliding cache's re-basing) changes nothing.

The bool mask of ``attention_mask`` is the source of truth; ``additive_mask`` turns it into the
float form the attention op consumes (``block_mask``: no mask at all where every key is
visible). Callers convert once per pass (training forward, one
``encode_units``, one whole ``denoise``) and hand the same tensor to every layer and step.
"""
from __future__ import annotations

import torch

SUFFIX_BLOCK = 1 << 40  # block id of the action tokens: after every prefix block


def unit_block_ids(num_units: int, unit_len: int, intra_unit: str, first_unit: int = 0, device=None) -> torch.Tensor:
    """(num_units * unit_len,) block ids for units ``first_unit .. first_unit + num_units - 1``.

    Ids are unit_index * unit_len + offset, where offset is 0 for every token of a unit
    (bidirectional) or the token's index inside its unit (causal ablation). Using unit_len as the
    stride keeps ids of different units ordered whatever the intra-unit rule.
    """
    units = torch.arange(first_unit, first_unit + num_units, device=device).repeat_interleave(unit_len)
    if intra_unit == "bidirectional":
        offset = torch.zeros(unit_len, dtype=torch.long, device=device)
    elif intra_unit == "causal":
        offset = torch.arange(unit_len, device=device)
    else:
        raise ValueError(f"intra_unit must be 'bidirectional' or 'causal', got {intra_unit!r}")
    return units * unit_len + offset.repeat(num_units)


def attention_mask(q_block: torch.Tensor, k_block: torch.Tensor, q_valid: torch.Tensor, k_valid: torch.Tensor) -> torch.Tensor:
    """(B, Nq, Nk) bool, True = may attend. Blocks (B or 1, N) long; valid (B, N) bool.

    Rows of invalid queries are all False (callers never read those outputs; the attention op
    lets such rows attend everywhere only to keep the arithmetic finite).
    """
    allowed = k_block[..., None, :] <= q_block[..., :, None]
    return allowed & q_valid[..., :, None] & k_valid[..., None, :]


def additive_mask(mask: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Bool mask (B, Nq, Nk) -> float (B, Nq, Nk): 0 where allowed, -inf where not.

    A query row with no allowed key (an invalid token) is let attend everywhere instead, so the
    softmax stays finite; such outputs are never used by valid tokens.
    """
    allowed = mask | ~mask.any(dim=-1, keepdim=True)
    return torch.zeros(mask.shape, dtype=dtype, device=mask.device).masked_fill_(~allowed, float("-inf"))


def block_mask(q_block: torch.Tensor, k_block: torch.Tensor, q_valid: torch.Tensor, k_valid: torch.Tensor,
               dtype: torch.dtype = torch.float32) -> torch.Tensor | None:
    """``additive_mask(attention_mask(...))``, or None when every query may attend every key (a
    streamed unit over a cache of valid tokens): every token valid and every key's block no later
    than every query's. Decided from the (B, N) vectors, so the (B, Nq, Nk) mask is built only when
    it is needed; with None the attention op runs unmasked, its fast path, and gives the same result
    (an all-zero additive mask changes nothing)."""
    everything = bool(q_valid.all()) and bool(k_valid.all()) and bool((k_block.amax(-1) <= q_block.amin(-1)).all())
    return None if everything else additive_mask(attention_mask(q_block, k_block, q_valid, k_valid), dtype)


def position_ids(valid: torch.Tensor, start: torch.Tensor | int = 0) -> torch.Tensor:
    """(B, N) long: ``start + cumsum(valid) - 1``; invalid tokens repeat the last valid position.

    Clamped at ``start`` so leading padding gets a harmless position (it is masked anyway).
    """
    pos = torch.cumsum(valid.long(), dim=-1) - 1
    if isinstance(start, torch.Tensor):
        start = start.reshape(-1, *([1] * (valid.dim() - 1)))
    return pos.clamp_min(0) + start


def prefix_layout(unit_valid: torch.Tensor, token_valid: torch.Tensor, intra_unit: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Block ids, validity and positions of a T-unit prefix.

    unit_valid (B, T) bool; token_valid (B, T, U) bool (per-token validity inside each unit).
    Returns block (1, T*U), valid (B, T*U), pos (B, T*U).
    """
    B, T, U = token_valid.shape
    valid = (token_valid & unit_valid[..., None]).reshape(B, T * U)
    block = unit_block_ids(T, U, intra_unit, device=token_valid.device)[None]
    return block, valid, position_ids(valid)


def _with_actions(prefix_block: torch.Tensor, prefix_valid: torch.Tensor, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Block ids and validity (B, N+H) of a prefix (block (B or 1, N), valid (B, N)) followed by H action tokens."""
    B, device = prefix_valid.shape[0], prefix_valid.device
    suffix_block = torch.full((B, horizon), SUFFIX_BLOCK, dtype=torch.long, device=device)
    block = torch.cat([prefix_block.to(device).expand(B, -1), suffix_block], dim=1)
    valid = torch.cat([prefix_valid, torch.ones(B, horizon, dtype=torch.bool, device=device)], dim=1)
    return block, valid


def full_mask(prefix_block: torch.Tensor, prefix_valid: torch.Tensor, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Mask over [prefix, H action tokens] for training: returns (mask (B, N+H, N+H), suffix_block (1, H))."""
    block, valid = _with_actions(prefix_block, prefix_valid, horizon)
    return attention_mask(block, block, valid, valid), block[:1, -horizon:]


def action_mask(prefix_block: torch.Tensor, prefix_valid: torch.Tensor, horizon: int) -> torch.Tensor:
    """(B, H, N+H) bool: the action tokens' rows of ``full_mask`` -- keys are the N prefix rows
    (e.g. the cache rows in use) followed by the H action tokens."""
    block, valid = _with_actions(prefix_block, prefix_valid, horizon)
    return attention_mask(block[:, -horizon:], block, valid[:, -horizon:], valid)
