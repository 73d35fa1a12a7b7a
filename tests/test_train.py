"""Training: LR schedule, resume, init, and 2-process gloo DDP == one process."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from streampi.data.lerobot import LeRobotWriter
from streampi.train import TrainConfig, lr_at, main
from test_data_lerobot import SIZE, synthetic_episode

ROOT = Path(__file__).resolve().parents[1]
# A model small enough for a few CPU steps in a test (the same code path as the tiny preset).
MICRO = ",".join(
    f"{k}={v}"
    for k, v in {
        "vision__image_size": 32, "vision__patch_size": 16, "vision__pool": 1, "vision__width": 32, "vision__depth": 1,
        "vision__mlp_dim": 64, "vision__heads": 2, "backbone__width": 32, "backbone__depth": 2, "backbone__mlp_dim": 64,
        "backbone__heads": 2, "backbone__head_dim": 16, "expert__width": 32, "expert__depth": 2, "expert__mlp_dim": 64,
        "expert__heads": 2, "expert__head_dim": 16, "action_horizon": 8,
    }.items()
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("train") / "ds"
    w = LeRobotWriter(root, image_shape=SIZE)
    for i in range(3):
        w.add_episode(synthetic_episode(12 + 3 * i, i))  # short: many samples get padded actions
    return root


def _args(dataset: Path, out: Path, steps: int, *extra: str) -> list[str]:
    return ["--dataset", str(dataset), "--out", str(out), "--steps", str(steps), "--batch-size", "4", "--frames", "3",
            "--warmup", "1", "--log-every", "1", "--threads", "1", "--overrides", MICRO, "--no-progress", *extra]


def test_lr_schedule():
    cfg = TrainConfig(dataset="x", out="y", lr=1e-3, warmup=10, steps=110, min_lr_ratio=0.1)
    assert lr_at(0, cfg) == pytest.approx(1e-4)
    assert lr_at(9, cfg) == pytest.approx(1e-3)
    assert lr_at(60, cfg) == pytest.approx(0.55e-3)
    assert lr_at(110, cfg) == pytest.approx(1e-4)


def test_train_resume_and_init(dataset, tmp_path):
    assert main(_args(dataset, tmp_path / "a", 4)) == 0
    log = [json.loads(l) for l in (tmp_path / "a/train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [1, 2, 3, 4] and all(np.isfinite(r["loss"]) for r in log)
    for f in ("model.safetensors", "config.json", "norm_stats.json", "train_state.pt"):
        assert (tmp_path / "a/final" / f).exists()

    # 2 steps, then resume to 4: same weights as 4 straight steps
    main(_args(dataset, tmp_path / "b", 2))
    main(_args(dataset, tmp_path / "b", 4, "--resume"))
    a, b = load_file(tmp_path / "a/final/model.safetensors"), load_file(tmp_path / "b/final/model.safetensors")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6)

    # init from a (single-frame) checkpoint starts from its weights
    main(_args(dataset, tmp_path / "c", 1, "--init", str(tmp_path / "a/final"), "--frames", "1", "--lr", "0"))
    c = load_file(tmp_path / "c/final/model.safetensors")
    for k in a:
        torch.testing.assert_close(a[k], c[k], rtol=0, atol=0)

    # the intra-unit mask is no parameter: a bidirectional checkpoint initialises a causal run
    main(_args(dataset, tmp_path / "d", 1, "--init", str(tmp_path / "a/final"), "--intra-unit", "causal", "--lr", "0"))
    d = load_file(tmp_path / "d/final/model.safetensors")
    assert all(torch.equal(a[k], d[k]) for k in a)
    assert json.loads((tmp_path / "d/final/config.json").read_text())["model"]["intra_unit"] == "causal"

    # nor is the number of views: a front-camera checkpoint initialises a run that adds the wrist views
    one_view = MICRO + ",num_views=1"
    main(_args(dataset, tmp_path / "e", 1, "--frames", "1", "--overrides", one_view))
    main(_args(dataset, tmp_path / "f", 1, "--init", str(tmp_path / "e/final"), "--lr", "0"))
    e, f = load_file(tmp_path / "e/final/model.safetensors"), load_file(tmp_path / "f/final/model.safetensors")
    assert e.keys() == f.keys() and all(torch.equal(e[k], f[k]) for k in e)
    assert json.loads((tmp_path / "f/final/config.json").read_text())["model"]["num_views"] == 3
    # nor is the pooling of the ViT's patch grid (it comes after the ViT): finer image tokens from the same weights
    pooled = MICRO.replace("vision__pool=1", "vision__pool=2") + ",num_views=1"
    main(_args(dataset, tmp_path / "h", 1, "--frames", "1", "--init", str(tmp_path / "e/final"), "--overrides", pooled, "--lr", "0"))
    h = load_file(tmp_path / "h/final/model.safetensors")
    assert e.keys() == h.keys() and all(torch.equal(e[k], h[k]) for k in e)
    assert json.loads((tmp_path / "h/final/config.json").read_text())["model"]["vision"]["pool"] == 2
    with pytest.raises(ValueError, match="config differs"):  # a real shape change is still refused
        main(_args(dataset, tmp_path / "g", 1, "--init", str(tmp_path / "e/final"), "--overrides", MICRO + ",backbone__mlp_dim=48"))


def test_stop_at_ends_early_on_the_full_schedule_and_resume_finishes_it(dataset, tmp_path):
    main(_args(dataset, tmp_path / "a", 6, "--warmup", "2"))
    main(_args(dataset, tmp_path / "b", 6, "--warmup", "2", "--stop-at", "4"))
    assert not (tmp_path / "b/final").exists()
    assert torch.load(tmp_path / "b/last/train_state.pt", weights_only=False)["step"] == 4
    main(_args(dataset, tmp_path / "b", 6, "--warmup", "2", "--resume"))
    a, b = load_file(tmp_path / "a/final/model.safetensors"), load_file(tmp_path / "b/final/model.safetensors")
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6)
    lrs = [[json.loads(l)["lr"] for l in (tmp_path / run / "train_log.jsonl").read_text().splitlines()] for run in ("a", "b")]
    assert lrs[0] == lrs[1]
    six, four = (TrainConfig(dataset="x", out="y", steps=n, warmup=2, lr=3e-4) for n in (6, 4))
    assert lrs[1][3] == pytest.approx(lr_at(3, six)) and lr_at(3, six) != pytest.approx(lr_at(3, four))  # not a 4-step run
    with pytest.raises(ValueError, match="stop_at"):
        main(_args(dataset, tmp_path / "c", 2, "--stop-at", "3"))


def test_widen_when_takes_more_threads_from_the_step_its_file_appears(dataset, tmp_path):
    marker = tmp_path / "other_lane_done"
    before = torch.get_num_threads()
    try:
        widen = ("--widen-when", str(marker), "--widen-threads", "2")
        main(_args(dataset, tmp_path / "a", 5, *widen, "--stop-at", "3"))  # no marker yet: one thread
        marker.touch()
        main(_args(dataset, tmp_path / "a", 5, *widen, "--resume"))  # the resumed call finds it at its first step
    finally:
        torch.set_num_threads(before)
    log = [json.loads(l) for l in (tmp_path / "a/train_log.jsonl").read_text().splitlines()]
    assert [(r["step"], r["threads"]) for r in log] == [(1, 1), (2, 1), (3, 1), (4, 2), (5, 2)]
    assert json.loads((tmp_path / "a/final/config.json").read_text())["extra"]["train"]["widened_at_step"] == 3

    # The budget recipe's T=5 lane widens when the other lane ends, a moment that depends on the machine. With the
    # vision tower frozen (the stages where it widens) the threads change nothing, to the bit (session 41 checked a
    # real stage, bw's T=5, too); training the tower, two threads differ from one in the last bits of a float.
    try:
        frozen = ("--init", str(tmp_path / "a/final"), "--freeze-vision")
        for name, threads in (("one", ()), ("two", ("--widen-when", str(marker), "--widen-threads", "2"))):
            main(_args(dataset, tmp_path / f"frozen_{name}", 5, *frozen, *threads))
            main(_args(dataset, tmp_path / f"trained_{name}", 5, *threads))
    finally:
        torch.set_num_threads(before)
    w = {n: load_file(tmp_path / n / "final/model.safetensors") for n in ("frozen_one", "frozen_two", "trained_one", "trained_two")}
    assert all(torch.equal(w["frozen_one"][k], w["frozen_two"][k]) for k in w["frozen_one"])
    for k in w["trained_one"]:
        torch.testing.assert_close(w["trained_one"][k], w["trained_two"][k], rtol=0, atol=1e-6)


def test_freeze_vision_keeps_the_towers_init_weights_and_trains_the_rest(dataset, tmp_path):
    main(_args(dataset, tmp_path / "a", 2, "--frames", "1"))
    main(_args(dataset, tmp_path / "b", 3, "--init", str(tmp_path / "a/final"), "--freeze-vision", "--lr", "1e-2"))
    a, b = load_file(tmp_path / "a/final/model.safetensors"), load_file(tmp_path / "b/final/model.safetensors")
    tower = [k for k in a if k.startswith("vision.")]
    assert tower and all(torch.equal(a[k], b[k]) for k in tower)
    assert not torch.equal(a["vision_proj.weight"], b["vision_proj.weight"])  # the projection into the backbone trains
    assert not torch.equal(a["embed.weight"], b["embed.weight"])
    # resumed, the optimizer's state matches the trainable parameters it was saved with
    main(_args(dataset, tmp_path / "b", 5, "--init", str(tmp_path / "a/final"), "--freeze-vision", "--lr", "1e-2", "--resume"))
    c = load_file(tmp_path / "b/final/model.safetensors")
    assert all(torch.equal(a[k], c[k]) for k in tower) and not torch.equal(b["embed.weight"], c["embed.weight"])
    with pytest.raises(ValueError, match="needs --init"):  # a frozen random tower is a mistake, not a recipe
        main(_args(dataset, tmp_path / "c", 1, "--freeze-vision"))


def test_cache_vision_trains_the_same_weights_as_running_the_frozen_tower(dataset, tmp_path):
    main(_args(dataset, tmp_path / "a", 2, "--frames", "1"))
    frozen = ("--init", str(tmp_path / "a/final"), "--freeze-vision", "--lr", "1e-2")
    main(_args(dataset, tmp_path / "run", 3, *frozen))
    main(_args(dataset, tmp_path / "cached", 3, *frozen, "--cache-vision"))
    run, cached = (load_file(tmp_path / d / "final/model.safetensors") for d in ("run", "cached"))
    for k in run:
        torch.testing.assert_close(run[k], cached[k], rtol=0, atol=1e-5)
    extra = json.loads((tmp_path / "cached/final/config.json").read_text())["extra"]["train"]
    assert 0 < extra["tower_cache_frames"] <= 12 + 15 + 18  # the frames the 3 batches drew, each computed once
    with pytest.raises(ValueError, match="add --freeze-vision"):
        main(_args(dataset, tmp_path / "c", 1, "--init", str(tmp_path / "a/final"), "--cache-vision"))
    with pytest.raises(ValueError, match="--augment cannot"):
        main(_args(dataset, tmp_path / "d", 1, *frozen, "--cache-vision", "--augment"))


def test_ddp_two_processes_equal_one(dataset, tmp_path):
    main(_args(dataset, tmp_path / "single", 3))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m", "streampi.train",
           *_args(dataset, tmp_path / "ddp", 3)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    cfg = json.loads((tmp_path / "ddp/final/config.json").read_text())
    assert cfg["extra"]["train"]["world_size"] == 2
    one, two = load_file(tmp_path / "single/final/model.safetensors"), load_file(tmp_path / "ddp/final/model.safetensors")
    assert one.keys() == two.keys()
    for k in one:
        torch.testing.assert_close(one[k], two[k], rtol=1e-4, atol=1e-5)
    l1 = [json.loads(l)["loss"] for l in (tmp_path / "single/train_log.jsonl").read_text().splitlines()]
    l2 = [json.loads(l)["loss"] for l in (tmp_path / "ddp/train_log.jsonl").read_text().splitlines()]
    np.testing.assert_allclose(l1, l2, rtol=1e-4)


def test_state_dropout_hides_only_the_state_tokens_and_zero_changes_no_draw(dataset):
    from streampi.data.batches import BatchBuilder
    from streampi.data.framecache import FrameCache
    from streampi.data.lerobot import LeRobotDataset
    from streampi.data.sampler import SamplerConfig, StreamSampler
    from streampi.train import TrainConfig, build_model

    ds = LeRobotDataset(dataset)
    model = build_model(TrainConfig(dataset=str(dataset), out="-", overrides=MICRO))
    builder = BatchBuilder(ds, FrameCache.build(ds), model.config)
    idx = StreamSampler(ds.bounds, SamplerConfig(frames=3, horizon=8)).sample(np.random.default_rng(0), 64)
    plain = builder.build(idx, np.random.default_rng(1))
    zero = builder.build(idx, np.random.default_rng(1), state_dropout=0.0)
    assert all(torch.equal(plain[k], zero[k]) for k in plain)
    dropped = builder.build(idx, np.random.default_rng(1), state_dropout=1.0)
    hidden = (plain["token_valid"] & ~dropped["token_valid"]).sum(-1)  # (B, T) tokens hidden per unit
    assert torch.all(hidden == model.config.state_dim)
    assert torch.equal(plain["noise"], dropped["noise"]) and torch.equal(plain["time"], dropped["time"])
    half = builder.build(idx, np.random.default_rng(1), state_dropout=0.5)
    per_sample = (plain["token_valid"] & ~half["token_valid"]).sum((-1, -2))
    assert set(per_sample.tolist()) == {0, 3 * model.config.state_dim} and 16 < int((per_sample > 0).sum()) < 48
    with pytest.raises(ValueError, match="state_dropout"):
        builder.build(idx, np.random.default_rng(1), state_dropout=1.5)
