"""SigLIP-style ViT, applied to each camera view on its own (So400m/14 in the pi05 preset).

Patch embedding (a strided conv), a learned position embedding, pre-norm blocks with
LayerNorm (eps 1e-6), biased attention and a gelu_tanh MLP, a final LayerNorm. The optional
``pool`` averages the patch grid (tiny/small presets) to cut tokens per view.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import VisionConfig


class ViTBlock(nn.Module):
    def __init__(self, cfg: VisionConfig):
        super().__init__()
        self.heads = cfg.heads
        self.norm1 = nn.LayerNorm(cfg.width, eps=1e-6)
        self.q = nn.Linear(cfg.width, cfg.width)
        self.k = nn.Linear(cfg.width, cfg.width)
        self.v = nn.Linear(cfg.width, cfg.width)
        self.o = nn.Linear(cfg.width, cfg.width)
        self.norm2 = nn.LayerNorm(cfg.width, eps=1e-6)
        self.fc1 = nn.Linear(cfg.width, cfg.mlp_dim)
        self.fc2 = nn.Linear(cfg.mlp_dim, cfg.width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, N, D = x.shape
        h = self.norm1(x)
        q, k, v = (lin(h).view(B, N, self.heads, D // self.heads).transpose(1, 2) for lin in (self.q, self.k, self.v))
        a = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(B, N, D)
        x = x + self.o(a)
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x)), approximate="tanh"))


class VisionTower(nn.Module):
    def __init__(self, cfg: VisionConfig):
        super().__init__()
        self.cfg = cfg
        self.patch_embed = nn.Conv2d(3, cfg.width, kernel_size=cfg.patch_size, stride=cfg.patch_size)
        self.pos_embed = nn.Parameter(torch.randn(cfg.grid * cfg.grid, cfg.width) * 0.02)
        self.blocks = nn.ModuleList(ViTBlock(cfg) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(cfg.width, eps=1e-6)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (N, 3, S, S) in [-1, 1] -> (N, tokens_per_view, width)."""
        x = self.patch_embed(images).flatten(2).transpose(1, 2) + self.pos_embed  # (N, grid^2, D)
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)
        p = self.cfg.pool
        if p > 1:
            g = self.cfg.grid
            x = F.avg_pool2d(x.transpose(1, 2).reshape(-1, self.cfg.width, g, g), p).flatten(2).transpose(1, 2)
        return x
