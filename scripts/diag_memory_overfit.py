#!/usr/bin/env python
"""Diagnostic: can a checkpoint learn to use its history at all? Fine-tunes it on a fixed set of
shell-game samples (0-swap episodes, given offsets from the release, history at delta = 5) and prints,
every 25 steps, the flow-matching loss with the true history and with the history of an episode
whose answer differs (same offset). A gap means the actions depend on the remembered cue.

    python scripts/diag_memory_overfit.py CKPT DATASET --frames 5 --offsets -10,-6,-2,0,1,2 --time-min 0.9

``--time-min`` draws the flow-matching time from U[time_min, 1] instead of the training
distribution: near pure noise the model cannot read the answer from the noisy actions.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from streampi import checkpoint as ckpt
from streampi.data.lerobot import LeRobotDataset
from streampi.experiments import _decision_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("dataset")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--offsets", default="-10,-6,-2,0,1,2")
    ap.add_argument("--episodes", type=int, default=12, help="this many 0-swap episodes")
    ap.add_argument("--steps", type=int, default=250)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--time-min", type=float, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, stats = ckpt.load(args.checkpoint)
    ds = LeRobotDataset(args.dataset)
    eps = [i for i in range(ds.num_episodes) if ds.episodes[i]["extra/swaps"] == 0][: args.episodes]
    offsets = tuple(int(x) for x in args.offsets.split(","))
    builder, idx, meta = _decision_batch(model, stats, args.dataset, args.frames, eps, offsets, 5)
    slot = np.array([m["final_slot"] for m in meta])
    other = np.array([next(j for j in range(len(meta)) if meta[j]["offset"] == meta[i]["offset"] and slot[j] != slot[i])
                      for i in range(len(meta))])  # a sample with another answer at the same offset
    memory = torch.from_numpy(np.array([m["offset"] >= 0 for m in meta]))  # cue no longer in view
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr)
    t0 = time.time()
    for step in range(args.steps + 1):
        batch = builder.build(idx, np.random.default_rng(step))
        if args.time_min is not None:
            batch["time"] = torch.empty_like(batch["time"]).uniform_(args.time_min, 1.0)
        if step % 25 == 0:
            model.eval()
            with torch.no_grad():
                wrong = dict(batch, images=batch["images"][torch.from_numpy(other)])
                sub = lambda b: {k: v[memory] for k, v in b.items()}  # noqa: E731
                print(f"step {step:4d}  memory samples: loss true history {float(model.loss(sub(batch))):.4f}"
                      f"  wrong history {float(model.loss(sub(wrong))):.4f}  ({time.time() - t0:.0f} s)", flush=True)
            model.train()
        loss = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()


if __name__ == "__main__":
    main()
