"""Mixture of transformers (pi0): the backbone and the action expert share every layer's attention.

Each layer holds two Gemma blocks with their own weights. Prefix tokens (images + prompt) go
through the backbone block, action tokens through the expert block; their queries, keys and
values are concatenated and one attention runs over all of them under the mask of masks.py.
Because no prefix token attends to an action token, the prefix can also be run alone first and
its keys/values kept (the streaming cache); the action tokens then attend to those keys. Both
ways give the same numbers: ``run_layers`` does either.
"""
from __future__ import annotations

import torch
from torch import nn

from .config import ModelConfig
from .gemma import GemmaBlock, apply_rope, attention
from .kvcache import KVCache

Rope = tuple[torch.Tensor, torch.Tensor]


class MoTLayer(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.backbone = GemmaBlock(config.backbone)
        self.expert = GemmaBlock(config.expert, cond_dim=config.expert.width)


def run_layers(
    layers: nn.ModuleList,
    pre: torch.Tensor | None,
    suf: torch.Tensor | None,
    cond: torch.Tensor | None,
    rope_pre: Rope | None,
    rope_suf: Rope | None,
    mask: torch.Tensor | None,
    cache: KVCache | None = None,
    pre_rows: slice | None = None,
    num_keys: int | None = None,
) -> torch.Tensor | None:
    """Run the prefix stream ``pre`` (B, Np, Dp) and/or the action stream ``suf`` (B, Ns, De).

    Without a cache the keys are [prefix, actions] of this call and mask is (B, Np+Ns, Np+Ns).
    With a cache, this call's prefix K/V are written to ``cache`` rows ``pre_rows`` (keys before
    and after RoPE), action K/V to the cache's suffix rows (right after the rows in use), and
    attention reads cache rows [0, num_keys); mask is then (B, Np+Ns, num_keys) and must describe
    those rows. ``mask`` is the additive float mask (masks.additive_mask), built once by the
    caller and shared by every layer (and every denoising step), or None where every key is visible.
    Returns the action stream after the last layer (None if suf is None). The prefix's last-layer
    output is never needed (actions only read prefix keys/values), so it is not computed.
    """
    n_pre = 0 if pre is None else pre.shape[1]
    depth = len(layers)
    for i, layer in enumerate(layers):
        last = i == depth - 1
        qs, ks, vs = [], [], []
        if pre is not None:
            q_p, k_raw, v_p, gate_p = layer.backbone.project(pre, None)
            k_p = apply_rope(k_raw, *rope_pre)
            if cache is not None:
                cache.write_prefix(i, pre_rows, k_raw, k_p, v_p)
            if not last:
                qs.append(apply_rope(q_p, *rope_pre))
            ks.append(k_p)
            vs.append(v_p)
        if suf is not None:
            q_s, k_s, v_s, gate_s = layer.expert.project(suf, cond)
            k_s = apply_rope(k_s, *rope_suf)
            if cache is not None:
                cache.write_suffix(i, k_s, v_s)
            qs.append(apply_rope(q_s, *rope_suf))
            ks.append(k_s)
            vs.append(v_s)
        if not qs:  # last layer of a prefix-only pass: its K/V are stored, nothing else is needed
            break
        if cache is None:
            k, v = torch.cat(ks, dim=1), torch.cat(vs, dim=1)
        else:
            k, v = cache.keys(i, num_keys)
        rows = mask if mask is None or not last or pre is None else mask[:, n_pre:]
        out = attention(qs[0] if len(qs) == 1 else torch.cat(qs, dim=1), k, v, rows)
        if pre is not None and not last:
            pre = layer.backbone.finish(pre, out[:, :n_pre], gate_p, None)
            out = out[:, n_pre:]
        if suf is not None:
            suf = layer.expert.finish(suf, out, gate_s, cond)
    return suf
