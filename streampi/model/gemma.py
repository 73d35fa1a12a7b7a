"""Gemma-style decoder pieces: RMSNorm, adaRMSNorm, RoPE, grouped-query attention, GeGLU MLP.

Conventions follow Gemma / openpi so imported weights mean the same thing here:
RMSNorm scales by (1 + weight) with a zero-initialized weight; RoPE rotates the two halves of
each head (not interleaved pairs); the attention scale is head_dim ** -0.5; the MLP is
down(gelu_tanh(gate(x)) * up(x)).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import GemmaConfig
from .masks import additive_mask

Norm = tuple[torch.Tensor, torch.Tensor | None]  # (normalized x, residual gate or None)


def _rms(x: torch.Tensor, eps: float, weight: torch.Tensor | None = None) -> torch.Tensor:
    """x * rsqrt(mean(x^2) + eps) (* weight) in float32; one fused op instead of five."""
    return F.rms_norm(x.float(), (x.shape[-1],), weight=weight, eps=eps)


class RMSNorm(nn.Module):
    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.zeros(dim))

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None) -> Norm:
        return _rms(x, self.eps, 1.0 + self.weight.float()).to(x.dtype), None


class AdaRMSNorm(nn.Module):
    """pi0.5's adaptive RMSNorm: a zero-initialized dense layer on the condition gives scale,
    shift and gate; y = x_hat * (1 + scale) + shift, and the caller's residual is x + y * gate."""

    def __init__(self, dim: int, cond_dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.dense = nn.Linear(cond_dim, 3 * dim)
        nn.init.zeros_(self.dense.weight)
        nn.init.zeros_(self.dense.bias)

    def modulation(self, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(1 + scale, shift, gate), each (B, 1, D), for the condition (B, cond_dim)."""
        scale, shift, gate = self.dense(cond)[:, None, :].chunk(3, dim=-1)
        return 1.0 + scale.float(), shift.float(), gate

    def forward(self, x: torch.Tensor, cond: "torch.Tensor | Modulations | None" = None) -> Norm:
        if cond is None:
            raise ValueError("AdaRMSNorm needs the time condition")
        one_plus_scale, shift, gate = cond[self] if isinstance(cond, Modulations) else self.modulation(cond)
        y = torch.addcmul(shift, _rms(x, self.eps), one_plus_scale)
        return y.to(x.dtype), gate


class Modulations(dict):
    """``AdaRMSNorm.modulation`` of every adaRMSNorm for one condition, computed ahead of time.

    Passed where a condition tensor goes. Denoising knows every step's t before it starts (t does
    not depend on x_t), so ``StreamPI.step_modulations`` computes all steps' modulations in one
    batched pass instead of 2 * depth + 1 small matmuls (and the time MLP) per step."""


def residual(x: torch.Tensor, y: torch.Tensor, gate: torch.Tensor | None) -> torch.Tensor:
    return x + y if gate is None else torch.addcmul(x, y, gate)  # x + y * gate in one op


def rope_tables(pos: torch.Tensor, head_dim: int, max_wavelength: float) -> tuple[torch.Tensor, torch.Tensor]:
    """cos, sin of shape (B, N, 1, head_dim/2) for integer positions pos (B, N).

    Computed in float64 before rounding to float32 so large positions keep their precision.
    """
    half = head_dim // 2
    inv_timescale = max_wavelength ** (-torch.arange(half, dtype=torch.float64, device=pos.device) * 2 / head_dim)
    angle = pos.to(torch.float64)[..., None] * inv_timescale  # (B, N, half)
    return angle.cos().float()[..., None, :], angle.sin().float()[..., None, :]


def apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate x (..., N, heads, head_dim) by the tables from ``rope_tables`` (broadcast over leading dims)."""
    x1, x2 = x.float().chunk(2, dim=-1)
    out = torch.cat([x1 * cos - x2 * sin, x2 * cos + x1 * sin], dim=-1)
    return out.to(x.dtype)


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Grouped-query attention. q (B, Nq, Hq, d); k, v (B, Nk, Hkv, d); returns (B, Nq, Hq * d).

    mask (B, Nq, Nk) is the additive float mask of ``masks.additive_mask`` (0 / -inf, already
    fixed up for rows with no allowed key), built once per pass by the caller, or None where every
    key is visible. A bool mask is converted here too, but that costs a conversion per call.
    """
    B, Nq, Hq, d = q.shape
    if mask is None and k.shape[2] == 1:
        # One KV head (MQA, as pi0.5): fold the heads into the query axis -- q (B, 1, Nq*Hq, d), a
        # view -- so the kernel reads K/V once for all heads, with no per-head expansion and no
        # transposes. Each query row attends on its own, so this is the same attention.
        out = F.scaled_dot_product_attention(q.reshape(B, 1, Nq * Hq, d), k.transpose(1, 2), v.transpose(1, 2))
        return out.reshape(B, Nq, Hq * d)
    if mask is not None:
        if mask.dtype == torch.bool:
            mask = additive_mask(mask, q.dtype)
        mask = mask[:, None]
    out = F.scaled_dot_product_attention(
        q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2), attn_mask=mask, enable_gqa=True
    )
    return out.transpose(1, 2).reshape(B, Nq, Hq * d)


class GeGLU(nn.Module):
    def __init__(self, width: int, mlp_dim: int):
        super().__init__()
        self.gate = nn.Linear(width, mlp_dim, bias=False)
        self.up = nn.Linear(width, mlp_dim, bias=False)
        self.down = nn.Linear(mlp_dim, width, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.down(F.gelu(self.gate(x), approximate="tanh") * self.up(x))


class GemmaBlock(nn.Module):
    """One decoder layer's weights, split into the part before attention (``project``) and the
    part after it (``finish``), so two blocks can share one joint attention (see expert.py).
    With ``cond_dim`` set, both norms are adaRMSNorms (the pi0.5 action expert)."""

    def __init__(self, cfg: GemmaConfig, cond_dim: int | None = None):
        super().__init__()
        self.cfg = cfg
        make_norm = (lambda: AdaRMSNorm(cfg.width, cond_dim)) if cond_dim else (lambda: RMSNorm(cfg.width))
        self.attn_norm = make_norm()
        self.q = nn.Linear(cfg.width, cfg.heads * cfg.head_dim, bias=False)
        self.k = nn.Linear(cfg.width, cfg.kv_heads * cfg.head_dim, bias=False)
        self.v = nn.Linear(cfg.width, cfg.kv_heads * cfg.head_dim, bias=False)
        self.o = nn.Linear(cfg.heads * cfg.head_dim, cfg.width, bias=False)
        self.mlp_norm = make_norm()
        self.mlp = GeGLU(cfg.width, cfg.mlp_dim)

    def project(self, x: torch.Tensor, cond: torch.Tensor | None):
        """x (B, N, width) -> q (B, N, Hq, d), k, v (B, N, Hkv, d) before RoPE, and the attention gate."""
        B, N, _ = x.shape
        c = self.cfg
        h, gate = self.attn_norm(x, cond)
        q = self.q(h).view(B, N, c.heads, c.head_dim)
        k = self.k(h).view(B, N, c.kv_heads, c.head_dim)
        v = self.v(h).view(B, N, c.kv_heads, c.head_dim)
        return q, k, v, gate

    def finish(self, x: torch.Tensor, attn: torch.Tensor, gate: torch.Tensor | None, cond: torch.Tensor | None) -> torch.Tensor:
        x = residual(x, self.o(attn), gate)
        h, mlp_gate = self.mlp_norm(x, cond)
        return residual(x, self.mlp(h), mlp_gate)
