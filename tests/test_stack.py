"""The simulated stack under the supervisor, over real Zenoh on 127.0.0.1 (random ports).

One stack (sim + scripted-expert policy + executor) serves the tests of this module in order:
chunks flow and the arms move; the executor holds the arms while the game master shuffles (the sim's
--hold-until-turn) and follows chunks from the release on; garbage on every subscribed key is counted and survived; a second
robot namespace on the same router does not cross-talk; kill -9 of the policy makes the executor
hold, the supervisor restarts the policy and chunks resume; SIGINT stops every child within 5 s.
Timeouts are generous (a loaded 2-core machine) but bounded.
"""
import os
import signal
import time

import msgpack
import numpy as np
import pytest

from nodes import messages as M
from nodes.keys import SPECS
from nodes.probe import LaunchedStack, Probe, pid_alive, wait_for

pytestmark = pytest.mark.stack

ROBOT = "stacktest"
WATCHDOG = 0.5
STACK = f"""
robot = "{ROBOT}"
[[node]]
name = "sim"
args = ["--image-size", "64", "--state-hz", "100", "--hold-until-turn"]
env = {{ MUJOCO_GL = "egl", OMP_NUM_THREADS = "1" }}
[[node]]
name = "policy"
args = ["--policy", "expert:shell_game"]
backoff = 0.2
env = {{ MUJOCO_GL = "egl", OMP_NUM_THREADS = "1" }}
[[node]]
name = "executor"
args = ["--watchdog", "{WATCHDOG}"]
env = {{ OMP_NUM_THREADS = "1" }}
"""
NODES = ("sim", "policy", "executor")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    work = tmp_path_factory.mktemp("stack")
    s = LaunchedStack(STACK, work)
    probe = Probe(ROBOT, s.endpoint)
    for key in ("chunk", "arm_state", "arm_command", "executor_status", "status", "cache_status", "episode"):
        probe.watch(key)
    s.probe, s.started = probe, time.monotonic()
    try:
        yield s
    finally:
        probe.close()
        s.stop()


def _all_alive(stack):
    return all(stack.probe.alive.get(n) for n in NODES)


def _arm_state(probe, arm):
    m = probe.latest("arm_state", lambda m: m.arm == arm)
    return None if m is None else m.position


def test_chunks_flow_and_simulated_arms_move(stack):
    p = stack.probe
    assert wait_for(lambda: _all_alive(stack), 90), f"nodes did not come up\n{stack.logs()}"
    t_alive = time.monotonic()

    def started():  # imports and model / scene loading done (slow on a loaded 2-core machine)
        return all(p.status_of(n) and p.status_of(n).state != "starting" for n in NODES)

    assert p.wait_for(started, 90), f"nodes did not finish starting\n{stack.logs()}"
    t_up = time.monotonic()
    assert p.wait_for(lambda: p.count("chunk") >= 3, 20), f"no chunks within 20 s of start-up\n{stack.logs()}"
    print(f"nodes alive after {t_alive - stack.started:.1f} s, started after {t_up - stack.started:.1f} s, "
          f"3 chunks {time.monotonic() - t_up:.1f} s later")
    chunk = p.latest("chunk")
    assert chunk.source == "expert:shell_game" and chunk.actions.shape[1] == 14
    q0 = {a: _arm_state(p, a) for a in ("left", "right")}
    assert all(q is not None for q in q0.values())

    def moved():
        return max(np.abs(_arm_state(p, a) - q0[a]).max() for a in q0) > 0.05

    assert p.wait_for(moved, 20), f"arms did not move\n{stack.logs()}"
    st = p.latest("executor_status")
    assert st.info["counters"].get("ticks", 0) > 100
    assert p.count("arm_command") > 50


def test_the_executor_holds_until_the_game_master_lets_go_then_tracks(stack):
    p = stack.probe
    assert wait_for(lambda: _all_alive(stack), 60)
    n = p.count("episode")  # a whole episode from its reset on: the executor may have come up after the first release
    assert p.wait_for(lambda: p.count("episode") > n, 30), stack.logs()
    t_reset = p.arrivals("episode")[-1][0]

    def modes_since() -> list[str]:
        return [m.state for t, m in p.arrivals("executor_status") if t > t_reset]

    assert p.wait_for(lambda: "tracking" in modes_since()[modes_since().index("hold"):] if "hold" in modes_since()
                      else False, 20), modes_since()
    counters = p.latest("executor_status").info["counters"]
    assert counters.get("holds", 0) >= 1 and counters.get("held_chunks", 0) >= 1, counters  # chunks set aside
    assert p.wait_for(lambda: p.status_of("sim").info["hold"] is False, 5)  # the game master let go (2 Hz heartbeat)


def _garbage(kind: str) -> list[bytes]:
    """Payloads that must all be refused for ``kind``: noise, bad envelopes, bad fields."""
    env = lambda body, v=M.VERSION, k=kind: msgpack.packb({"k": k, "v": v, "b": body}, use_bin_type=True)
    nan7 = {"dt": "f4", "sh": [7], "d": np.full(7, np.nan, np.float32).tobytes()}
    six = {"dt": "f4", "sh": [6], "d": np.zeros(6, np.float32).tobytes()}
    bad = [os.urandom(64), b"", env({}, v=99), env({}, k="nope"), msgpack.packb([1, 2, 3])]
    per_kind = {
        "joint_state": [env({"arm": "left", "timestamp": 1.0, "seq": 0, "position": nan7}),
                        env({"arm": "left", "timestamp": 1.0, "seq": 0, "position": six})],
        "joint_command": [env({"arm": "left", "timestamp": 1.0, "seq": 0, "source": "x", "position": nan7}),
                          env({"arm": "right", "timestamp": 1.0, "seq": 0, "source": "x", "position": six})],
        "chunk": [M.Chunk(0, 1.0, 1 / 30, np.full((10, 14), np.nan, np.float32)).encode(),
                  M.Chunk(0, 1.0, 1 / 30, np.zeros((10, 13), np.float32)).encode()],
        "estop": [env({"engaged": "yes", "timestamp": 1.0, "source": "", "reason": ""})],
        "hold": [env({"engaged": 1.5, "timestamp": 1.0, "source": "", "reason": ""})],
        "episode": [env({"task": "t", "seed": "x", "success": True, "steps": 1, "duration": 1.0,
                         "timestamp": 1.0, "reason": ""})],
        "world": [M.WorldState("shell_game", float("nan"), {}).encode(),
                  M.WorldState("shell_game", 1.0, {"q": [float("inf")]}).encode()],
        "instruction": [env({"text": 5, "timestamp": 1.0})],
        "cache_reset": [env({"timestamp": float("nan"), "reason": ""})],
        "image": [env({"camera": "front", "timestamp": 1.0, "seq": 0, "width": 64, "height": 64,
                       "encoding": "rgb8", "data": b"\0" * 100})],
    }
    return bad + per_kind.get(kind, [])


def _rejected(probe, node, kind):
    st = probe.status_of(node)
    return 0 if st is None else st.counters.get(f"rejected.{kind}", 0)


def test_garbage_on_every_subscribed_key_is_counted_and_survived(stack):
    p = stack.probe
    assert wait_for(lambda: _all_alive(stack), 60)
    # past "starting": a node's heartbeat runs from its first line, its subscriptions are declared during its setup
    assert p.wait_for(lambda: all(p.status_of(n) and p.status_of(n).state != "starting" for n in NODES), 30)
    subscribed = {n: p.status_of(n).info["subscribed"] for n in NODES}
    assert "chunk" in subscribed["executor"] and "arm_command" in subscribed["sim"]
    before = {(n, SPECS[k].message): _rejected(p, n, SPECS[k].message) for n in NODES for k in subscribed[n]}
    sent: dict[tuple[str, str], int] = {}
    keys = sorted({k for ks in subscribed.values() for k in ks})
    for key in keys:
        kind = SPECS[key].message
        fields = {"arm": "left"} if "{arm}" in SPECS[key].template else \
            {"camera": "front"} if "{camera}" in SPECS[key].template else {}
        payloads = _garbage(kind)
        for payload in payloads:
            p.put(key, payload, **fields)
            time.sleep(0.005)
        for n in NODES:
            if key in subscribed[n]:
                sent[(n, kind)] = sent.get((n, kind), 0) + len(payloads)
    n_chunks = p.count("chunk")

    def all_counted():
        return all(_rejected(p, n, kind) - before[(n, kind)] >= k for (n, kind), k in sent.items())

    def short() -> dict:  # (node, kind) -> (counted, sent), only where counting fell short
        counted = {nk: _rejected(p, *nk) - before[nk] for nk in sent}
        return {nk: (counted[nk], k) for nk, k in sent.items() if counted[nk] < k}

    assert p.wait_for(all_counted, 15), short()
    # still alive, still working, the e-stop was not latched by junk
    assert _all_alive(stack)
    assert p.wait_for(lambda: p.count("chunk") > n_chunks + 3, 20), stack.logs()
    assert not p.latest("executor_status").info["estop"]
    assert all(stack.node(n).get("restarts") == 0 for n in NODES), stack.status()


def test_two_robot_namespaces_do_not_cross_talk(stack, tmp_path):
    other = "otherrobot"
    toml = f"""
robot = "{other}"
[router]
enabled = false
connect = ["{stack.endpoint}"]
[[node]]
name = "policy"
args = ["--policy", "expert:shell_game"]
env = {{ MUJOCO_GL = "egl", OMP_NUM_THREADS = "1" }}
[[node]]
name = "executor"
env = {{ OMP_NUM_THREADS = "1" }}
"""
    with LaunchedStack(toml, tmp_path, name="other") as b, Probe(other, stack.endpoint) as pb:
        for key in ("chunk", "arm_state", "world", "status", "arm_command"):
            pb.watch(key)
        assert pb.wait_for(lambda: pb.alive.get("policy") and pb.alive.get("executor"), 60), b.logs()
        assert pb.wait_for(lambda: pb.status_of("executor") and pb.status_of("policy"), 10)
        n_a = stack.probe.count("chunk")
        time.sleep(3.0)
        # stack A's sim publishes 100 Hz states and 30 Hz world states, none of which reach B
        assert pb.count("arm_state") == 0 and pb.count("world") == 0 and pb.count("chunk") == 0
        assert pb.count("arm_command") == 0  # B's executor has no arm state to start from
        assert pb.status_of("executor").state == "waiting for arm state"
        assert pb.status_of("policy").state.startswith("waiting")
        # ...and A saw neither B's nodes nor any of their traffic, and kept working
        assert {n for n, up in stack.probe.alive.items() if up} == set(NODES)
        assert stack.probe.count("chunk") > n_a


def test_sim_reset_queryable_switches_seed_and_refuses_unknown_tasks(stack):
    p = stack.probe
    n_episodes = p.count("episode")
    (reply,) = p.query("sim_reset", M.SimReset("shell_game", 7), timeout=20)
    assert reply.ok and reply.seed == 7 and reply.instruction
    assert p.wait_for(lambda: p.count("episode") > n_episodes, 10)
    assert p.latest("episode").reason in ("reset", "timeout", "success")  # why the previous one ended
    (bad,) = p.query("sim_reset", M.SimReset("no_such_task", 1), timeout=20)
    assert not bad.ok and "no_such_task" in bad.error
    assert p.wait_for(lambda: p.status_of("sim").info["seed"] >= 7 and p.status_of("sim").state == "ok", 10)


def _ctl(stack, *args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "streampi", "node", "ctl", *args, "--robot", ROBOT,
                           "--connect", stack.endpoint], capture_output=True, text=True, timeout=60)


def test_estop_from_the_terminal_latches_and_releases(stack):
    p = stack.probe
    assert _ctl(stack, "estop", "--reason", "test").returncode == 0
    assert p.wait_for(lambda: p.latest("executor_status").info["estop"], 10)
    assert p.wait_for(lambda: p.status_of("sim").info["estop"], 10)  # the simulated arms hold too
    n = p.count("chunk")
    assert p.wait_for(lambda: p.count("chunk") > n + 2, 10)  # chunks keep coming...
    assert p.latest("executor_status").info["estop"]  # ...and do not release it
    assert p.latest("executor_status").info["counters"].get("rejected_estop", 0) > 0
    out = _ctl(stack, "status")
    assert out.returncode == 0 and "executor" in out.stdout and "estop" in out.stdout
    assert _ctl(stack, "release").returncode == 0
    assert p.wait_for(lambda: not p.latest("executor_status").info["estop"], 10)
    assert p.wait_for(lambda: p.latest("executor_status").state == "tracking", 20)
    assert p.wait_for(lambda: not p.status_of("sim").info["estop"], 10)


def test_hold_from_the_terminal_holds_the_arms_and_unhold_lets_them_move(stack):
    p = stack.probe
    # in the robot's turn of an episode: the sim's own hold would otherwise end the operator's at the release
    assert p.wait_for(lambda: p.status_of("sim").info["hold"] is False and
                      p.latest("executor_status").state == "tracking", 20)
    t0 = time.monotonic()
    assert _ctl(stack, "hold", "--reason", "test").returncode == 0
    assert p.wait_for(lambda: any(t > t0 and m.state == "hold" and m.info["hold_reason"] == "ctl: test"
                                  for t, m in p.arrivals("executor_status")), 10)
    t1 = time.monotonic()
    assert _ctl(stack, "unhold").returncode == 0
    assert p.wait_for(lambda: any(t > t1 and m.state == "tracking" for t, m in p.arrivals("executor_status")), 10)


def test_kill_policy_executor_holds_supervisor_restarts_chunks_resume(stack):
    p = stack.probe
    assert wait_for(lambda: _all_alive(stack), 60)
    # kill early in an episode: an episode reset restarts the executor (mode idle), which would hold
    # the arms too but not exercise the watchdog
    n = p.count("episode")
    assert p.wait_for(lambda: p.count("episode") > n, 30)
    t_episode = p.arrivals("episode")[-1][0]
    assert p.wait_for(lambda: any(t > t_episode + 0.3 and m.state == "tracking"  # the restarted executor
                                  for t, m in p.arrivals("executor_status")), 20)
    old = stack.node("policy")
    os.kill(old["pid"], signal.SIGKILL)
    t_kill = time.monotonic()

    def held():
        st = p.latest("executor_status")
        return st.state == "watchdog" and max(abs(v) for v in st.info["velocity"]) < 1e-6

    assert p.wait_for(lambda: p.latest("executor_status").state == "watchdog", 5), stack.logs()
    t_watchdog = time.monotonic() - t_kill
    assert p.wait_for(held, 5), p.latest("executor_status").info["velocity"]
    print(f"watchdog after {t_watchdog:.2f} s (timeout {WATCHDOG} s), held after {time.monotonic() - t_kill:.2f} s")
    assert t_watchdog < WATCHDOG + 2.0  # bounded: the timeout plus status/heartbeat latency on a loaded box
    assert wait_for(lambda: stack.node("policy").get("restarts") == 1 and stack.node("policy").get("pid") != old["pid"],
                    30), stack.status()
    assert stack.node("policy")["last_rc"] == -signal.SIGKILL
    t_restart = time.monotonic()
    assert p.wait_for(lambda: any(t > t_restart and m.seq >= 2 for t, m in p.arrivals("chunk")), 60), stack.logs()
    assert p.wait_for(lambda: p.latest("executor_status").state == "tracking", 10)
    assert not pid_alive(old["pid"])


def test_sigint_stops_every_child_within_5_s(stack):
    pids = stack.child_pids()
    assert len(pids) == 3 and all(pid_alive(pid) for pid in pids)
    took = stack.stop()
    assert stack.proc.returncode == 0
    assert took <= 5.0, f"shutdown took {took:.2f} s"
    assert not any(pid_alive(pid) for pid in pids)
    status = stack.status()
    assert all(n["process"] == "stopped" for n in status["nodes"])
    for n in NODES:
        assert (stack.log_dir / f"{n}.log").stat().st_size > 0
