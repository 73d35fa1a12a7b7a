"""``streampi bench executor``: ChunkExecutor compute time per tick and 200 Hz loop jitter.

1. Compute: ticks as fast as possible while 30 Hz chunks (H=50) stream in every 0.1 s, in closed
   loop with an ideal arm; per-tick and per-submit wall time (submit without the collision check,
   with it as it runs by default: the knots due within ``collision_lead``, and with
   ``collision_eager``: every knot of the chunk).
2. Real time: a fixed-rate loop doing real ticks, for each sleep strategy:
   ``sleep`` = time.sleep() until the deadline; ``sleep+spin`` = sleep until ``spin`` seconds
   before it, then busy-wait (the OS wakes a sleeper up to ~1 ms late; the spin absorbs that).
   Period error = |actual period - nominal|; lateness = how far after its deadline a tick began.
   Deadlines advance by whole periods (no drift); a tick later than a full period is an overrun.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from robot.executor import ChunkExecutor, ExecutorConfig
from robot.executor.timing import request_realtime_priority, sleep_until
from robot.piper import params
from streampi.bench import report
from streampi.types import ActionChunk

HOME = np.tile(np.append(params.HOME_QPOS, 0.03), 2)


def _wave(t: float) -> np.ndarray:
    q = HOME.copy()
    q[0] += 0.5 * np.sin(np.pi * t)
    q[7 + 3] += 0.4 * np.sin(4.0 * t)
    q[6] = 0.035 + 0.02 * np.sin(1.3 * t)
    return q


def _chunk(t_obs: float, horizon: int = 50, dt: float = 1 / 30, t0: float = 0.0) -> ActionChunk:
    """A chunk of the reference from observation time ``t_obs`` (the reference starts at ``t0``)."""
    acts = np.stack([_wave(t_obs - t0 + i * dt) for i in range(horizon)]).astype(np.float32)
    return ActionChunk(acts, t_obs, dt, source="bench")


def _pct(x: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(x, dtype=np.float64) * 1e3  # -> ms
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def compute_time(ticks: int, hz: float) -> dict:
    ex = ChunkExecutor(ExecutorConfig(control_hz=hz, check_collisions=False))
    period = 1.0 / hz
    q = ex.tick(0.0, _wave(0.0))
    tick_s, tick_cpu, submit_s = [], [], []
    for k in range(1, ticks):
        t = k * period
        if k % int(round(0.1 * hz)) == 0:
            c = _chunk(t - 0.05)
            t0 = time.perf_counter()
            ex.submit(c)
            submit_s.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.thread_time()
        q = ex.tick(t, q)
        tick_s.append(time.perf_counter() - t0)
        tick_cpu.append(time.thread_time() - c0)  # CPU time: unaffected by preemption
    assert ex.counters["accepted"] == len(submit_s), ex.counters
    out = {"tick": _pct(tick_s), "tick_cpu": _pct(tick_cpu), "submit": _pct(submit_s)}
    # submit including the arm-arm / arm-table check (Pinocchio + coal): default, then every knot
    for key, eager in (("submit_with_collision_check", False), ("submit_with_eager_collision_check", True)):
        ex_c = ChunkExecutor(ExecutorConfig(control_hz=hz, collision_eager=eager))
        ex_c.tick(0.0, _wave(0.0))
        coll_s = []
        for i in range(20):
            c = _chunk(0.0)
            t0 = time.perf_counter()
            ex_c.submit(c, now=0.0)
            coll_s.append(time.perf_counter() - t0)
        assert ex_c.counters["accepted"] == len(coll_s), ex_c.counters
        out[key] = _pct(coll_s)
        out[key.replace("submit_with_", "knots_in_")] = ex_c.counters["collision_knots_checked"] / len(coll_s)
        out["collision_check"] = ex_c.status()["collision_check"]
    return out


def realtime_loop(seconds: float, hz: float, strategy: str, spin: float) -> dict:
    ex = ChunkExecutor(ExecutorConfig(control_hz=hz, check_collisions=False))
    period = 1.0 / hz
    t_start = time.monotonic()
    q = ex.tick(t_start, _wave(0.0))
    starts, work, late = [], [], []
    overruns = 0
    deadline = t_start + period
    next_chunk = t_start + 0.1
    n = int(seconds * hz)
    for _ in range(n):
        now = sleep_until(deadline, spin if strategy == "sleep+spin" else 0.0)
        starts.append(now)
        late.append(now - deadline)
        if now >= next_chunk:  # a 10 Hz policy, 50 ms latency
            ex.submit(_chunk(now - 0.05, t0=t_start), now=now)
            next_chunk += 0.1
        t0 = time.perf_counter()
        q = ex.tick(now, q)
        work.append(time.perf_counter() - t0)
        deadline += period
        if time.monotonic() > deadline:  # missed the next deadline entirely: skip it, keep the grid
            overruns += 1
            deadline += period * np.ceil((time.monotonic() - deadline) / period)
    periods = np.diff(starts)
    err = np.abs(periods - period)
    out = {"strategy": strategy, "ticks": n, "period_error": _pct(err), "lateness": _pct(np.maximum(late, 0.0)),
           "tick_work": _pct(work), "overruns": overruns, "mean_period_ms": float(periods.mean() * 1e3),
           "executor_counters": dict(ex.counters)}
    # the loop must have been tracking real chunks, not holding
    assert ex.counters["accepted"] >= int(seconds * 10) - 2, ex.counters
    if strategy != "sleep":
        out["spin_ms"] = spin * 1e3
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="streampi bench executor", description=__doc__.split("\n")[0])
    ap.add_argument("--hz", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=10.0, help="per real-time strategy")
    ap.add_argument("--ticks", type=int, default=4000, help="compute-time ticks")
    ap.add_argument("--spin", type=float, default=0.0015, help="busy-wait this long before each deadline [s]")
    ap.add_argument("--realtime", action="store_true", help="also run the loops under SCHED_FIFO (needs privileges)")
    ap.add_argument("--out", default=None, help="results directory (default docs/results)")
    args = ap.parse_args(argv)

    comp = compute_time(args.ticks, args.hz)
    loops = []
    for lp in (realtime_loop(args.seconds, args.hz, s, args.spin) for s in ("sleep", "sleep+spin")):
        loops.append({**lp, "scheduler": "default"})
    sched = "default"
    if args.realtime:  # the same loops again with a real-time priority, if the OS grants it
        sched = request_realtime_priority()
        if sched.startswith("SCHED_FIFO"):
            for lp in (realtime_loop(args.seconds, args.hz, s, args.spin) for s in ("sleep", "sleep+spin")):
                loops.append({**lp, "scheduler": sched})
    load = os.getloadavg()
    def row(name: str, key: str, note: str) -> list[str]:
        return [name, f"{comp[key]['p50_ms']:.3f}", f"{comp[key]['p99_ms']:.3f}", f"{comp[key]['max_ms']:.3f}", note]

    rows = [
        row("tick compute", "tick", "wall"),
        row("tick CPU time", "tick_cpu", "thread_time"),
        row("submit (H=50)", "submit", ""),
        row("submit + collision check (default)", "submit_with_collision_check",
            f"{comp['knots_in_collision_check']:.0f} knots checked in submit"),
        row("submit + collision check (eager)", "submit_with_eager_collision_check",
            f"{comp['knots_in_eager_collision_check']:.0f} knots checked in submit"),
    ]
    for lp in loops:
        pe = lp["period_error"]
        rows.append([f"{args.hz:.0f} Hz period error, {lp['strategy']}, {lp['scheduler']}", f"{pe['p50_ms']:.3f}", f"{pe['p99_ms']:.3f}",
                     f"{pe['max_ms']:.3f}", f"overruns {lp['overruns']}/{lp['ticks']}"])
    table = report.format_table(["what [ms]", "p50", "p99", "max", "note"], rows)
    table += f"\n\nreal-time priority: {sched}; load average after the run: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores"
    best = min(lp["period_error"]["p99_ms"] for lp in loops)
    table += f"\ntarget p99 period error <= 1 ms: {'met' if best <= 1.0 else 'NOT met'} (best p99 {best:.3f} ms)"
    payload = {"hz": args.hz, "scheduler": sched, "loadavg": list(load), "compute": comp, "loops": loops,
               "target_p99_period_error_ms": 1.0, "target_met": best <= 1.0}
    command = "streampi bench executor " + " ".join(argv)
    report.write("executor", payload, table, command.strip(), out_dir=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
