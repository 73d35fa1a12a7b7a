"""Decode a dataset's videos once into uint8 memmaps, so CPU training never waits on a decoder.

``<cache_dir>/<camera>.npy`` holds (N, H, W, 3) uint8 indexed by the dataset's global frame index.
A manifest records which dataset and cameras it was built from. A cache from another state of the
dataset (or whose build was interrupted) is rebuilt; one that lacks a camera gets only that camera
decoded, so a front-camera run and a three-view run share one cache, and files another training is
reading are never rewritten under it.
"""
from __future__ import annotations

import fcntl
import json
from pathlib import Path
from typing import Iterable

import numpy as np

from streampi.data.lerobot import EPISODES_PATH, LeRobotDataset


def _fingerprint(ds: LeRobotDataset) -> dict:
    return {
        "root": str(ds.root.resolve()),
        "total_frames": ds.num_frames,
        "total_episodes": ds.num_episodes,
        "episodes_mtime_ns": (ds.root / EPISODES_PATH).stat().st_mtime_ns,
    }


class FrameCache:
    """Random access to every decoded frame: ``cache.gather(idx)``."""

    def __init__(self, cache_dir: Path, cameras: tuple[str, ...]):
        self.dir = Path(cache_dir)
        self.cameras = cameras
        self.arrays = {cam: np.load(self.dir / f"{cam}.npy", mmap_mode="r") for cam in cameras}

    @classmethod
    def build(cls, ds: LeRobotDataset, cache_dir: str | Path | None = None, cameras: Iterable[str] | None = None, progress: bool = False) -> "FrameCache":
        """Open the cache for ``ds``, decoding the videos first if the cache is missing or stale."""
        cameras = tuple(cameras or ds.cameras)
        unknown = set(cameras) - set(ds.cameras)
        if unknown:
            raise ValueError(f"dataset has no camera {sorted(unknown)}; it has {ds.cameras}")
        cache_dir = Path(cache_dir) if cache_dir is not None else ds.root / ".framecache"
        cache_dir.mkdir(parents=True, exist_ok=True)
        # Several trainings may start on one dataset at once: one builds, the others wait for it.
        with open(cache_dir / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            cls._build_locked(ds, cache_dir, cameras, progress)
        return cls(cache_dir, cameras)

    @staticmethod
    def _build_locked(ds: LeRobotDataset, cache_dir: Path, cameras: tuple[str, ...], progress: bool) -> None:
        manifest_path = cache_dir / "manifest.json"
        fingerprint = _fingerprint(ds)
        have: list[str] = []
        if manifest_path.exists():
            old = json.loads(manifest_path.read_text())
            if old.get("fingerprint") == fingerprint and old.get("complete"):
                have = list(old["cameras"])
        missing = [cam for cam in cameras if cam not in have]
        if not missing:
            return
        manifest_path.unlink(missing_ok=True)  # marks the cache incomplete until the end
        h, w = ds.image_shape
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(missing) * ds.num_episodes, desc="decoding videos", unit="ep")
        for cam in missing:
            arr = np.lib.format.open_memmap(cache_dir / f"{cam}.npy", mode="w+", dtype=np.uint8, shape=(ds.num_frames, h, w, 3))
            for ep in range(ds.num_episodes):
                a, b = ds.bounds[ep]
                arr[a:b] = ds.episode_frames(ep, cam)
                if bar is not None:
                    bar.update(1)
            arr.flush()
            del arr
        if bar is not None:
            bar.close()
        done = {"fingerprint": fingerprint, "cameras": have + missing, "complete": True}
        manifest_path.write_text(json.dumps(done, indent=2))

    @property
    def num_frames(self) -> int:
        return int(next(iter(self.arrays.values())).shape[0])

    def gather(self, frames: np.ndarray, cameras: Iterable[str] | None = None) -> np.ndarray:
        """frames (...,) global indices -> (..., V, H, W, 3) uint8."""
        cams = tuple(cameras or self.cameras)
        flat = np.asarray(frames).reshape(-1)
        out = np.stack([self.arrays[c][flat] for c in cams], axis=1)  # (n, V, H, W, 3)
        return out.reshape(*np.shape(frames), *out.shape[1:])
