"""DashboardModel: plain state, no Zenoh, no viser."""
import threading

import numpy as np
import pytest

from dashboards.model import (
    DashboardConfig,
    DashboardModel,
    cache_event,
    inference_seconds,
    polyline_segments,
    trajectory_colors,
)


def _img(value: int, h: int = 48, w: int = 64) -> np.ndarray:
    return np.full((h, w, 3), value, dtype=np.uint8)


def _tips(q: np.ndarray) -> np.ndarray:
    """Stand-in FK: tip = first three joints of each arm (enough to check the wiring)."""
    return np.stack([q[:, 0:3], q[:, 7:10]], axis=1)


def test_cache_thumbnails_match_frames_by_timestamp():
    m = DashboardModel(DashboardConfig(frame_ring=20, match_tolerance=0.01))
    for i in range(30):  # frames at 30 Hz with brightness = index
        m.on_image("front", _img(i), timestamp=i / 30, now=i / 30)
    # entries for frames 12, 17, 22, 27 (+2 ms jitter) and one whose frame left the ring (frame 3)
    entries = [{"seq": s, "timestamp": f / 30 + 0.002} for s, f in enumerate((3, 12, 17, 22, 27))]
    m.on_cache_status({"policy": "sliding", "frames": 5, "capacity": 5, "entries": entries}, now=1.0)
    thumbs = m.cache_thumbnails()
    assert [t.seq for t in thumbs] == [0, 1, 2, 3, 4]  # one per entry, in order
    assert thumbs[0].image is None  # frame 3 fell out of the 20-frame ring
    assert [int(t.image[0, 0, 0]) for t in thumbs[1:]] == [12, 17, 22, 27]
    assert thumbs[-1].age == pytest.approx(29 / 30 - (27 / 30 + 0.002))
    assert thumbs[1].image.shape[1] == m.config.thumb_width


def test_matched_thumbnails_stay_pinned_while_in_the_cache():
    m = DashboardModel(DashboardConfig(frame_ring=5))
    for i in range(3):
        m.on_image("front", _img(i), i / 30, i / 30)
    m.on_cache_status({"policy": "x", "capacity": 2, "entries": [{"seq": 0, "timestamp": 2 / 30}]}, 0.1)
    assert m.cache_thumbnails()[0].image is not None  # matched (the UI asks on every cache change)
    for i in range(3, 40):  # a slow policy: its frame leaves the 5-frame ring
        m.on_image("front", _img(i), i / 30, i / 30)
    t = m.cache_thumbnails()[0]
    assert t.image is not None and int(t.image[0, 0, 0]) == 2 and t.age == pytest.approx(37 / 30)
    m.on_cache_status({"policy": "x", "capacity": 2, "entries": [{"seq": 1, "timestamp": 39 / 30}]}, 2.0)
    m.cache_thumbnails()
    assert list(m._pinned) == [(1, 39 / 30)]  # the evicted entry's thumbnail is dropped


def test_thumbnails_only_from_the_thumb_camera_and_clock_reset_clears_ring():
    m = DashboardModel()
    m.on_image("left_wrist", _img(9), 1.0, 1.0)
    m.on_cache_status({"policy": "tumbling", "capacity": 3, "entries": [{"seq": 0, "timestamp": 1.0}]}, 1.0)
    assert m.cache_thumbnails()[0].image is None
    m.on_image("front", _img(5), 1.0, 1.0)
    assert m.cache_thumbnails()[0].image is not None
    m.on_image("front", _img(6), 0.1, 1.1)  # the camera host restarted: its clock went back
    m.on_cache_status({"policy": "tumbling", "capacity": 3, "entries": [{"seq": 1, "timestamp": 1.0}]}, 1.2)
    assert m.cache_thumbnails()[0].image is None  # old frames are no match for new entries


@pytest.mark.parametrize(
    "old,new,event",
    [
        ([], [(0, 0.0)], "fill"),
        ([(0, 0.0)], [(0, 0.0), (1, 0.1)], "fill"),
        ([(0, 0.0), (1, 0.1)], [(1, 0.1), (2, 0.2)], "slide"),
        ([(0, 0.0), (1, 0.1)], [(2, 0.2)], "flush"),
        ([(0, 0.0), (1, 0.1)], [], "flush"),
        ([(5, 0.5), (6, 0.6)], [(0, 0.0)], "reset"),
        ([], [], "empty"),
    ],
)
def test_cache_event(old, new, event):
    assert cache_event(old, new) == event


def test_cache_status_fields():
    m = DashboardModel()
    m.on_cache_status({"policy": "tumbling", "frames": 5, "capacity": 5, "entries": [], "bytes": 10}, 2.0)
    c = m.cache()
    assert (c.policy, c.frames, c.capacity, c.entries, c.extra) == ("tumbling", 5, 5, (), {"bytes": 10})


def test_chunks_keep_current_and_previous_with_fk_and_plots():
    m = DashboardModel(tip_fn=_tips)
    a1 = np.zeros((10, 14), np.float32)
    a2 = np.ones((10, 14), np.float32)
    m.on_chunk(a1, timestamp=1.0, dt=1 / 30, now=1.05, timings={"node_step_s": 0.03, "obs_age_s": 0.05})
    m.on_chunk(a2, timestamp=2.0, dt=1 / 30, now=2.04, timings={"total_s": 0.05, "obs_age_s": 0.04})
    cur, prev = m.chunks()
    assert cur.tips.shape == (10, 2, 3) and np.all(cur.tips == 1) and np.all(prev.tips == 0)
    t, age = m.series("chunk_age_ms")
    np.testing.assert_allclose(age, [50.0, 40.0], atol=1e-6)
    _, inf = m.series("inference_ms")
    np.testing.assert_allclose(inf, [30.0, 50.0], atol=1e-6)
    with pytest.raises(ValueError):
        m.on_chunk(np.zeros((10, 7)), 1.0, 1 / 30, 1.0)


def test_inference_seconds():
    assert inference_seconds({"total_s": 0.1, "encode_s": 0.05, "node_step_s": 0.12}) == 0.1
    assert inference_seconds({"node_step_s": 0.12, "obs_age_s": 0.2}) == 0.12
    assert np.isnan(inference_seconds({"obs_age_s": 0.2}))  # an age is not an inference time


def test_executed_path_sampled_at_path_period_and_bounded():
    m = DashboardModel(DashboardConfig(path_points=5, path_period=0.1), tip_fn=_tips)
    for i in range(100):  # 100 Hz state for 1 s
        for arm in ("left", "right"):
            m.on_joint_state(arm, np.full(7, i, np.float32), timestamp=i / 100, now=i / 100)
    path = m.executed_path()
    assert path.shape == (5, 2, 3)  # bounded ring
    assert np.all(np.diff(path[:, 0, 0]) >= 9)  # ~10 state samples apart
    with pytest.raises(ValueError):
        m.on_joint_state("left", np.zeros(6), 0.0, 0.0)


def test_executor_status_estop_and_series():
    m = DashboardModel()
    assert m.estop_latched() is None
    m.on_executor_status({"estop": True, "loop_hz": 199.5, "tracking_error": [0.001, -0.003]}, 1.0)
    assert m.estop_latched() is True
    assert m.series("executor_hz")[1].tolist() == [199.5]
    np.testing.assert_allclose(m.series("tracking_mrad")[1], [3.0])
    # ChunkExecutor.status() as the executor node sends it: rate from the ticks counter
    m2 = DashboardModel()
    m2.on_executor_status({"estop": False, "ticks": 1000, "stamp": 10.0, "tracking_error": None}, 10.0)
    m2.on_executor_status({"estop": False, "ticks": 1020, "stamp": 10.1,
                           "tracking_error": {"max": 0.004, "left": 0.004, "right": 0.001}}, 10.1)
    np.testing.assert_allclose(m2.series("executor_hz")[1], [200.0])
    np.testing.assert_allclose(m2.series("tracking_mrad")[1], [4.0])
    m.on_executor_status({"estop": False}, 2.0)
    assert m.estop_latched() is False
    m.on_executor_status({"state": "estop"}, 3.0)  # no flag: the state string decides
    assert m.estop_latched() is True


def test_node_health_counts_restarts():
    m = DashboardModel()
    m.on_alive("policy", True, 1.0)
    m.on_alive("policy", False, 2.0)
    m.on_alive("policy", True, 3.0)
    m.on_alive("policy", True, 3.5)  # a repeated PUT is not a restart
    h = m.nodes()["policy"]
    assert (h.alive, h.appearances, h.since) == (True, 2, 3.0)
    m.set_malformed({"image": 3})
    assert m.malformed() == {"image": 3}


def test_bounded_memory_over_many_messages():
    cfg = DashboardConfig(frame_ring=10, plot_points=7)
    m = DashboardModel(cfg, tip_fn=_tips)
    for i in range(2000):
        m.on_image("front", _img(i % 255), i / 30, i / 30)
        m.on_chunk(np.zeros((5, 14), np.float32), i / 30, 1 / 30, i / 30 + 0.01, {"total": 0.01})
    assert len(m._thumbs) == 10
    assert len(m.series("chunk_age_ms")[0]) == 7


def test_thread_safety_smoke():
    m = DashboardModel(tip_fn=_tips)
    stop = threading.Event()

    def writer():
        i = 0
        while not stop.is_set():
            m.on_image("front", _img(i % 255), i / 30, i / 30)
            m.on_cache_status({"policy": "sliding", "capacity": 3, "entries": [{"seq": i, "timestamp": i / 30}]}, i)
            m.on_joint_state("left", np.zeros(7), i, i)
            i += 1

    th = threading.Thread(target=writer)
    th.start()
    try:
        for _ in range(300):
            m.cache_thumbnails()
            m.executed_path()
            m.versions()
    finally:
        stop.set()
        th.join()


def test_line_helpers():
    segs, cols = polyline_segments(np.arange(12, dtype=np.float32).reshape(4, 3), trajectory_colors(4))
    assert segs.shape == (3, 2, 3) and cols.shape == (3, 2, 3)
    np.testing.assert_array_equal(segs[1, 0], segs[0, 1])
    c = trajectory_colors(5, alpha=0.3)
    assert c.dtype == np.uint8 and c.shape == (5, 3) and c.min() > 100  # faded toward white
