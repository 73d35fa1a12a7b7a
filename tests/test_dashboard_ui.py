"""DashboardUI without a browser: a real viser server, a fake clock, the handles' contents checked."""
import re

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from dashboards.model import DashboardModel  # noqa: E402
from dashboards.ui import Controls, DashboardUI, display_size  # noqa: E402
from nodes.probe import free_port  # noqa: E402


class Clock:
    t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def ui():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    calls = []
    controls = Controls(
        estop=lambda on: calls.append(("estop", on)) or "sent",
        set_instruction=lambda text: calls.append(("instruction", text)) or "sent",
        reset_cache=lambda: calls.append(("reset",)) or "sent",
        sim_reset=lambda task, seed: 1 / 0,  # a failing command is shown, not raised
    )
    clock = Clock()
    model = DashboardModel(tip_fn=lambda q: np.stack([q[:, 0:3], q[:, 7:10]], axis=1))
    u = DashboardUI(server, model, controls, tasks=("shell_game",), clock=clock)
    try:
        yield u, model, clock, calls
    finally:
        server.stop()


def banner(u) -> str:
    return re.search(r'data-estop="(\w+)"', u._estop_html.content).group(1)


def test_estop_banner_follows_the_executor_and_goes_stale(ui):
    u, m, clock, _ = ui
    u.refresh()
    assert banner(u) == "unknown"
    m.on_executor_status({"estop": False, "state": "tracking"}, clock.t)
    u.refresh()
    assert banner(u) == "armed"
    clock.t += 0.1
    m.on_executor_status({"estop": True, "state": "estop"}, clock.t)
    u.refresh()
    assert banner(u) == "latched" and "E-STOP LATCHED" in u._estop_html.content
    clock.t += 5.0  # the executor stopped reporting: never keep showing its last state
    u.refresh()
    assert banner(u) == "unknown"
    # the task's hold (the shell game's game master): armed, holding, and why
    m.on_executor_status({"estop": False, "state": "hold", "hold": True, "hold_reason": "sim: shell_game: <shuffle>"},
                         clock.t)
    u.refresh()
    assert banner(u) == "holding" and "EXECUTOR HOLDING — sim: shell_game: &lt;shuffle&gt;" in u._estop_html.content
    clock.t += 0.1
    m.on_executor_status({"estop": True, "state": "estop", "hold": True, "hold_reason": "x"}, clock.t)
    u.refresh()
    assert banner(u) == "latched"  # an e-stop outranks a hold
    clock.t += 0.1
    m.on_executor_status({"estop": False, "state": "tracking", "hold": False, "hold_reason": ""}, clock.t)
    u.refresh()
    assert banner(u) == "armed"


def test_cache_block_and_camera_frames(ui):
    u, m, clock, _ = ui
    for i in range(10):
        clock.t = 100.0 + i / 30
        for cam in ("front", "left_wrist", "right_wrist"):
            m.on_image(cam, np.full((96, 96, 3), 10 * i, np.uint8), clock.t, clock.t)
    entries = [{"seq": s, "timestamp": 100.0 + f / 30} for s, f in ((4, 2), (5, 6), (6, 9))]
    m.on_cache_status({"policy": "StreamPI T=4 sliding/stream", "cache": "sliding", "frames": 4, "capacity": 4,
                       "entries": entries, "instruction": "find the <ball>"}, clock.t)
    u.refresh()
    html = u._cache_html.content
    assert re.findall(r'class="streampi-cache-thumb" data-seq="(\d+)"', html) == ["4", "5", "6"]
    assert html.count("data:image/jpeg;base64,") == 3 and 'data-policy="sliding"' in html
    assert html.count("border:1px dashed") == 1  # one free slot of four
    assert 'class="streampi-prompt">prompt: <i>find the &lt;ball&gt;</i>' in html  # what the model encodes, escaped
    assert u.drawn == {"front": 1, "left_wrist": 1, "right_wrist": 1}  # only the newest frame is drawn
    assert u._cams["front"].image.shape == (192, 192, 3)  # 96 px repeated up for display
    clock.t += 3.0  # the feeds stop: labels say so
    u._last.pop("nodes", None)
    u.refresh()
    assert u._cams["front"].label == "front (no new frame)"


def test_nodes_table_and_chunk_lines(ui):
    u, m, clock, _ = ui
    m.on_alive("policy", True, clock.t)
    m.on_alive("policy", False, clock.t + 1)
    m.on_alive("policy", True, clock.t + 2)
    m.on_node_status("policy", {"rejected.image": 3, "steps": 10}, clock.t)
    m.set_malformed({"chunk": 2})
    m.on_chunk(np.zeros((8, 14), np.float32), clock.t, 1 / 30, clock.t + 0.05, {"total_s": 0.03})
    m.on_chunk(np.ones((8, 14), np.float32), clock.t, 1 / 30, clock.t + 0.05, {"total_s": 0.03})
    clock.t += 3
    u.refresh()
    table = u._nodes_html.content
    assert 'data-node="policy" data-alive="1"' in table and "<td>1</td>" in table  # one restart
    assert "rejected.image 3" in table and "chunk: 2" in table
    cur = u._lines["current", "left"]
    assert cur.visible and cur.points.shape == (7, 2, 3) and np.all(cur.points == 1)
    assert u._lines["previous", "left"].visible and np.all(u._lines["previous", "left"].points == 0)


def test_episode_result_shown(ui):
    u, m, _, _ = ui
    m.on_episode({"task": "shell_game", "seed": 4, "success": True, "steps": 300, "reason": "success"})
    u.refresh()
    assert "seed 4" in u._episode_md.content and "**success**" in u._episode_md.content


def test_a_failing_control_is_reported_not_raised(ui):
    u, _, _, calls = ui
    u._run(lambda: u.controls.sim_reset("shell_game", 1))
    assert "ZeroDivisionError" in u._message.content
    u._run(lambda: u.controls.estop(True))
    assert calls == [("estop", True)] and u._message.content == "sent"


def test_display_size():
    assert display_size(np.zeros((96, 128, 3), np.uint8)).shape == (192, 256, 3)
    big = np.zeros((224, 224, 3), np.uint8)
    assert display_size(big) is big
