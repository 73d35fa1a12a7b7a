"""``streampi node <name> [args]``: run one node in this process; ``--list`` prints the manifests."""
from __future__ import annotations

import importlib
import sys

# node type -> module exposing MANIFEST and main(argv) -> int
NODES: dict[str, str] = {
    "camera": "nodes.camera",
    "sim": "nodes.sim",
    "policy": "nodes.policy",
    "executor": "nodes.executor",
    "arm": "nodes.arm",
    "dashboard": "dashboards.node",
    "ctl": "nodes.ctl",
}


def manifest(name: str):
    """The manifest of a node type (imports its module)."""
    return importlib.import_module(NODES[name]).MANIFEST


def describe(name: str) -> str:
    m = manifest(name)
    lines = [f"{m.node}: {m.doc}"]
    for role, port in m.ports():
        lines.append(f"  {role:<7} {port.key:<16} {port.doc}")
    return "\n".join(lines)


def key_table() -> str:
    """The key table of docs/ARCHITECTURE.md, generated from keys.SPECS and every node's manifest."""
    from nodes.keys import SPECS

    users: dict[str, dict[str, list[str]]] = {k: {"w": [], "r": []} for k in SPECS}
    for name in NODES:
        try:
            m = manifest(name)
        except ImportError:
            continue
        for role, port in m.ports():
            users[port.key]["w" if role in ("writes", "serves") else "r"].append(m.node)
    users["status"]["w"] = users["alive"]["w"] = ["every node"]
    users["alive"]["r"] = ["dashboard", "supervisor"]
    users["status"]["r"] = sorted(set(users["status"]["r"]) | {"supervisor"})
    lines = ["| key under `streampi/<robot>/` | message | written by | read by | what |", "|---|---|---|---|---|"]
    for k, spec in SPECS.items():
        key = spec.template + (" (queryable)" if spec.queryable else "")
        lines.append(f"| `{key}` | {spec.message or 'liveliness'} | {', '.join(users[k]['w']) or '-'} | "
                     f"{', '.join(sorted(set(users[k]['r']))) or '-'} | {spec.doc} |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: streampi node <name> [--robot R] [--zenoh-config F] [--connect EP] ... | --list | --key-table\n")
        print("nodes: " + ", ".join(NODES))
        return 0
    if argv[0] == "--key-table":
        print(key_table())
        return 0
    if argv[0] == "--list":
        for name in NODES:
            try:
                print(describe(name) + "\n")
            except ImportError as e:
                print(f"{name}: not available ({e})\n")
        return 0
    if argv[0] not in NODES:
        print(f"streampi node: unknown node {argv[0]!r}; one of {', '.join(NODES)}", file=sys.stderr)
        return 2
    return int(importlib.import_module(NODES[argv[0]]).main(argv[1:]) or 0)
