"""The dashboard node's Zenoh wiring, in one process and without a browser: real messages over a
real Zenoh session (``dashboards.traffic``) reach the model; the page's controls publish; garbage
is counted and survived."""
import threading
import time

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")

from dashboards.browser import open_page_socket  # noqa: E402
from dashboards.node import MANIFEST, Dashboard  # noqa: E402
from dashboards.traffic import SyntheticTraffic, client_config, router_config  # noqa: E402
from nodes import messages as M  # noqa: E402
from nodes.node import Node  # noqa: E402
from nodes.probe import free_port, wait_for  # noqa: E402

pytestmark = pytest.mark.stack
ROBOT = "dashnode"


@pytest.fixture(scope="module")
def dash():
    zport = free_port()
    router = zenoh.open(router_config(zport))
    session = zenoh.open(client_config(zport))
    traffic = SyntheticTraffic(session, ROBOT, size=96, cache="sliding", frames=3, delta=3)
    stop = threading.Event()
    ticker = threading.Thread(target=traffic.run, args=(stop,), daemon=True)
    ticker.start()
    node = Node(MANIFEST, robot=ROBOT, connect=[f"tcp/127.0.0.1:{zport}"])
    d = Dashboard(node, port=free_port(), sim_controls=True)
    loop = threading.Thread(target=d.run, daemon=True)
    loop.start()
    try:
        yield d, traffic, session
    finally:
        node.stop()
        loop.join(timeout=5)
        d.close()
        node.close()
        stop.set()
        ticker.join(timeout=5)
        traffic.close()
        session.close()
        router.close()


def test_messages_reach_the_model(dash):
    d, _, _ = dash
    m = d.model
    assert wait_for(lambda: all(m.frame(c) is not None for c in ("front", "left_wrist", "right_wrist")), 20)
    assert wait_for(lambda: len(m.cache().entries) == 3, 20)
    # every cache entry matched to a frame received here (once the entries postdate our subscription)
    assert wait_for(lambda: all(t.image is not None for t in m.cache_thumbnails()), 10)
    thumbs = m.cache_thumbnails()
    assert len(thumbs) == 3 and [t.seq for t in thumbs] == sorted(t.seq for t in thumbs)
    assert wait_for(lambda: len(m.executed_path()) >= 5, 20)  # FK of the measured state (robot.kinematics)
    cur, _ = m.chunks()
    assert cur.tips.shape == (30, 2, 3) and np.isfinite(cur.tips).all()
    assert np.all(cur.tips[:, 0, 1] > cur.tips[:, 1, 1])  # the left tip stays left (+y) of the right one
    assert wait_for(lambda: len(m.series("executor_hz")[1]) >= 2, 20)
    assert 150 < np.median(m.series("executor_hz")[1]) < 250  # from the ticks counter, 200 Hz
    assert wait_for(lambda: {"sim", "policy", "executor", "dashboard"} <= set(m.nodes()), 20)


def test_frames_are_pushed_only_while_a_page_is_open(dash):
    d, _, _ = dash
    assert wait_for(lambda: d.model.frame("front") is not None, 20)
    time.sleep(1.0)  # ~30 frames arrive with nobody looking
    assert d.ui.drawn["front"] == 0 and not d.server.get_clients()
    with open_page_socket(d.server.get_port()):
        assert wait_for(lambda: d.ui.drawn["front"] > 5, 20)  # frames pushed to the page
    assert wait_for(lambda: not d.server.get_clients(), 10)
    time.sleep(0.3)  # a refresh already past its check may still finish
    settled = d.ui.drawn["front"]
    time.sleep(1.0)
    assert d.ui.drawn["front"] == settled


def test_controls_publish(dash):
    d, traffic, session = dash
    got = []
    sub = session.declare_subscriber(d.node.keys.key("instruction"),
                                     lambda s: got.append(M.decode(s.payload.to_bytes(), "instruction")))
    try:
        assert "Type" in d._set_instruction("   ")  # empty: refused, nothing sent
        # a fresh subscriber takes a moment to be routed: send until it hears one
        assert wait_for(lambda: "sent" in d._set_instruction("pick up the cup") and got, 10, poll=0.5)
        assert {m.text for m in got} == {"pick up the cup"}
        assert wait_for(lambda: d.model.instruction() == "pick up the cup", 10)  # read back from the key
    finally:
        sub.undeclare()
    d._estop(True)
    assert wait_for(lambda: traffic.estop and d.model.estop_latched() is True, 10)
    d._estop(False)
    assert wait_for(lambda: not traffic.estop and d.model.estop_latched() is False, 10)
    assert "no reply" in d._sim_reset("shell_game", 3)  # no sim node in this test: a clear message


def test_garbage_is_counted_and_survived(dash):
    d, _, session = dash
    keys = d.node.keys
    bad = {
        keys.image("front"): b"\x00not msgpack",
        keys.key("chunk"): M.encode(M.Instruction("wrong kind")),
        keys.key("cache_status"): b"\x93\x01\x02\x03",
    }
    for key, payload in bad.items():
        session.put(key, payload)
    assert wait_for(lambda: sum(d.node.rejects.counts.values()) >= 3, 10)
    assert wait_for(lambda: sum(d.model.malformed().values()) >= 3, 10)  # shown on the page
    before = d.model.frame("front").count
    assert wait_for(lambda: d.model.frame("front").count > before + 5, 10)  # still receiving
