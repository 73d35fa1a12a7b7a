"""Two options that make a small model read small objects: the vision tower's keypoint code
(``vision__keypoints``) and hiding the state (``train --state-dropout``, ``StreamPolicy(hide_state=)``)."""
import dataclasses

import numpy as np
import pytest
import torch

from model_testlib import ObsStream, micro_config, random_model
from streampi.model.config import VisionConfig
from streampi.model.prompt import PromptBuilder, state_token_mask
from streampi.model.tokenizer import ByteTokenizer
from streampi.model.vision import VisionTower
from streampi.policy import StreamPolicy

torch.set_num_threads(1)


def keypoint_micro():
    cfg = micro_config()
    return dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, image_size=64, patch_size=8, pool=4, keypoints=True))


def test_keypoints_are_where_each_channel_fires():
    tower = VisionTower(VisionConfig(image_size=64, patch_size=8, width=8, depth=1, mlp_dim=16, heads=2, pool=4, keypoints=True))
    g = tower.cfg.grid  # 8 x 8 patches
    x = torch.zeros(1, g * g, 8)
    x[0, 2 * g + 6, 0] = 50.0  # channel 0 fires at row 2, column 6 only
    kp = tower.keypoints(x)  # (1, 8, 2)
    col, row = np.linspace(-1, 1, g)[6], np.linspace(-1, 1, g)[2]
    assert torch.allclose(kp[0, 0], torch.tensor([col, row], dtype=torch.float32), atol=1e-4)
    assert torch.allclose(kp[0, 1], torch.zeros(2), atol=1e-6)  # a flat channel: the grid's centre


def test_keypoint_code_moves_a_pooled_token_when_a_small_object_moves_inside_its_block():
    """Without keypoints a 4x4-pooled token is blind to where an object sits inside its block (the patch
    embedding is the same at each place, the position embedding starts small); with them it is not."""
    torch.manual_seed(0)
    plain = VisionTower(VisionConfig(image_size=64, patch_size=8, width=16, depth=1, mlp_dim=32, heads=2, pool=4))
    with_kp = VisionTower(dataclasses.replace(plain.cfg, keypoints=True))
    with_kp.load_state_dict(plain.state_dict(), strict=False)
    with torch.no_grad():
        plain.pos_embed.zero_()
        with_kp.pos_embed.zero_()
        torch.nn.init.normal_(with_kp.keypoint_proj.weight, std=1.0)
    a = -torch.ones(1, 3, 64, 64)
    b = a.clone()
    a[..., 0:8, 0:8] = 1.0  # one bright patch, top-left corner of the top-left block ...
    b[..., 24:32, 24:32] = 1.0  # ... or its bottom-right corner
    with torch.no_grad():
        assert torch.allclose(plain(a), plain(b), atol=1e-5)
        assert (with_kp(a) - with_kp(b)).abs().max() > 0.1


def test_keypoint_model_streams_like_it_recomputes_and_counts_its_parameters():
    cfg = keypoint_micro()
    model = random_model(cfg)
    base = random_model(dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, keypoints=False)))
    D = cfg.vision.width
    assert sum(p.numel() for p in model.parameters()) - sum(p.numel() for p in base.parameters()) == 2 * D * D + D
    stream = StreamPolicy(model, frames=3, cache="tumbling", mode="stream")
    recompute = StreamPolicy(model, frames=3, cache="tumbling", mode="recompute")
    obs = ObsStream(cfg.vision.image_size, seed=1)
    for _ in range(4):
        o, n = obs(), obs.noise(cfg)
        assert np.abs(stream.step(o, n).actions - recompute.step(o, n).actions).max() < 1e-4


def test_state_token_mask_marks_exactly_the_state_bins():
    cfg = micro_config()
    tokens, valid = PromptBuilder(cfg)("stop the ball", np.linspace(-1, 1, 14))
    mask = state_token_mask(tokens, ByteTokenizer())
    assert mask.sum() == cfg.state_dim and not (mask & ~valid).any()
    assert ByteTokenizer().decode(tokens[valid & ~mask]) == "Task: stop the ball, State: ;\nAction: "
    with pytest.raises(ValueError, match="byte tokenizer"):
        state_token_mask(tokens, object())


def test_hidden_state_changes_nothing_the_state_could_say():
    """With the state hidden the chunk no longer depends on the state; shown, it does."""
    cfg = micro_config()
    model = random_model(cfg)
    shown = StreamPolicy(model, frames=1, hide_state=False)
    hidden = StreamPolicy(model, frames=1, hide_state=True)
    o = ObsStream(cfg.vision.image_size, seed=2)()
    other = dataclasses.replace(o, state=-o.state)
    noise = ObsStream(cfg.vision.image_size, seed=3).noise(cfg)
    runs = {}
    for name, policy in (("shown", shown), ("hidden", hidden)):
        chunks = []
        for obs in (o, other):
            policy.reset()
            chunks.append(policy.step(obs, noise).actions)
        runs[name] = np.abs(chunks[0] - chunks[1]).max()
    assert runs["hidden"] < 1e-6 < runs["shown"]


def test_hidden_state_policy_matches_a_training_batch_with_the_state_dropped():
    """The policy hides the same tokens that state_dropout=1 hides in training: same prefix, same chunk."""
    from streampi.model.normalize import identity_stats, normalize
    from streampi.policy import preprocess_image

    cfg = micro_config()
    model = random_model(cfg)
    policy = StreamPolicy(model, frames=1, hide_state=True, pack_prompt=False)
    stream = ObsStream(cfg.vision.image_size, seed=4)
    o, noise = stream(), stream.noise(cfg)
    chunk = policy.step(o, noise).actions
    tokens, valid = PromptBuilder(cfg)(o.instruction, normalize(o.state, identity_stats(14)))
    valid = valid & ~state_token_mask(tokens, ByteTokenizer())
    imgs = np.stack([preprocess_image(o.images[c], cfg.vision.image_size) for c in policy.cameras])
    with torch.no_grad():
        ref = model.sample_actions(torch.from_numpy(imgs)[None, None], torch.ones(1, 1, len(policy.cameras), dtype=torch.bool),
                                   torch.from_numpy(tokens)[None, None], torch.from_numpy(valid)[None, None],
                                   torch.ones(1, 1, dtype=torch.bool), noise=torch.from_numpy(noise)[None])
    assert np.abs(chunk - ref[0, :, :14].numpy()).max() < 1e-4


def test_load_policy_hides_the_state_of_a_checkpoint_trained_without_it(tmp_path):
    from streampi import checkpoint
    from streampi.evaluate import load_policy, trained_without_state
    from streampi.model.normalize import identity_stats

    cfg = keypoint_micro()
    stats = {"state": identity_stats(14), "actions": identity_stats(14)}
    for name, dropout in (("never", 1.0), ("half", 0.5), ("old", None)):
        train = {"tasks": ["stop the ball"]} | ({} if dropout is None else {"state_dropout": dropout})
        checkpoint.save(tmp_path / name, random_model(cfg), stats, extra={"train": train})
    assert [trained_without_state(str(tmp_path / n)) for n in ("never", "half", "old")] == [True, False, False]
    assert load_policy(str(tmp_path / "never")).hide_state and not load_policy(str(tmp_path / "half")).hide_state
    assert load_policy(str(tmp_path / "half"), hide_state=True).hide_state
    model, _ = checkpoint.load(str(tmp_path / "never"))
    assert model.config.vision.keypoints  # the readout option survives the round trip
