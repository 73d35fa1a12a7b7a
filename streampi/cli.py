"""``streampi`` command line: one sub-command per module, imported only when used.

Each sub-command lives in its own module and exposes ``main(argv: list[str]) -> int``.
"""
from __future__ import annotations

import importlib
import sys

# sub-command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("sim.cli", "run a simulated task with its scripted expert; --list lists tasks"),
    "record": ("streampi.data.record", "record scripted demonstrations as a LeRobot v3.0 dataset"),
    "train": ("streampi.train", "train a policy on a dataset"),
    "eval": ("streampi.evaluate", "evaluate a checkpoint in the simulator"),
    "bench": ("streampi.bench", "benchmarks: latency, e2e, transport, executor, sim"),
    "launch": ("nodes.supervisor", "launch a stack of nodes from a TOML file"),
    "node": ("nodes.run", "run one node: streampi node <name> [--robot R] ..."),
}


def _usage() -> str:
    lines = ["usage: streampi <command> [args]", "", "commands:"]
    lines += [f"  {name:<8} {help_}" for name, (_, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"streampi: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
