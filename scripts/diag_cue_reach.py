"""How often does a shell-game training sample's visible history reach the cue? For every stage of a trained chain,
draw that stage's own training samples (its dataset, T, interval, masking and focus, read from the stage's
checkpoint config) and count, per target-frame bucket after the cups cover the ball, the samples whose visible
(unmasked) history holds a frame that shows the ball (frame index <= LAST_CUE_FRAME of its episode). A sample whose
target needs the answer but whose history holds no cue frame can only be fitted by acting without the memory.

    .venv/bin/python scripts/diag_cue_reach.py /work/runs13 /work/runs15 /work/runs16 --frames 5 --seed-suffix _s2

Prints a table and writes JSON (--out). Draws as many samples per stage as that stage trained on (steps x batch),
with its own sampler, so the counts are the chain's training diet up to the sampler's randomness.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sim.tasks.shell_game import COVERED_FRAME
from streampi.data.lerobot import LeRobotDataset
from streampi.data.sampler import SamplerConfig, StreamSampler

LAST_CUE_FRAME = COVERED_FRAME - 2  # frame 10: the cup still 6.8 cm above the table, the ball in full view
BUCKETS = ((COVERED_FRAME, 15), (15, 21), (21, 31), (31, 10**9))  # target frame index ranges [a, b) inside an episode
# the shipped chain's stages in training order (stage 1 is single-frame: no history to reach anything)
STAGES = ("s2a_f", "s2a_f2", "s2a_fx", "s2a_fd", "s2a_fm", "dt", "dt2", "dg", "dg2", "dg3", "dg4", "w7", "w7dg")


def stage_dir(runs: Path, stage: str, frames: int, suffix: str) -> Path:
    """Stage 2a's second part lives in its own directory (``s2a_f_t5_s22``), every other stage in ``<stage>_t<T><sfx>``."""
    return runs / (f"s2a_f_t{frames}{suffix}2" if stage == "s2a_f2" else f"{stage}_t{frames}{suffix}")


def bucket_counts(bounds: np.ndarray, cfg: SamplerConfig, episodes: np.ndarray, focus: tuple[int, int, float] | None,
                  samples: int, rng: np.random.Generator, batch: int = 4096) -> dict[str, list[int]]:
    """Per target bucket: [samples, samples whose visible history holds a cue frame]."""
    sampler = StreamSampler(bounds, cfg, episodes, focus=focus)
    counts = {f"{a}-{b - 1}" if b < 10**9 else f">={a}": [0, 0] for a, b in BUCKETS}
    left = samples
    while left > 0:
        n = min(batch, left)
        s = sampler.sample(rng, n)
        left -= n
        start = bounds[s.episode, 0]
        target = s.frames[:, -1] - start  # (B,) frame index of the target inside its episode
        visible_cue = ((s.frames - start[:, None] <= LAST_CUE_FRAME) & s.unit_valid).any(axis=1)  # (B,)
        for (a, b), key in zip(BUCKETS, counts):
            inside = (target >= a) & (target < b)
            counts[key][0] += int(inside.sum())
            counts[key][1] += int((inside & visible_cue).sum())
    return counts


def parse_focus(text: str | None) -> tuple[int, int, float] | None:
    if not text:
        return None
    a, b, w = text.split(":")
    return int(a), int(b), float(w)


def chain_diet(runs: Path, frames: int, suffix: str, seed: int) -> list[dict]:
    """One entry per stage found: its sampling settings and bucket counts."""
    rng = np.random.default_rng(seed)
    datasets: dict[str, LeRobotDataset] = {}
    rows = []
    for stage in STAGES:
        config = stage_dir(runs, stage, frames, suffix) / "final" / "config.json"
        if not config.exists():
            continue
        train = json.loads(config.read_text())["extra"]["train"]
        ds = datasets.setdefault(train["dataset"], LeRobotDataset(train["dataset"]))
        val = set(train.get("val_episodes") or [])
        episodes = np.array([e for e in range(ds.num_episodes) if e not in val])
        cfg = SamplerConfig(frames=train["frames"], horizon=1, interval=train["interval"], delta_min=train["delta_min"],
                            delta_max=train["delta_max"], delta=train["delta"], mask=train["mask"])
        counts = bucket_counts(ds.bounds, cfg, episodes, parse_focus(train.get("focus")), train["steps"] * train["batch_size"], rng)
        rows.append({"stage": stage, "steps": train["steps"], "interval": train["interval"], "delta": train["delta"],
                     "mask": train["mask"], "focus": train.get("focus"), "counts": counts})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run directories of trained chains")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--seed-suffix", default="_s2", help="the chain's training-seed suffix of its stage directories")
    ap.add_argument("--seed", type=int, default=0, help="the sampler's seed for this count")
    ap.add_argument("--out", type=Path, help="write the JSON here")
    args = ap.parse_args()
    result = {}
    for runs in args.runs:
        rows = chain_diet(runs, args.frames, args.seed_suffix, args.seed)
        total = {k: [sum(r["counts"][k][i] for r in rows) for i in (0, 1)] for k in rows[0]["counts"]} if rows else {}
        result[str(runs)] = {"stages": rows, "total": total}
    keys = next(iter(result.values()))["total"].keys()
    print(f"T={args.frames}: share of training samples whose visible history holds a cue frame (<= {LAST_CUE_FRAME}), "
          "per target frame, over the whole chain after stage 1")
    print("| run | " + " | ".join(f"target {k}" for k in keys) + " |")
    print("|---|" + "---|" * len(keys))
    for runs, r in result.items():
        cells = [f"{100 * c / n:.0f} % of {n}" if n else "–" for n, c in r["total"].values()]
        print(f"| {runs} | " + " | ".join(cells) + " |")
    if args.out:
        args.out.write_text(json.dumps({"frames": args.frames, "last_cue_frame": LAST_CUE_FRAME, "runs": result}, indent=1))


if __name__ == "__main__":
    main()
