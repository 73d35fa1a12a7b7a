"""``streampi bench latency``: per-step latency of ``StreamPolicy`` vs the number of frames T,
streaming (encode only the new unit) vs window recompute, for both cache policies -- the paper's
Table "inference time of different streaming frames", measured side by side with its baseline.

    streampi bench latency                                   # tiny: T in 1,3,5,8,10, 20 trials
    streampi bench latency --presets small --trials 3 --frames 1,10 --caches sliding --warmup 0
    streampi bench latency --presets tiny --trials 2 --frames 1,3 --out /tmp/r   # smoke run

What one sample is:
- ``sliding``: one ``step()`` with the window full (T units visible to the model);
- ``tumbling``: one whole cycle of T steps (the window grows 1..T, then is flushed); the headline
  number is the step that sees the full window, ``cycle`` is the mean over the cycle (what the
  robot gets on average), ``by_fill`` the mean per window size.
Trials run round-robin over all configurations (one sample of each per round), so a change of the
machine's load during the run hits every configuration alike and ratios stay comparable.
Encode/denoise split: ``ActionChunk.timings`` (the policy's own timers, synced on CUDA); ``step``
is this module's wall clock around ``policy.step``. Memory is measured in a separate untimed pass
(an RSS-sampling thread on CPU, ``torch.cuda.max_memory_allocated`` on CUDA).
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any

import numpy as np
import torch

from streampi.bench import report
from streampi.bench.stats import RssPeak, loadavg, summary
from streampi.model import StreamPI, preset
from streampi.policy import CACHES, MODES, StreamPolicy
from streampi.types import CAMERAS, STATE_DIM, Observation

PAPER_MS = {1: 94.4, 3: 97.9, 5: 103.6, 8: 110.9, 10: 117.9}  # RTX 4090, pi0.5 3B, streaming
TARGET_STREAM_RATIO = 1.10  # step(T=10) / step(T=1), streaming
TARGET_RECOMPUTE_RATIO = 4.0  # recompute / stream at T=10
TIMING_KEYS = ("preprocess_s", "encode_s", "denoise_s")


@dataclasses.dataclass
class Case:
    preset: str
    frames: int
    cache: str
    mode: str
    policy: StreamPolicy
    samples: list[dict[str, float]] = dataclasses.field(default_factory=list)  # one per step

    @property
    def name(self) -> str:
        return f"{self.preset}/{self.cache}/{self.mode}/T={self.frames}"

    def trial(self, frames: "Frames") -> None:
        """One sample: a step (sliding) or a whole cycle of T steps (tumbling); records every step."""
        for _ in range(self.frames if self.cache == "tumbling" else 1):
            obs = frames.next()
            c0, t0 = time.thread_time(), time.perf_counter()
            chunk = self.policy.step(obs)
            wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
            self.samples.append({"fill": len(chunk.cache_frames), "step_s": wall, "step_cpu_s": cpu,
                                 **{k: chunk.timings[k] for k in TIMING_KEYS}})

    def warm_up(self, frames: "Frames", extra: int) -> None:
        """Fill the window (sliding) or run whole cycles (tumbling), leaving the next step at a cycle start."""
        self.policy.reset()
        steps = self.frames * max(1, extra) if self.cache == "tumbling" else self.frames + extra
        for _ in range(steps):
            self.policy.step(frames.next())


class Frames:
    """A few random observations at the model's image size, cycled with increasing timestamps."""

    def __init__(self, image_size: int, seed: int = 0, n: int = 4) -> None:
        rng = np.random.default_rng(seed)
        self.obs = [{c: rng.integers(0, 256, (image_size, image_size, 3), dtype=np.uint8) for c in CAMERAS}
                    for _ in range(n)]
        self.state = rng.uniform(-0.5, 0.5, (n, STATE_DIM)).astype(np.float32)
        self.i = 0

    def next(self) -> Observation:
        k = self.i % len(self.obs)
        self.i += 1
        return Observation(self.obs[k], self.state[k], "pick up the cup and place it in the bowl", self.i / 30.0)


def cache_bytes(model: StreamPI, frames: int, unit_len: int | None = None) -> dict[str, int]:
    """KV-cache sizes: per frame (unit) and the whole preallocated cache for T frames.

    ``unit_len``: the policy's rows per unit (packed prompt), default the padded config.unit_len."""
    c = model.config
    b = c.backbone
    elem = model.vision_proj.weight.element_size()
    row = b.depth * b.kv_heads * b.head_dim * elem  # one token's K (or V) over all layers
    cache = model.new_cache(1, frames, unit_len=unit_len)
    U = cache.unit_len
    allocated = sum(t.numel() * t.element_size() for t in (cache.k_raw, cache.k, cache.v, cache.valid, cache.block, cache.pos))
    return {
        "tokens_per_frame": U,
        "padded_tokens_per_frame": c.unit_len,  # with the prompt padded to max_prompt_len
        "kv_bytes_per_frame": 2 * row * U,  # rotated K + V, what a usual KV cache holds
        "cache_bytes_per_frame": 3 * row * U,  # + K before RoPE (kept for exact re-basing)
        "cache_bytes_allocated": int(allocated),  # T frames + the action rows + masks/positions
    }


def measure_memory(case: Case, frames: Frames, device: torch.device) -> dict[str, int]:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
        before = torch.cuda.memory_allocated(device)
        case.trial(frames)
        case.samples.pop()  # untimed pass: keep only timed samples
        return {"cuda_allocated_bytes": int(before), "cuda_peak_bytes": int(torch.cuda.max_memory_allocated(device))}
    n = len(case.samples)
    with RssPeak() as peak:
        case.trial(frames)
    del case.samples[n:]
    return {"rss_before_bytes": peak.before, "rss_peak_bytes": peak.peak, "step_rss_growth_bytes": peak.peak - peak.before}


def profile(case: Case, frames: Frames, steps: int) -> str:
    """torch.profiler operator table (self time) over ``steps`` steps of a warmed-up case."""
    from torch.profiler import ProfilerActivity, profile as tprofile

    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if case.policy.device.type == "cuda" else [])
    n = len(case.samples)
    with tprofile(activities=acts) as prof:
        for _ in range(steps):
            case.trial(frames)
    del case.samples[n:]
    key = "self_cuda_time_total" if case.policy.device.type == "cuda" else "self_cpu_time_total"
    return prof.key_averages().table(sort_by=key, row_limit=15)


def _ms(samples: list[dict], key: str) -> dict:
    return summary([s[key] for s in samples])


def result(case: Case, model: StreamPI) -> dict[str, Any]:
    full = [s for s in case.samples if s["fill"] == case.frames]
    out: dict[str, Any] = {
        "preset": case.preset, "frames": case.frames, "cache": case.cache, "mode": case.mode,
        "trials": len(full),
        "step_ms": _ms(full, "step_s"),
        "step_cpu_ms": _ms(full, "step_cpu_s"),
        "preprocess_ms": _ms(full, "preprocess_s"),
        "encode_ms": _ms(full, "encode_s"),
        "denoise_ms": _ms(full, "denoise_s"),
        "cycle_ms": _ms(case.samples, "step_s"),
        "by_fill_ms": {str(k): float(np.mean([s["step_s"] for s in case.samples if s["fill"] == k]) * 1e3)
                       for k in sorted({s["fill"] for s in case.samples})},
        **cache_bytes(model, case.frames, case.policy._cache.unit_len),
    }
    return out


def ratios(results: list[dict], presets: list[str], frames: list[int], metric: str = "step_ms", stat: str = "mean") -> list[dict]:
    """The two target ratios per preset and cache policy (T_lo = smallest T, T_hi = largest)."""
    lo, hi = min(frames), max(frames)
    out = []
    pick = {(r["preset"], r["cache"], r["mode"], r["frames"]): r[metric][stat] for r in results}
    for p in presets:
        for cache in CACHES:
            s_lo, s_hi = pick.get((p, cache, "stream", lo)), pick.get((p, cache, "stream", hi))
            r_hi = pick.get((p, cache, "recompute", hi))
            if s_lo is None or s_hi is None:
                continue
            row = {"preset": p, "cache": cache, "t_lo": lo, "t_hi": hi, "metric": f"{metric} {stat}",
                   "stream_ratio": s_hi / s_lo, "stream_target": TARGET_STREAM_RATIO,
                   "stream_met": s_hi / s_lo <= TARGET_STREAM_RATIO}
            if r_hi is not None:
                row.update(recompute_ratio=r_hi / s_hi, recompute_target=TARGET_RECOMPUTE_RATIO,
                           recompute_met=r_hi / s_hi >= TARGET_RECOMPUTE_RATIO)
            out.append(row)
    return out


def table(results: list[dict], metric: tuple[str, str] = ("step_ms", "mean")) -> str:
    m, s = metric
    base = {(r["preset"], r["cache"], r["mode"]): r[m][s] for r in results if r["frames"] == min(x["frames"] for x in results)}
    rows = []
    for r in results:
        st, enc, den = r["step_ms"], r["encode_ms"], r["denoise_ms"]
        rel = r[m][s] / base[(r["preset"], r["cache"], r["mode"])] if (r["preset"], r["cache"], r["mode"]) in base else float("nan")
        mem = r.get("memory", {})
        peak = mem.get("cuda_peak_bytes", mem.get("step_rss_growth_bytes"))
        rows.append([r["preset"], r["cache"], r["mode"], r["frames"], r["trials"],
                     f"{st['mean']:.1f} ± {st['std']:.1f}", f"{st['median']:.1f}", f"{r['step_cpu_ms']['median']:.1f}",
                     f"{enc['mean']:.1f}", f"{den['mean']:.1f}",
                     f"{r['cycle_ms']['mean']:.1f}", f"{rel:.2f}", PAPER_MS.get(r["frames"], "") if r["mode"] == "stream" else "",
                     f"{r['kv_bytes_per_frame'] / 1024:.0f}", "" if peak is None else f"{peak / 2**20:.1f}"])
    return report.format_table(
        ["preset", "cache", "mode", "T", "n", "step ms (mean ± std)", "median", "CPU ms (median)", "encode ms", "denoise ms", "cycle ms",
         f"× T_min ({m.replace('_ms', '')} {s})", "paper ms", "KV KiB/frame", "peak MiB"], rows)


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="streampi bench latency", description=__doc__.split("\n")[0])
    p.add_argument("--presets", default="tiny", help="comma-separated model presets (random weights)")
    p.add_argument("--frames", default="1,3,5,8,10", help="comma-separated T values")
    p.add_argument("--caches", default=",".join(CACHES))
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--trials", type=int, default=20, help="timed samples per configuration (rounds)")
    p.add_argument("--warmup", type=int, default=1, help="extra warm-up steps (sliding) / cycles (tumbling, min 1)")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (0: leave the default)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--dtype", choices=("float32", "bfloat16"), default="float32")
    p.add_argument("--profile-steps", type=int, default=3, help="profiled steps per profiled case (0: none)")
    p.add_argument("--no-memory", action="store_true", help="skip the memory pass")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-pack", action="store_true", help="pad every unit's prompt to max_prompt_len (the layout before packing)")
    p.add_argument("--name", default=None, help="results file name (default latency_<presets>)")
    p.add_argument("--out", default=None, help="results directory (default docs/results)")
    args = p.parse_args(argv)
    args.presets = [s for s in args.presets.split(",") if s]
    args.frames = sorted({int(s) for s in args.frames.split(",") if s})
    args.caches = [s for s in args.caches.split(",") if s]
    args.modes = [s for s in args.modes.split(",") if s]
    for name, values, allowed in (("caches", args.caches, CACHES), ("modes", args.modes, MODES)):
        bad = set(values) - set(allowed)
        if bad:
            p.error(f"--{name}: unknown {sorted(bad)}; choose from {allowed}")
    if not args.frames or min(args.frames) < 1 or args.trials < 1:
        p.error("--frames must be positive integers and --trials >= 1")
    return args


def main(argv: list[str]) -> int:
    args = parse(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    dtype = getattr(torch, args.dtype)
    load_start, t_start = loadavg(), time.monotonic()
    results, profiles, rng = [], {}, np.random.default_rng(args.seed)
    for name in args.presets:
        torch.manual_seed(args.seed)
        model = StreamPI(preset(name)).to(device=device, dtype=dtype).eval()
        frames = Frames(model.config.vision.image_size, args.seed)
        cases = [Case(name, T, cache, mode, StreamPolicy(model, frames=T, cache=cache, mode=mode, seed=args.seed,
                                                                pack_prompt=not args.no_pack))
                 for cache in args.caches for mode in args.modes for T in args.frames]
        for case in cases:
            case.warm_up(frames, args.warmup)
        for n in range(args.trials):  # round-robin: one sample of every case per round
            for i in rng.permutation(len(cases)):
                cases[i].trial(frames)
            print(f"{name}: round {n + 1}/{args.trials} done ({time.monotonic() - t_start:.0f} s)", flush=True)
        for case in cases:
            res = result(case, model)
            if not args.no_memory:
                res["memory"] = measure_memory(case, frames, device)
            results.append(res)
        if args.profile_steps:
            by = {(c.cache, c.mode, c.frames): c for c in cases}
            cache0 = "sliding" if "sliding" in args.caches else args.caches[0]
            for key in ((cache0, "stream", min(args.frames)), (cache0, "stream", max(args.frames)),
                        (cache0, "recompute", max(args.frames))):
                if key in by:
                    profiles[by[key].name] = profile(by[key], frames, args.profile_steps)
        del cases, model
    # On a shared CPU, wall time mostly measures how often the process was descheduled; with one
    # torch thread the step's own CPU time (thread_time) is the load-robust cost. Both are reported.
    metrics = [("step_ms", "mean"), ("step_ms", "median")]
    if device.type == "cpu" and torch.get_num_threads() == 1:
        metrics.append(("step_cpu_ms", "median"))
    by_metric = {f"{m} {s}": ratios(results, args.presets, args.frames, m, s) for m, s in metrics}
    headline = f"{metrics[-1][0]} {metrics[-1][1]}"
    checks = by_metric[headline]
    text = table(results, metrics[-1]) + "\n"
    for label, rows in by_metric.items():
        for c in rows:
            text += (f"\n[{label}{' (headline)' if label == headline else ''}] {c['preset']}/{c['cache']}: "
                     f"stream T={c['t_hi']}/T={c['t_lo']} = {c['stream_ratio']:.2f} "
                     f"(target <= {c['stream_target']:.2f}: {'met' if c['stream_met'] else 'MISSED'})")
            if "recompute_ratio" in c:
                text += (f"; recompute/stream at T={c['t_hi']} = {c['recompute_ratio']:.2f} "
                         f"(target >= {c['recompute_target']:.1f}: {'met' if c['recompute_met'] else 'MISSED'})")
    payload = {
        "presets": args.presets, "frames": args.frames, "caches": args.caches, "modes": args.modes,
        "trials": args.trials, "warmup": args.warmup, "threads": torch.get_num_threads(), "device": str(device),
        "dtype": args.dtype, "pack_prompt": not args.no_pack, "loadavg_start": load_start, "loadavg_end": loadavg(),
        "wall_s": time.monotonic() - t_start, "paper_ms": {str(k): v for k, v in PAPER_MS.items()},
        "results": results, "targets": checks, "targets_metric": headline, "targets_by_metric": by_metric,
        "profiles": profiles,
    }
    name = args.name or "latency_" + "-".join(args.presets)
    report.write(name, payload, text, " ".join(["streampi bench latency", *argv]), out_dir=args.out)
    return 0
