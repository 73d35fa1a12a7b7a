"""Can a fresh tiny model learn to tell 8 decision frames apart by their images alone?

The hidden rolling ball's models ignore their images (``streampi.experiments image-sensitivity``). This
isolates the question from the data, the steps and the state: frame 9 of 8 recorded episodes (the expert
has just committed to the ball's crossing point), the state hidden so that only the images differ, and
nothing else to learn. Every `--steps/5` steps it prints the training loss, how much the sampled chunk
changes when each sample is shown another sample's images (same noise; 0 = blind) and the sampled chunk's
squared error against the expert's (the mean-only answer has ~0.11-0.15 here).

Session 15 (2-core CPU): with the tiny variant of the main table, 1000 steps, lr 1e-3, the change stays
below 1e-4 (pooling 4, 2 or 1, or with --freeze-vit); with --solid (8 flat colours instead) it is 0.09 after
40 steps; with --keypoints it rises after ~500 steps to 0.22 (error 0.02).

Usage: MUJOCO_GL=egl .venv/bin/python scripts/diag_memorize_images.py DATASET [--steps 1000] [--pool 4]
       [--keypoints] [--solid] [--freeze-vit]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from streampi.data.batches import BatchBuilder, norm_stats_from_dataset  # noqa: E402
from streampi.data.framecache import FrameCache  # noqa: E402
from streampi.data.lerobot import LeRobotDataset  # noqa: E402
from streampi.data.sampler import SampleIndices, action_indices, history_indices  # noqa: E402
from streampi.model import StreamPI, preset  # noqa: E402
from streampi.train import _parse_overrides  # noqa: E402

TINY = Path(__file__).with_name("shell_game_common.sh")  # MODEL="...": the main table's tiny variant


def tiny_overrides() -> dict:
    line = next(l for l in TINY.read_text().splitlines() if l.startswith("MODEL="))
    return _parse_overrides(line.split("=", 1)[1].strip('"'))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--pool", type=int, default=4)
    ap.add_argument("--keypoints", action="store_true")
    ap.add_argument("--solid", action="store_true", help="replace the 8 images by 8 flat colours (a signal any model can read)")
    ap.add_argument("--freeze-vit", action="store_true", help="keep the vision tower at its random initialization")
    ap.add_argument("--frame", type=int, default=9)
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.manual_seed(0)
    cfg = preset("tiny", **{**tiny_overrides(), "vision__pool": args.pool, "vision__keypoints": args.keypoints})
    model = StreamPI(cfg).train()
    ds = LeRobotDataset(args.dataset)
    builder = BatchBuilder(ds, FrameCache.build(ds, cameras=("front",)), cfg, norm_stats_from_dataset(ds))
    eps = np.arange(0, 32, 4)  # 8 episodes
    starts, ends = ds.bounds[eps, 0], ds.bounds[eps, 1]
    targets = starts + args.frame
    idx = SampleIndices(history_indices(targets, starts, np.zeros((8, 0), np.int64)), np.ones((8, 1), bool),
                        *action_indices(targets, ends, cfg.action_horizon), np.zeros(8, np.int64))
    solid = torch.linspace(-0.9, 0.9, 8)[:, None, None, None, None, None].expand(8, 1, 1, 3, 96, 96).clone()

    def batch(seed: int) -> dict:
        b = builder.build(idx, np.random.default_rng(seed), state_dropout=1.0)
        if args.solid:
            b["images"] = solid
        return b

    if args.freeze_vit:
        model.vision.requires_grad_(False)
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=args.lr, weight_decay=0.0)
    other = torch.roll(torch.arange(8), 1)

    def probe() -> tuple[float, float]:
        model.eval()
        with torch.no_grad():
            b = batch(123)
            noise = torch.randn(b["actions"].shape, generator=torch.Generator().manual_seed(0))
            rest = (b["image_valid"], b["tokens"], b["token_valid"], b["unit_valid"])
            own = model.sample_actions(b["images"], *rest, noise=noise)
            swapped = model.sample_actions(b["images"][other], *rest, noise=noise)
        model.train()
        return float((own - swapped).abs().mean()), float((own - b["actions"]).pow(2).mean())

    print("start: image swap changes the chunk by %.4f, chunk error %.4f" % probe())
    for step in range(args.steps):
        loss = model.loss(batch(step))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if (step + 1) % max(1, args.steps // 5) == 0:
            print(f"step {step + 1}: loss {loss.item():.4f}; image swap changes the chunk by %.4f, chunk error %.4f" % probe())


if __name__ == "__main__":
    main()
