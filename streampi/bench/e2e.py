"""``streampi bench e2e``: reaction latency in the running stack (supervisor, real Zenoh, one OS
process per node): camera stamp -> chunk published -> first executor command computed from it,
and the age of the observation behind every command the arm executes.

    streampi bench e2e                               # tiny random-weight policy, δ in 1,3,5
    streampi bench e2e --deltas 5 --duration 10 --out /tmp/r
    streampi bench e2e --checkpoint checkpoints/shell_game --frames 5 --cache sliding

Stack: ``sim`` (MuJoCo in real time, three cameras, stamps each frame at render time) ->
``policy`` (StreamPolicy every δ frames) -> ``executor`` (ChunkExecutor at 200 Hz) -> ``sim``.
A probe (a Zenoh client in this process) records chunks, the left arm's commands and frames.
All stamps are this host's monotonic clock. The executor node labels each command with the
policy seq and observation stamp of the newest chunk in its plan (``JointCommand.chunk_seq``,
read before the tick, so a command is never credited to a chunk it was not computed from).

Per chunk: ``reaction = first command labelled with it - its camera stamp``, split into
``capture -> step start`` (waiting for the step, incl. frame transport), ``step`` (the policy's
total_s), ``publish -> first command`` (chunk transport + executor submit + wait for the tick).
Per command: ``age = command time - stamp of the observation behind it``; it grows between chunks,
so it depends on the inference interval δ (one row per δ).
Executor loop in the stack: the period error |actual - nominal period| of its scheduled 200 Hz
ticks (from ``executor/status``, which lists them per status), and the collision-checked knots
per accepted chunk.

Without ``--checkpoint`` a random tiny model is saved to a temporary directory with action
normalization stats centred on the PiPER home pose (±0.02 rad), so its chunks are safe and
accepted; latency does not depend on the weights.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from streampi.bench import report
from streampi.bench.stats import loadavg, summary
from streampi.types import CONTROL_HZ, STATE_DIM

TARGET_P50_MS = 60.0
# Per-chunk stage timers (ActionChunk.timings keys) -> names in the JSON, in pipeline order:
# render + publish + transport of the last view used, its wait in the node, the policy step's parts.
STAGES = {"capture_to_receive_s": "capture -> last view received", "receive_to_step_s": "received -> step start",
          "preprocess_s": "preprocess", "encode_s": "encode", "denoise_s": "denoise"}
STACK = """\
robot = "{robot}"
[[node]]
name = "sim"
args = ["--task", "{task}", "--image-size", "{image_size}", "--fps", "{fps}", "--no-auto-reset"]
restart = "no"
env = {{ OMP_NUM_THREADS = "1" }}
[[node]]
name = "policy"
args = ["--policy", "{policy}", "--frames", "{frames}", "--cache", "{cache}", "--mode", "{mode}",
        "--delta", "{delta}", "--threads", "{threads}", "--cpu", "{policy_cpu}", "--wake", "{wake}",
        "--clock-camera", "{clock_camera}"]
restart = "no"
env = {{ OMP_NUM_THREADS = "{threads}" }}
[[node]]
name = "executor"
args = ["--hz", "{hz}"{executor_extra}]
restart = "no"
env = {{ OMP_NUM_THREADS = "1" }}
"""


def prompt_len_for(task: str, preset_name: str) -> int | None:
    """A max_prompt_len that holds ``task``'s instruction, or None when the preset's already does."""
    import sim
    from streampi.model import preset
    from streampi.model.prompt import PromptBuilder

    env = sim.make(task)
    instruction = env.instruction
    env.close()
    have = preset(preset_name).max_prompt_len
    need = len(PromptBuilder(preset(preset_name, max_prompt_len=4096)).ids(instruction, np.zeros(STATE_DIM)))
    return None if need <= have else -(-need // 16) * 16


def random_checkpoint(directory: Path, preset_name: str = "tiny", seed: int = 0, **overrides: Any) -> Path:
    """A random-weight checkpoint whose chunks stay within ±0.02 rad of the home pose."""
    import torch

    from robot.piper.params import HOME_QPOS
    from streampi import checkpoint
    from streampi.model import StreamPI, preset

    torch.manual_seed(seed)
    model = StreamPI(preset(preset_name, **overrides))
    home = np.concatenate([HOME_QPOS, [0.035]] * 2)  # (14,) joints + gripper per arm
    spread = np.tile(np.append(np.full(6, 0.02), 0.005), 2)
    stats = {"state": {"q01": (home - 1.0).tolist(), "q99": (home + 1.0).tolist()},
             "actions": {"q01": (home - spread).tolist(), "q99": (home + spread).tolist()}}
    for s in stats.values():
        s["mean"], s["std"] = [0.0] * STATE_DIM, [1.0] * STATE_DIM
    return checkpoint.save(directory, model, stats, extra={"note": "random weights, for streampi bench e2e"})


def analyse(chunks: list[tuple[float, Any]], commands: list[Any], frames: list[Any], t0: float, t1: float) -> dict:
    """Latency figures from what the probe recorded between t0 and t1 (probe arrival times)."""
    first_cmd: dict[int, float] = {}
    ages = []
    for c in commands:
        if c.chunk_seq is None or not t0 <= c.timestamp <= t1:
            continue
        first_cmd.setdefault(c.chunk_seq, c.timestamp)
        ages.append(c.timestamp - c.chunk_stamp)
    frame_stamps = np.array(sorted(f.timestamp for f in frames))
    reaction, wait, step, out, behind, missing = [], [], [], [], [], 0
    stages: dict[str, list[float]] = {k: [] for k in STAGES}
    for arrived, ch in chunks:
        if not t0 <= ch.sent <= t1 - 0.5:  # leave time for the command after the last chunk
            continue
        if ch.seq not in first_cmd:
            missing += 1
            continue
        total = ch.timings.get("total_s", 0.0)
        start = ch.sent - total
        reaction.append(first_cmd[ch.seq] - ch.timestamp)
        wait.append(start - ch.timestamp)
        step.append(total)
        out.append(first_cmd[ch.seq] - ch.sent)
        for key in STAGES:
            if key in ch.timings:
                stages[key].append(ch.timings[key])
        if frame_stamps.size:  # frames rendered after this observation and before the step began
            behind.append(int(np.sum((frame_stamps > ch.timestamp + 1e-6) & (frame_stamps <= start))))
    intervals = np.diff(sorted(ch.sent for _, ch in chunks if t0 <= ch.sent <= t1))
    return {
        "chunks": len(reaction), "chunks_without_command": missing, "commands": len(ages),
        "reaction_ms": summary(reaction),
        "capture_to_step_start_ms": summary(wait),
        "step_ms": summary(step),
        "publish_to_first_command_ms": summary(out),
        "command_obs_age_ms": summary(ages),
        "chunk_interval_ms": summary(intervals),
        "newer_frames_at_step_start": summary(behind, scale=1.0),
        # the chunk's own timers (policy node + StreamPolicy), p50 etc. in ms per stage
        "stages_ms": {STAGES[k]: summary(v) for k, v in stages.items() if v},
    }


def executor_loop(statuses: list[Any], t0: float, t1: float) -> dict:
    """The executor node's tick period error and counters between t0 and t1 (its status stamps)."""
    inside = [m for m in statuses if t0 <= m.timestamp <= t1 and isinstance(m.info.get("loop"), dict)]
    errors = [e for m in inside for e in m.info["loop"].get("period_error_ms", [])]
    first, last = (inside[0].counters, inside[-1].counters) if inside else ({}, {})

    def delta(key: str) -> float:
        return last.get(key, 0) - first.get(key, 0)

    chunks = delta("accepted")
    return {"period_error_ms": summary(errors, scale=1.0), "scheduled_ticks": len(errors),
            "overruns": int(inside[-1].info.get("loop_overruns", 0) - inside[0].info.get("loop_overruns", 0)) if inside else 0,
            "arrival_ticks": int(inside[-1].info["loop"].get("arrival_ticks", 0) - inside[0].info["loop"].get("arrival_ticks", 0))
            if inside else 0, "chunks_accepted": int(chunks),
            "collision_knots_per_chunk": delta("collision_knots_checked") / chunks if chunks else None,
            "collision_truncations": int(delta("collision_truncations")),
            "chunks_refused": int(sum(delta(k) for k in last if k.startswith("rejected_")))}


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far (Linux /proc), None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def node_cpu(stack: Any) -> dict[str, float | None]:
    return {n["name"]: cpu_seconds(n["pid"]) if n.get("pid") else None for n in stack.status()["nodes"]}


def run_stack(args: argparse.Namespace, delta: int, policy: str, workdir: Path) -> dict:
    from nodes.probe import LaunchedStack, Probe

    toml = STACK.format(robot=args.robot, task=args.task, image_size=args.image_size, fps=args.fps, policy=policy,
                        frames=args.frames, cache=args.cache, mode=args.mode, delta=delta, threads=args.threads,
                        policy_cpu=args.policy_cpu, wake=args.wake, clock_camera=args.clock_camera, hz=args.hz,
                        executor_extra="".join(f', "{f}"' for f in executor_flags(args)))
    with LaunchedStack(toml, workdir, name=f"e2e_delta{delta}") as stack, \
            Probe(args.robot, stack.endpoint, keep=1_000_000) as probe:
        probe.watch("chunk")
        probe.watch("arm_command", arm="left")
        probe.watch("image", camera="front")
        probe.watch("status")
        probe.watch("executor_status")
        started = time.monotonic()
        if not probe.wait_for(lambda: any(c.chunk_seq is not None for c in probe.messages("arm_command")[-50:]),
                              timeout=args.startup):
            raise RuntimeError(f"no executor command from a policy chunk within {args.startup} s:\n{stack.logs()}")
        startup = time.monotonic() - started
        time.sleep(args.settle)
        cpu0, probe0, t0 = node_cpu(stack), time.process_time(), time.monotonic()
        time.sleep(args.duration)
        cpu1, probe1, t1 = node_cpu(stack), time.process_time(), time.monotonic()
        time.sleep(0.3)
        res = analyse(probe.arrivals("chunk"), probe.messages("arm_command"), probe.messages("image"), t0, t1)
        res.update(delta=delta, startup_s=startup, duration_s=t1 - t0)
        res["executor_loop"] = executor_loop(probe.messages("executor_status"), t0, t1)
        # share of one core each node used while measured: where the 2 shared cores went
        res["node_cpu_percent"] = {n: round((cpu1[n] - cpu0[n]) / (t1 - t0) * 100, 1)
                                   for n in cpu0 if cpu0[n] is not None and cpu1.get(n) is not None}
        # this process (the probe recording commands, chunks, front frames, statuses) uses the cores too
        res["probe_cpu_percent"] = round((probe1 - probe0) / (t1 - t0) * 100, 1)
        for node in ("sim", "policy", "executor"):
            st = probe.status_of(node)
            res[f"{node}_status"] = {"state": st.state, "counters": dict(st.counters)} if st else None
        sim_info = probe.status_of("sim")
        res["sim_real_time_factor"] = sim_info.info.get("real_time_factor") if sim_info else None
    return res


def executor_flags(args: argparse.Namespace) -> list[str]:
    return ["--lookahead", f"{args.lookahead:g}"] + [f for f, on in (("--no-collisions", args.no_collisions), ("--eager-collisions", args.eager_collisions),
                            ("--no-arrival-tick", args.no_arrival_tick), ("--realtime", args.realtime)) if on]


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="streampi bench e2e", description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default=None, help="policy checkpoint (default: a random tiny one)")
    p.add_argument("--preset", default="tiny", help="preset of the random checkpoint")
    p.add_argument("--deltas", default="1,3,5", help="comma-separated inference intervals δ [frames]")
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--cache", choices=("tumbling", "sliding"), default="tumbling")
    p.add_argument("--mode", choices=("stream", "recompute"), default="stream")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the policy node")
    p.add_argument("--policy-cpu", type=int, default=-1,
                   help="pin the policy node's stepping thread to this CPU (its --cpu; -1: not pinned, as launch/sim.toml)")
    p.add_argument("--task", default="shell_game")
    p.add_argument("--image-size", type=int, default=96)
    p.add_argument("--fps", type=float, default=CONTROL_HZ)
    p.add_argument("--hz", type=float, default=200.0, help="executor rate")
    p.add_argument("--lookahead", type=float, default=0.1,
                   help="executor's plan look-ahead [s] (launch/sim.toml's; results before 2026-12-14 ran with 0)")
    p.add_argument("--no-collisions", action="store_true",
                   help="diagnostic: the executor skips its collision check of each chunk (to size that stage)")
    p.add_argument("--eager-collisions", action="store_true",
                   help="A/B: the executor checks every knot of a chunk on arrival (default: the knots due soon)")
    p.add_argument("--realtime", action="store_true",
                   help="the executor node asks for SCHED_FIFO for its loop (its --realtime, on in launch/sim.toml)")
    p.add_argument("--no-arrival-tick", action="store_true",
                   help="A/B: a new chunk waits for the executor's next scheduled tick (default: one extra tick on arrival)")
    p.add_argument("--wake", choices=("views", "clock"), default="views",
                   help="policy node: step on a complete set of new views (views) or on the clock camera's frame")
    p.add_argument("--clock-camera", default="front", help="camera whose frames pace the policy with --wake clock")
    p.add_argument("--duration", type=float, default=20.0, help="measured seconds per δ")
    p.add_argument("--settle", type=float, default=2.0, help="seconds between the first command and measuring")
    p.add_argument("--startup", type=float, default=120.0, help="max seconds until the first command")
    p.add_argument("--robot", default="e2e", help="key namespace of the benchmark stack")
    p.add_argument("--workdir", default=None, help="keep the stack's logs here (default: a temporary dir)")
    p.add_argument("--out", default=None, help="results directory (default docs/results)")
    p.add_argument("--name", default="e2e", help="results file name (e2e...)")
    args = p.parse_args(argv)
    if not args.name.startswith("e2e"):
        p.error("--name must start with 'e2e' (the results page groups files by that prefix)")
    args.deltas = [int(d) for d in args.deltas.split(",") if d]
    if not args.deltas or min(args.deltas) < 1:
        p.error("--deltas must be positive integers")
    return args


def main(argv: list[str]) -> int:
    args = parse(argv)
    load_start, t_start = loadavg(), time.monotonic()
    runs = []
    with tempfile.TemporaryDirectory(prefix="streampi_e2e_") as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        prompt_len = None if args.checkpoint else prompt_len_for(args.task, args.preset)
        overrides = {"max_prompt_len": prompt_len} if prompt_len else {}
        policy = args.checkpoint or str(random_checkpoint(work / "ckpt", args.preset, **overrides))
        for delta in args.deltas:
            runs.append(run_stack(args, delta, policy, work))
    rows = []
    for r in runs:
        re, age = r["reaction_ms"], r["command_obs_age_ms"]
        rows.append([r["delta"], r["chunks"], f"{re['median']:.1f}", f"{re['p99']:.1f}",
                     f"{r['capture_to_step_start_ms']['median']:.1f}", f"{r['step_ms']['median']:.1f}",
                     f"{r['publish_to_first_command_ms']['median']:.1f}", f"{r['chunk_interval_ms']['median']:.1f}",
                     f"{age['median']:.1f}", f"{age['p99']:.1f}"])
    text = report.format_table(
        ["δ [frames]", "chunks", "reaction p50 ms", "reaction p99 ms", "capture→step p50", "step p50",
         "publish→cmd p50", "chunk interval p50", "cmd obs age p50", "cmd obs age p99"], rows)
    text += f"\n\nexecutor node in the stack ({args.hz:.0f} Hz; period error = |actual - nominal period| of its scheduled ticks, ms):\n\n"
    loop_rows = []
    for r in runs:
        lp = r["executor_loop"]
        pe, knots = lp["period_error_ms"], lp["collision_knots_per_chunk"]
        loop_rows.append([r["delta"], lp["scheduled_ticks"], f"{pe['median']:.3f}", f"{pe['p99']:.3f}", f"{pe['max']:.3f}",
                          lp["overruns"], lp["arrival_ticks"], "" if knots is None else f"{knots:.1f}",
                          lp["collision_truncations"], lp["chunks_refused"], f"{r['node_cpu_percent'].get('executor', float('nan')):.1f}"])
    text += report.format_table(["δ [frames]", "ticks", "period err p50", "p99", "max", "overruns", "arrival ticks",
                                 "checked knots / chunk", "plans cut", "chunks refused", "CPU % of a core"], loop_rows)
    text += "\n\nwhere a reaction goes (p50 per stage, ms; the stages' p50s need not add up to the reaction p50):\n\n"
    names = list(STAGES.values())
    text += report.format_table(["δ [frames]", *names, "publish→cmd", "reaction"], [
        [r["delta"], *(f"{r['stages_ms'][n]['median']:.1f}" if n in r.get("stages_ms", {}) else "" for n in names),
         f"{r['publish_to_first_command_ms']['median']:.1f}", f"{r['reaction_ms']['median']:.1f}"] for r in runs])
    p50 = min(r["reaction_ms"]["median"] for r in runs)
    met = p50 <= TARGET_P50_MS
    text += f"\n\nreaction p50 (best δ) = {p50:.1f} ms (target <= {TARGET_P50_MS:.0f} ms: {'met' if met else 'MISSED'})"
    payload = {
        "checkpoint": args.checkpoint or f"random {args.preset} (temporary)", "preset": args.preset,
        "preset_overrides": overrides,
        "frames": args.frames, "cache": args.cache, "mode": args.mode, "policy_threads": args.threads, "policy_cpu": args.policy_cpu,
        "task": args.task, "image_size": args.image_size, "fps": args.fps, "executor_hz": args.hz,
        "executor_collision_check": "off" if args.no_collisions else ("eager" if args.eager_collisions else "lazy"),
        "executor_arrival_tick": not args.no_arrival_tick, "executor_realtime": args.realtime, "executor_lookahead_s": args.lookahead, "wake": args.wake, "clock_camera": args.clock_camera, "duration_s": args.duration, "deltas": args.deltas,
        "loadavg_start": load_start, "loadavg_end": loadavg(), "wall_s": time.monotonic() - t_start,
        "runs": runs, "target": {"reaction_p50_ms": TARGET_P50_MS, "best_p50_ms": p50, "met": met},
    }
    report.write(args.name, payload, text, " ".join(["streampi bench e2e", *argv]), out_dir=args.out)
    return 0
