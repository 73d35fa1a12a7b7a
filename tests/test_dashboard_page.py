"""The dashboard node in its own process, fed real messages over a real Zenoh session by an in-test
publisher (``dashboards.traffic``), checked in headless Chromium through Playwright.

The same checks against the real sim + policy + executor stack are in test_dashboard_stack.py.
"""
import collections
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("playwright")
zenoh = pytest.importorskip("zenoh")

from dashboards import browser as B  # noqa: E402
from dashboards.traffic import SyntheticTraffic, client_config, router_config  # noqa: E402
from nodes import messages as M  # noqa: E402
from nodes.keys import Keys  # noqa: E402

pytestmark = [pytest.mark.browser, pytest.mark.stack]
REPO = Path(__file__).resolve().parents[1]
ROBOT = "dashtest"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(port: int, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"dashboard exited with {proc.returncode}")
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2.0).read()
            return
        except OSError:
            time.sleep(0.3)
    raise TimeoutError("dashboard did not start serving")


class Latest:
    """The newest decoded message on a key, seen by the test itself."""

    def __init__(self, session, key: str, kind: str):
        self.msg = None
        self.history = collections.deque(maxlen=50)  # (receive time, message)
        self._sub = session.declare_subscriber(key, self._on)
        self._kind = kind

    def _on(self, sample) -> None:
        try:
            self.msg = M.decode(sample.payload.to_bytes(), self._kind)
            self.history.append((time.monotonic(), self.msg))
        except M.DecodeError:
            pass

    def close(self) -> None:
        self._sub.undeclare()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    try:
        B.chromium_path()
    except FileNotFoundError as e:
        pytest.fail(str(e))  # make test installs it (sysdeps); a missing browser is a setup error
    zport, hport = free_port(), free_port()
    router = zenoh.open(router_config(zport))
    session = zenoh.open(client_config(zport))
    traffic = SyntheticTraffic(session, ROBOT, cache="tumbling", frames=4, delta=4)
    stop = threading.Event()
    ticker = threading.Thread(target=traffic.run, args=(stop,), daemon=True)
    ticker.start()
    log = open(tmp_path_factory.mktemp("dash") / "dashboard.log", "w+")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "streampi", "node", "dashboard", "--robot", ROBOT, "--sim-controls",
         "--connect", f"tcp/127.0.0.1:{zport}", "--port", str(hport)],
        cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=env,
    )
    keys = Keys(ROBOT)
    cache = Latest(session, keys.key("cache_status"), "cache_status")
    executor = Latest(session, keys.key("executor_status"), "status")
    try:
        wait_http(hport, proc)
        with B.open_page(f"http://127.0.0.1:{hport}", 1280, 900, timeout=60) as page:
            yield {"page": page, "traffic": traffic, "cache": cache, "executor": executor, "proc": proc}
    finally:
        cache.close()
        executor.close()
        proc.send_signal(2)  # SIGINT: the node closes its session and exits
        try:
            rc = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = "killed"
        stop.set()
        ticker.join(timeout=5)
        traffic.close()
        session.close()
        router.close()
        log.seek(0)
        print(log.read()[-3000:])
        assert rc == 0, "the dashboard node did not exit cleanly on SIGINT"


def cameras_not_blank(page) -> dict | None:
    """The three camera images from one screenshot, if every one shows a pattern (not flat)."""
    imgs = B.camera_images(page)
    ok = len(imgs) == 3 and all(a.shape[0] >= 100 and a.shape[1] >= 100 and a.std() > 10 for a in imgs.values())
    return imgs if ok else None


def test_camera_images_are_not_blank(stack):
    imgs = B.wait_for(lambda: cameras_not_blank(stack["page"]), 60, period=0.5, what="three non-blank cameras")
    assert sorted(imgs) == ["front", "left_wrist", "right_wrist"]
    # each stream shows its own picture (the synthetic cameras differ in colour)
    means = [imgs[c].reshape(-1, 3).mean(0) for c in ("front", "left_wrist", "right_wrist")]
    assert min(np.abs(a - b).max() for i, a in enumerate(means) for b in means[i + 1:]) > 10


def test_cache_thumbnails_match_cache_status(stack):
    """The thumbnails on the page are exactly the entries of a cache status the policy published in
    the last 3 s (a loaded machine may show the page a few updates late), at several fill levels."""
    page, cache = stack["page"], stack["cache"]
    matched = set()

    def same() -> bool:
        got = B.cache_seqs(page)
        recent = [[e.seq for e in m.entries] for t, m in list(cache.history) if time.monotonic() - t < 3.0]
        if got and got in recent:
            matched.add(len(got))
        return len(matched) >= 2  # tumbling, capacity 4: the count goes 1, 2, 3, 4, flush, 1, ...

    B.wait_for(same, 60, period=0.1, what="page thumbnails == a recent cache status, at two fill levels")
    assert B.cache_images_shown(page) >= 1  # matched to real frames, not only placeholders
    assert page.get_attribute("#streampi-cache", "data-policy") == "tumbling"


def test_estop_button_latches_executor_and_release(stack):
    page, executor = stack["page"], stack["executor"]
    B.wait_for(lambda: B.estop_state(page) == "armed", 20, what="armed banner")
    B.press(page, "E-STOP")
    B.wait_for(lambda: executor.msg is not None and executor.msg.info.get("estop") is True, 10,
               what="executor status estop=True")
    B.wait_for(lambda: B.estop_state(page) == "latched", 10, what="latched banner")
    time.sleep(1.0)
    assert executor.msg.info["estop"] is True and B.estop_state(page) == "latched"  # stays latched
    B.press(page, "Release e-stop")
    B.wait_for(lambda: executor.msg.info.get("estop") is False, 10, what="executor released")
    B.wait_for(lambda: B.estop_state(page) == "armed", 10, what="armed banner again")


def test_dashboard_survives_policy_restart_and_shows_it(stack):
    page, traffic, proc = stack["page"], stack["traffic"], stack["proc"]
    B.wait_for(lambda: B.node_row(page, "policy") == (True, 0), 20, what="policy up, 0 restarts")
    seq_before = max(B.wait_for(lambda: B.cache_seqs(page), 10, what="cache shown"))
    traffic.drop_node("policy")
    B.wait_for(lambda: B.node_row(page, "policy") == (False, 0), 20, what="policy shown DOWN")
    time.sleep(1.0)
    traffic.revive_node("policy")  # restarted: empty cache, seq from 0
    B.wait_for(lambda: B.node_row(page, "policy") == (True, 1), 20, what="policy up again, 1 restart")
    # the restarted policy numbers its units from 0 again: the page shows the new cache, not the old
    B.wait_for(lambda: (lambda s: bool(s) and max(s) < seq_before)(B.cache_seqs(page)), 20, what="fresh cache")
    assert proc.poll() is None
    # the cameras kept streaming through it
    assert B.wait_for(lambda: cameras_not_blank(page), 30, period=0.5, what="cameras after the restart")


def test_page_shows_no_error_and_counters(stack):
    page = stack["page"]
    text = page.inner_text("#streampi-nodes")
    assert "malformed messages seen here: none" in text
    assert np.isfinite(float(page.get_attribute("#streampi-cache", "data-count")))
