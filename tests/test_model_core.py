"""Model pieces: parameter counts, joint pass == cached pass, tokenizer, prompt, normalization."""
import numpy as np
import pytest
import torch

from model_testlib import micro_config, random_model
from streampi.model import StreamPI, preset
from streampi.model.batch import random_batch, validate_batch
from streampi.model.gemma import apply_rope, rope_tables
from streampi.model.image import preprocess_image, resize_with_pad
from streampi.model.normalize import compute_stats, normalize, unnormalize
from streampi.model.prompt import PromptBuilder, discretize_state
from streampi.model.tokenizer import ByteTokenizer

torch.set_num_threads(1)

PI05_PARAMS = 3_353_433_872  # SigLIP 412.4M + projector 2.4M + Gemma 2B 2508.5M + expert 311.4M + adaRMS 116.5M + action/time 2.2M


def _count(model):
    return sum(p.numel() for p in model.parameters())


def test_pi05_instantiates_on_meta_with_the_published_parameter_count(capsys):
    with torch.device("meta"):
        model = StreamPI(preset("pi05"))
    n = _count(model)
    vision = _count(model.vision)
    backbone = sum(_count(layer.backbone) for layer in model.layers) + _count(model.backbone_norm) + _count(model.embed)
    with capsys.disabled():
        print(f"\npi05 parameters: {n:,} (vision {vision:,}, backbone {backbone:,})")
    assert vision == 412_442_352  # SigLIP So400m/14 without its pooling head
    assert backbone == 526_647_296 + 1_981_884_416  # Gemma 2B: embedding + 18 layers + final norm
    assert n == PI05_PARAMS


def test_tiny_preset_is_a_few_million_parameters():
    n = _count(StreamPI(preset("tiny")))
    assert 2_000_000 <= n <= 5_000_000, n


def test_parameter_count_does_not_depend_on_frames():
    cfg = micro_config()
    model = random_model(cfg)
    n, keys = _count(model), list(model.state_dict())
    for T in (1, 3, 5, 10):
        b = random_batch(cfg, 1, T, torch.Generator().manual_seed(T))
        assert torch.isfinite(model.loss(b))
        assert _count(model) == n and list(model.state_dict()) == keys


def test_joint_training_pass_equals_cached_inference_pass():
    # At t = 1 the noisy input is the noise itself, so one Euler step of length 1 gives
    # x0 = noise - v: the cached path's velocity, comparable with the joint pass's loss.
    cfg = preset("tiny")
    model = random_model(cfg, std=0.05)
    b = random_batch(cfg, 2, 3, torch.Generator().manual_seed(1))
    b["unit_valid"] = torch.tensor([[True, True, True], [False, True, True]])
    b["noise"] = torch.randn(2, cfg.action_horizon, cfg.action_dim)
    b["time"] = torch.ones(2)
    with torch.no_grad():
        joint = model.loss(b)
        x0 = model.sample_actions(b["images"], b["image_valid"], b["tokens"], b["token_valid"], b["unit_valid"], noise=b["noise"], num_steps=1)
    cached = ((b["noise"] - x0) - (b["noise"] - b["actions"])).pow(2).mean()
    assert abs(joint.item() - cached.item()) < 1e-5


def test_intra_unit_causal_ablation_changes_the_output():
    cfg = micro_config()
    b = random_batch(cfg, 1, 2, torch.Generator().manual_seed(0))
    b["time"], b["noise"] = torch.full((1,), 0.5), torch.randn(1, cfg.action_horizon, cfg.action_dim)
    bi = random_model(cfg).loss(b)
    ca = random_model(micro_config(intra_unit="causal")).loss(b)
    assert not torch.allclose(bi, ca)


def test_masked_earliest_units_do_not_influence_actions():
    cfg = micro_config()
    model = random_model(cfg)
    b = random_batch(cfg, 1, 3, torch.Generator().manual_seed(0))
    b["unit_valid"] = torch.tensor([[False, True, True]])
    noise = torch.randn(1, cfg.action_horizon, cfg.action_dim)
    args = lambda bb: (bb["images"], bb["image_valid"], bb["tokens"], bb["token_valid"], bb["unit_valid"])
    a = model.sample_actions(*args(b), noise=noise)
    b2 = dict(b, images=b["images"].clone(), tokens=b["tokens"].clone())
    b2["images"][:, 0] = torch.rand_like(b2["images"][:, 0])
    b2["tokens"][:, 0] = 7
    assert torch.allclose(a, model.sample_actions(*args(b2), noise=noise), atol=1e-6)
    # and a 2-unit window without the masked unit is the same computation
    short = {k: v[:, 1:] if k in ("images", "image_valid", "tokens", "token_valid", "unit_valid") else v for k, v in b.items()}
    assert torch.allclose(a, model.sample_actions(*args(short), noise=noise), atol=1e-5)


def test_rope_rotation_is_relative():
    x = torch.randn(1, 4, 1, 16)
    y = torch.randn(1, 4, 1, 16)
    p = torch.tensor([[0, 3, 7, 9]])
    s0 = (apply_rope(x, *rope_tables(p, 16, 1e4)) * apply_rope(y, *rope_tables(p, 16, 1e4))[:, :1]).sum(-1)
    s1 = (apply_rope(x, *rope_tables(p + 1000, 16, 1e4)) * apply_rope(y, *rope_tables(p + 1000, 16, 1e4))[:, :1]).sum(-1)
    assert torch.allclose(s0, s1, atol=1e-4)


def test_vision_features_in_place_of_images_give_the_same_loss():
    cfg = micro_config()
    model = StreamPI(cfg)
    b = random_batch(cfg, 2, 3, torch.Generator().manual_seed(0))
    b["unit_valid"][0, 0] = False  # a masked unit's features are not read, as its images are not
    b["noise"], b["time"] = torch.randn(2, cfg.action_horizon, cfg.action_dim), torch.rand(2)
    with torch.no_grad():
        features = model.vision(b["images"].flatten(0, 2)).unflatten(0, b["images"].shape[:3])  # (B, T, V, P, Dv)
    from_features = {k: v for k, v in b.items() if k != "images"} | {"vision_features": features}
    torch.testing.assert_close(model.loss(from_features), model.loss(b), rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="exactly one of images and vision_features"):
        model.loss(dict(b, vision_features=features))
    with pytest.raises(ValueError, match="vision_features"):
        model.loss(dict(from_features, vision_features=features[..., :-1]))


def test_batch_contract_rejects_bad_batches():
    cfg = micro_config()
    b = random_batch(cfg, 2, 2)
    assert validate_batch(b, cfg) == (2, 2)
    with pytest.raises(ValueError, match="missing keys"):
        validate_batch({k: v for k, v in b.items() if k != "tokens"}, cfg)
    with pytest.raises(ValueError, match="actions"):
        validate_batch(dict(b, actions=b["actions"][:, :-1]), cfg)
    bad = dict(b, unit_valid=torch.tensor([[True, False], [True, True]]))
    with pytest.raises(ValueError, match="last unit"):
        validate_batch(bad, cfg)


def test_byte_tokenizer_prompt_round_trips_the_pi05_text():
    tok = ByteTokenizer()
    ids = tok.encode_prompt("pick up the cup", [0, 128, 255])
    assert ids[0] == tok.bos_id
    assert tok.decode(ids) == "Task: pick up the cup, State: 0 128 255;\nAction: "
    with pytest.raises(ValueError):
        tok.encode_prompt("x", [256])


def test_compact_byte_tokenizer_is_the_same_text_in_22_fewer_tokens_with_the_same_state_symbols():
    from streampi.model.prompt import state_token_mask
    from streampi.model.tokenizer import CompactByteTokenizer

    tok, full = CompactByteTokenizer(), ByteTokenizer()
    bins = list(range(0, 256, 19))  # 14 bins
    ids, ref = tok.encode_prompt("find the ball", bins), full.encode_prompt("find the ball", bins)
    assert tok.decode(ids) == full.decode(ref) == f"Task: find the ball, State: {' '.join(map(str, bins))};\nAction: "
    assert len(ref) - len(ids) == 22 and max(ids) < tok.vocab_size == 518
    assert state_token_mask(np.array(ids), tok).sum() == len(bins)  # hiding the state finds exactly its symbols
    cfg = preset("tiny", tokenizer="bytes_compact", vocab_size=518, max_prompt_len=32)
    tokens, valid = PromptBuilder(cfg)("find the ball", np.zeros(14))
    assert valid.sum() == 31 and tokens[0] == tok.bos_id
    with pytest.raises(ValueError, match="vocab"):  # the model needs the three extra symbols
        PromptBuilder(preset("tiny", tokenizer="bytes_compact"))


def test_prompts_for_a_whole_episode_at_once_equal_the_prompts_one_by_one():
    """PromptBuilder.many (what BatchBuilder tokenizes a dataset with) gives each row exactly what one call gives,
    for both byte tokenizers, states out of [-1, 1] and shorter than state_dim included; its errors are the same."""
    rng = np.random.default_rng(0)
    states = rng.uniform(-1.3, 1.3, (40, 14))
    states[0, :3] = [-1.0, 0.999, 1.0]
    for cfg in (preset("tiny"), preset("tiny", tokenizer="bytes_compact", vocab_size=518, max_prompt_len=32)):
        prompts = PromptBuilder(cfg)
        tokens, valid = prompts.many("Find the Ball", states)
        for i, s in enumerate(states):
            t, v = prompts("Find the Ball", s)
            assert np.array_equal(tokens[i], t) and np.array_equal(valid[i], v)
        with pytest.raises(ValueError, match="max_prompt_len"):
            prompts.many("x" * 200, states)
        with pytest.raises(ValueError, match="NaN"):
            prompts.many("x", np.full((2, 14), np.nan))


def test_state_discretization_and_prompt_builder():
    bins = discretize_state(np.array([-1.0, -0.999, 0.0, 0.999, 1.0, 5.0]), dim=8)
    assert bins.tolist() == [0, 0, 128, 255, 255, 255, 128, 128]
    cfg = preset("tiny")
    tokens, valid = PromptBuilder(cfg)("Find the Ball", np.zeros(14))
    assert tokens.shape == (cfg.max_prompt_len,) and valid.sum() < cfg.max_prompt_len
    assert not tokens[~valid].any()
    with pytest.raises(ValueError, match="max_prompt_len"):
        PromptBuilder(cfg)("x" * 200, np.zeros(14))
    with pytest.raises(ValueError, match="NaN"):
        PromptBuilder(cfg)("x", np.full(14, np.nan))


def test_quantile_normalization_round_trip():
    x = np.random.default_rng(0).normal(size=(1000, 14)).astype(np.float32) * 3 + 1
    stats = compute_stats(x)
    y = normalize(x, stats)
    assert np.quantile(y, 0.01, axis=0) == pytest.approx(-1, abs=1e-3)
    assert np.quantile(y, 0.99, axis=0) == pytest.approx(1, abs=1e-3)
    np.testing.assert_allclose(unnormalize(y, stats), x, atol=1e-4)


def test_resize_with_pad_keeps_aspect_and_scales_to_unit_range():
    img = np.full((48, 96, 3), 255, np.uint8)
    out = resize_with_pad(img, 96)
    assert out.shape == (96, 96, 3)
    assert out[:24].max() == 0 and out[24:72].min() == 255 and out[72:].max() == 0
    x = preprocess_image(img, 96)
    assert x.shape == (3, 96, 96) and x.min() == -1.0 and x.max() == 1.0
    with pytest.raises(ValueError):
        resize_with_pad(np.zeros((4, 4), np.uint8), 8)


def test_sentencepiece_path_fails_clearly_without_its_model_file():
    from streampi.model.tokenizer import make_tokenizer

    with pytest.raises(ValueError, match="model_path"):
        make_tokenizer("sentencepiece")
    with pytest.raises((ImportError, OSError)):
        make_tokenizer("sentencepiece", "/nonexistent/tokenizer.model")


def test_preset_overrides_and_config_round_trip():
    from streampi.model.config import ModelConfig

    cfg = preset("tiny", vision__pool=1, action_horizon=16)
    assert cfg.vision.pool == 1 and cfg.action_horizon == 16 and cfg.vision.tokens_per_view == 36
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")
    with pytest.raises(ValueError, match="unknown model config keys"):
        ModelConfig.from_dict({**cfg.to_dict(), "frames": 5})
    with pytest.raises(ValueError, match="head_dim"):
        preset("tiny", expert__head_dim=32)
