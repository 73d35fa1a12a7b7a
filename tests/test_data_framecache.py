"""Frame cache: decoded once, equals the decoded videos, rebuilt when the dataset changes."""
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
