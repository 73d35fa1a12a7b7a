"""``streampi eval``: success rate of a checkpoint in the simulator.

    streampi eval --checkpoint checkpoints/shell_game_t5 --task shell_game --episodes 50 \
        --frames 5 --interval 5 --cache sliding --option level=touch --option swaps=easy

Simulator + ``StreamPolicy`` + ``ChunkExecutor`` in one process, lockstep
(``streampi.data.rollout``), episodes spread over worker processes. Prints the success rate with
a 95 % Wilson interval and writes ``<out>.json`` and ``<out>.md`` (and episode videos on request).
Evaluation seeds start at 100000 by default, far from the recording seeds (0, 1, ...).
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import sim

from robot.executor.config import add_table_lift_arg
from streampi.data.rollout import RolloutConfig, run_episode

EVAL_SEED0 = 100_000


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # the interval always holds p; at 0 or n successes rounding can put a bound a hair inside it (6/6 and 100/100 gave 0.9999999999999999)
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


HELD = "arms held until the robot's turn"  # how a result and its report label name a --hold-until-turn cell


@dataclass(frozen=True)
class EvalConfig:
    checkpoint: str
    task: str
    episodes: int = 50
    frames: int = 5
    interval: int = 5
    cache: str = "sliding"
    mode: str = "stream"
    jitter: bool = False  # δ ~ U{3..7} per policy call instead of a fixed interval
    executor: bool = True
    seed: int = EVAL_SEED0
    options: tuple[tuple[str, str], ...] = ()
    instruction: str | None = None  # default: the instruction the checkpoint was trained on
    videos: int = 0  # save the first N episodes' front-camera videos
    max_frames: int | None = None  # default: the task's episode length
    table_lift: float = 0.0  # [m] executor: raise gripper-table knots up to this instead of refusing
    video_dir: str | None = None
    noise_scale: float = 1.0  # the flow's starting noise is N(0, noise_scale^2): 0 gives one deterministic chunk per input
    fixed_noise: bool = False  # one noise draw per episode, reused by every chunk
    hide_state: bool | None = None  # mask the prompt's state tokens; None: as the checkpoint was trained
    hold_until_turn: bool = False  # the arms hold their start pose until the task lets the robot act (RolloutConfig)


def trained_instruction(checkpoint: str) -> str | None:
    """The single task string of the checkpoint's training data, if it recorded one."""
    cfg = json.loads((Path(checkpoint) / "config.json").read_text())
    tasks = cfg.get("extra", {}).get("train", {}).get("tasks") or []
    return tasks[0] if len(tasks) == 1 else None


def trained_without_state(checkpoint: str) -> bool:
    """The checkpoint never saw the state in training (``train --state-dropout 1``)."""
    cfg = json.loads((Path(checkpoint) / "config.json").read_text())
    return float(cfg.get("extra", {}).get("train", {}).get("state_dropout") or 0.0) >= 1.0


def load_policy(checkpoint: str, instruction: str | None = None, hide_state: bool | None = None, **kw):
    """``StreamPolicy`` for a checkpoint as it was trained: its number of views (the first
    ``num_views`` of ``CAMERAS``), unless ``instruction`` is given its training instruction, and
    unless ``hide_state`` is given the state hidden if it never saw one."""
    from streampi.checkpoint import load_config
    from streampi.policy import StreamPolicy
    from streampi.types import CAMERAS

    views = load_config(checkpoint).num_views
    hide = trained_without_state(checkpoint) if hide_state is None else hide_state
    policy = StreamPolicy.from_checkpoint(checkpoint, cameras=CAMERAS[:views], hide_state=hide, **kw)
    text = instruction or trained_instruction(checkpoint)
    if text:
        policy.set_instruction(text)
    return policy


_WORKER: dict = {}


def _worker_init(cfg: EvalConfig) -> None:
    import torch

    torch.set_num_threads(1)

    policy = load_policy(cfg.checkpoint, cfg.instruction, frames=cfg.frames, cache=cfg.cache, mode=cfg.mode,
                         noise_scale=cfg.noise_scale, fixed_noise=cfg.fixed_noise, hide_state=cfg.hide_state)
    _WORKER.update(cfg=cfg, policy=policy, env=sim.make(cfg.task, seed=cfg.seed, **dict(cfg.options)))


def _run_one(seed: int) -> dict:
    cfg, policy, env = _WORKER["cfg"], _WORKER["policy"], _WORKER["env"]
    env.seed = seed
    policy.reset(seed=seed)  # the flow-matching noise of this episode, whichever worker runs it
    rollout = RolloutConfig(max_frames=cfg.max_frames or env.max_steps, interval=cfg.interval, jitter=(3, 7) if cfg.jitter else None, executor=cfg.executor,
                            table_lift=cfg.table_lift, hold_until_turn=cfg.hold_until_turn)
    keep_video = seed - cfg.seed < cfg.videos
    res = run_episode(env, policy.step, rollout, np.random.default_rng(seed), record=keep_video)
    out = {"seed": seed, "success": bool(res.success), "frames": res.frames, "rejected": res.rejected, "table_lifts": res.table_lifts,
           "mean_step_s": float(np.mean(res.chunk_times)) if res.chunk_times else 0.0}
    for key in ("pattern", "answer"):
        if hasattr(env, key):
            out[key] = getattr(env, key)
    if hasattr(env, "pairs"):
        out["swaps"] = len(env.pairs)
    out.update(env.outcome())
    if keep_video and cfg.video_dir:
        from streampi.data import video

        Path(cfg.video_dir).mkdir(parents=True, exist_ok=True)
        cam = "front" if "front" in res.images else next(iter(res.images))
        video.encode(Path(cfg.video_dir) / f"episode_{seed}.mp4", np.stack(res.images[cam]), 30, "libx264", crf=23, gop=30)
    return out


def evaluate(cfg: EvalConfig, workers: int = 1, progress: bool = True) -> dict:
    seeds = list(range(cfg.seed, cfg.seed + cfg.episodes))
    t0 = time.time()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(seeds), desc=f"eval T={cfg.frames} {cfg.cache}", unit="ep", dynamic_ncols=True)
    episodes = []
    if workers > 1:
        with mp.get_context("spawn").Pool(workers, initializer=_worker_init, initargs=(cfg,)) as pool:
            for r in pool.imap_unordered(_run_one, seeds):
                episodes.append(r)
                if bar is not None:
                    bar.update(1)
    else:
        _worker_init(cfg)
        for s in seeds:
            episodes.append(_run_one(s))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    episodes.sort(key=lambda r: r["seed"])
    k, n = sum(r["success"] for r in episodes), len(episodes)
    lo, hi = wilson(k, n)
    by_swaps: dict = defaultdict(lambda: [0, 0])
    for r in episodes:
        if "swaps" in r:
            by_swaps[r["swaps"]][0] += r["success"]
            by_swaps[r["swaps"]][1] += 1
    return {
        "config": {**asdict(cfg), "options": dict(cfg.options)},
        "successes": k,
        "episodes": n,
        "success_rate": k / n if n else 0.0,
        "wilson95": [lo, hi],
        "by_swaps": {str(s): {"successes": a, "episodes": b, "rate": a / b} for s, (a, b) in sorted(by_swaps.items())},
        "mean_policy_step_s": float(np.mean([r["mean_step_s"] for r in episodes])) if episodes else 0.0,
        "wall_s": round(time.time() - t0, 1),
        "workers": workers,
        # the policy's noise generator restarts at each episode's seed (before session 14 it ran on across the
        # episodes of a worker, so a cell's draws depended on the worker count and order)
        "noise_seeding": "per episode",
        "episodes_detail": episodes,
    }


def markdown(result: dict, command: str) -> str:
    c = result["config"]
    lo, hi = result["wilson95"]
    noise = f", noise scale {c['noise_scale']:g}" if c.get("noise_scale", 1.0) != 1.0 else ""
    noise += ", one noise draw per episode" if c.get("fixed_noise") else ""
    noise += ", state hidden" if c.get("hide_state") else ""
    noise += f", {HELD}" if c.get("hold_until_turn") else ""
    lines = [
        f"# eval {c['task']}: {Path(c['checkpoint']).as_posix()}",
        "",
        f"T={c['frames']}, interval={'U{3..7}' if c['jitter'] else c['interval']}, cache={c['cache']}, mode={c['mode']}, "
        f"executor={c['executor']}{', table lift ' + str(c['table_lift']) + ' m' if c.get('table_lift') else ''}{noise}, options={c['options']}, seeds {c['seed']}..{c['seed'] + c['episodes'] - 1}",
        "",
        f"**success {result['successes']}/{result['episodes']} = {100 * result['success_rate']:.1f} %** "
        f"(95 % Wilson interval {100 * lo:.1f}–{100 * hi:.1f} %)",
        "",
    ]
    if result["by_swaps"]:
        lines += ["| swaps | success | episodes | rate |", "|---|---|---|---|"]
        lines += [f"| {s} | {v['successes']} | {v['episodes']} | {100 * v['rate']:.1f} % |" for s, v in result["by_swaps"].items()]
        lines.append("")
    lines += [f"mean policy step {1000 * result['mean_policy_step_s']:.1f} ms, wall {result['wall_s']} s on {result['workers']} worker(s)", "",
              f"command: `{command}`", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="streampi eval", description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--task", required=True)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--interval", type=int, default=5)
    ap.add_argument("--cache", choices=["sliding", "tumbling"], default="sliding")
    ap.add_argument("--mode", choices=["stream", "recompute"], default="stream")
    ap.add_argument("--jitter", action="store_true", help="test-time interval jitter: δ ~ U{3..7} per policy call")
    ap.add_argument("--no-executor", action="store_true")
    add_table_lift_arg(ap)
    ap.add_argument("--seed", type=int, default=EVAL_SEED0)
    ap.add_argument("--option", action="append", default=[], type=sim.option_arg, metavar="KEY=VALUE")
    ap.add_argument("--instruction", default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--videos", type=int, default=0)
    ap.add_argument("--out", default=None, help="path prefix for .json/.md (default: <checkpoint>/eval_<task>_T<frames>_<cache>)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="scale of the flow's starting noise: 1 samples the learned distribution, 0 is deterministic")
    ap.add_argument("--fixed-noise", action="store_true", help="one noise draw per episode, reused by every chunk")
    ap.add_argument("--hide-state", action="store_true", help="mask the state tokens (default: only for a checkpoint trained without them)")
    ap.add_argument("--hold-until-turn", action="store_true",
                    help="the arms hold their start pose until the task lets the robot act (the shell game: from the "
                         "release on); the policy is still called, and caches, every interval")
    args = ap.parse_args(argv)
    if not Path(args.checkpoint, "config.json").exists():
        print(f"streampi eval: {args.checkpoint} is not a checkpoint directory", file=sys.stderr)
        return 2
    out = Path(args.out or Path(args.checkpoint) / f"eval_{args.task}_T{args.frames}_{args.cache}{'_jitter' if args.jitter else ''}")
    cfg = EvalConfig(args.checkpoint, args.task, episodes=args.episodes, frames=args.frames, interval=args.interval, cache=args.cache,
                     mode=args.mode, jitter=args.jitter, executor=not args.no_executor, seed=args.seed,
                     options=tuple(sorted(args.option)), instruction=args.instruction, table_lift=args.table_lift,
                     videos=args.videos, video_dir=str(out) + "_videos" if args.videos else None,
                     noise_scale=args.noise_scale, fixed_noise=args.fixed_noise,
                     hide_state=True if args.hide_state else trained_without_state(args.checkpoint),
                     hold_until_turn=args.hold_until_turn)
    result = evaluate(cfg, args.workers, progress=not args.no_progress)
    command = "streampi eval " + " ".join(argv)
    from streampi.bench.report import machine

    result["command"], result["machine"] = command, machine()
    out.parent.mkdir(parents=True, exist_ok=True)
    # the suffixes are appended, not swapped in: a prefix such as "run_ns0.5" keeps its ".5"
    out.parent.joinpath(out.name + ".json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    md = markdown(result, command)
    out.parent.joinpath(out.name + ".md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
