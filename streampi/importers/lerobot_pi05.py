"""Import a LeRobot ``pi05`` checkpoint (PyTorch port of openpi's pi0.5) into StreamPI.

LeRobot layout (keys may carry a leading ``model.``; the older transformers layout with
``paligemma.language_model.model.`` / ``paligemma.vision_tower.`` is accepted too):

    paligemma_with_expert.paligemma.model.vision_tower.vision_model.embeddings.patch_embedding.*
    paligemma_with_expert.paligemma.model.vision_tower.vision_model.encoder.layers.{i}.{layer_norm1,self_attn.{q,k,v,out}_proj,layer_norm2,mlp.fc1,mlp.fc2}.*
    paligemma_with_expert.paligemma.model.multi_modal_projector.linear.*
    paligemma_with_expert.paligemma.model.language_model.{embed_tokens,layers.{i}.*,norm}.*
    paligemma_with_expert.gemma_expert.model.layers.{i}.{input_layernorm.dense,self_attn.*,post_attention_layernorm.dense,mlp.*}.*
    paligemma_with_expert.gemma_expert.model.norm.dense.*
    action_in_proj.*, action_out_proj.*, time_mlp_in.*, time_mlp_out.*

Ignored on purpose: both ``lm_head.weight`` (the backbone's is tied to ``embed_tokens``; the
expert's is never used by flow matching) and the expert's ``embed_tokens`` if present. Anything
else that does not map, and anything of ours left unfilled, is an error listing the keys.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..checkpoint import CheckpointError, check_state_dict
from ..model import ModelConfig, StreamPI

_PG_NEW = "paligemma_with_expert.paligemma.model."
_PG_OLD = "paligemma_with_expert.paligemma."
_EX = "paligemma_with_expert.gemma_expert.model."
IGNORED = (
    "paligemma_with_expert.paligemma.lm_head.weight",
    "paligemma_with_expert.gemma_expert.lm_head.weight",
    _EX + "embed_tokens.weight",
)

_VIT = {"norm1": "layer_norm1", "q": "self_attn.q_proj", "k": "self_attn.k_proj", "v": "self_attn.v_proj",
        "o": "self_attn.out_proj", "norm2": "layer_norm2", "fc1": "mlp.fc1", "fc2": "mlp.fc2"}
_GEMMA = {"q": "self_attn.q_proj", "k": "self_attn.k_proj", "v": "self_attn.v_proj", "o": "self_attn.o_proj",
          "mlp.gate": "mlp.gate_proj", "mlp.up": "mlp.up_proj", "mlp.down": "mlp.down_proj",
          "attn_norm": "input_layernorm", "mlp_norm": "post_attention_layernorm"}


def _sources(ours: str) -> list[str]:
    """Candidate LeRobot names for one of our keys (new transformers layout first)."""
    parts = ours.split(".")
    vis = [_PG_NEW + "vision_tower.vision_model.", _PG_OLD + "vision_tower.vision_model."]
    lm = [_PG_NEW + "language_model.", _PG_OLD + "language_model.model."]
    proj = [_PG_NEW + "multi_modal_projector.linear.", _PG_OLD + "multi_modal_projector.linear."]
    leaf = parts[-1]
    if parts[0] == "vision":
        if parts[1] == "patch_embed":
            return [p + "embeddings.patch_embedding." + leaf for p in vis]
        if parts[1] == "pos_embed":
            return [p + "embeddings.position_embedding.weight" for p in vis]
        if parts[1] == "norm":
            return [p + "post_layernorm." + leaf for p in vis]
        if parts[1] == "blocks":
            i, name = parts[2], _VIT[parts[3]]
            return [p + f"encoder.layers.{i}.{name}.{leaf}" for p in vis]
    if parts[0] == "vision_proj":
        return [p + leaf for p in proj]
    if parts[0] == "embed":
        return [p + "embed_tokens.weight" for p in lm]
    if parts[0] == "backbone_norm":
        return [p + "norm.weight" for p in lm]
    if parts[0] == "expert_norm":
        return [_EX + "norm.dense." + leaf]
    if parts[0] == "layers":
        i, stack = parts[1], parts[2]
        inner = ".".join(parts[3:-1])
        if inner.endswith(".dense"):  # adaRMSNorm of the expert
            name = _GEMMA[inner[: -len(".dense")]] + ".dense"
        else:
            name = _GEMMA[inner]
        prefixes = lm if stack == "backbone" else [_EX]
        return [p + f"layers.{i}.{name}.{leaf}" for p in prefixes]
    return [ours]  # action_in_proj, action_out_proj, time_mlp_in, time_mlp_out keep their names


def convert(state: dict[str, torch.Tensor], config: ModelConfig) -> dict[str, torch.Tensor]:
    """LeRobot pi05 tensors -> our state dict. Raises CheckpointError on any unmapped/missing key."""
    state = {k[len("model."):] if k.startswith("model.") else k: v for k, v in state.items()}
    with torch.device("meta"):
        ours = StreamPI(config).state_dict()
    out: dict[str, torch.Tensor] = {}
    used: set[str] = set()
    missing: list[str] = []
    for key in ours:
        src = next((s for s in _sources(key) if s in state), None)
        if src is None:
            missing.append(f"{key} (looked for {_sources(key)[0]})")
            continue
        out[key] = state[src]
        used.add(src)
    unexpected = sorted(set(state) - used - set(IGNORED))
    if missing or unexpected:
        raise CheckpointError(
            f"LeRobot pi05 import: {len(missing)} missing: {missing[:10]}; {len(unexpected)} unexpected: {unexpected[:10]}"
        )
    return out


def load_lerobot_pi05(path: str | Path, config: ModelConfig, device: str | torch.device = "cpu") -> StreamPI:
    """StreamPI with weights from a LeRobot pi05 ``model.safetensors`` (strict)."""
    from safetensors.torch import load_file

    tensors = convert(load_file(str(path)), config)
    with torch.device("meta"):
        model = StreamPI(config)
    check_state_dict(model, tensors, str(path))
    model.load_state_dict(tensors, strict=True, assign=True)
    return model.to(device).eval()
