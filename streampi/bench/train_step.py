"""``streampi bench train``: where a training step's time goes, per number of frames T.

One step as ``streampi train`` runs it (flow-matching loss forward, backward, gradient clipping, AdamW) on a
random batch of the real shapes, against the vision tower alone (forward + backward on the same images). The
difference is the backbone, the action expert and the optimizer. The batch's pixel work is timed on its own: turning
the frame cache's uint8 frames into the model's floats, and the colour augmentation (``train --augment``), which
every fine-tuning stage of the shell game recipes runs; the rest of batch building (indexing) takes well under a
millisecond. The questions it answers: how much does a stage save that freezes the vision tower
(``train --freeze-vision``), and one that also caches the tower's outputs (``--cache-vision``)? Both are timed too.
Default model: the shell game recipes' (``MODEL`` in ``scripts/shell_game_common.sh``).
"""
from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path

import numpy as np
import torch

from streampi.bench import report
from streampi.data.batches import color_jitter, images_to_model
from streampi.model.batch import random_batch

COMMON_SH = Path(__file__).resolve().parents[2] / "scripts" / "shell_game_common.sh"


def recipe_overrides() -> str:
    """The ``MODEL`` overrides the shell game scripts train with (one source: the script)."""
    m = re.search(r'^MODEL="([^"]+)"', COMMON_SH.read_text(), re.MULTILINE)
    if m is None:
        raise RuntimeError(f"no MODEL=\"...\" line in {COMMON_SH}")
    return m.group(1)


def full_batch(config, batch_size: int, frames: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    """``random_batch`` with every unit and prompt token valid: the costliest step of that shape (a masked unit
    would skip the vision tower, a shorter prompt is trimmed), so runs with different draws time the same work."""
    batch = random_batch(config, batch_size, frames, g)
    batch["unit_valid"][:] = True
    batch["token_valid"][:] = True
    return batch


def _median_ms(fn, steps: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def measure(preset_name: str, overrides: str, frames: int, batch_size: int, steps: int) -> dict:
    from streampi.train import TrainConfig, build_model

    model = build_model(TrainConfig(dataset="", out="", preset=preset_name, overrides=overrides))
    config = model.config
    g = torch.Generator().manual_seed(frames)
    batch = full_batch(config, batch_size, frames, g)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)

    def full_step() -> None:
        model.loss(batch, generator=g).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    views = batch["images"].flatten(0, 2)  # (B*T*V, 3, S, S): what the loss sends through the tower

    def vision_step() -> None:
        model.vision(views).square().mean().backward()
        model.zero_grad(set_to_none=True)

    full = _median_ms(full_step, steps)
    vision = _median_ms(vision_step, steps)
    # train --freeze-vision: the tower runs forward only, AdamW updates the rest
    model.vision.requires_grad_(False)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    frozen = _median_ms(full_step, steps)
    # train --cache-vision: the batch carries the tower's outputs (streampi.data.towercache), the tower does not run
    with torch.no_grad():
        features = model.vision(views).unflatten(0, batch["images"].shape[:3])  # (B, T, V, P, Dv)
    del batch["images"]
    batch["vision_features"] = features
    cached = _median_ms(full_step, steps)
    # the batch's pixels: the frame cache's (B, T, V, S, S, 3) uint8 frames to floats, then train --augment
    size = config.vision.image_size
    frames_u8 = torch.randint(0, 256, (*views.shape[:1], size, size, 3), generator=g, dtype=torch.uint8)
    frames_u8 = frames_u8.unflatten(0, features.shape[:3]).numpy()  # (B, T, V, S, S, 3)
    to_model = _median_ms(lambda: images_to_model(frames_u8, size), steps)
    images = images_to_model(frames_u8, size)
    jitter = _median_ms(lambda: color_jitter(images, g, batch_size, slice(None)), steps)
    return {"frames": frames, "batch_size": batch_size, "steps": steps, "unit_len": config.unit_len,
            "params": sum(p.numel() for p in model.parameters()), "step_ms": full, "vision_fwd_bwd_ms": vision,
            "vision_share": vision / full, "rest_ms": full - vision, "frozen_vision_step_ms": frozen,
            "cached_vision_step_ms": cached, "images_to_model_ms": to_model, "color_jitter_ms": jitter}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="streampi bench train", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--overrides", default=None, help="preset overrides (default: the shell game recipes' MODEL)")
    ap.add_argument("--frames", default="1,3,5")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--steps", type=int, default=8, help="timed steps per T (after 2 untimed)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None, help="results directory (default docs/results)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    overrides = recipe_overrides() if args.overrides is None else args.overrides
    load_before = os.getloadavg()[0]
    results = [measure(args.preset, overrides, int(t), args.batch_size, args.steps) for t in args.frames.split(",")]
    rows = [[r["frames"], r["batch_size"], round(r["step_ms"], 1), round(r["vision_fwd_bwd_ms"], 1),
             f"{100 * r['vision_share']:.0f} %", round(r["rest_ms"], 1), round(r["frozen_vision_step_ms"], 1),
             round(r["cached_vision_step_ms"], 1), round(r["images_to_model_ms"], 1), round(r["color_jitter_ms"], 1)]
            for r in results]
    table = report.format_table(["T", "batch", "step ms (median)", "vision fwd+bwd ms", "vision share",
                                 "rest ms (backbone, expert, AdamW)", "step ms, tower frozen",
                                 "step ms, tower outputs cached", "batch frames to floats ms",
                                 "colour augmentation ms"], rows)
    load = (load_before, os.getloadavg()[0])
    table += (f"\n\n{results[0]['params']:,} parameters, {results[0]['unit_len']} tokens per unit; "
              f"torch threads {args.threads}; 1-min load average before/after: {load[0]:.1f} / {load[1]:.1f}")
    command = (f"streampi bench train --preset {args.preset} --frames {args.frames} --batch-size {args.batch_size} "
               f"--steps {args.steps} --threads {args.threads}" + (f" --overrides {args.overrides}" if args.overrides else ""))
    report.write("train_step", {"preset": args.preset, "overrides": overrides, "results": results,
                                "load_average": load}, table, command, out_dir=args.out)
    return 0
