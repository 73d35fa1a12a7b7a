"""``streampi bench sim``: wall time per ``TaskEnv.step()`` (1/30 s of physics at 500 Hz plus the
three camera renders), split into physics and rendering, at 96 px and 224 px.

The episode is driven by the task's scripted expert so contacts and motion are realistic.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

import sim
from streampi.bench import report


def measure(task: str, size: int, steps: int) -> dict:
    env = sim.make(task, seed=0, image_size=size)
    env.reset()
    ex = env.expert()
    physics, render, total = [], [], []
    for _ in range(steps):
        if env.done:
            env.reset()
            ex = env.expert()
        action = ex.act(env.privileged(), 1)[0]
        t0 = time.perf_counter()
        env.advance(action)
        t1 = time.perf_counter()
        env.observation()
        t2 = time.perf_counter()
        physics.append(t1 - t0)
        render.append(t2 - t1)
        total.append(t2 - t0)
    env.close()
    ms = lambda xs: float(np.median(xs) * 1000)  # noqa: E731
    return {"task": task, "size": size, "steps": steps, "step_ms_median": ms(total),
            "step_ms_p90": float(np.percentile(total, 90) * 1000), "physics_ms": ms(physics), "render_ms": ms(render)}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="streampi bench sim")
    ap.add_argument("--task", default="shell_game", choices=sim.TASKS)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--sizes", default="96,224")
    ap.add_argument("--out", default=None, help="results directory (default docs/results)")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()[0]
    rows, results = [], []
    for size in (int(s) for s in args.sizes.split(",")):
        r = measure(args.task, size, args.steps)
        results.append(r)
        rows.append([r["task"], f"{size} px x3", round(r["step_ms_median"], 2), round(r["step_ms_p90"], 2),
                     round(r["physics_ms"], 2), round(r["render_ms"], 2)])
    table = report.format_table(["task", "cameras", "step ms (median)", "step ms (p90)", "physics ms", "render ms"], rows)
    load = (load_before, os.getloadavg()[0])
    table += ("\n\ntarget: <= 15 ms per step with three 96 px cameras (gym-aloha: ~280 ms here)"
              f"\n1-min load average before/after: {load[0]:.1f} / {load[1]:.1f} (rendering is Mesa on the CPU: "
              "it slows down when other processes use the cores)")
    report.write("sim", {"results": results, "target_ms_96px": 15.0, "load_average": load}, table,
                 f"streampi bench sim --task {args.task} --steps {args.steps} --sizes {args.sizes}",
                 out_dir=args.out)
    return 0
