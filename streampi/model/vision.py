"""SigLIP-style ViT, applied to each camera view on its own (So400m/14 in the pi05 preset).

Patch embedding (a strided conv), a learned position embedding, pre-norm blocks with
LayerNorm (eps 1e-6), biased attention and a gelu_tanh MLP, a final LayerNorm. The optional
``pool`` averages the patch grid (tiny/small presets) to cut tokens per view.

Optional ``keypoints`` (off in every preset): a spatial softmax over the patch grid per channel gives
the expected (x, y) at which each channel fires (Levine et al. 2016), and a linear map of those 2 * width
numbers is added to every output token. Why: a small object (the rolling ball covers about one 8 px
patch of 144) changes one patch token, and pooled 4x4 it changes a token by a tenth; the backbone then
averages it with ~50 prompt tokens. Trained from scratch with the state in its prompt, such a model leaves
the images' content unused; the keypoint code states where things are in a few large numbers, and with the
state hidden from the first step (train --state-dropout 1) the hidden ball's model can read its images:
one training run of five did (docs/results/rolling_ball_hidden.md).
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
        if cfg.keypoints:
            self.keypoint_proj = nn.Linear(2 * cfg.width, cfg.width)

    def keypoints(self, x: torch.Tensor) -> torch.Tensor:
        """Patch features (N, grid^2, D) -> (N, D, 2): where each channel fires, as the expected (x, y) in
        [-1, 1] (left/top = -1) under its softmax over the grid."""
        # the grid's coordinates are built here, not kept as a buffer: checkpoints load on the meta device
        line = torch.linspace(-1, 1, self.cfg.grid, device=x.device)
        ys, xs = torch.meshgrid(line, line, indexing="ij")
        grid_xy = torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=1)  # (grid^2, 2), row-major like the patches
        where = x.float().softmax(dim=1)  # (N, grid^2, D)
        return torch.einsum("npd,pc->ndc", where, grid_xy)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (N, 3, S, S) in [-1, 1] -> (N, tokens_per_view, width)."""
        x = self.patch_embed(images).flatten(2).transpose(1, 2) + self.pos_embed  # (N, grid^2, D)
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)
        code = self.keypoint_proj(self.keypoints(x).flatten(1).to(x.dtype)) if self.cfg.keypoints else None  # (N, D)
        p = self.cfg.pool
        if p > 1:
            g = self.cfg.grid
            x = F.avg_pool2d(x.transpose(1, 2).reshape(-1, self.cfg.width, g, g), p).flatten(2).transpose(1, 2)
        return x if code is None else x + code[:, None]
