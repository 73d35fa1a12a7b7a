"""scripts/check_lerobot.py without LeRobot: the comparison must notice every kind of disagreement.

The real run (`make check-lerobot`) needs the separate LeRobot venv and is not part of `make test`;
here a stand-in for LeRobot's side is built from our own reader, so the comparison starts out
equal, and single fields are then corrupted one at a time.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from streampi.data.lerobot import Episode, LeRobotDataset, LeRobotWriter, image_key

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("check_lerobot", REPO / "scripts" / "check_lerobot.py")
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)

CAMS = ("front", "left_wrist")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ds") / "tiny"
    rng = np.random.default_rng(0)
    w = LeRobotWriter(root, image_shape=(16, 16), cameras=CAMS, codec="libx264", crf=18)
    for e, (n, task) in enumerate(((6, "pick the cup"), (9, "roll the bottle"))):
        ramp = np.linspace(0, 255, n, dtype=np.float32)[:, None, None, None]
        images = {c: np.broadcast_to(ramp + 40 * k, (n, 16, 16, 3)).clip(0, 255).astype(np.uint8) for k, c in enumerate(CAMS)}
        w.add_episode(Episode(images=images, state=rng.normal(size=(n, 14)).astype(np.float32),
                              action=rng.normal(size=(n, 14)).astype(np.float32), task=task))
    return root


def stand_in(root: Path, out: Path) -> dict:
    """What the LeRobot side writes, made from our reader (LeRobot's window rules: clamp and pad)."""
    ds = LeRobotDataset(root)
    frames = {c: np.concatenate([ds.episode_frames(e, c) for e in range(ds.num_episodes)]) for c in ds.cameras}
    idx = np.array([0, 1, 5, 6, 14])
    b = ds.bounds[ds.episode_index[idx]]

    def window(deltas):
        want = idx[:, None] + np.asarray(deltas)[None]
        return np.clip(want, b[:, :1], b[:, 1:] - 1), (want < b[:, :1]) | (want >= b[:, 1:])

    past, past_pad = window(check.WINDOW_PAST)
    fut, fut_pad = window(check.WINDOW_FUTURE)
    last = ds.num_episodes - 1
    a, z = ds.bounds[last]
    arrays = {"index": ds.index, "frame_index": ds.frame_index, "episode_index": ds.episode_index, "task_index": ds.task_index,
              "timestamp": ds.timestamp, "observation_state": ds.state.copy(), "action": ds.action,
              "win_index": idx, "win_state": ds.state[past], "win_state_pad": past_pad, "win_action": ds.action[fut],
              "win_action_pad": fut_pad, "win_front": frames["front"][past], "win_front_pad": past_pad,
              "sub_index": np.arange(a, z), "sub_state": ds.state[a:z]}
    arrays.update({f"img_{image_key(c)}": frames[c].copy() for c in ds.cameras})
    np.savez(out, **arrays)
    return {"len": ds.num_frames, "total_episodes": ds.num_episodes, "total_frames": ds.num_frames, "fps": ds.fps,
            "video_keys": [image_key(c) for c in ds.cameras], "tasks": list(ds.tasks),
            "episode_lengths": [e["length"] for e in ds.episodes], "item_tasks": [ds.task(int(e)) for e in ds.episode_index],
            "stats": {k: ds.stats[k] for k in ("observation.state", "action")}, "uint8_residual": 0.0, "read_s": 0.0,
            "sub_episode": last}


def corrupt(npz: Path, key: str, fn) -> None:
    arrays = dict(np.load(npz))
    arrays[key] = fn(arrays[key].copy())
    np.savez(npz, **arrays)


def test_equal_datasets_pass(dataset, tmp_path):
    theirs = stand_in(dataset, tmp_path / "t.npz")
    res = check.compare(dataset, tmp_path / "t.npz", theirs)
    assert res["passed"], res
    assert all(v == 0 for v in res["mismatch"].values())
    assert all(r["max_abs_diff"] == 0 and r["psnr_db"] is None for r in res["images"].values())
    assert res["windows"] == {"probed_frames": 5, "mismatches": 0}


def _flip_last_bit(x):
    x.view(np.uint32)[3, 2] ^= 1  # one ulp in one state value
    return x


def _flip_pad(x):
    x[0, 0] = not x[0, 0]
    return x


def _bump_pixel(x):
    x[4, 3, 3, 1] ^= 8
    return x


def _frame_off_by_one(x):
    x[2] = x[3].copy()
    return x


@pytest.mark.parametrize("key, fn, where", [
    ("observation_state", _flip_last_bit, "observation.state"),
    ("timestamp", lambda x: x + np.float32(1e-6), "timestamp"),
    ("episode_index", lambda x: x[::-1].copy(), "episode_index"),
    ("win_action_pad", _flip_pad, "windows"),
    ("img_observation.images.left_wrist", _bump_pixel, "images"),
    ("img_observation.images.left_wrist", _frame_off_by_one, "images"),
])
def test_each_disagreement_fails(dataset, tmp_path, key, fn, where):
    theirs = stand_in(dataset, tmp_path / "t.npz")
    corrupt(tmp_path / "t.npz", key, fn)
    res = check.compare(dataset, tmp_path / "t.npz", theirs)
    assert not res["passed"]
    if where == "windows":
        assert res["windows"]["mismatches"] == 1
    elif where == "images":
        assert res["images"]["left_wrist"]["max_abs_diff"] > check.IMAGE_MAX_ABS_DIFF and res["images"]["front"]["max_abs_diff"] == 0
    else:
        assert res["mismatch"][where] >= 1 and sum(v for k, v in res["mismatch"].items() if k != where) == 0


def test_rounding_difference_in_images_passes(dataset, tmp_path):
    # another FFmpeg's YUV -> RGB conversion may round a pixel differently: not a disagreement
    theirs = stand_in(dataset, tmp_path / "t.npz")
    corrupt(tmp_path / "t.npz", "img_observation.images.front", lambda x: np.minimum(x, 254) + 1)
    res = check.compare(dataset, tmp_path / "t.npz", theirs)
    assert res["passed"] and res["images"]["front"]["max_abs_diff"] == 1 and res["images"]["front"]["psnr_db"] > 40


def test_task_string_and_stats_disagreements_fail(dataset, tmp_path):
    theirs = stand_in(dataset, tmp_path / "t.npz")
    theirs["item_tasks"][-1] = "roll the bottle "
    res = check.compare(dataset, tmp_path / "t.npz", theirs)
    assert res["mismatch"]["task"] == 1 and not res["passed"]
    theirs = stand_in(dataset, tmp_path / "t.npz")
    theirs["stats"]["action"]["mean"][0] += 1e-12
    res = check.compare(dataset, tmp_path / "t.npz", theirs)
    assert res["meta_equal"]["stats"] is False and not res["passed"]


def test_ffmpeg_links_use_plain_sonames(tmp_path):
    libs = tmp_path / "av.libs"
    libs.mkdir()
    for name in ("libavcodec-7ee0753d.so.61.19.101", "libswscale-5efb2ca5.so.8.3.100", "libdav1d-f1894f21.so.7.0.0"):
        (libs / name).write_bytes(b"")
    out = check.ffmpeg_from_pyav(libs, tmp_path / "links")
    assert sorted(p.name for p in out.iterdir()) == ["libavcodec.so.61", "libswscale.so.8"]
    assert (out / "libavcodec.so.61").resolve() == (libs / "libavcodec-7ee0753d.so.61.19.101").resolve()
    assert check._ffmpeg_major_of_libavcodec([59]) == 5 and check._ffmpeg_major_of_libavcodec([61]) == 7
