"""StreamPolicy: stream == recompute (tumbling), sliding == a naive reference, instruction changes,
bounded positions over 10 000 sliding steps."""
import numpy as np
import pytest
import torch

from model_testlib import ObsStream, micro_config, random_model
from streampi.model.gemma import apply_rope, rope_tables
from streampi.model.masks import position_ids
from streampi.policy import StreamPolicy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def micro():
    cfg = micro_config()
    return cfg, random_model(cfg)


@pytest.mark.parametrize("frames", [1, 2, 3, 4, 5, 6])
def test_stream_equals_recompute_with_tumbling_cache(micro, frames):
    cfg, model = micro
    stream = StreamPolicy(model, frames=frames, cache="tumbling", mode="stream")
    recompute = StreamPolicy(model, frames=frames, cache="tumbling", mode="recompute")
    obs = ObsStream(cfg.vision.image_size, seed=frames)
    for _ in range(2 * frames + 1):  # crosses at least two flushes
        o, n = obs(), obs.noise(cfg)
        a, b = stream.step(o, n), recompute.step(o, n)
        assert np.abs(a.actions - b.actions).max() < 1e-4
        assert [f.seq for f in a.cache_frames] == [f.seq for f in b.cache_frames]
    assert len(a.cache_frames) == (2 * frames + 1 - 1) % frames + 1


def test_stream_equals_recompute_on_the_tiny_preset():
    from streampi.model import preset

    cfg = preset("tiny")
    model = random_model(cfg, std=0.05)
    stream = StreamPolicy(model, frames=3, cache="tumbling", mode="stream")
    recompute = StreamPolicy(model, frames=3, cache="tumbling", mode="recompute")
    obs = ObsStream(96, seed=3)
    for _ in range(4):
        o, n = obs(), obs.noise(cfg)
        assert np.abs(stream.step(o, n).actions - recompute.step(o, n).actions).max() < 1e-4


def _naive_attention(q, k, v, mask):
    """q (1,Nq,H,d), k/v (1,Nk,Hkv,d), mask (Nq,Nk) -> (1,Nq,H*d), written out by hand."""
    rep = q.shape[2] // k.shape[2]
    k, v = k.repeat_interleave(rep, dim=2), v.repeat_interleave(rep, dim=2)
    scores = torch.einsum("bqhd,bkhd->bhqk", q, k) / q.shape[-1] ** 0.5
    mask = mask | ~mask.any(-1, keepdim=True)
    w = scores.masked_fill(~mask, float("-inf")).softmax(-1)
    return torch.einsum("bhqk,bkhd->bqhd", w, v).reshape(1, q.shape[1], -1)


class NaiveSliding:
    """The sliding-cache recurrence with Python lists, per-unit loops and absolute (never
    re-based) positions: kept units' K/V are those computed when they were encoded."""

    def __init__(self, model, frames, num_steps):
        self.model, self.T, self.N = model, frames, num_steps
        self.units = []  # dicts: k (per layer, pre-RoPE), v, valid (U,), pos (U,)
        self.total_valid = 0

    def rope(self, x, pos):
        c = self.model.config
        return apply_rope(x, *rope_tables(pos[None], c.backbone.head_dim, c.rope_max_wavelength))

    @torch.no_grad()
    def step(self, x, noise):
        m, cfg = self.model, self.model.config
        units, valid = m.embed_units(x["images"], x["image_valid"], x["tokens"], x["token_valid"])
        h, valid = units[0], valid[0, 0]  # (1, U, D), (U,)
        if len(self.units) == self.T:
            self.units.pop(0)
        pos = position_ids(valid[None], self.total_valid)[0]
        ks, vs = [], []
        for l, layer in enumerate(m.layers):
            q, k, v, gate = layer.backbone.project(h, None)
            K = torch.cat([self.rope(u["k"][l], u["pos"]) for u in self.units] + [self.rope(k, pos)], dim=1)
            V = torch.cat([u["v"][l] for u in self.units] + [v], dim=1)
            kvalid = torch.cat([u["valid"] for u in self.units] + [valid])
            mask = valid[:, None] & kvalid[None, :]
            out = _naive_attention(self.rope(q, pos), K, V, mask)
            ks.append(k)
            vs.append(v)
            h = layer.backbone.finish(h, out, gate, None)
        self.units.append({"k": ks, "v": vs, "valid": valid, "pos": pos})
        self.total_valid += int(valid.sum())
        H = cfg.action_horizon
        spos = self.total_valid + torch.arange(H)
        kvalid = torch.cat([u["valid"] for u in self.units] + [torch.ones(H, dtype=torch.bool)])
        mask = torch.ones(H, 1, dtype=torch.bool) & kvalid[None, :]
        xa, dt = noise, -1.0 / self.N
        for i in range(self.N):
            t = torch.full((1,), 1.0 + i * dt)
            cond = m.time_condition(t)
            s = m.action_in_proj(xa)
            for l, layer in enumerate(m.layers):
                q, k, v, gate = layer.expert.project(s, cond)
                K = torch.cat([self.rope(u["k"][l], u["pos"]) for u in self.units] + [self.rope(k, spos)], dim=1)
                V = torch.cat([u["v"][l] for u in self.units] + [v], dim=1)
                s = layer.expert.finish(s, _naive_attention(self.rope(q, spos), K, V, mask), gate, cond)
            xa = xa + dt * m.action_out_proj(m.expert_norm(s, cond)[0])
        return xa[0].numpy()


@pytest.mark.parametrize("frames", [2, 3])
def test_sliding_cache_equals_naive_reference_after_evictions(micro, frames):
    cfg, model = micro
    policy = StreamPolicy(model, frames=frames, cache="sliding", mode="stream", num_steps=3)
    ref = NaiveSliding(model, frames, num_steps=3)
    obs = ObsStream(cfg.vision.image_size, seed=10 + frames)
    for i in range(3 * frames + 2):
        o, n = obs(), obs.noise(cfg)
        if i % 4 == 3:  # a missing camera: masked tokens inside the ring
            del o.images["left_wrist"]
        x = policy._preprocess(o)
        a = policy.step(o, n).actions
        b = ref.step(x, torch.from_numpy(n)[None])[:, :14]
        assert np.abs(a - b).max() < 1e-4, i
    status = policy.cache_status()
    assert [e["seq"] for e in status["entries"]] == list(range(3 * frames + 2 - frames, 3 * frames + 2))
    assert status["positions"][0] == 0


def test_sliding_differs_from_recomputing_the_window(micro):
    cfg, model = micro
    stream = StreamPolicy(model, frames=2, cache="sliding", mode="stream")
    window = StreamPolicy(model, frames=2, cache="sliding", mode="recompute")
    obs = ObsStream(cfg.vision.image_size, seed=5)
    diffs = []
    for _ in range(4):
        o, n = obs(), obs.noise(cfg)
        diffs.append(np.abs(stream.step(o, n).actions - window.step(o, n).actions).max())
    assert max(diffs[:2]) < 1e-4  # identical until the first eviction
    assert min(diffs[2:]) > 1e-6  # afterwards kept units carry what they saw of evicted ones


@pytest.mark.slow
def test_ten_thousand_sliding_steps_keep_positions_bounded_and_outputs_finite():
    # The smallest model that still has every piece: the point is the cache bookkeeping.
    from streampi.model.config import GemmaConfig, VisionConfig

    g = GemmaConfig(width=16, depth=1, mlp_dim=32, heads=1, kv_heads=1, head_dim=8)
    cfg = micro_config(max_prompt_len=44, action_horizon=2, backbone=g, expert=g, num_views=1,
                       vision=VisionConfig(image_size=16, patch_size=16, width=16, depth=1, mlp_dim=32, heads=2))
    model = random_model(cfg)
    T = 3
    policy = StreamPolicy(model, frames=T, cache="sliding", mode="stream", num_steps=1)
    stream = ObsStream(16, seed=0, instruction="go")
    o, noise = stream(), stream.noise(cfg)
    bound = T * cfg.unit_len
    for i in range(10_000):
        o.timestamp = i / 30
        chunk = policy.step(o, noise)
        if i == 10:
            settled = chunk.actions
        if i % 500 == 0 or i == 9_999:
            assert np.isfinite(chunk.actions).all()
            lo, hi = policy.cache_status()["positions"]
            assert lo == 0 and hi < bound
        if i > 10 and i % 500 == 0:
            # A constant input settles the recurrence after a few evictions; with growing or
            # drifting positions the chunk would keep changing.
            assert np.abs(chunk.actions - settled).max() < 1e-5, i
    status = policy.cache_status()
    assert status["steps"] == 10_000 and [e["seq"] for e in status["entries"]] == [9_997, 9_998, 9_999]
    assert int(policy._cache.pos.max()) < bound


def test_instruction_change_flushes_by_default(micro):
    cfg, model = micro
    obs = ObsStream(cfg.vision.image_size, seed=1)
    policy = StreamPolicy(model, frames=3, cache="tumbling")
    for _ in range(2):
        policy.step(obs(), obs.noise(cfg))
    o, n = obs("stack the cups"), obs.noise(cfg)
    chunk = policy.step(o, n)
    assert [f.seq for f in chunk.cache_frames] == [2]
    assert policy.cache_status()["positions"][0] == 0
    fresh = StreamPolicy(model, frames=3, cache="tumbling").step(o, n)
    np.testing.assert_allclose(chunk.actions, fresh.actions, atol=1e-5)


def test_instruction_change_keep_holds_old_units_with_their_own_prompts(micro):
    cfg, model = micro
    obs = ObsStream(cfg.vision.image_size, seed=2)
    stream = StreamPolicy(model, frames=3, on_instruction_change="keep")
    recompute = StreamPolicy(model, frames=3, mode="recompute", on_instruction_change="keep")
    for instr in ("find the ball", "find the ball", "stack the cups"):
        o, n = obs(instr), obs.noise(cfg)
        a, b = stream.step(o, n), recompute.step(o, n)
    assert len(a.cache_frames) == 3
    assert np.abs(a.actions - b.actions).max() < 1e-4


def test_set_instruction_overrides_and_bad_input_loses_nothing(micro):
    cfg, model = micro
    obs = ObsStream(cfg.vision.image_size, seed=3)
    policy = StreamPolicy(model, frames=3)
    policy.step(obs(), obs.noise(cfg))
    policy.set_instruction("stack the cups")
    policy.step(obs(), obs.noise(cfg))
    assert policy.cache_status()["instruction"] == "stack the cups"
    assert len(policy.cache_status()["entries"]) == 1  # the override changed the instruction: flushed
    with pytest.raises(ValueError, match="max_prompt_len"):
        policy.set_instruction("a very long instruction " * 10)
    bad = obs()
    bad.state = np.full(14, np.nan, np.float32)
    with pytest.raises(ValueError, match="state"):
        policy.step(bad)
    with pytest.raises(ValueError, match="noise"):
        policy.step(obs(), noise=np.zeros((3, 3), np.float32))
    status = policy.cache_status()
    assert status["instruction"] == "stack the cups" and len(status["entries"]) == 1 and status["steps"] == 2


def test_cache_status_and_chunk_fields(micro):
    cfg, model = micro
    obs = ObsStream(cfg.vision.image_size, seed=4)
    policy = StreamPolicy(model, frames=2, cache="sliding", name="test-policy")
    for _ in range(3):
        o = obs()
        chunk = policy.step(o)
    s = policy.cache_status()
    assert s["policy"] == "test-policy" and s["frames"] == 2 and s["capacity"] == 2
    assert [e["seq"] for e in s["entries"]] == [1, 2]
    assert s["entries"][-1]["timestamp"] == pytest.approx(o.timestamp)
    assert chunk.actions.shape == (cfg.action_horizon, 14) and chunk.actions.dtype == np.float32
    assert chunk.timestamp == o.timestamp
    assert {"encode_s", "denoise_s", "total_s"} <= set(chunk.timings)
    policy.reset()
    assert policy.cache_status()["entries"] == [] and policy.cache_status()["positions"] is None


def test_invalid_arguments_are_refused(micro):
    _, model = micro
    for kw in ({"frames": 0}, {"cache": "lru"}, {"mode": "fast"}, {"on_instruction_change": "ignore"}, {"noise_scale": -0.1},
               {"noise_scale": 1.5}):
        with pytest.raises(ValueError):
            StreamPolicy(model, **kw)


def test_noise_scale_zero_is_the_chunk_from_zero_noise_and_one_is_the_default(micro):
    cfg, model = micro
    obs = ObsStream(cfg.vision.image_size, seed=8)
    frames = [obs() for _ in range(3)]
    zero = StreamPolicy(model, frames=2, cache="sliding", noise_scale=0.0, seed=1)
    explicit = StreamPolicy(model, frames=2, cache="sliding", seed=2)
    default, one = StreamPolicy(model, frames=2, cache="sliding", seed=3), StreamPolicy(model, frames=2, cache="sliding", noise_scale=1.0, seed=3)
    half = StreamPolicy(model, frames=2, cache="sliding", noise_scale=0.5, seed=3)
    for o in frames:
        a = zero.step(o).actions
        assert np.abs(a - explicit.step(o, np.zeros((cfg.action_horizon, cfg.action_dim), np.float32)).actions).max() < 1e-5
        d, h = default.step(o).actions, half.step(o).actions
        assert np.array_equal(d, one.step(o).actions)
        assert np.abs(d - a).max() > 1e-3 and 0 < np.abs(h - a).max() < np.abs(d - a).max()  # a smaller start, closer to the centre


def test_fixed_noise_reuses_one_draw_per_episode_and_reset_seed_repeats_an_episode(micro):
    cfg, model = micro
    obs = ObsStream(cfg.vision.image_size, seed=9)
    frames = [obs() for _ in range(3)]
    fixed = StreamPolicy(model, frames=2, cache="sliding", fixed_noise=True)
    reference = StreamPolicy(model, frames=2, cache="sliding")
    fixed.reset(seed=5)
    first = fixed.step(frames[0]).actions
    noise = fixed._episode_noise[0].numpy()
    assert np.abs(first - reference.step(frames[0], noise).actions).max() < 1e-5
    for o in frames[1:]:  # every later step starts from the first step's draw
        assert np.abs(fixed.step(o).actions - reference.step(o, noise).actions).max() < 1e-5
    fixed.reset(seed=6)
    fixed.step(frames[0])
    assert not np.array_equal(fixed._episode_noise[0].numpy(), noise)  # a new episode, a new draw

    fresh = StreamPolicy(model, frames=2, cache="sliding", seed=11)
    fresh.reset(seed=5)
    run = [fresh.step(o).actions for o in frames]
    fresh.step(obs())  # an episode in between ...
    fresh.reset(seed=5)  # ... does not change what seed 5 gives
    assert all(np.array_equal(a, fresh.step(o).actions) for a, o in zip(run, frames))


def test_denoising_leaves_the_prefix_cache_untouched_and_storage_is_never_reallocated(micro):
    cfg, model = micro
    policy = StreamPolicy(model, frames=2, cache="sliding")
    obs = ObsStream(cfg.vision.image_size, seed=6)
    policy.step(obs())  # the first step sizes the cache to the packed prompt; then it stays
    cache = policy._cache
    ptrs = [t.data_ptr() for t in (cache.k_raw, cache.k, cache.v, cache.valid, cache.block, cache.pos)]
    for _ in range(2):
        policy.step(obs())
    P = cache.prefix_len
    before = [cache.k[:, :, :P].clone(), cache.v[:, :, :P].clone(), cache.k_raw.clone(), cache.valid[:, :P].clone()]
    noise = torch.from_numpy(obs.noise(cfg))[None]
    a = model.denoise(cache, noise)
    after = [cache.k[:, :, :P], cache.v[:, :, :P], cache.k_raw, cache.valid[:, :P]]
    assert all(torch.equal(x, y) for x, y in zip(before, after))
    assert torch.equal(a, model.denoise(cache, noise))  # denoising again from the same cache: same chunk
    assert ptrs == [t.data_ptr() for t in (cache.k_raw, cache.k, cache.v, cache.valid, cache.block, cache.pos)]


@pytest.mark.parametrize("cache", ["tumbling", "sliding"])
@pytest.mark.parametrize("mode", ["stream", "recompute"])
def test_packed_prompt_units_give_the_same_chunks_as_padded_ones(micro, cache, mode):
    """Packing the prompt (units sized to the real prompt) changes no chunk, across an instruction
    change to a longer instruction (the cache is resized after the flush)."""
    cfg, model = micro
    packed = StreamPolicy(model, frames=3, cache=cache, mode=mode)
    padded = StreamPolicy(model, frames=3, cache=cache, mode=mode, pack_prompt=False)
    obs = ObsStream(cfg.vision.image_size, seed=7)
    lengths = set()
    for i in range(8):
        o = obs("pick it" if i >= 4 else None)
        noise = obs.noise(cfg)
        a, b = packed.step(o, noise), padded.step(o, noise)
        lengths.add(packed._cache.unit_len)
        assert padded._cache.unit_len == cfg.unit_len
        assert np.abs(a.actions - b.actions).max() < 1e-5
    assert len(lengths) == 2 and max(lengths) < cfg.unit_len
