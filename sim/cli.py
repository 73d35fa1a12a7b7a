"""``streampi sim``: run a task with its scripted expert, save a video, or check success rates.

  streampi sim --list
  streampi sim --task shell_game --seed 3 --save episode.mp4 [--size 224] [--level touch]
  streampi sim --task shell_game --check 100     # expert, hold and zero-action policies, seeds 0..99
  streampi sim --task shell_game --check 30 --executor   # the expert behind the ChunkExecutor
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import sim
from sim import experts as E


def run_episode(env, policy: str = "expert", frames: list | None = None, size: int | None = None) -> bool:
    """Run one episode (already configured seed). ``policy``: "expert"; "hold" (keep the ready
    pose); "zero" (the all-zeros action: arms fold to the SDK zero pose, grippers closed).
    Returns whether the task succeeded at any step."""
    env.reset()
    ex = env.expert()
    ok = False
    while not env.done:
        if policy == "expert":
            action = ex.act(env.privileged(), 1)[0]
        else:
            action = E.ready_q14() if policy == "hold" else np.zeros(14)
        env.advance(action)
        ok = ok or env.success()
        if frames is not None:
            imgs = env.sim.render(size)
            frames.append(np.concatenate([imgs[c] for c in env.sim.config.cameras], axis=1))
    return ok


def save_video(path: str, frames: list[np.ndarray], fps: int = 30) -> None:
    import av

    h, w = frames[0].shape[:2]
    with av.open(path, "w") as out:
        stream = out.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
        for f in frames:
            out.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f[: h - h % 2, : w - w % 2]), format="rgb24")))
        out.mux(stream.encode(None))


def run_via_executor(env) -> bool:
    """The expert the way ``streampi record`` runs it: a 30-step chunk every 5 frames through the
    ``ChunkExecutor`` at 200 Hz (``streampi.data.rollout``)."""
    from streampi.data.record import expert_source
    from streampi.data.rollout import RolloutConfig
    from streampi.data.rollout import run_episode as rollout

    return rollout(env, expert_source(env, 30), RolloutConfig(max_frames=env.max_steps)).success


def check(task: str, n: int, options: dict, write: bool, executor: bool = False) -> int:
    env = sim.make(task, seed=0, image_size=32, **options)
    results = {}
    t0 = time.perf_counter()
    for policy in ("expert",) if executor else ("expert", "hold", "zero"):
        wins = []
        for seed in range(n):
            env.seed = seed
            try:
                wins.append(run_via_executor(env) if executor else run_episode(env, policy))
            except E.PlanningError as e:  # an expert that cannot plan counts as a failure, loudly
                print(f"seed {seed}: {policy} raised {e}", file=sys.stderr)
                wins.append(False)
        results[policy] = wins
    env.close()
    rows = [[task, env.level, p + (" via executor" if executor else ""), f"{sum(w)}/{n}", [i for i, ok in enumerate(w) if ok != (p == 'expert')][:20]]
            for p, w in results.items()]
    from streampi.bench import report

    table = report.format_table(["task", "level", "policy", "successes", "unexpected outcomes (first 20 seeds)"], rows)
    payload = {"task": task, "level": env.level, "options": options, "seeds": n, "via_executor": executor,
               "expert_successes": int(sum(results["expert"])),
               **{f"{p}_successes": int(sum(results[p])) for p in ("hold", "zero") if p in results},
               "expert_failed_seeds": [i for i, ok in enumerate(results["expert"]) if not ok],
               "seconds": round(time.perf_counter() - t0, 1)}
    suffix = ("" if not options else "_" + "_".join(f"{v}" for v in options.values())) + ("_executor" if executor else "")
    cmd = (f"streampi sim --task {task} --check {n}" + "".join(f" --{k} {v}" for k, v in options.items())
           + (" --executor" if executor else ""))
    if write:
        report.write(f"sim_check_{task}{suffix}", payload, table, cmd)
    else:
        print(table)
    return 0 if sum(results["expert"]) >= 0.95 * n else 1


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="streampi sim", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--list", action="store_true", help="list the tasks")
    ap.add_argument("--task", choices=sim.TASKS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--level", default=None, help="task difficulty level (see the task's docstring)")
    ap.add_argument("--swaps", default=None, help="shell_game: paper | easy | all")
    ap.add_argument("--save", metavar="MP4", help="write the episode's three camera views as a video")
    ap.add_argument("--size", type=int, default=224, help="image size for --save")
    ap.add_argument("--check", type=int, metavar="N", help="success of the expert, a hold and a zero-action policy on seeds 0..N-1")
    ap.add_argument("--executor", action="store_true", help="with --check: run the expert through the ChunkExecutor as streampi record does")
    ap.add_argument("--no-write", action="store_true", help="with --check: do not write docs/results")
    args = ap.parse_args(argv)
    if args.list:
        for name in sim.TASKS:
            try:
                cls = sim.task_class(name)
            except ImportError:
                print(f"{name:<15} (not implemented yet)")
                continue
            print(f"{name:<15} levels={','.join(cls.levels):<12} {cls.instruction}")
        return 0
    if not args.task:
        ap.error("--task is required (or --list)")
    options = {k: v for k, v in (("level", args.level), ("swaps", args.swaps)) if v is not None}
    if args.check:
        return check(args.task, args.check, options, not args.no_write, args.executor)
    env = sim.make(args.task, seed=args.seed, image_size=args.size, **options)
    frames: list[np.ndarray] | None = [] if args.save else None
    ok = run_episode(env, "expert", frames, args.size)
    print(f"{args.task} seed {args.seed}: {'success' if ok else 'failure'} after {env.steps} steps "
          f"({env.sim.time:.2f} s simulated); instruction: {env.instruction!r}")
    if args.save:
        save_video(args.save, frames)
        print(f"wrote {args.save} ({len(frames)} frames)")
    env.close()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
