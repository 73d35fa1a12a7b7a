"""Frame cache: decoded once, equals the decoded videos, rebuilt when the dataset changes, extended per camera."""
from __future__ import annotations

import numpy as np

from streampi.data.framecache import FrameCache
from streampi.data.lerobot import LeRobotDataset, LeRobotWriter
from test_data_lerobot import SIZE, synthetic_episode


def test_cache_matches_decoded_video_and_rebuilds_when_stale(tmp_path):
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    for i in range(2):
        w.add_episode(synthetic_episode(12 + i, i))
    ds = LeRobotDataset(tmp_path / "ds")
    cache = FrameCache.build(ds)
    assert cache.num_frames == ds.num_frames
    a, b = ds.bounds[1]
    np.testing.assert_array_equal(cache.arrays["left_wrist"][a:b], ds.episode_frames(1, "left_wrist"))
    idx = np.array([[0, 3], [b - 1, a]])
    out = cache.gather(idx, ["front", "right_wrist"])
    assert out.shape == (2, 2, 2, *SIZE, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[1, 0, 1], cache.arrays["right_wrist"][b - 1])

    mtime = (cache.dir / "front.npy").stat().st_mtime_ns
    FrameCache.build(ds)  # up to date: not rewritten
    assert (cache.dir / "front.npy").stat().st_mtime_ns == mtime
    w.add_episode(synthetic_episode(5, 9))
    ds2 = LeRobotDataset(tmp_path / "ds")
    assert FrameCache.build(ds2).num_frames == ds2.num_frames


def test_cache_adds_a_missing_camera_without_rewriting_the_others(tmp_path):
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    w.add_episode(synthetic_episode(10, 0))
    ds = LeRobotDataset(tmp_path / "ds")
    FrameCache.build(ds, cameras=["front"])
    assert not (ds.root / ".framecache/left_wrist.npy").exists()
    front_mtime = (ds.root / ".framecache/front.npy").stat().st_mtime_ns
    both = FrameCache.build(ds, cameras=["front", "left_wrist"])  # a three-view run after a front-camera one
    assert (ds.root / ".framecache/front.npy").stat().st_mtime_ns == front_mtime
    np.testing.assert_array_equal(both.arrays["left_wrist"], ds.episode_frames(0, "left_wrist"))
    FrameCache.build(ds, cameras=["front"])  # and the front-camera run again: nothing rewritten, nothing lost
    assert (ds.root / ".framecache/front.npy").stat().st_mtime_ns == front_mtime
    assert FrameCache.build(ds, cameras=["left_wrist"]).arrays["left_wrist"].shape[0] == ds.num_frames
