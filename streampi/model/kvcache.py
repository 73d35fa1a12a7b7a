"""Preallocated per-layer key/value storage for the prefix (and scratch rows for the actions).

Layout per layer (P = units x unit_len prefix rows, H action rows):

    k_raw (L, B, P, Hkv, d)    prefix keys *before* RoPE  -- what the cache really keeps
    k     (L, B, P+H, Hkv, d)  keys rotated to the current positions (prefix), action keys
    v     (L, B, P+H, Hkv, d)
    valid (B, P), block (B, P), pos (B, P): per-row mask inputs and positions of the prefix

Unit slot s owns rows [s*U, (s+1)*U). Attention reads only the rows in use: the slots
0..used_units-1 (a high-water mark, reset by ``clear``) -- R = used_units * U rows -- and the
action tokens' keys/values are written right after them, at rows [R, R+H). So a cache holding
k of T units (a tumbling window, or a sliding one still filling) costs attention over k*U + H
keys, not T*U + H; with the cache full the action rows are the tail [P, P+H). Policies fill the
lowest free slot, which keeps held units at the front. Action rows may lie in slots that hold no
unit yet (their k/v rows are scratch until a unit is encoded there); held units' rows are never
written by denoising.

``unit_len`` defaults to ``config.unit_len`` (the prompt padded to max_prompt_len); a policy
whose prompt length is fixed for an instruction passes the packed length instead
(``V * tokens_per_view + len(prompt)``), so no padding rows are stored or attended.

Keeping keys before RoPE is what lets the sliding cache re-base positions exactly: ``rotate``
recomputes ``k`` from ``k_raw`` at new positions in one vectorized op, so nothing accumulates
rounding error however often positions are re-based (rotating already-rotated keys by -d would).
"""
from __future__ import annotations

import torch

from .config import ModelConfig
from .gemma import apply_rope, rope_tables


class KVCache:
    def __init__(self, config: ModelConfig, batch: int, units: int, device=None, dtype=torch.float32, unit_len: int | None = None):
        c = config.backbone
        self.config = config
        self.units = units
        self.unit_len = config.unit_len if unit_len is None else unit_len
        self.prefix_len = units * self.unit_len
        self.suffix_len = config.action_horizon
        L, B, P, S = c.depth, batch, self.prefix_len, self.suffix_len
        shape = (L, B, P + S, c.kv_heads, c.head_dim)
        self.k_raw = torch.zeros(L, B, P, c.kv_heads, c.head_dim, device=device, dtype=dtype)
        self.k = torch.zeros(shape, device=device, dtype=dtype)
        self.v = torch.zeros(shape, device=device, dtype=dtype)
        self.valid = torch.zeros(B, P, dtype=torch.bool, device=device)
        self.block = torch.zeros(B, P, dtype=torch.long, device=device)
        self.pos = torch.zeros(B, P, dtype=torch.long, device=device)
        self.used_units = 0  # slots [0, used_units) may hold units; attention reads only their rows
        # Positions in a cache never exceed P + H (windows restart at 0 or are re-based), so the
        # RoPE tables are computed once; rope() gathers rows (same values as rope_tables).
        cos, sin = rope_tables(torch.arange(P + S, device=device)[None], c.head_dim, config.rope_max_wavelength)
        self._cos, self._sin = cos[0], sin[0]  # (P+H, 1, d/2)

    def clear(self) -> None:
        """Forget every unit (their rows become invalid); storage is kept."""
        self.valid.zero_()
        self.used_units = 0

    def use_slots(self, slot: int, count: int = 1) -> None:
        """Slots slot..slot+count-1 are about to hold units: attention will read their rows."""
        if slot < 0 or slot + count > self.units:
            raise ValueError(f"slots {slot}..{slot + count - 1} outside a cache of {self.units} units")
        self.used_units = max(self.used_units, slot + count)

    @property
    def used_rows(self) -> int:
        return self.used_units * self.unit_len

    def unit_rows(self, slot: int, count: int = 1) -> slice:
        return slice(slot * self.unit_len, (slot + count) * self.unit_len)

    @property
    def suffix_rows(self) -> slice:
        """Rows of the action keys/values: right after the rows in use."""
        return slice(self.used_rows, self.used_rows + self.suffix_len)

    def write_prefix(self, layer: int, rows: slice, k_raw: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> None:
        self.k_raw[layer, :, rows] = k_raw
        self.k[layer, :, rows] = k
        self.v[layer, :, rows] = v

    def write_suffix(self, layer: int, k: torch.Tensor, v: torch.Tensor) -> None:
        self.k[layer, :, self.suffix_rows] = k
        self.v[layer, :, self.suffix_rows] = v

    def keys(self, layer: int, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self.k[layer, :, :n], self.v[layer, :, :n]

    def rope(self, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """cos, sin (B, N, 1, d/2) for positions pos (B, N) < P + H, from the precomputed table."""
        if int(pos.max()) >= self._cos.shape[0]:
            raise ValueError(f"position {int(pos.max())} outside the cache's table of {self._cos.shape[0]}")
        return self._cos[pos], self._sin[pos]

    def rotate(self, pos: torch.Tensor) -> None:
        """Re-rotate every cached prefix key to positions pos (B, P), all layers at once."""
        self.k[:, :, : self.prefix_len] = apply_rope(self.k_raw, *self.rope(pos))
        self.pos.copy_(pos)
