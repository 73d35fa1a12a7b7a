"""``streampi train``: train a StreamPI policy on a LeRobot v3.0 dataset.

    streampi train --preset tiny --dataset data/shell_game --frames 5 --steps 3000 --out runs/sg_t5

AdamW, linear warmup then cosine decay, gradient clipping, checkpoints through
``streampi.checkpoint`` (plus ``train_state.pt`` for resuming), initialisation from another
checkpoint (``--init``: the paper fine-tunes a single-frame model), a JSONL log, bf16 autocast on a
GPU, and data parallel under ``torchrun`` (gloo on CPU, nccl on GPU).

Data parallel is exact: every rank draws the same global batch of indices and flow-matching noise
from ``(seed, step)`` and keeps its own slice, and each rank's loss is weighted by its share of
the valid actions, so N ranks compute the same update as one process with the whole batch.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from streampi.data.batches import BatchBuilder, select_episodes
from streampi.data.framecache import FrameCache
from streampi.data.lerobot import LeRobotDataset
from streampi.data.sampler import SamplerConfig, StreamSampler
from streampi.types import CAMERAS


@dataclass(frozen=True)
class TrainConfig:
    dataset: str
    out: str
    preset: str = "tiny"
    frames: int = 5
    batch_size: int = 32  # global batch (split over ranks)
    steps: int = 2000
    lr: float = 3e-4
    min_lr_ratio: float = 0.1
    warmup: int = 100
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    interval: str = "random"
    delta_min: int = 3
    delta_max: int = 7
    delta: int = 5
    mask: str = "sample"
    where: str | None = None  # episode filter on recorded metadata, e.g. "swaps<=1"
    focus: str | None = None  # "a:b:w": targets at frame index a..b-1 of their episode drawn w times as often
    val_episodes: int = 0  # held out from the end of the (filtered) episode list
    seed: int = 0
    save_every: int = 500
    # end this call after this many steps of the ``steps``-step schedule (0: all of it); ``last`` is saved there and
    # ``--resume`` goes on as if it had never stopped (how a screen trains several stage-A candidates a little first)
    stop_at: int = 0
    log_every: int = 10
    val_every: int = 250
    init: str | None = None
    resume: bool = False
    threads: int = 2
    # a path: once it exists, go on with ``widen_threads`` threads (a run beside this one on the machine has ended)
    widen_when: str | None = None
    widen_threads: int = 2
    intra_unit: str = "bidirectional"
    augment: bool = False  # colour jitter + pixel noise on the training images (batches.color_jitter)
    # hide each sample's state tokens with this probability (1 = never show the state): the proprio shortcut
    # otherwise lets a policy ignore small objects in the images (see docs/results/rolling_ball_hidden.md)
    state_dropout: float = 0.0
    # keep the vision tower at its --init weights: no gradient, so no backward through it and no activations kept
    # (a frozen tower is also what a per-frame feature cache would need); the projection into the backbone still trains
    freeze_vision: bool = False
    # with freeze_vision: compute each frame's tower output once and reuse it (streampi.data.towercache); not with augment
    cache_vision: bool = False
    time_alpha: float = 1.5  # flow-matching time ~ Beta(time_alpha, 1); pi0.5 uses 1.5, larger = more weight near pure noise
    overrides: str = ""  # extra preset overrides "key=value,key=value"


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Linear warmup to ``lr``, then cosine down to ``lr * min_lr_ratio`` at ``steps``."""
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    progress = min(1.0, (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup))
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress)))


def _parse_overrides(text: str) -> dict:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, value = item.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def build_model(cfg: TrainConfig):
    from streampi.model import StreamPI, preset

    overrides = _parse_overrides(cfg.overrides)
    overrides.setdefault("intra_unit", cfg.intra_unit)
    return StreamPI(preset(cfg.preset, **overrides))


class Dist:
    """torch.distributed when launched by torchrun, a no-op otherwise."""

    def __init__(self) -> None:
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.enabled = self.world > 1
        if self.enabled:
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            torch.distributed.init_process_group(backend)

    @property
    def main(self) -> bool:
        return self.rank == 0

    def all_sum(self, x: torch.Tensor) -> torch.Tensor:
        if self.enabled:
            torch.distributed.all_reduce(x)
        return x

    def barrier(self) -> None:
        if self.enabled:
            torch.distributed.barrier()

    def close(self) -> None:
        if self.enabled:
            torch.distributed.destroy_process_group()


def _save(out: Path, model, norm_stats, optimizer, step: int, cfg: TrainConfig, extra: dict) -> None:
    from streampi import checkpoint

    tmp = out.with_name(out.name + ".partial")
    checkpoint.save(tmp, model, norm_stats, extra={"train": {**dataclasses.asdict(cfg), **extra, "step": step}})
    torch.save({"optimizer": optimizer.state_dict(), "step": step}, tmp / "train_state.pt")
    if out.exists():
        import shutil

        shutil.rmtree(out)
    os.replace(tmp, out)


def train(cfg: TrainConfig, progress: bool = True) -> Path:
    """Run training; returns the final checkpoint directory ``<out>/final`` (``<out>/last`` after ``stop_at``)."""
    if not 0 <= cfg.stop_at <= cfg.steps:  # before any model, dataset or frame cache is built
        raise ValueError(f"stop_at {cfg.stop_at} is outside 0..steps ({cfg.steps})")
    torch.set_num_threads(cfg.threads)
    dist = Dist()
    device = torch.device(f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu")
    out = Path(cfg.out)
    if cfg.batch_size % dist.world:
        raise ValueError(f"batch_size {cfg.batch_size} is not divisible by {dist.world} ranks")

    if cfg.freeze_vision and not (cfg.init or cfg.resume):
        raise ValueError("--freeze-vision keeps the tower's --init weights: it needs --init (or --resume)")
    if cfg.cache_vision and not cfg.freeze_vision:
        raise ValueError("--cache-vision reuses the tower's outputs, which only a frozen tower keeps: add --freeze-vision")
    if cfg.cache_vision and cfg.augment:
        raise ValueError("--cache-vision stores the tower's outputs of the decoded frames: --augment cannot reach them")
    torch.manual_seed(cfg.seed)  # same initial weights on every rank
    model = build_model(cfg).to(device)
    if cfg.freeze_vision:
        model.vision.requires_grad_(False)
    cameras = CAMERAS[: model.config.num_views]  # the views a model with fewer than 3 takes
    ds = LeRobotDataset(cfg.dataset)
    if dist.main:
        FrameCache.build(ds, cameras=cameras, progress=progress)
    dist.barrier()
    cache = FrameCache.build(ds, cameras=cameras)
    episodes = select_episodes(ds, cfg.where)
    val_eps = episodes[len(episodes) - cfg.val_episodes :] if cfg.val_episodes else np.array([], np.int64)
    train_eps = episodes[: len(episodes) - cfg.val_episodes]

    start_step = 0
    trainable = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(trainable, lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.95))
    builder = BatchBuilder(ds, cache, model.config, time_alpha=cfg.time_alpha)
    norm_stats = builder.norm_stats
    if cfg.cache_vision:
        from streampi.data.towercache import TowerCache

        builder.tower_cache = TowerCache(model.vision, cache, cameras, model.config.vision.image_size)
    if cfg.resume and (out / "last" / "train_state.pt").exists():
        from streampi import checkpoint

        loaded, norm_stats = checkpoint.load(out / "last")
        model.load_state_dict(loaded.state_dict())
        state = torch.load(out / "last" / "train_state.pt", map_location=device, weights_only=False)
        optimizer.load_state_dict(state["optimizer"])
        start_step = int(state["step"])
        builder.set_norm_stats(norm_stats)
    elif cfg.init:
        from streampi import checkpoint

        loaded, _ = checkpoint.load(cfg.init)
        # neither the intra-unit mask, the number of views nor the token pooling is a parameter (every view goes
        # through the same ViT, pooled after it): a bidirectional front-camera checkpoint may be fine-tuned causal,
        # with the wrist views added or with finer image tokens
        same_weights = dataclasses.replace(loaded.config, intra_unit=model.config.intra_unit, num_views=model.config.num_views,
                                           vision=dataclasses.replace(loaded.config.vision, pool=model.config.vision.pool))
        if same_weights != model.config:
            raise ValueError(f"--init {cfg.init}: its model config differs from --preset {cfg.preset} with the given overrides")
        model.load_state_dict(loaded.state_dict())  # norm stats come from this dataset
    model.train()
    step_fn = LossModule(model)
    if dist.enabled:
        step_fn = torch.nn.parallel.DistributedDataParallel(step_fn, find_unused_parameters=True)  # some weights get no gradient from the loss

    scfg = SamplerConfig(frames=cfg.frames, horizon=model.config.action_horizon, interval=cfg.interval, delta_min=cfg.delta_min, delta_max=cfg.delta_max, delta=cfg.delta, mask=cfg.mask)
    focus = tuple(float(x) if i == 2 else int(x) for i, x in enumerate(cfg.focus.split(":"))) if cfg.focus else None
    sampler = StreamSampler(ds.bounds, scfg, train_eps, focus=focus)
    per_rank = cfg.batch_size // dist.world
    mine = slice(dist.rank * per_rank, (dist.rank + 1) * per_rank)
    use_bf16 = device.type == "cuda"
    extra = {"tasks": sorted({ds.task(int(e)) for e in train_eps}), "dataset_episodes": int(len(train_eps)), "val_episodes": [int(e) for e in val_eps], "world_size": dist.world}

    log = None
    if dist.main:
        out.mkdir(parents=True, exist_ok=True)
        log = open(out / "train_log.jsonl", "a")
    bar = None
    if progress and dist.main:
        from tqdm import tqdm

        bar = tqdm(total=cfg.steps, initial=start_step, desc=f"train T={cfg.frames}", unit="step", dynamic_ncols=True)
    stop = cfg.stop_at or cfg.steps
    t0 = time.time()
    step = start_step
    widened = False
    for step in range(start_step, stop):
        if cfg.widen_when and not widened and os.path.exists(cfg.widen_when):
            torch.set_num_threads(cfg.widen_threads)
            widened = True
            extra["widened_at_step"] = step
        rng = np.random.default_rng([cfg.seed, step])
        idx = sampler.sample(rng, cfg.batch_size)
        batch = builder.build(idx, rng, rows=mine, device=device, augment=cfg.augment, state_dropout=cfg.state_dropout)
        # Weight by this rank's share of valid actions: DDP averages over ranks, so the sum over
        # ranks of (share * world * local mean) equals the whole batch's valid-weighted mean.
        n_valid = batch["action_valid"].sum().to(torch.float64)
        total = dist.all_sum(n_valid.clone())
        weight = (n_valid * dist.world / total).float()
        for group in optimizer.param_groups:
            group["lr"] = lr_at(step, cfg)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=use_bf16):
            loss = step_fn(batch)
        (loss * weight).backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(trainable, cfg.grad_clip)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

        global_loss = float(dist.all_sum((loss.detach().double() * n_valid)) / total)
        if dist.main:
            rec = {"step": step + 1, "loss": global_loss, "lr": lr_at(step, cfg), "grad_norm": float(grad_norm), "elapsed_s": round(time.time() - t0, 2),
                   "threads": torch.get_num_threads()}
            if cfg.val_episodes and ((step + 1) % cfg.val_every == 0 or step + 1 == cfg.steps):
                rec["val_loss"] = validation_loss(model, builder, ds, val_eps, scfg, cfg.seed, device,
                                                  hide_state=cfg.state_dropout >= 1.0)
            if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps or "val_loss" in rec:
                log.write(json.dumps(rec) + "\n")
                log.flush()
            if bar is not None:
                bar.set_postfix(loss=f"{global_loss:.4f}", lr=f"{rec['lr']:.1e}")
                bar.update(1)
            if (step + 1) % cfg.save_every == 0 and step + 1 < stop:  # the call's last step is saved below
                _save(out / "last", model, norm_stats, optimizer, step + 1, cfg, extra)
    stopped_early = stop < cfg.steps
    if dist.main:
        extra["train_wall_s"] = round(time.time() - t0, 1)
        if builder.tower_cache is not None:
            extra["tower_cache_frames"] = builder.tower_cache.computed  # of this call (a resumed one starts empty)
        if start_step < stop:  # a call with nothing left to train leaves ``last`` as it is
            _save(out / "last", model, norm_stats, optimizer, stop, cfg, extra)
        if not stopped_early:
            _save(out / "final", model, norm_stats, optimizer, cfg.steps, cfg, extra)
        if bar is not None:
            bar.close()
        log.close()
    dist.barrier()
    dist.close()
    return out / ("last" if stopped_early else "final")


@torch.no_grad()
def validation_loss(model, builder: BatchBuilder, ds: LeRobotDataset, episodes: np.ndarray, scfg: SamplerConfig, seed: int, device,
                    batches: int = 4, batch_size: int = 32, hide_state: bool = False) -> float:
    """Flow-matching loss on held-out episodes with fixed indices and noise (comparable across steps),
    with the state shown as the policy shows it (``hide_state`` for a model trained never to see it)."""
    model.eval()
    sampler = StreamSampler(ds.bounds, scfg, episodes)
    total, n = 0.0, 0
    for i in range(batches):
        rng = np.random.default_rng([seed, 10_000_000 + i])
        batch = builder.build(sampler.sample(rng, batch_size), rng, device=device, state_dropout=float(hide_state))
        total += float(model.loss(batch))
        n += 1
    model.train()
    return total / n


class LossModule(torch.nn.Module):
    """DDP hooks into ``forward``; the model's training entry point is ``.loss(batch)``."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.model.loss(batch)


def parse_args(argv: list[str]) -> TrainConfig:
    ap = argparse.ArgumentParser(prog="streampi train", description="train a StreamPI policy on a LeRobot v3.0 dataset")
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    for name, f in fields.items():
        flag = "--" + name.replace("_", "-")
        if f.type in ("bool", bool):  # --x / --no-x: a later flag wins, so a script's extra flags can turn one off
            ap.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default)
        else:
            kind = {"int": int, "float": float}.get(str(f.type), str)
            required = f.default is dataclasses.MISSING
            ap.add_argument(flag, type=kind, required=required, default=None if required else f.default)
    ap.add_argument("--no-progress", action="store_true")
    args = vars(ap.parse_args(argv))
    args.pop("no_progress")
    return TrainConfig(**args)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cfg = parse_args(argv)
    final = train(cfg, progress="--no-progress" not in argv)
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"checkpoint: {final}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
