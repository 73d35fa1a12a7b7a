"""LeRobot v3.0 writer/reader: format check, exact read-back, codec loss, crash safety."""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from streampi.data import lerobot, video
from streampi.data.lerobot import META_FILES, Episode, LeRobotDataset, LeRobotWriter, check_format
from streampi.types import CAMERAS

SIZE = (32, 48)  # small, even, not square: catches height/width mix-ups


def synthetic_episode(n: int, seed: int, task: str = "find the ball") -> Episode:
    """Smooth moving gradients (codec-friendly like rendered scenes) and random vectors."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0 : SIZE[0], 0 : SIZE[1]]
    images = {}
    for c, cam in enumerate(CAMERAS):
        t = np.arange(n)[:, None, None]
        r = (xx * 4 + t * 3 + c * 40) % 256
        g = (yy * 6 + t * 2) % 256
        b = np.broadcast_to(60 + 50 * c + 0 * t, r.shape)
        images[cam] = np.stack([r, g, b], axis=-1).astype(np.uint8)
    state = rng.normal(size=(n, 14)).astype(np.float32)
    action = rng.normal(size=(n, 14)).astype(np.float32)
    return Episode(images, state, action, task, extra={"seed": seed})


@pytest.mark.parametrize("codec", ["libsvtav1", "libx264"])
def test_round_trip_exact_and_psnr(tmp_path, codec):
    eps = [synthetic_episode(20 + 7 * i, i, task=["find the ball", "roll"][i % 2]) for i in range(3)]
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE, codec=codec)
    for e in eps:
        w.add_episode(e)
    assert check_format(tmp_path / "ds") == []

    ds = LeRobotDataset(tmp_path / "ds")
    assert ds.num_episodes == 3 and ds.num_frames == sum(len(e) for e in eps)
    assert ds.tasks == ["find the ball", "roll"]
    assert ds.cameras == CAMERAS and ds.fps == 30
    np.testing.assert_array_equal(ds.index, np.arange(ds.num_frames))
    worst = np.inf
    for i, e in enumerate(eps):
        a, b = ds.bounds[i]
        np.testing.assert_array_equal(ds.state[a:b], e.state)  # exact: float32 in parquet
        np.testing.assert_array_equal(ds.action[a:b], e.action)
        np.testing.assert_array_equal(ds.frame_index[a:b], np.arange(len(e)))
        np.testing.assert_array_equal(ds.episode_index[a:b], i)
        np.testing.assert_array_equal(ds.timestamp[a:b], (np.arange(len(e)) / 30).astype(np.float32))
        assert ds.task(i) == e.task and ds.task_index[a] == ds.tasks.index(e.task)
        assert ds.episodes[i]["extra/seed"] == i
        for cam in CAMERAS:
            frames = ds.episode_frames(i, cam)
            assert frames.shape == e.images[cam].shape
            worst = min(worst, video.psnr(frames, e.images[cam]))
    # Lossy codec at crf 30: measured ~33 dB (svt-av1) / ~40 dB (x264) on these gradients.
    assert worst > 28.0, worst

    info = json.loads((tmp_path / "ds/meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["total_frames"] == ds.num_frames
    assert info["features"]["observation.images.front"]["shape"] == [SIZE[0], SIZE[1], 3]
    stats = json.loads((tmp_path / "ds/meta/stats.json").read_text())
    all_state = np.concatenate([e.state for e in eps]).astype(np.float64)
    np.testing.assert_allclose(stats["observation.state"]["q01"], np.quantile(all_state, 0.01, axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats["observation.state"]["mean"], all_state.mean(0), rtol=1e-6)
    assert np.array(stats["observation.images.front"]["mean"]).shape == (3, 1, 1)


def test_refuses_bad_input_and_existing_dataset(tmp_path):
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    e = synthetic_episode(5, 0)
    e.state = e.state[:, :7]
    with pytest.raises(ValueError, match="state"):
        w.add_episode(e)
    bad = synthetic_episode(5, 0)
    bad.action[2, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        w.add_episode(bad)
    w.add_episode(synthetic_episode(5, 1))
    with pytest.raises(FileExistsError):
        LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    assert LeRobotDataset(tmp_path / "ds").num_episodes == 1  # nothing lost


def test_format_check_catches_corruption(tmp_path):
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    w.add_episode(synthetic_episode(6, 0))
    info_path = tmp_path / "ds/meta/info.json"
    info = json.loads(info_path.read_text())
    info["total_frames"] = 99
    info["codebase_version"] = "v2.1"
    info_path.write_text(json.dumps(info))
    problems = check_format(tmp_path / "ds")
    assert any("codebase_version" in p for p in problems) and any("total_frames" in p for p in problems)
    with pytest.raises(ValueError, match="codebase_version"):
        LeRobotDataset(tmp_path / "ds")



@pytest.mark.parametrize("name", META_FILES)
def test_format_check_names_a_missing_metadata_file(tmp_path, name):
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    w.add_episode(synthetic_episode(6, 0))
    (tmp_path / "ds" / "meta" / name).unlink()
    assert check_format(tmp_path / "ds") == [f"missing meta/{name}"]

def _record_forever(root: str, ready) -> None:
    w = LeRobotWriter(root, image_shape=SIZE, resume=True)
    i = 0
    while True:
        w.add_episode(synthetic_episode(30, i))
        i += 1
        if i == 2:
            ready.set()


def test_crash_mid_recording_keeps_finished_episodes(tmp_path):
    root = str(tmp_path / "ds")
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    proc = ctx.Process(target=_record_forever, args=(root, ready))
    proc.start()
    assert ready.wait(120)
    time.sleep(0.05)  # land somewhere inside a later episode
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()

    assert check_format(root) == []
    ds = LeRobotDataset(root)
    n = ds.num_episodes
    assert n >= 2
    for i in range(n):
        a, b = ds.bounds[i]
        np.testing.assert_array_equal(ds.state[a:b], synthetic_episode(30, i).state)
    # Resume appends after the last finished episode and removes the crash's leftovers.
    w = LeRobotWriter(root, image_shape=SIZE, resume=True)
    assert w.num_episodes == n
    w.add_episode(synthetic_episode(30, n))
    assert not list((tmp_path / "ds").rglob("*.partial"))
    assert check_format(root) == [] and LeRobotDataset(root).num_episodes == n + 1


class _Died(BaseException):
    """Stands for the process dying at that point (SIGKILL); nothing after it runs."""


def test_death_while_the_metadata_is_written_leaves_the_last_commit(tmp_path, monkeypatch):
    """CI once killed the recorder between meta/episodes and meta/info.json: 3 episode rows, total_episodes 2.
    The metadata is now staged whole and swapped in, so dying at the last file leaves the previous commit."""
    root = tmp_path / "ds"
    w = LeRobotWriter(root, image_shape=SIZE)
    w.add_episode(synthetic_episode(6, 0))
    real = lerobot._atomic_write_json

    def dies_at_info(path, obj):
        if path.name == "info.json":
            raise _Died
        real(path, obj)

    monkeypatch.setattr(lerobot, "_atomic_write_json", dies_at_info)
    with pytest.raises(_Died):
        w.add_episode(synthetic_episode(6, 1))
    monkeypatch.undo()
    assert check_format(root) == [] and LeRobotDataset(root).num_episodes == 1
    assert (root / "meta.next").exists()  # the staged, unfinished next metadata
    w = LeRobotWriter(root, image_shape=SIZE, resume=True)
    assert not (root / "meta.next").exists() and w.num_episodes == 1
    w.add_episode(synthetic_episode(6, 1))
    ds = LeRobotDataset(root)
    assert check_format(root) == [] and ds.num_episodes == 2
    np.testing.assert_array_equal(ds.state[ds.bounds[1][0] : ds.bounds[1][1]], synthetic_episode(6, 1).state)


def test_metadata_commit_where_paths_cannot_be_exchanged(tmp_path, monkeypatch):
    def cannot(a, b):
        raise OSError(22, "Invalid argument")

    monkeypatch.setattr(lerobot, "_exchange_paths", cannot)
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    for i in range(3):
        w.add_episode(synthetic_episode(5, i, task=f"task {i % 2}"))
    ds = LeRobotDataset(tmp_path / "ds")
    assert check_format(tmp_path / "ds") == [] and ds.num_episodes == 3 and ds.tasks == ["task 0", "task 1"]
    assert not (tmp_path / "ds/meta.next").exists()


def test_data_and_video_paths_follow_chunks(tmp_path):
    assert lerobot._chunk_file(0) == (0, 0) and lerobot._chunk_file(1001) == (1, 1)
    w = LeRobotWriter(tmp_path / "ds", image_shape=SIZE)
    w.add_episode(synthetic_episode(4, 0))
    assert (tmp_path / "ds/data/chunk-000/file-000.parquet").exists()
    assert (tmp_path / "ds/videos/observation.images.left_wrist/chunk-000/file-000.mp4").exists()
