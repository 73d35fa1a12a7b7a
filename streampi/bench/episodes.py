"""``streampi bench episodes``: task success of the running stack, ``make run``'s own, episode by episode.

    streampi bench episodes                                   # launch/sim.toml, 50 episodes, seeds 100000..
    streampi bench episodes --free --name episodes_free       # the arms not held until the game master lets go

The stack is ``launch/sim.toml`` (what ``make run`` starts) less the dashboard (``--only``), under the supervisor,
over real Zenoh, in real time: the sim node (``--seed``, auto-reset to the next seed), the policy node (the shipped
checkpoint, or the expert where none is shipped) and the executor node. ``--free`` appends the sim node's
``--no-hold-until-turn`` (``streampi launch --args``). Once the policy's first chunk has reached the executor, a
``sim/reset`` query restarts seed ``--seed`` so that no episode is counted that began before the policy was up; then
every ``sim/episode`` result of seeds ``--seed`` .. ``--seed + episodes - 1`` is taken as it comes. The lockstep
``streampi eval`` runs the same seeds, so the two can be compared episode by episode (``outcomes``: one character per
seed, ``1`` success). Unlike lockstep, the policy here shares the cores with the simulator and the executor in real
time, so a slow step means older observations, not a paused world.
"""
from __future__ import annotations

import argparse
import collections
import tempfile
import time
from pathlib import Path

from streampi.bench import report
from streampi.bench.stats import loadavg
from streampi.evaluate import wilson
from streampi.experiments import outcome_text, touch_split

LAUNCH = Path(__file__).resolve().parents[2] / "launch" / "sim.toml"
NODES = "sim,policy,executor"


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="streampi bench episodes", description=__doc__.split("\n")[0])
    p.add_argument("--launch", default=str(LAUNCH), help="the stack file (default: make run's launch/sim.toml)")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--seed", type=int, default=100000, help="first episode seed (streampi eval's evaluation seeds)")
    p.add_argument("--free", action="store_true", help="the sim node's --no-hold-until-turn: arms free from the start")
    p.add_argument("--startup", type=float, default=180.0, help="max seconds until the first chunk is executed")
    p.add_argument("--robot", default="episodes", help="key namespace of the benchmark stack")
    p.add_argument("--workdir", default=None, help="keep the stack's logs here (default: a temporary dir)")
    p.add_argument("--out", default=None, help="results directory (default docs/results)")
    p.add_argument("--name", default="episodes", help="results file name (episodes...)")
    args = p.parse_args(argv)
    if not args.name.startswith("episodes"):
        p.error("--name must start with 'episodes'")
    if args.episodes < 1:
        p.error("--episodes must be positive")
    return args


def summarize(results: dict[int, dict], first_seed: int, episodes: int) -> dict:
    """Success count, Wilson interval and the per-seed outcome string of the episodes ``first_seed`` onward."""
    seeds = range(first_seed, first_seed + episodes)
    flags = [bool(results[s]["success"]) for s in seeds]
    k, lo_hi = sum(flags), wilson(sum(flags), episodes)
    detail = {"episodes_detail": [results[s] for s in seeds], "episodes": episodes}
    # the shell game's cups, in streampi eval's words and fields; nothing for other tasks
    cups_text, cups = outcome_text(detail) if touch_split(detail) else ("", {})
    return {**cups, **({"cups": cups_text} if cups else {}), "successes": k, "episodes": episodes, "success_rate": k / episodes, "wilson95": list(lo_hi),
            "seeds": [first_seed, first_seed + episodes - 1], "outcomes": "".join("1" if f else "0" for f in flags),
            "reasons": dict(sorted(collections.Counter(results[s]["reason"] for s in seeds).items())),
            "median_duration_s": sorted(results[s]["duration"] for s in seeds)[episodes // 2]}


def run(args: argparse.Namespace, workdir: Path) -> dict:
    from nodes import messages as M
    from nodes.probe import LaunchedStack, Probe

    sim_args = f"sim=--seed {args.seed}" + (" --no-hold-until-turn" if args.free else "")
    extra = ["--only", NODES, "--robot", args.robot, "--args", sim_args]
    with LaunchedStack(Path(args.launch).read_text(), workdir, extra_args=extra, name="episodes") as stack, \
            Probe(args.robot, stack.endpoint, keep=100_000) as probe:
        for key in ("episode", "executor_status", "status", "hold"):
            probe.watch(key)
        t_start = time.monotonic()
        if not probe.wait_for(lambda: (probe.latest("executor_status") is not None and
                                       probe.latest("executor_status").info["counters"].get("accepted", 0) > 0),
                              args.startup):
            raise RuntimeError(f"no chunk executed within {args.startup} s:\n{stack.logs()}")
        startup = time.monotonic() - t_start
        t_reset = time.monotonic()  # the sim stamps results on this host's clock: older ones are not counted
        replies = probe.query("sim_reset", M.SimReset("", args.seed), timeout=20.0)
        if not replies or not replies[0].ok:
            raise RuntimeError(f"sim/reset to seed {args.seed} failed: {replies}")
        wanted = set(range(args.seed, args.seed + args.episodes))

        def results() -> dict[int, dict]:  # the first ending of each wanted seed after the reset, not a reset
            out: dict[int, dict] = {}
            for m in probe.messages("episode"):
                if m.timestamp > t_reset and m.seed in wanted and m.reason != "reset" and m.seed not in out:
                    out[m.seed] = {**m.outcome, "success": m.success, "reason": m.reason, "duration": m.duration,
                                   "steps": m.steps}  # the task's own keys never override the result's
            return out

        # an episode lasts at most its task's seconds plus the reset pause: allow 4x that
        budget = 4 * 6.0 * args.episodes + 60
        if not probe.wait_for(lambda: wanted <= set(results()), budget, poll=0.5):
            raise RuntimeError(f"{len(results())} of {args.episodes} episodes in {budget:.0f} s:\n{stack.logs()}")
        wall = time.monotonic() - t_reset
        got = results()
        ex = probe.latest("executor_status")
        policy, sim = probe.status_of("policy"), probe.status_of("sim")
        res = summarize(got, args.seed, args.episodes)
        res.update(policy=policy.info.get("policy") if policy else None, startup_s=round(startup, 1), episodes_wall_s=round(wall, 1), held=not args.free,
                   holds_sent=sum(1 for m in probe.messages("hold") if m.engaged),
                   executor_counters=dict(ex.info["counters"]) if ex else None,
                   policy_status={"state": policy.state, "counters": dict(policy.counters)} if policy else None,
                   sim_real_time_factor=sim.info.get("real_time_factor") if sim else None,
                   per_seed={str(s): got[s] for s in sorted(wanted)})
    return res


def main(argv: list[str]) -> int:
    args = parse(argv)
    load_start, t0 = loadavg(), time.monotonic()
    with tempfile.TemporaryDirectory(prefix="streampi_episodes_") as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        res = run(args, work)
    lo, hi = res["wilson95"]
    counters = res["executor_counters"] or {}
    refused = sum(v for k, v in counters.items() if k.startswith("rejected_"))
    table = report.format_table(
        ["arms", "episodes (seeds)", "success", "rate", "95 % Wilson", "ended by", "chunks held", "chunks refused",
         "sim real-time factor"],
        [["held until the release" if res["held"] else "free",
          f"{res['episodes']} ({res['seeds'][0]}..{res['seeds'][1]})", f"{res['successes']}/{res['episodes']}",
          f"{100 * res['success_rate']:.0f} %", f"{100 * lo:.0f}–{100 * hi:.0f} %",
          ", ".join(f"{r} {n}" for r, n in res["reasons"].items()), counters.get("held_chunks", 0), refused,
          res["sim_real_time_factor"]]])
    table += f"\n\npolicy: {res['policy']}; {res['episodes_wall_s']:.0f} s for the episodes, {res['startup_s']:.0f} s start-up"
    if "cups" in res:  # as streampi eval reports it: motor failures (no cup) apart from wrong choices
        table += f"; {res['cups']}"
    payload = {"launch": args.launch, "nodes": NODES, **res, "loadavg_start": load_start, "loadavg_end": loadavg(),
               "wall_s": round(time.monotonic() - t0, 1)}
    report.write(args.name, payload, table, " ".join(["streampi bench episodes", *argv]), out_dir=args.out)
    return 0
