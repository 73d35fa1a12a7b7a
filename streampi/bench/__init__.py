"""``streampi bench <what>``: each benchmark is a module here exposing ``main(argv) -> int``.

Every benchmark prints a table and writes JSON to ``docs/results/`` via ``streampi.bench.report``.
"""
from __future__ import annotations

import importlib
import sys

# name -> (module, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "latency": ("streampi.bench.latency", "StreamPolicy step latency vs T, stream vs recompute"),
    "e2e": ("streampi.bench.e2e", "camera stamp -> chunk -> first executor command, in the running stack"),
    "transport": ("streampi.bench.transport", "image/chunk latency through the message layer vs raw Zenoh"),
    "executor": ("streampi.bench.executor", "executor per-tick compute time and 200 Hz loop jitter"),
    "sim": ("streampi.bench.sim", "simulator step time with three cameras"),
    "episodes": ("streampi.bench.episodes", "task success of the running stack (make run's), episode by episode"),
    "train": ("streampi.bench.train_step", "training step time per T, and the vision tower's share of it"),
    "page": ("streampi.bench.page", "gather every results JSON into docs/results/benchmarks.md"),
}


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: streampi bench <what> [args]\n")
        for name, (_, help_) in BENCHMARKS.items():
            print(f"  {name:<10} {help_}")
        return 0
    if argv[0] == "all":
        rc = 0
        for name in BENCHMARKS:
            rc |= main([name, *argv[1:]])
        return rc
    if argv[0] not in BENCHMARKS:
        print(f"streampi bench: unknown benchmark {argv[0]!r}", file=sys.stderr)
        return 2
    return int(importlib.import_module(BENCHMARKS[argv[0]][0]).main(argv[1:]) or 0)
