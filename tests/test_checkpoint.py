"""Checkpoints: bit-exact round trip, loud errors, T-independence, the LeRobot pi05 importer."""
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from model_testlib import ObsStream, micro_config, random_model
from streampi import checkpoint
from streampi.checkpoint import CheckpointError
from streampi.importers.lerobot_pi05 import convert, load_lerobot_pi05
from streampi.model import StreamPI
from streampi.model.normalize import compute_stats
from streampi.policy import StreamPolicy

torch.set_num_threads(1)


def _stats():
    rng = np.random.default_rng(0)
    return {"state": compute_stats(rng.normal(size=(100, 14))), "actions": compute_stats(rng.normal(size=(100, 14)))}


def test_round_trip_is_bit_exact(tmp_path):
    model = random_model(micro_config())
    stats = _stats()
    checkpoint.save(tmp_path / "ck", model, stats, extra={"trained_frames": 1})
    loaded, loaded_stats = checkpoint.load(tmp_path / "ck")
    assert loaded.config == model.config
    assert loaded_stats == stats
    a, b = model.state_dict(), loaded.state_dict()
    assert list(a) == list(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k


def test_a_single_frame_checkpoint_runs_with_five_frames(tmp_path):
    cfg = micro_config()
    model = random_model(cfg)
    n = sum(p.numel() for p in model.parameters())
    checkpoint.save(tmp_path / "ck", model, _stats(), extra={"trained_frames": 1})
    policy = StreamPolicy.from_checkpoint(tmp_path / "ck", frames=5)
    assert sum(p.numel() for p in policy.model.parameters()) == n
    obs = ObsStream(cfg.vision.image_size)
    for _ in range(6):
        chunk = policy.step(obs())
        assert np.isfinite(chunk.actions).all()
    assert len(policy.cache_status()["entries"]) == 1  # tumbling: flushed after 5 units


def test_missing_unexpected_and_misshapen_tensors_are_listed(tmp_path):
    model = random_model(micro_config())
    d = checkpoint.save(tmp_path / "ck", model, _stats())
    tensors = load_file(str(d / "model.safetensors"))
    tensors.pop("action_in_proj.weight")
    tensors["extra.weight"] = torch.zeros(1)
    tensors["action_out_proj.bias"] = torch.zeros(3)
    save_file(tensors, str(d / "model.safetensors"))
    with pytest.raises(CheckpointError) as e:
        checkpoint.load(d)
    msg = str(e.value)
    assert "missing 1 keys: action_in_proj.weight" in msg
    assert "unexpected 1 keys: extra.weight" in msg
    assert "action_out_proj.bias: checkpoint (3,)" in msg


def test_a_checkpoint_of_another_config_is_refused(tmp_path):
    d = checkpoint.save(tmp_path / "ck", random_model(micro_config()), _stats())
    cfg = json.loads((d / "config.json").read_text())
    cfg["model"]["backbone"]["width"] = 48
    (d / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="shape mismatches"):
        checkpoint.load(d)


@pytest.mark.parametrize("damage", ["no_config", "bad_json", "wrong_format", "unknown_key", "no_stats", "bad_stats", "garbage_weights", "no_weights"])
def test_malformed_checkpoints_raise_clear_errors(tmp_path, damage):
    d = checkpoint.save(tmp_path / "ck", random_model(micro_config()), _stats())
    if damage == "no_config":
        (d / "config.json").unlink()
    elif damage == "bad_json":
        (d / "config.json").write_text("{not json")
    elif damage == "wrong_format":
        (d / "config.json").write_text(json.dumps({"format": "other", "model": {}}))
    elif damage == "unknown_key":
        cfg = json.loads((d / "config.json").read_text())
        cfg["model"]["frames"] = 5
        (d / "config.json").write_text(json.dumps(cfg))
    elif damage == "no_stats":
        (d / "norm_stats.json").unlink()
    elif damage == "bad_stats":
        (d / "norm_stats.json").write_text(json.dumps({"state": {"q01": [0.0], "q99": [1.0]}}))
    elif damage == "garbage_weights":
        (d / "model.safetensors").write_bytes(b"\x00" * 64)
    elif damage == "no_weights":
        (d / "model.safetensors").unlink()
    with pytest.raises(CheckpointError):
        checkpoint.load(d)


def _lerobot_layout(cfg, rng):
    """A synthetic LeRobot pi05 state dict for cfg, names written out from LeRobot's layout."""
    v, b, e = cfg.vision, cfg.backbone, cfg.expert
    t = lambda *shape: torch.from_numpy(rng.standard_normal(shape).astype(np.float32))
    pg = "model.paligemma_with_expert.paligemma.model."
    vm = pg + "vision_tower.vision_model."
    sd = {
        vm + "embeddings.patch_embedding.weight": t(v.width, 3, v.patch_size, v.patch_size),
        vm + "embeddings.patch_embedding.bias": t(v.width),
        vm + "embeddings.position_embedding.weight": t(v.grid ** 2, v.width),
        vm + "post_layernorm.weight": t(v.width),
        vm + "post_layernorm.bias": t(v.width),
        pg + "multi_modal_projector.linear.weight": t(b.width, v.width),
        pg + "multi_modal_projector.linear.bias": t(b.width),
        pg + "language_model.embed_tokens.weight": t(cfg.vocab_size, b.width),
        pg + "language_model.norm.weight": t(b.width),
        "model.paligemma_with_expert.paligemma.lm_head.weight": t(cfg.vocab_size, b.width),
        "model.paligemma_with_expert.gemma_expert.lm_head.weight": t(cfg.vocab_size, e.width),
        "model.paligemma_with_expert.gemma_expert.model.norm.dense.weight": t(3 * e.width, e.width),
        "model.paligemma_with_expert.gemma_expert.model.norm.dense.bias": t(3 * e.width),
        "model.action_in_proj.weight": t(e.width, cfg.action_dim),
        "model.action_in_proj.bias": t(e.width),
        "model.action_out_proj.weight": t(cfg.action_dim, e.width),
        "model.action_out_proj.bias": t(cfg.action_dim),
        "model.time_mlp_in.weight": t(e.width, e.width),
        "model.time_mlp_in.bias": t(e.width),
        "model.time_mlp_out.weight": t(e.width, e.width),
        "model.time_mlp_out.bias": t(e.width),
    }
    for i in range(v.depth):
        p = vm + f"encoder.layers.{i}."
        for n in ("layer_norm1", "layer_norm2"):
            sd[p + n + ".weight"], sd[p + n + ".bias"] = t(v.width), t(v.width)
        for n in ("q_proj", "k_proj", "v_proj", "out_proj"):
            sd[p + f"self_attn.{n}.weight"], sd[p + f"self_attn.{n}.bias"] = t(v.width, v.width), t(v.width)
        sd[p + "mlp.fc1.weight"], sd[p + "mlp.fc1.bias"] = t(v.mlp_dim, v.width), t(v.mlp_dim)
        sd[p + "mlp.fc2.weight"], sd[p + "mlp.fc2.bias"] = t(v.width, v.mlp_dim), t(v.width)
    for prefix, c, ada in ((pg + "language_model.", b, False), ("model.paligemma_with_expert.gemma_expert.model.", e, True)):
        for i in range(c.depth):
            p = prefix + f"layers.{i}."
            sd[p + "self_attn.q_proj.weight"] = t(c.heads * c.head_dim, c.width)
            sd[p + "self_attn.k_proj.weight"] = t(c.kv_heads * c.head_dim, c.width)
            sd[p + "self_attn.v_proj.weight"] = t(c.kv_heads * c.head_dim, c.width)
            sd[p + "self_attn.o_proj.weight"] = t(c.width, c.heads * c.head_dim)
            sd[p + "mlp.gate_proj.weight"] = t(c.mlp_dim, c.width)
            sd[p + "mlp.up_proj.weight"] = t(c.mlp_dim, c.width)
            sd[p + "mlp.down_proj.weight"] = t(c.width, c.mlp_dim)
            for n in ("input_layernorm", "post_attention_layernorm"):
                if ada:
                    sd[p + n + ".dense.weight"], sd[p + n + ".dense.bias"] = t(3 * c.width, c.width), t(3 * c.width)
                else:
                    sd[p + n + ".weight"] = t(c.width)
    return sd


def test_lerobot_pi05_layout_imports_onto_a_shrunken_config(tmp_path):
    cfg = micro_config(state_dim=32, action_dim=32, max_prompt_len=80)
    sd = _lerobot_layout(cfg, np.random.default_rng(0))
    save_file(sd, str(tmp_path / "model.safetensors"))
    model = load_lerobot_pi05(tmp_path / "model.safetensors", cfg)
    ours = model.state_dict()
    pg = "model.paligemma_with_expert.paligemma.model."
    assert torch.equal(ours["vision.blocks.0.o.weight"], sd[pg + "vision_tower.vision_model.encoder.layers.0.self_attn.out_proj.weight"])
    assert torch.equal(ours["layers.1.backbone.mlp.gate.weight"], sd[pg + "language_model.layers.1.mlp.gate_proj.weight"])
    assert torch.equal(ours["layers.0.expert.mlp_norm.dense.bias"],
                       sd["model.paligemma_with_expert.gemma_expert.model.layers.0.post_attention_layernorm.dense.bias"])
    assert torch.equal(ours["embed.weight"], sd[pg + "language_model.embed_tokens.weight"])
    assert torch.equal(ours["time_mlp_out.bias"], sd["model.time_mlp_out.bias"])
    # every tensor of ours came from exactly one LeRobot tensor (the two lm_heads are ignored)
    assert len(ours) == len(sd) - 2
    policy = StreamPolicy(model, frames=2)
    assert np.isfinite(policy.step(ObsStream(cfg.vision.image_size)()).actions).all()


def test_lerobot_import_lists_missing_and_unexpected_keys():
    cfg = micro_config()
    sd = _lerobot_layout(cfg, np.random.default_rng(0))
    sd.pop("model.time_mlp_in.bias")
    sd["model.some_new_head.weight"] = torch.zeros(1)
    with pytest.raises(CheckpointError, match=r"1 missing: \['time_mlp_in.bias.*1 unexpected: \['some_new_head.weight'\]"):
        convert(sd, cfg)
    with torch.device("meta"):
        assert len(StreamPI(cfg).state_dict()) == len(_lerobot_layout(cfg, np.random.default_rng(0))) - 2
