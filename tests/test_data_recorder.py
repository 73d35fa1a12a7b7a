"""The recorder node's core: asynchronous inputs -> 30 Hz frames -> a valid v3.0 dataset."""
from __future__ import annotations

import numpy as np

from nodes.recorder import LiveRecorder
from streampi.data.lerobot import LeRobotDataset, LeRobotWriter, check_format
from streampi.types import CAMERAS


def test_live_recorder_assembles_frames(tmp_path):
    writer = LeRobotWriter(tmp_path / "ds", image_shape=(16, 16))
    rec = LiveRecorder(writer, "find the ball", min_frames=3, max_frames=None)
    img = lambda v: np.full((16, 16, 3), v, np.uint8)
    rec.on_image("front", img(0), 0.0)  # no states yet: dropped
    assert rec.dropped == 1
    for i in range(12):
        t = i / 30
        for arm, off in (("left", 0.0), ("right", 1.0)):
            rec.on_state(arm, np.full(7, i + off))
            rec.on_command(arm, np.full(7, 100 + i + off))
        rec.on_image("left_wrist", img(50), t - 0.01)
        rec.on_image("right_wrist", img(60), t - 0.02)
        rec.on_image("front", img(10 * i), t)
        rec.on_image("front", img(255), t + 0.001)  # a duplicate within one period: ignored
    assert rec.frames == 12
    assert rec.end_episode(success=True) == 0
    assert rec.end_episode() is None  # nothing recorded since
    assert check_format(tmp_path / "ds") == []
    ds = LeRobotDataset(tmp_path / "ds")
    assert ds.num_frames == 12 and ds.episodes[0]["extra/success"] is True
    np.testing.assert_array_equal(ds.state[:, 0], np.arange(12))
    np.testing.assert_array_equal(ds.state[:, 7], np.arange(12) + 1)
    np.testing.assert_array_equal(ds.action[:, 0], 100 + np.arange(12))
    front = ds.episode_frames(0, "front")
    assert abs(int(front[5].mean()) - 50) <= 3  # lossy codec on a flat image


def test_live_recorder_splits_and_discards_short(tmp_path):
    writer = LeRobotWriter(tmp_path / "ds", image_shape=(16, 16))
    rec = LiveRecorder(writer, "teleop", min_frames=5, max_frames=6)
    for arm in ("left", "right"):
        rec.on_state(arm, np.zeros(7))
        rec.on_command(arm, np.zeros(7))
    done = []
    for i in range(15):
        for cam in CAMERAS:
            done.append(rec.on_image(cam, np.zeros((16, 16, 3), np.uint8), i / 30))
    assert [d for d in done if d is not None] == [0, 1]
    assert rec.end_episode() is None and rec.discarded == 1  # 3 frames < min_frames
    assert LeRobotDataset(tmp_path / "ds").num_episodes == 2
