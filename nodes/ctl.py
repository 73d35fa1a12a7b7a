"""``streampi node ctl <action>``: operator commands from a terminal (no dashboard needed).

    streampi node ctl estop [--reason "..."]     # latch the e-stop (executor, sim arms, real arms)
    streampi node ctl release                    # release it (real arms stay off without --remote-resume)
    streampi node ctl hold [--reason "..."]      # hold the arms where they are (not latched: a task's pause)
    streampi node ctl unhold                     # let them move again
    streampi node ctl instruction "pick up the left cup"   # operator instruction ("" clears it)
    streampi node ctl reset-cache
    streampi node ctl sim-reset [--task T] [--seed N]
    streampi node ctl status                     # one line per node from the heartbeats
"""
from __future__ import annotations

import argparse
import sys
import time

from nodes import messages as M
from nodes.node import Manifest, Node, Port, add_args, now, setup_logging

MANIFEST = Manifest(
    node="ctl",
    doc="one-shot operator commands: e-stop, hold, instruction, cache reset, sim reset, status",
    reads=(Port("status", "heartbeats, for `ctl status`"),),
    writes=(
        Port("estop", "engage / release the e-stop"),
        Port("hold", "hold the arms / let them move (a game master's pause on the real rig)"),
        Port("instruction", "operator instruction for the policy"),
        Port("cache_reset", "flush the policy's KV cache"),
    ),
    queries=(Port("sim_reset", "reset the simulator to a task + seed"),),
)


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node ctl", description=MANIFEST.doc))
    p.add_argument("action", choices=("estop", "release", "hold", "unhold", "instruction", "reset-cache", "sim-reset", "status"))
    p.add_argument("text", nargs="?", default=None, help="the instruction (for `instruction`)")
    p.add_argument("--reason", default="")
    p.add_argument("--task", default="")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--wait", type=float, default=1.5, help="seconds to collect heartbeats (`status`)")
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse(argv)
    setup_logging(args.log_level, "ctl")
    node = Node(MANIFEST, robot=args.robot, zenoh_config_path=args.zenoh_config, connect=args.connect,
                listen=args.listen, name=args.name or "ctl", heartbeat=False, wait_router=5.0)
    try:
        return _act(node, args)
    finally:
        node.close()


def _act(node: Node, args: argparse.Namespace) -> int:
    if args.action == "status":
        seen: dict[str, M.Status] = {}
        node.subscribe("status", lambda m: seen.__setitem__(m.node, m))
        time.sleep(args.wait)
        for name, st in sorted(seen.items()):
            bad = sum(v for k, v in st.counters.items() if k.startswith("rejected."))
            print(f"{name:<16} {st.state:<30} rejected={bad}")
        return 0 if seen else 1
    if args.action == "sim-reset":
        replies = node.query("sim_reset", M.SimReset(args.task, args.seed), timeout=20.0)
        for r in replies:
            print(f"ok: {r.task} seed {r.seed}: {r.instruction}" if r.ok else f"refused: {r.error}")
        return 0 if replies and all(r.ok for r in replies) else 1
    pubs = {"estop": "estop", "release": "estop", "hold": "hold", "unhold": "hold", "instruction": "instruction", "reset-cache": "cache_reset"}
    pub = node.publisher(pubs[args.action], reliable=True)
    time.sleep(0.3)  # let the subscribers' interest reach this fresh session
    if args.action in ("estop", "release"):
        pub.put(M.EStop(args.action == "estop", now(), "ctl", args.reason))
    elif args.action in ("hold", "unhold"):
        pub.put(M.Hold(args.action == "hold", now(), "ctl", args.reason))
    elif args.action == "instruction":
        if args.text is None:
            print("streampi node ctl instruction: give the text (\"\" clears the operator instruction)", file=sys.stderr)
            return 2
        pub.put(M.Instruction(args.text, now(), "operator"))
    else:
        pub.put(M.CacheReset(now(), args.reason or "ctl"))
    time.sleep(0.2)  # flush before the session closes
    return 0
