"""``streampi record``: scripted demonstrations as a LeRobot v3.0 dataset.

    streampi record --task shell_game --episodes 200 --out data/shell_game --workers 2

Each episode runs the task's privileged scripted expert in-process, in lockstep with the
simulator, through the same loop and ``ChunkExecutor`` that evaluation uses
(``streampi.data.rollout``). Workers simulate episodes in parallel; the main process writes them
in seed order, so the dataset is the same for any number of workers. Episodes whose expert fails
are skipped (and counted). A crash keeps every episode written so far; ``--resume`` continues.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

import sim
from robot.executor.config import add_table_lift_arg
from sim.experts import PlanningError
from streampi.data.lerobot import Episode, LeRobotWriter
from streampi.data.rollout import RolloutConfig, run_episode
from streampi.types import ActionChunk


@dataclass(frozen=True)
class RecordJob:
    task: str
    seed: int
    image_size: int
    options: tuple[tuple[str, str], ...]  # task options, e.g. (("level", "touch"), ("swaps", "easy"))
    rollout: RolloutConfig
    horizon: int = 30
    instruction: str | None = None  # recorded task string (default: the env's instruction)
    keep_failed: bool = False  # also keep episodes the expert did not finish (tests, debugging)
    driver: "DriverSpec | None" = None  # a trained policy moves the arms, the expert labels (DAgger)


@dataclass(frozen=True)
class DriverSpec:
    """A checkpoint that drives the arms while the expert's chunks are recorded as labels."""

    checkpoint: str
    frames: int = 5
    cache: str = "sliding"


_DRIVERS: dict = {}  # DriverSpec -> StreamPolicy, one per worker process


def driver_source(spec: DriverSpec, seed: int):
    """The policy of ``spec`` as a chunk source, reset and seeded for episode ``seed``."""
    import torch

    from streampi.evaluate import load_policy

    if spec not in _DRIVERS:
        _DRIVERS[spec] = load_policy(spec.checkpoint, frames=spec.frames, cache=spec.cache)
    policy = _DRIVERS[spec]
    policy.reset()
    torch.manual_seed(seed)  # the flow-matching noise of this episode
    return policy.step


def expert_source(env, horizon: int):
    """A chunk source that asks the privileged expert for ``horizon`` targets."""
    expert = env.expert()
    if hasattr(expert, "reset"):
        expert.reset()

    def source(obs) -> ActionChunk:
        actions = np.asarray(expert.act(env.privileged(), horizon), np.float32)
        return ActionChunk(actions=actions, timestamp=obs.timestamp, source=f"expert:{env.name}")

    return source


def episode_info(env) -> dict:
    """Scalar facts about the episode worth keeping as metadata (never shown to the policy)."""
    info = {}
    for key in ("pattern", "level", "answer"):
        value = getattr(env, key, None)
        if isinstance(value, (int, float, str, bool, np.integer)):
            info[key] = value.item() if isinstance(value, np.integer) else value
    if hasattr(env, "pairs"):
        info["swaps"] = len(env.pairs)
    return info


def record_one(job: RecordJob) -> tuple[int, Episode | None, dict]:
    """Simulate one episode; returns (seed, episode or None if the expert failed, stats)."""
    env = sim.make(job.task, seed=job.seed, image_size=job.image_size, **dict(job.options))
    try:
        t = time.perf_counter()
        rollout = RolloutConfig(**{**asdict(job.rollout), "max_frames": job.rollout.max_frames or env.max_steps})
        driver = driver_source(job.driver, job.seed) if job.driver else None
        try:
            res = run_episode(env, expert_source(env, job.horizon), rollout, np.random.default_rng(job.seed), record=True, driver=driver)
        except PlanningError as e:  # dropped like any failed demonstration, and said why in the summary
            return job.seed, None, {"seconds": time.perf_counter() - t, "success": False, "error": str(e)}
        stats = {"seconds": time.perf_counter() - t, "frames": res.frames, "success": res.success, "rejected": res.rejected}
        if not res.success and not job.keep_failed and job.driver is None:  # a driven episode's labels are the expert's either way
            return job.seed, None, stats
        ep = Episode(
            images={cam: np.stack(frames) for cam, frames in res.images.items()},
            state=np.stack(res.states),
            action=np.stack(res.actions),
            task=job.instruction or env.instruction,
            extra={"seed": job.seed, "success": bool(res.success), "perturb_std": job.rollout.perturb_std,
                   "table_lift": job.rollout.table_lift, "table_lifts": res.table_lifts,
                   "driver": job.driver.checkpoint if job.driver else "expert", **episode_info(env)},
        )
        return job.seed, ep, stats
    finally:
        env.close()


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def record(task: str, episodes: int, out: str, workers: int = 1, seed: int = 0, image_size: int = 96, options: dict | None = None,
           rollout: RolloutConfig | None = None, codec: str = "libsvtav1", resume: bool = False, instruction: str | None = None,
           max_attempts: int | None = None, progress: bool = True, keep_failed: bool = False, crf: int = 30,
           driver: DriverSpec | None = None) -> dict:
    """Record ``episodes`` successful expert episodes (seeds ``seed, seed+1, ...``) into ``out``."""
    rollout = rollout or RolloutConfig(max_frames=0, stop_on_success=False)
    writer = LeRobotWriter(out, image_shape=(image_size, image_size), codec=codec, crf=crf, resume=resume)
    done_seeds = {e.get("extra/seed") for e in writer.episode_rows}
    need = episodes - writer.num_episodes  # a resumed dataset may already be complete: then nothing is recorded
    max_attempts = max_attempts or 2 * episodes + 10
    seeds = (s for s in range(seed, seed + max_attempts) if s not in done_seeds) if need > 0 else iter(())
    opts = tuple(sorted((options or {}).items()))
    jobs = (RecordJob(task, s, image_size, opts, rollout, instruction=instruction, keep_failed=keep_failed, driver=driver) for s in seeds)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, initial=writer.num_episodes, desc=f"record {task}", unit="ep", dynamic_ncols=True)
    failed, planning_errors, sim_seconds, t0 = [], {}, 0.0, time.time()
    pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker) if workers > 1 and need > 0 else None
    caller_threads = None  # in-process driving borrows the caller's torch threads and gives them back
    if pool is None and driver is not None:
        import torch

        caller_threads = torch.get_num_threads()
        _init_worker()  # one thread for the driver's policy here too: torch's default thrashes beside other jobs
    try:
        results = pool.imap(record_one, jobs) if pool else map(record_one, jobs)
        for s, ep, stats in results:
            sim_seconds += stats["seconds"]
            if ep is None:
                failed.append(s)
                if "error" in stats:
                    planning_errors[s] = stats["error"]
            else:
                writer.add_episode(ep)
                if bar is not None:
                    bar.update(1)
            if writer.num_episodes >= episodes or len(failed) + writer.num_episodes >= max_attempts:
                break
    finally:
        if pool:
            pool.terminate()
        if caller_threads is not None:
            torch.set_num_threads(caller_threads)
        if bar is not None:
            bar.close()
    summary = {"task": task, "episodes": writer.num_episodes, "frames": writer.num_frames, "failed_seeds": failed,
               "planning_errors": planning_errors,
               "wall_s": round(time.time() - t0, 1), "sim_s": round(sim_seconds, 1), "out": out, "options": dict(opts),
               "perturb_std": rollout.perturb_std, "driver": driver.checkpoint if driver else None}
    if writer.num_episodes < episodes:
        print(f"warning: only {writer.num_episodes} of {episodes} episodes succeeded within {max_attempts} seeds", file=sys.stderr)
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="streampi record", description=__doc__.splitlines()[0])
    ap.add_argument("--task", required=True)
    ap.add_argument("--episodes", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="first episode seed (then seed+1, ...)")
    ap.add_argument("--image-size", type=int, default=96)
    ap.add_argument("--option", action="append", default=[], type=sim.option_arg, metavar="KEY=VALUE",
                    help="task option, e.g. level=touch, swaps=easy")
    ap.add_argument("--interval", type=int, default=5, help="frames between expert re-plans")
    ap.add_argument("--no-executor", action="store_true", help="send targets straight to env.step instead of the ChunkExecutor")
    ap.add_argument("--perturb-std", type=float, default=0.0,
                    help="noise injection: the arms execute the expert's chunks plus a slow random joint offset of this std [rad] "
                         "while the labels stay the expert's (DART-style; 0 = off)")
    ap.add_argument("--perturb-gripper-std", type=float, default=0.002, help="the same for the grippers [m]")
    add_table_lift_arg(ap)
    ap.add_argument("--driver", metavar="CHECKPOINT", default=None,
                    help="DAgger: this policy moves the arms, the expert's chunks are recorded as labels (episodes kept whatever the outcome)")
    ap.add_argument("--hold-until-turn", action="store_true",
                    help="the arms hold their start pose until the task lets the robot act (with --driver: the driver "
                         "moves them only from then on; the expert never acts before it anyway)")
    ap.add_argument("--driver-frames", type=int, default=5)
    ap.add_argument("--driver-cache", default="sliding", choices=["sliding", "tumbling"])
    ap.add_argument("--codec", default="libsvtav1", choices=["libsvtav1", "libx264"])
    ap.add_argument("--crf", type=int, default=30, help="video quality (lower = closer to the rendered frames; 0 = lossless luma with x264)")
    ap.add_argument("--instruction", default=None, help="task string stored in the dataset (default: the env's instruction)")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    options = dict(args.option)
    rollout = RolloutConfig(max_frames=0, interval=args.interval, executor=not args.no_executor, stop_on_success=False,
                            perturb_std=args.perturb_std, perturb_gripper_std=args.perturb_gripper_std, table_lift=args.table_lift,
                            hold_until_turn=args.hold_until_turn)
    summary = record(args.task, args.episodes, args.out, args.workers, args.seed, args.image_size, options, rollout,
                     args.codec, args.resume, args.instruction, crf=args.crf,
                     driver=DriverSpec(args.driver, args.driver_frames, args.driver_cache) if args.driver else None)
    print(summary)
    return 0 if summary["episodes"] >= args.episodes else 1
