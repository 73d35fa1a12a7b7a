"""The dashboard in the real stack: supervisor + sim + policy (a real StreamPolicy with a KV cache,
random tiny weights) + executor + dashboard over real Zenoh, the page in headless Chromium.

Checks the issue's acceptance: camera images non-blank (pixels of a screenshot), cache thumbnails
== the policy's cache status, the page's E-STOP latches the executor (executor status key), and
the dashboard survives a kill -9 of the policy node and shows the restart.
"""
import os
import signal
import time

import numpy as np
import pytest

pytest.importorskip("playwright")

from dashboards import browser as B  # noqa: E402
from model_testlib import micro_config, random_model  # noqa: E402
from nodes.probe import LaunchedStack, Probe, free_port, wait_for  # noqa: E402
from robot.piper import params as P  # noqa: E402
from streampi import checkpoint  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.stack]
ROBOT = "dashstack"
FRAMES = 3


def tiny_checkpoint(path) -> str:
    """Random weights; actions normalized into a narrow band around the home pose, so the arms
    move a little and safely (the executor clamps and checks collisions anyway)."""
    home = np.tile(np.append(P.HOME_QPOS, 0.035), 2)
    band = np.tile(np.append(np.full(6, 0.05), 0.01), 2)
    stats = {
        "state": {"q01": (home - 1.0).tolist(), "q99": (home + 1.0).tolist()},
        "actions": {"q01": (home - band).tolist(), "q99": (home + band).tolist()},
    }
    # the prompt holds the sim task's instruction + 14 state tokens (byte tokenizer): ~110 tokens
    checkpoint.save(path, random_model(micro_config(action_horizon=10, max_prompt_len=160)), stats)
    return str(path)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    work = tmp_path_factory.mktemp("dashstack")
    ckpt = tiny_checkpoint(work / "ckpt")
    hport = free_port()
    toml = f"""
robot = "{ROBOT}"
[[node]]
name = "sim"
args = ["--image-size", "96", "--state-hz", "100"]
env = {{ MUJOCO_GL = "egl", OMP_NUM_THREADS = "1" }}
[[node]]
name = "policy"
args = ["--policy", "{ckpt}", "--frames", "{FRAMES}", "--cache", "tumbling", "--delta", "3", "--threads", "1"]
backoff = 0.2
env = {{ OMP_NUM_THREADS = "1" }}
[[node]]
name = "executor"
args = ["--watchdog", "0.5"]
env = {{ OMP_NUM_THREADS = "1" }}
[[node]]
name = "dashboard"
args = ["--port", "{hport}"]
env = {{ OMP_NUM_THREADS = "1" }}
"""
    # The browser stands for the user's machine. Sharing two cores with the stack's busy main threads (each node its
    # own session, so its own scheduler group) it got a fifth of a core: page calls took 4-20 s here, over 60 s on a
    # slower CI host. Below the browser they take ~2 s. Nice 10, not 19: a stack given almost no CPU left the
    # restarted policy too slow to come back within the test's wait.
    s = LaunchedStack(toml, work, nice=10)
    probe = None
    try:
        probe = Probe(ROBOT, s.endpoint)  # inside the try: a probe that cannot connect must not orphan the stack
        for key in ("cache_status", "executor_status", "chunk"):
            probe.watch(key)
        nodes = ("sim", "policy", "executor", "dashboard")
        assert wait_for(lambda: all(probe.alive.get(n) for n in nodes), 120), f"stack did not come up\n{s.logs()}"
        assert wait_for(lambda: probe.count("chunk") >= 2, 60), f"no chunks\n{s.logs()}"
        # half the device pixels: a quarter of the software-WebGL raster beside the stack (camera crops stay 96 px)
        with B.open_page(f"http://127.0.0.1:{hport}", 1280, 900, timeout=90, scale=0.5) as page:
            s.page, s.probe = page, probe
            yield s
    finally:
        if probe is not None:
            probe.close()
        s.stop()


def test_the_stack_runs_below_the_browser(stack):
    """Every node at nice 10, its own session's scheduler autogroup too where the kernel has them."""
    for name in ("sim", "policy", "executor", "dashboard"):
        pid = stack.node(name)["pid"]
        assert os.getpriority(os.PRIO_PROCESS, pid) == 10, name
        group = f"/proc/{pid}/autogroup"
        if os.path.exists(group):
            assert open(group).read().split()[-1] == "10", (name, open(group).read())


def test_real_cameras_are_not_blank(stack):
    def ok():
        imgs = B.camera_images(stack.page)
        return len(imgs) == 3 and all(min(a.shape[:2]) >= 64 and a.std() > 5 for a in imgs.values())

    assert B.wait_for(ok, 90, period=0.5, what="three non-blank sim cameras")


def test_every_plot_draws_its_line(stack):
    # the dashboard pushes nothing before this page opened, so every plot got its first data on a live page
    assert B.wait_for(lambda: (n := B.plot_line_pixels(stack.page)) and min(n) > 50, 60, period=1.0,
                      what="a line in every plot")


def _page_matches_recent_status(page, probe, window: float = 3.0) -> int | None:
    got = B.cache_seqs(page)
    recent = [[e.seq for e in m.entries] for t, m in probe.arrivals("cache_status") if time.monotonic() - t < window]
    return len(got) if got and got in recent else None


def test_cache_thumbnails_match_the_policys_cache_status(stack):
    page, probe = stack.page, stack.probe
    seen = set()

    def matched_two_levels():
        n = _page_matches_recent_status(page, probe)
        if n is not None:
            seen.add(n)
        return len(seen) >= 2

    assert B.wait_for(matched_two_levels, 90, period=0.1, what="thumbnails == cache status at two fill levels")
    assert max(seen) <= FRAMES
    assert page.get_attribute("#streampi-cache", "data-policy") == "tumbling"
    assert B.cache_images_shown(page) >= 1  # thumbnails are real frames matched by timestamp


def test_page_estop_latches_the_executor(stack):
    page, probe = stack.page, stack.probe

    def executor_estop():
        m = probe.latest("executor_status")
        return None if m is None else m.info.get("estop")

    B.wait_for(lambda: executor_estop() is False, 30, what="executor running")
    B.press(page, "E-STOP")
    # the page sends the press from its busy main thread: the page's timeout, not the executor's
    B.wait_for(lambda: executor_estop() is True, B.PAGE_TIMEOUT, what="executor status estop=True")
    B.wait_for(lambda: B.estop_state(page) == "latched", B.PAGE_TIMEOUT, what="latched banner")
    time.sleep(1.5)  # chunks keep coming; the latch holds
    assert executor_estop() is True
    B.press(page, "Release e-stop")
    B.wait_for(lambda: executor_estop() is False, B.PAGE_TIMEOUT, what="executor released")


def test_dashboard_survives_policy_restart(stack):
    page = stack.page
    row = B.wait_for(lambda: (lambda r: r if r and r[0] else None)(B.node_row(page, "policy")), 30, what="policy up")
    restarts0 = row[1]
    print("policy row before the kill", row, "supervisor:", stack.node("policy"))
    pid = stack.node("policy")["pid"]
    dash_pid = stack.node("dashboard")["pid"]
    os.kill(pid, signal.SIGKILL)
    B.wait_for(lambda: (lambda r: r is not None and r[0] and r[1] >= restarts0 + 1)(B.node_row(page, "policy")), 120,
               period=0.5, what="policy restarted and shown up again with one more restart")
    assert stack.node("dashboard")["pid"] == dash_pid  # the dashboard itself was not restarted
    # the page counts restarts from liveliness tokens; the supervisor from its own bookkeeping
    assert B.wait_for(lambda: B.node_row(page, "policy")[1] == stack.node("policy")["restarts"], B.PAGE_TIMEOUT,
                      what="page restarts == supervisor restarts")
    # the restarted policy fills a fresh cache and the page follows it
    assert B.wait_for(lambda: _page_matches_recent_status(page, stack.probe), 60, period=0.1,
                      what="thumbnails follow the restarted policy")
    imgs = B.camera_images(page)
    assert len(imgs) == 3 and all(a.std() > 5 for a in imgs.values())
