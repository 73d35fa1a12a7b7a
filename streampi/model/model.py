"""StreamPI: a pi0.5-style VLA whose prefix is T atomic units (all views + prompt of one step).

    images (B,T,V,3,S,S) --ViT per view--> proj --\
                                                     +--> units (B, T, U, D) --> backbone stream
    tokens (B,T,L) --embed * sqrt(D)-----------------/
    noisy actions (B,H,A) --action_in_proj--> expert stream (adaRMSNorm on the time embedding)
    both streams share every layer's attention (expert.py) under the block mask (masks.py)
    expert output --final adaRMSNorm--> action_out_proj --> velocity (B,H,A)

T is not a parameter: it only changes the sequence length and the mask.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .batch import trim_prompt_padding, validate_batch
from .config import ModelConfig
from .expert import MoTLayer, run_layers
from .flow import euler, euler_times, flow_loss, noisy_actions, sample_time, time_embedding
from .gemma import AdaRMSNorm, Modulations, RMSNorm, rope_tables
from .kvcache import KVCache
from .masks import action_mask, additive_mask, attention_mask, block_mask, full_mask, position_ids, prefix_layout, unit_block_ids
from .vision import VisionTower


class StreamPI(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        b, e = config.backbone, config.expert
        self.vision = VisionTower(config.vision)
        self.vision_proj = nn.Linear(config.vision.width, b.width)
        self.embed = nn.Embedding(config.vocab_size, b.width)
        self.layers = nn.ModuleList(MoTLayer(config) for _ in range(b.depth))
        # The backbone's final norm is unused by flow matching (actions read only per-layer K/V);
        # it is kept so pi0.5 weights import one-to-one and the parameter count matches.
        self.backbone_norm = RMSNorm(b.width)
        self.expert_norm = AdaRMSNorm(e.width, e.width)
        self.action_in_proj = nn.Linear(config.action_dim, e.width)
        self.action_out_proj = nn.Linear(e.width, config.action_dim)
        self.time_mlp_in = nn.Linear(e.width, e.width)
        self.time_mlp_out = nn.Linear(e.width, e.width)
        if not _on_meta(self):
            self.apply(_init)
            if config.vision.keypoints:  # unit-scale code from the start: at 0.02 it would be lost among the features
                nn.init.normal_(self.vision.keypoint_proj.weight, std=(2 * config.vision.width) ** -0.5)

    # ---- embedding -------------------------------------------------------------------------
    def embed_units(self, images: torch.Tensor | None, image_valid: torch.Tensor, tokens: torch.Tensor, token_valid: torch.Tensor,
                    features: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Units (B, T, U, D) and per-token validity (B, T, U) from images (B,T,V,3,S,S) and prompts (B,T,L).

        The ViT runs only on valid views; a missing view's slots are zeros and masked. ``features``
        (B,T,V,P,Dv) replaces ``images`` with the ViT's output computed before (a frozen tower's cache).
        """
        B, T, V = image_valid.shape
        P = self.config.vision.tokens_per_view
        D = self.config.backbone.width
        flat_valid = image_valid.reshape(-1)
        img_tokens = torch.zeros(B * T * V, P, D, device=tokens.device, dtype=self.vision_proj.weight.dtype)
        if bool(flat_valid.any()):
            if features is None:
                views = images.reshape(B * T * V, *images.shape[3:])[flat_valid].to(img_tokens.dtype)
                seen = self.vision(views)  # (n, P, Dv)
            else:
                seen = features.reshape(B * T * V, P, -1)[flat_valid].to(img_tokens.dtype)
            img_tokens[flat_valid] = self.vision_proj(seen)
        img_tokens = img_tokens.reshape(B, T, V * P, D)
        txt = self.embed(tokens) * math.sqrt(D)
        units = torch.cat([img_tokens, txt.to(img_tokens.dtype)], dim=2)
        valid = torch.cat([image_valid.repeat_interleave(P, dim=-1), token_valid], dim=-1)
        return units, valid

    def time_condition(self, t: torch.Tensor) -> torch.Tensor:
        c = self.config
        emb = time_embedding(t, c.expert.width, c.time_min_period, c.time_max_period).to(self.time_mlp_in.weight.dtype)
        return F.silu(self.time_mlp_out(F.silu(self.time_mlp_in(emb))))

    def step_modulations(self, times: list[float], batch: int, device=None) -> list[Modulations]:
        """Every adaRMSNorm's modulation at each of the given times, for a batch of ``batch``:
        one batched pass over all times (the time MLP, then each norm's dense layer)."""
        t = torch.tensor(times, dtype=torch.float32, device=device).repeat_interleave(batch)  # (N*B,)
        cond = self.time_condition(t)
        per_norm = {m: m.modulation(cond) for m in self.modules() if isinstance(m, AdaRMSNorm)}
        return [Modulations({m: tuple(v[i * batch:(i + 1) * batch] for v in mod) for m, mod in per_norm.items()})
                for i in range(len(times))]

    def _rope(self, pos: torch.Tensor):
        c = self.config.backbone
        return rope_tables(pos, c.head_dim, self.config.rope_max_wavelength)

    def _velocity(self, cond: torch.Tensor, suf_out: torch.Tensor) -> torch.Tensor:
        return self.action_out_proj(self.expert_norm(suf_out, cond)[0])

    # ---- training --------------------------------------------------------------------------
    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None) -> torch.Tensor:
        """Flow-matching loss on a training batch (see batch.py); one joint pass over prefix + actions."""
        c = self.config
        B, T = validate_batch(batch, c)
        device = batch["actions"].device
        unit_valid = batch["unit_valid"]
        image_valid = batch["image_valid"] & unit_valid[..., None]  # masked units skip the ViT
        tokens, token_valid = trim_prompt_padding(batch["tokens"], batch["token_valid"])
        units, tok_valid = self.embed_units(batch.get("images"), image_valid, tokens, token_valid, batch.get("vision_features"))
        block, valid, pos = prefix_layout(unit_valid, tok_valid, c.intra_unit)
        pre = units.reshape(B, -1, units.shape[-1])  # (B, T*U, D), U = this batch's unit length
        actions = batch["actions"]
        noise = batch.get("noise")
        if noise is None:
            noise = torch.randn(actions.shape, generator=generator, device=device)
        t = batch.get("time")
        if t is None:
            t = sample_time(B, generator, device)
        x_t, target = noisy_actions(actions, noise, t)
        cond = self.time_condition(t)
        suf = self.action_in_proj(x_t.to(cond.dtype))
        mask, _ = full_mask(block, valid, c.action_horizon)
        mask = additive_mask(mask, pre.dtype)
        suf_pos = valid.sum(-1, keepdim=True) + torch.arange(c.action_horizon, device=device)
        out = run_layers(self.layers, pre, suf, cond, self._rope(pos), self._rope(suf_pos), mask)
        return flow_loss(self._velocity(cond, out), target, batch["action_valid"])

    # ---- inference with a KV cache ----------------------------------------------------------
    def new_cache(self, batch: int, units: int, unit_len: int | None = None) -> KVCache:
        """A cache of ``units`` slots of ``unit_len`` rows (default config.unit_len: padded prompts)."""
        p = self.vision_proj.weight
        return KVCache(self.config, batch, units, device=p.device, dtype=p.dtype, unit_len=unit_len)

    @torch.inference_mode()
    def encode_units(self, cache: KVCache, slot: int, units: torch.Tensor, valid: torch.Tensor, first_unit: int, pos: torch.Tensor) -> None:
        """Encode k consecutive units (B, k, U, D) into cache slots slot..slot+k-1.

        ``first_unit`` is the running index of the first of them (its block id; later units have
        larger ids), ``pos`` (B, k*U) their positions. Cached rows outside these slots must already
        hold valid/block/rotated keys; the new units attend to them under the one mask rule.
        """
        B, k, U, _ = units.shape
        cache.use_slots(slot, k)
        rows = cache.unit_rows(slot, k)
        valid = valid.reshape(B, k * U)
        block = unit_block_ids(k, U, self.config.intra_unit, first_unit, device=valid.device)[None].expand(B, -1)
        cache.valid[:, rows] = valid
        cache.block[:, rows] = block
        cache.pos[:, rows] = pos
        n = cache.used_rows  # slots not in use hold no unit: their (masked) rows are not read
        mask = block_mask(block, cache.block[:, :n], valid, cache.valid[:, :n], cache.k.dtype)
        run_layers(self.layers, units.reshape(B, k * U, -1), None, None, cache.rope(pos), None,
                   mask, cache=cache, pre_rows=rows, num_keys=n)

    @torch.inference_mode()
    def denoise(self, cache: KVCache, noise: torch.Tensor, num_steps: int | None = None) -> torch.Tensor:
        """Euler-integrate actions (B, H, A) from noise, attending to the cached units (not modified).

        Keys are the cache rows in use followed by the action tokens (written at ``suffix_rows``);
        the mask is built once here for all steps and layers, and so is every step's time
        conditioning (``step_modulations``: it depends on t only, not on x_t).
        """
        c = self.config
        H = c.action_horizon
        n = cache.used_rows
        # the actions see every valid cached row and each other: no mask unless a row is invalid
        valid = cache.valid[:, :n]
        mask = None if bool(valid.all()) else additive_mask(action_mask(cache.block[:, :n], valid, H), cache.k.dtype)
        suf_pos = cache.valid.sum(-1, keepdim=True) + torch.arange(H, device=noise.device)
        rope_suf = cache.rope(suf_pos)
        num_steps = num_steps or c.num_denoise_steps
        mods = self.step_modulations(euler_times(num_steps), noise.shape[0], noise.device)
        dtype = self.action_in_proj.weight.dtype

        def velocity(x: torch.Tensor, t: torch.Tensor, step: int) -> torch.Tensor:
            suf = self.action_in_proj(x.to(dtype))
            out = run_layers(self.layers, None, suf, mods[step], None, rope_suf, mask, cache=cache, num_keys=n + H)
            return self._velocity(mods[step], out).float()

        return euler(velocity, noise.float(), num_steps)

    @torch.no_grad()
    def sample_actions(self, images, image_valid, tokens, token_valid, unit_valid, noise: torch.Tensor | None = None,
                       num_steps: int | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """Actions (B, H, A) for a whole window of T units encoded at once (no streaming state)."""
        c = self.config
        B, T = unit_valid.shape
        units, tok_valid = self.embed_units(images, image_valid & unit_valid[..., None], tokens, token_valid)
        valid = tok_valid & unit_valid[..., None]
        cache = self.new_cache(B, T, unit_len=units.shape[2])
        pos = position_ids(valid.reshape(B, -1))
        self.encode_units(cache, 0, units, valid, 0, pos)
        if noise is None:
            noise = torch.randn(B, c.action_horizon, c.action_dim, generator=generator, device=units.device)
        return self.denoise(cache, noise, num_steps)


def _on_meta(module: nn.Module) -> bool:
    return any(p.is_meta for p in module.parameters())


def _init(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.Embedding):
        nn.init.normal_(m.weight, std=0.02)
    elif isinstance(m, AdaRMSNorm):
        nn.init.zeros_(m.dense.weight)
        nn.init.zeros_(m.dense.bias)
