"""Manifests, the generated key table in docs/ARCHITECTURE.md, and the shipped launch files."""
import argparse
import importlib
from pathlib import Path

import pytest

from nodes import run, supervisor
from nodes.keys import SPECS
from nodes.node import Manifest, Port

REPO = Path(__file__).resolve().parents[1]


def test_every_node_type_has_a_manifest_of_known_keys():
    for name in run.NODES:
        m = run.manifest(name)
        assert isinstance(m, Manifest) and m.node == name and m.doc
        for role, port in m.ports():
            assert port.key in SPECS and port.doc, (name, role, port)


def test_a_port_must_name_a_known_key():
    with pytest.raises(ValueError):
        Port("no_such_key", "x")


def test_every_key_has_a_writer():
    table = run.key_table()
    for line in table.splitlines()[2:]:
        assert line.split("|")[3].strip() != "-", line


def test_architecture_doc_lists_the_current_key_table():
    doc = (REPO / "docs" / "ARCHITECTURE.md").read_text()
    for line in run.key_table().splitlines():
        assert line in doc, f"docs/ARCHITECTURE.md is stale; regenerate with `streampi node --key-table`:\n{line}"
    for spec in SPECS.values():
        assert f"`{spec.template}" in doc


@pytest.mark.parametrize("stack", ["sim", "real", "policy_host"])
def test_launch_files_parse_and_their_node_args_are_accepted(stack):
    spec = supervisor.load(REPO / "launch" / f"{stack}.toml")
    assert spec.nodes
    sup = supervisor.Supervisor(spec, table=False)
    for n in spec.nodes:
        mod = importlib.import_module(run.NODES[n.type])
        if not hasattr(mod, "parse"):  # the dashboard parses inside main()
            continue
        args = mod.parse(sup.command(n)[5:])  # drop "python -m streampi node <type>"
        assert isinstance(args, argparse.Namespace) and args.robot == spec.robot


def test_make_run_uses_the_sim_stack():
    assert "streampi launch launch/sim.toml" in (REPO / "Makefile").read_text()
