"""Supervisor: stack files, restart policy with backoff and a maximum, shutdown without orphans.
The process tests use camera nodes (no simulator, no torch) so they stay cheap."""
import os
import signal
import time

import pytest

from nodes import supervisor as S
from nodes.probe import LaunchedStack, Probe, pid_alive, wait_for

REPO = S.REPO


def _write(tmp_path, text):
    p = tmp_path / "stack.toml"
    p.write_text(text)
    return p


def test_load_parses_nodes_and_defaults(tmp_path):
    spec = S.load(_write(tmp_path, """
robot = "rig-a"
[router]
listen = ["tcp/0.0.0.0:7500"]
[[node]]
name = "front"
type = "camera"
args = ["--camera", "front", "--fps", 30]
[[node]]
name = "executor"
restart = "always"
max_restarts = 3
"""), log_dir=str(tmp_path / "logs"))
    assert spec.robot == "rig-a" and [n.name for n in spec.nodes] == ["front", "executor"]
    assert spec.nodes[0].args == ["--camera", "front", "--fps", "30"] and spec.nodes[1].type == "executor"
    assert spec.nodes[1].restart == "always" and spec.nodes[1].max_restarts == 3
    cmd = S.Supervisor(spec, table=False).command(spec.nodes[0])
    assert cmd[-4:] == ["--camera", "front", "--fps", "30"]
    assert "--robot" in cmd and "rig-a" in cmd and "--name" in cmd
    assert cmd[cmd.index("--connect") + 1] == "tcp/127.0.0.1:7500"  # nodes reach 0.0.0.0 via loopback


@pytest.mark.parametrize("text, match", [
    ('robot = "a"\nbogus = 1\n', "unknown top-level"),
    ('[[node]]\nname = "a"\n[[node]]\nname = "a"\n', "unique"),
    ('[[node]]\nname = "a"\nrestart = "sometimes"\n', "restart"),
    ('robot = "a/b"\n', "invalid robot"),
    ('[[node]]\nname = "a"\ncolour = "red"\n', "colour"),
])
def test_load_refuses_bad_stack_files(tmp_path, text, match):
    with pytest.raises((ValueError, TypeError), match=match):
        S.load(_write(tmp_path, text))


def test_cli_reports_a_bad_file_without_a_traceback(tmp_path, capsys):
    assert S.main([str(_write(tmp_path, "robot = 'a'\nbogus = 1\n"))]) == 2
    assert "unknown top-level" in capsys.readouterr().err


def test_only_and_args_pick_the_nodes_and_append_to_their_args(tmp_path, capsys):
    spec = S.load(REPO / "launch" / "sim.toml", log_dir=str(tmp_path / "logs"))
    sim_args = list(next(n for n in spec.nodes if n.name == "sim").args)
    S.select_nodes(spec, "sim,policy,executor", ["sim=--seed 100000 --no-hold-until-turn", "policy=--delta 5"])
    assert [n.name for n in spec.nodes] == ["sim", "policy", "executor"]  # the dashboard left out
    sim = spec.nodes[0]
    assert sim.args == [*sim_args, "--seed", "100000", "--no-hold-until-turn"]
    from nodes import sim as sim_node
    parsed = sim_node.parse(sim.args)
    assert parsed.seed == 100000 and not parsed.hold_until_turn  # the later flag wins over the TOML's
    assert spec.nodes[1].args[-2:] == ["--delta", "5"]
    for only, extra, match in ((None, ["camera=--fps 5"], "NODE one of"), (None, ["sim --seed 1"], "NODE=ARGS"),
                               ("sim,nope", [], "no node named")):
        with pytest.raises(ValueError, match=match):
            S.select_nodes(S.load(REPO / "launch" / "sim.toml"), only, extra)
    assert S.main([str(REPO / "launch" / "sim.toml"), "--args", "nope=--x", "--log-dir", str(tmp_path / "l2")]) == 2
    assert "NODE one of" in capsys.readouterr().err


def test_status_table_lists_every_node(tmp_path):
    spec = S.load(_write(tmp_path, '[[node]]\nname = "cam"\ntype = "camera"\n'), log_dir=str(tmp_path / "l"))
    sup = S.Supervisor(spec, table=False)
    text = sup._render(sup.snapshot())
    assert "cam" in text and "restarts" in text and "pending" in text


STACK = """
robot = "suptest"
[[node]]
name = "cam"
type = "camera"
args = ["--width", "32", "--height", "32", "--fps", "10"]
backoff = 0.2
[[node]]
name = "oneshot"
type = "camera"
args = ["--width", "32", "--height", "32", "--fps", "10"]
restart = "no"
[[node]]
name = "broken"
type = "camera"
args = ["--source", "/nonexistent/clip.mp4"]
max_restarts = 2
backoff = 0.1
"""


@pytest.mark.stack
def test_restart_policy_backoff_max_and_clean_shutdown(tmp_path):
    with LaunchedStack(STACK, tmp_path) as stack, Probe("suptest", stack.endpoint) as p:
        assert p.wait_for(lambda: p.alive.get("cam") and p.alive.get("oneshot"), 60), stack.logs()
        # a node that cannot start is retried max_restarts times, then left failed
        assert wait_for(lambda: stack.node("broken").get("process") == "failed", 60), stack.logs()
        assert stack.node("broken")["restarts"] == 2 and stack.node("broken")["last_rc"] == 1
        assert "cannot open camera source" in (stack.log_dir / "broken.log").read_text()
        # on-failure: kill -9 -> restarted; liveliness comes back
        cam = stack.node("cam")["pid"]
        os.kill(cam, signal.SIGKILL)
        assert wait_for(lambda: stack.node("cam").get("restarts") == 1 and stack.node("cam")["pid"] != cam, 30)
        assert p.wait_for(lambda: p.alive.get("cam"), 30)
        # restart = "no": a killed node stays down, and its liveliness token is gone
        one = stack.node("oneshot")["pid"]
        os.kill(one, signal.SIGKILL)
        assert wait_for(lambda: stack.node("oneshot").get("process") == "exited", 30)
        assert p.wait_for(lambda: p.alive.get("oneshot") is False, 30)
        assert stack.node("oneshot")["restarts"] == 0
        pids = stack.child_pids()
        took = stack.stop()
        assert took < 5.0 and not any(pid_alive(x) for x in pids)


@pytest.mark.stack
def test_children_die_with_a_killed_supervisor(tmp_path):
    stack = LaunchedStack(STACK.split("[[node]]\nname = \"oneshot\"")[0], tmp_path)
    try:
        assert wait_for(lambda: stack.node("cam").get("alive"), 60), stack.logs()
        pid = stack.node("cam")["pid"]
        os.kill(stack.proc.pid, signal.SIGKILL)  # no chance to clean up
        stack.proc.wait()
        assert wait_for(lambda: not pid_alive(pid), 10), "camera node orphaned"
    finally:
        stack.stop()


@pytest.mark.stack
def test_a_hung_node_is_killed_by_the_health_check_and_restarted(tmp_path):
    toml = """
robot = "hungtest"
[[node]]
name = "cam"
type = "camera"
args = ["--width", "32", "--height", "32", "--fps", "10"]
backoff = 0.2
health_timeout = 2.0
"""
    with LaunchedStack(toml, tmp_path) as stack:
        assert wait_for(lambda: stack.node("cam").get("health") == "ok", 60), stack.logs()
        pid = stack.node("cam")["pid"]
        os.kill(pid, signal.SIGSTOP)  # alive as a process, silent as a node
        assert wait_for(lambda: stack.node("cam").get("unhealthy_kills") == 1, 20), stack.status()
        assert wait_for(lambda: stack.node("cam").get("restarts") == 1 and stack.node("cam")["pid"] != pid, 20)
        assert wait_for(lambda: stack.node("cam").get("health") == "ok", 60), stack.logs()
        assert not pid_alive(pid)


class _Exited:
    """Stands in for a Popen that has exited with ``rc`` (the restart rule only polls it)."""

    def __init__(self, rc):
        self.rc, self.pid = rc, 0

    def poll(self):
        return self.rc


def test_backoff_doubles_caps_and_resets_after_a_healthy_run(tmp_path, monkeypatch):
    spec = S.load(_write(tmp_path, '[[node]]\nname = "n"\ntype = "camera"\nbackoff = 1.0\nmax_restarts = 20\n'),
                  log_dir=str(tmp_path / "l"))
    sup = S.Supervisor(spec, table=False)
    child = sup.children[0]
    monkeypatch.setattr(sup, "_start", lambda c: setattr(c, "state", "running"))
    delays = []
    for _ in range(6):  # crash right after each start
        child.proc, child.state, child.started_at = _Exited(1), "running", time.monotonic()
        sup._reap(child)
        delays.append(round(child.next_start - time.monotonic()))
        child.next_start = 0.0
        sup.step()  # due: restarted
    assert delays == [1, 2, 4, 8, 10, 10] and child.restarts == child.streak == 6
    child.proc, child.state, child.started_at = _Exited(1), "running", time.monotonic() - S.HEALTHY_AFTER - 1
    sup._reap(child)
    assert child.streak == 0 and round(child.next_start - time.monotonic()) == 1  # a long run resets it


def test_restart_rules(tmp_path):
    text = "".join(f'[[node]]\nname = "{n}"\ntype = "camera"\nrestart = "{r}"\nmax_restarts = 1\n'
                   for n, r in (("no", "no"), ("fail", "on-failure"), ("always", "always")))
    sup = S.Supervisor(S.load(_write(tmp_path, text), log_dir=str(tmp_path / "l")), table=False)
    no, fail, always = sup.children
    for child, rc in ((no, 1), (fail, 0), (always, 0)):
        child.proc, child.state, child.started_at = _Exited(rc), "running", time.monotonic()
        sup._reap(child)
    assert (no.state, fail.state, always.state) == ("exited", "exited", "backoff")
    fail.proc, fail.state, fail.streak = _Exited(3), "running", 1  # already restarted once in a row
    sup._reap(fail)
    assert fail.state == "failed" and fail.last_rc == 3
