"""LeRobot dataset format v3.0: a crash-safe writer, a reader and a format check.

Layout (``root``)::

    meta/info.json                          codebase_version "v3.0", fps, features, totals, paths
    meta/stats.json                         per feature min/max/mean/std/count/q01..q99
    meta/tasks.parquet                      pandas index = task string, column task_index
    meta/episodes/chunk-000/file-000.parquet  one row per episode (lengths, file refs, timestamps)
    data/chunk-CCC/file-FFF.parquet          one row per frame: state, action, indices
    videos/observation.images.<cam>/chunk-CCC/file-FFF.mp4

Crash safety: every episode gets its own data file and its own video file per camera (v3.0 allows
several episodes per file; one per file means a finished episode is never rewritten). Files are
written under a ``.partial`` name and renamed into place. After each episode the four metadata files
are written whole into ``meta.next/`` and swapped with ``meta/`` in one step (Linux's
``renameat2(RENAME_EXCHANGE)``), so the dataset on disk always describes exactly the finished
episodes: a crash leaves at most ``.partial`` files and a ``meta.next/``, which the reader ignores and
``resume`` deletes. Where the filesystem cannot exchange two paths, the files are renamed into
``meta/`` one after another, all of them staged first (a window of four renames).
"""
from __future__ import annotations

import ctypes
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from streampi.data import video
from streampi.types import ARMS, CAMERAS, JOINTS_PER_ARM, STATE_DIM

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # files per chunk directory
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
META_EPISODES = "episodes/chunk-000/file-000.parquet"  # under meta/
EPISODES_PATH = f"meta/{META_EPISODES}"
META_FILES = ("tasks.parquet", META_EPISODES, "stats.json", "info.json")  # under meta/, info.json last
META_NEXT = "meta.next"  # the next metadata, staged whole before it is swapped with meta/
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)  # q01 q10 q50 q90 q99
IMAGE_STATS_STRIDE = 10  # image statistics from every 10th frame: cheap, and enough for a mean
STATE_NAMES = [f"{arm}_{n}" for arm in ARMS for n in (*(f"joint_{j + 1}" for j in range(JOINTS_PER_ARM)), "gripper")]


def image_key(camera: str) -> str:
    return f"observation.images.{camera}"


@dataclass
class Episode:
    """One recorded episode, N frames at the dataset's fps."""

    images: dict[str, np.ndarray]  # camera -> (N, H, W, 3) uint8
    state: np.ndarray  # (N, 14) float32, measured joint positions
    action: np.ndarray  # (N, 14) float32, commanded joint targets
    task: str
    extra: dict[str, Any] = field(default_factory=dict)  # scalar per-episode metadata (seed, success, ...)

    def __len__(self) -> int:
        return int(self.state.shape[0])

    def validate(self, cameras: Iterable[str], image_shape: tuple[int, int]) -> None:
        n = len(self)
        if n < 1:
            raise ValueError("an episode needs at least one frame")
        for name, arr in (("state", self.state), ("action", self.action)):
            if arr.shape != (n, STATE_DIM):
                raise ValueError(f"{name} must be ({n}, {STATE_DIM}), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} contains NaN or inf")
        for cam in cameras:
            if cam not in self.images:
                raise ValueError(f"episode lacks camera {cam!r}")
            img = self.images[cam]
            if img.shape != (n, *image_shape, 3) or img.dtype != np.uint8:
                raise ValueError(f"{cam}: images must be ({n}, {image_shape[0]}, {image_shape[1]}, 3) uint8, got {img.shape} {img.dtype}")
        if not self.task:
            raise ValueError("episode task must be a non-empty string")


# ----------------------------------------------------------------------------- small helpers


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def _atomic_write_table(path: Path, table: pa.Table) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


_AT_FDCWD, _RENAME_EXCHANGE = -100, 2  # <fcntl.h>, <linux/fs.h>


def _exchange_paths(a: Path, b: Path) -> None:
    """Swap two existing paths in one atomic step; OSError where the OS or filesystem cannot."""
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)  # glibc >= 2.28
    if renameat2 is None:
        raise OSError(f"no renameat2 to swap {a} and {b}")
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err), str(a), str(b))


def _commit_dir(staged: Path, target: Path, files: Iterable[str]) -> None:
    """Make the directory ``staged`` the new ``target`` (the old one is deleted)."""
    if not target.exists():
        os.rename(staged, target)
        return
    try:
        _exchange_paths(staged, target)
    except OSError:  # no atomic exchange here: every file is staged, so the window is a few renames
        for rel in files:
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(staged / rel, target / rel)
    shutil.rmtree(staged)


def _chunk_file(episode_index: int) -> tuple[int, int]:
    return episode_index // CHUNKS_SIZE, episode_index % CHUNKS_SIZE


def _vector_stats(x: np.ndarray) -> dict[str, list[float]]:
    """min/max/mean/std/count and quantiles over axis 0 of (N, D)."""
    x = np.asarray(x, dtype=np.float64)
    out = {
        "min": x.min(0).tolist(),
        "max": x.max(0).tolist(),
        "mean": x.mean(0).tolist(),
        "std": x.std(0).tolist(),
        "count": [int(x.shape[0])],
    }
    for key, q in zip(QUANTILE_KEYS, np.quantile(x, QUANTILES, axis=0)):
        out[key] = q.tolist()
    return out


def _image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel stats of (N, H, W, 3) uint8 frames scaled to [0, 1] -> each (3,)."""
    px = frames[::IMAGE_STATS_STRIDE].reshape(-1, 3).astype(np.float64) / 255.0
    out = {"min": px.min(0), "max": px.max(0), "mean": px.mean(0), "std": px.std(0), "count": np.array([px.shape[0] // (frames.shape[1] * frames.shape[2])])}
    for key, q in zip(QUANTILE_KEYS, np.quantile(px, QUANTILES, axis=0)):
        out[key] = q
    return out


def _aggregate_image_stats(per_episode: list[dict[str, np.ndarray]]) -> dict[str, list]:
    """Pool per-episode channel stats (quantiles: count-weighted mean, as LeRobot does)."""
    w = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    w = w / w.sum()
    mean = sum(wi * s["mean"] for wi, s in zip(w, per_episode))
    var = sum(wi * (s["std"] ** 2 + (s["mean"] - mean) ** 2) for wi, s in zip(w, per_episode))
    out: dict[str, Any] = {
        "min": np.min([s["min"] for s in per_episode], 0),
        "max": np.max([s["max"] for s in per_episode], 0),
        "mean": mean,
        "std": np.sqrt(var),
    }
    for key in QUANTILE_KEYS:
        out[key] = sum(wi * s[key] for wi, s in zip(w, per_episode))
    # LeRobot keeps image stats as (3, 1, 1) so they broadcast over (3, H, W).
    res = {k: [[[float(c)]] for c in v] for k, v in out.items()}
    res["count"] = [int(sum(s["count"][0] for s in per_episode))]
    return res


def _tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet: pandas reads the ``task`` column back as the index (LeRobot's layout)."""
    table = pa.table({"task": pa.array(tasks, pa.string()), "task_index": pa.array(range(len(tasks)), pa.int64())})
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _float_list_column(x: np.ndarray) -> pa.Array:
    x = np.ascontiguousarray(x, dtype=np.float32)
    return pa.ListArray.from_arrays(pa.array(np.arange(0, x.size + 1, x.shape[1], dtype=np.int32)), pa.array(x.reshape(-1)))


def _list_column_to_numpy(col: pa.ChunkedArray, width: int) -> np.ndarray:
    flat = pa.concat_arrays([c.flatten() for c in col.chunks]) if col.num_chunks else pa.array([], pa.float32())
    return np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.float32).reshape(-1, width)


# ----------------------------------------------------------------------------- writer


class LeRobotWriter:
    """Appends episodes to a v3.0 dataset directory; every ``add_episode`` leaves it loadable."""

    def __init__(
        self,
        root: str | Path,
        image_shape: tuple[int, int] = (96, 96),
        cameras: Iterable[str] = CAMERAS,
        fps: int = 30,
        codec: str = "libsvtav1",
        crf: int = 30,
        robot_type: str = "piper_x2",
        resume: bool = False,
    ):
        self.root = Path(root)
        self.cameras = tuple(cameras)
        self.image_shape = tuple(image_shape)
        self.fps, self.codec, self.crf, self.robot_type = int(fps), codec, int(crf), robot_type
        if codec not in video.CODEC_NAMES:
            raise ValueError(f"codec must be one of {sorted(video.CODEC_NAMES)}, got {codec!r}")
        self._episodes: list[dict[str, Any]] = []  # rows of meta/episodes
        self._tasks: list[str] = []
        self._state: list[np.ndarray] = []
        self._action: list[np.ndarray] = []
        self._image_stats: dict[str, list[dict[str, np.ndarray]]] = {c: [] for c in self.cameras}
        if (self.root / "meta" / "info.json").exists():
            if not resume:
                raise FileExistsError(f"{self.root} already holds a dataset; pass resume=True to append to it")
            self._load_existing()
        elif self.root.exists() and any(self.root.iterdir()) and not resume:
            raise FileExistsError(f"{self.root} exists and is not empty")
        self._remove_partials()

    # -- public

    @property
    def num_episodes(self) -> int:
        return len(self._episodes)

    @property
    def num_frames(self) -> int:
        return sum(e["length"] for e in self._episodes)

    @property
    def episode_rows(self) -> list[dict[str, Any]]:
        """The meta/episodes rows written so far (copies)."""
        return [dict(e) for e in self._episodes]

    def add_episode(self, ep: Episode) -> int:
        """Write one finished episode and update the metadata; returns its episode index."""
        ep.validate(self.cameras, self.image_shape)
        index = self.num_episodes
        chunk, file = _chunk_file(index)
        n, start = len(ep), self.num_frames
        if ep.task not in self._tasks:
            self._tasks.append(ep.task)
        task_index = self._tasks.index(ep.task)
        duration = n / self.fps

        row: dict[str, Any] = {
            "episode_index": index,
            "tasks": [ep.task],
            "length": n,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": start,
            "dataset_to_index": start + n,
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
        for cam in self.cameras:
            key = image_key(cam)
            path = self.root / VIDEO_PATH.format(video_key=key, chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".partial")
            video.encode(tmp, ep.images[cam], self.fps, self.codec, self.crf)
            os.replace(tmp, path)
            row[f"videos/{key}/chunk_index"] = chunk
            row[f"videos/{key}/file_index"] = file
            row[f"videos/{key}/from_timestamp"] = 0.0
            row[f"videos/{key}/to_timestamp"] = duration
            stats = _image_stats(ep.images[cam])
            self._image_stats[cam].append(stats)
            for name, value in stats.items():
                row[f"stats/{key}/{name}"] = [float(v) for v in value]
        for name, value in ep.extra.items():
            row[f"extra/{name}"] = value

        frames = np.arange(n)
        data = pa.table(
            {
                "observation.state": _float_list_column(ep.state),
                "action": _float_list_column(ep.action),
                "timestamp": pa.array((frames / self.fps).astype(np.float32)),
                "frame_index": pa.array(frames, pa.int64()),
                "episode_index": pa.array(np.full(n, index), pa.int64()),
                "index": pa.array(start + frames, pa.int64()),
                "task_index": pa.array(np.full(n, task_index), pa.int64()),
            }
        )
        _atomic_write_table(self.root / DATA_PATH.format(chunk_index=chunk, file_index=file), data)

        self._episodes.append(row)
        self._state.append(np.asarray(ep.state, np.float32))
        self._action.append(np.asarray(ep.action, np.float32))
        self._write_meta()
        return index

    # -- internals

    def _features(self) -> dict[str, Any]:
        h, w = self.image_shape
        feats: dict[str, Any] = {}
        for cam in self.cameras:
            feats[image_key(cam)] = {
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": video.CODEC_NAMES[self.codec],
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": self.fps,
                    "video.channels": 3,
                    "has_audio": False,
                },
            }
        for key in ("observation.state", "action"):
            feats[key] = {"dtype": "float32", "shape": [STATE_DIM], "names": STATE_NAMES}
        feats["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
        for key in ("frame_index", "episode_index", "index", "task_index"):
            feats[key] = {"dtype": "int64", "shape": [1], "names": None}
        return feats

    def _write_meta(self) -> None:
        meta = self.root / META_NEXT
        shutil.rmtree(meta, ignore_errors=True)
        _atomic_write_table(meta / "tasks.parquet", _tasks_table(self._tasks))
        # every key of every row: from_pylist alone takes the columns of the first row and would drop
        # a metadata field that only later (e.g. resumed) episodes carry
        keys = list(dict.fromkeys(k for row in self._episodes for k in row))
        _atomic_write_table(meta / META_EPISODES, pa.Table.from_pylist([{k: row.get(k) for k in keys} for row in self._episodes]))
        stats: dict[str, Any] = {
            "observation.state": _vector_stats(np.concatenate(self._state)),
            "action": _vector_stats(np.concatenate(self._action)),
        }
        for cam in self.cameras:
            stats[image_key(cam)] = _aggregate_image_stats(self._image_stats[cam])
        _atomic_write_json(meta / "stats.json", stats)

        def size_mb(pattern: str) -> float:
            return sum(p.stat().st_size for p in self.root.glob(pattern)) / 2**20

        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": self.num_episodes,
            "total_frames": self.num_frames,
            "total_tasks": len(self._tasks),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": round(size_mb("data/**/*.parquet"), 3),
            "video_files_size_in_mb": round(size_mb("videos/**/*.mp4"), 3),
            "fps": self.fps,
            "splits": {"train": f"0:{self.num_episodes}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH,
            "features": self._features(),
        }
        _atomic_write_json(meta / "info.json", info)
        _commit_dir(meta, self.root / "meta", META_FILES)

    def _load_existing(self) -> None:
        ds = LeRobotDataset(self.root)
        info_shape = tuple(ds.info["features"][image_key(self.cameras[0])]["shape"][:2])
        if info_shape != self.image_shape or ds.fps != self.fps or ds.cameras != self.cameras:
            raise ValueError(f"cannot resume {self.root}: it has {ds.cameras} {info_shape} at {ds.fps} fps")
        self._episodes = ds.episodes
        self._tasks = list(ds.tasks)
        for e in ds.episodes:
            a, b = e["dataset_from_index"], e["dataset_to_index"]
            self._state.append(ds.state[a:b])
            self._action.append(ds.action[a:b])
            for cam in self.cameras:
                key = image_key(cam)
                self._image_stats[cam].append({s: np.asarray(e[f"stats/{key}/{s}"]) for s in ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)})
        # Files of an episode that never reached the metadata (crash after its video was written).
        known = {(e["data/chunk_index"], e["data/file_index"]) for e in ds.episodes}
        for p in list(self.root.glob("data/chunk-*/file-*.parquet")) + list(self.root.glob("videos/*/chunk-*/file-*.mp4")):
            cf = (int(p.parent.name.split("-")[1]), int(p.stem.split("-")[1]))
            if cf not in known:
                p.unlink()

    def _remove_partials(self) -> None:
        shutil.rmtree(self.root / META_NEXT, ignore_errors=True)
        if self.root.exists():
            for p in self.root.rglob("*.partial"):
                p.unlink()


# ----------------------------------------------------------------------------- reader


class LeRobotDataset:
    """Reads a v3.0 directory: all tabular data in memory as numpy, videos decoded on request.

    The episode table is the source of truth; files it does not reference (e.g. left by a crash)
    are ignored.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.exists():
            raise FileNotFoundError(f"{self.root}: no meta/info.json (not a LeRobot dataset)")
        self.info = json.loads(info_path.read_text())
        if self.info.get("codebase_version") != CODEBASE_VERSION:
            raise ValueError(f"{self.root}: codebase_version {self.info.get('codebase_version')!r}, expected {CODEBASE_VERSION!r}")
        self.fps = int(self.info["fps"])
        self.cameras = tuple(k.split(".", 2)[2] for k, f in self.info["features"].items() if f["dtype"] == "video")
        self.stats = json.loads((self.root / "meta" / "stats.json").read_text())
        tasks = pq.read_table(self.root / "meta" / "tasks.parquet").to_pydict()
        order = np.argsort(tasks["task_index"])
        self.tasks = [tasks["task"][i] for i in order]
        self.episodes = sorted(pq.read_table(self.root / EPISODES_PATH).to_pylist(), key=lambda e: e["episode_index"])

        tables = []
        for chunk, file in sorted({(e["data/chunk_index"], e["data/file_index"]) for e in self.episodes}):
            tables.append(pq.read_table(self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)))
        data = pa.concat_tables(tables).sort_by("index") if tables else None
        if data is None:
            raise ValueError(f"{self.root}: dataset has no episodes")
        self.state = _list_column_to_numpy(data["observation.state"], STATE_DIM)
        self.action = _list_column_to_numpy(data["action"], STATE_DIM)
        self.timestamp = data["timestamp"].to_numpy().astype(np.float32)
        self.frame_index = data["frame_index"].to_numpy()
        self.episode_index = data["episode_index"].to_numpy()
        self.index = data["index"].to_numpy()
        self.task_index = data["task_index"].to_numpy()
        # (E, 2) global [from, to) frame range of each episode
        self.bounds = np.array([(e["dataset_from_index"], e["dataset_to_index"]) for e in self.episodes], dtype=np.int64)

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    @property
    def num_frames(self) -> int:
        return int(self.index.shape[0])

    @property
    def image_shape(self) -> tuple[int, int]:
        return tuple(self.info["features"][image_key(self.cameras[0])]["shape"][:2])

    def task(self, episode: int) -> str:
        return self.episodes[episode]["tasks"][0]

    def video_path(self, episode: int, camera: str) -> Path:
        e, key = self.episodes[episode], image_key(camera)
        return self.root / self.info["video_path"].format(video_key=key, chunk_index=e[f"videos/{key}/chunk_index"], file_index=e[f"videos/{key}/file_index"])

    def episode_frames(self, episode: int, camera: str) -> np.ndarray:
        """(length, H, W, 3) uint8 frames of one episode from one camera."""
        e, key = self.episodes[episode], image_key(camera)
        frames, _ = video.decode(self.video_path(episode, camera), e[f"videos/{key}/from_timestamp"], e[f"videos/{key}/to_timestamp"])
        if frames.shape[0] != e["length"]:
            raise ValueError(f"episode {episode} {camera}: decoded {frames.shape[0]} frames, expected {e['length']}")
        return frames


# ----------------------------------------------------------------------------- format check

REQUIRED_INFO = ("codebase_version", "fps", "total_episodes", "total_frames", "total_tasks", "chunks_size", "data_path", "video_path", "features", "robot_type", "splits")
REQUIRED_EPISODE_COLUMNS = ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index", "dataset_to_index")
REQUIRED_DATA_COLUMNS = ("observation.state", "action", "timestamp", "frame_index", "episode_index", "index", "task_index")
REQUIRED_STATS = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)


def check_format(root: str | Path, decode_videos: bool = True) -> list[str]:
    """Problems found against the v3.0 layout (empty list = passes)."""
    root = Path(root)
    problems: list[str] = []
    for rel in (f"meta/{name}" for name in META_FILES):
        if not (root / rel).exists():
            problems.append(f"missing {rel}")
    if problems:
        return problems
    info = json.loads((root / "meta/info.json").read_text())
    problems += [f"info.json lacks {k}" for k in REQUIRED_INFO if k not in info]
    feats = info.get("features", {})
    video_keys = [k for k, f in feats.items() if f.get("dtype") == "video"]
    for k in ("observation.state", "action", *REQUIRED_DATA_COLUMNS[2:]):
        if k not in feats:
            problems.append(f"features lacks {k}")
    tasks = pq.read_table(root / "meta/tasks.parquet")
    if "task_index" not in tasks.column_names:
        problems.append("tasks.parquet lacks task_index")
    meta = tasks.schema.metadata or {}
    if b"pandas" not in meta or json.loads(meta[b"pandas"])["index_columns"] != ["task"]:
        problems.append("tasks.parquet: the task string is not the pandas index")
    episodes = pq.read_table(root / EPISODES_PATH)
    needed = list(REQUIRED_EPISODE_COLUMNS)
    for k in video_keys:
        needed += [f"videos/{k}/chunk_index", f"videos/{k}/file_index", f"videos/{k}/from_timestamp", f"videos/{k}/to_timestamp"]
    problems += [f"episodes parquet lacks {c}" for c in needed if c not in episodes.column_names]
    stats = json.loads((root / "meta/stats.json").read_text())
    for k in ("observation.state", "action", *video_keys):
        if k not in stats:
            problems.append(f"stats.json lacks {k}")
            continue
        problems += [f"stats.json {k} lacks {s}" for s in REQUIRED_STATS if s not in stats[k]]
    if problems:
        return problems

    eps = sorted(episodes.to_pylist(), key=lambda e: e["episode_index"])
    if [e["episode_index"] for e in eps] != list(range(len(eps))):
        problems.append("episode indices are not 0..E-1")
    if info["total_episodes"] != len(eps):
        problems.append(f"total_episodes {info['total_episodes']} != {len(eps)} episode rows")
    if info["total_frames"] != sum(e["length"] for e in eps):
        problems.append("total_frames != sum of episode lengths")
    expected_from = 0
    fps = info["fps"]
    for e in eps:
        i = e["episode_index"]
        if e["dataset_from_index"] != expected_from or e["dataset_to_index"] - e["dataset_from_index"] != e["length"]:
            problems.append(f"episode {i}: dataset_from/to_index inconsistent")
        expected_from = e["dataset_to_index"]
        path = root / info["data_path"].format(chunk_index=e["data/chunk_index"], file_index=e["data/file_index"])
        if not path.exists():
            problems.append(f"episode {i}: missing {path.relative_to(root)}")
            continue
        table = pq.read_table(path)
        missing = [c for c in REQUIRED_DATA_COLUMNS if c not in table.column_names]
        if missing:
            problems.append(f"{path.relative_to(root)} lacks {missing}")
            continue
        sel = table.filter(pc.equal(table["episode_index"], i))
        fi, idx, ts = (sel[c].to_numpy() for c in ("frame_index", "index", "timestamp"))
        if len(fi) != e["length"] or not np.array_equal(fi, np.arange(e["length"])):
            problems.append(f"episode {i}: frame_index is not 0..length-1")
        if not np.array_equal(idx, np.arange(e["dataset_from_index"], e["dataset_to_index"])):
            problems.append(f"episode {i}: index does not match dataset_from/to_index")
        if not np.allclose(ts, fi / fps, atol=1e-4):
            problems.append(f"episode {i}: timestamps are not frame_index / fps")
        for k in video_keys:
            vpath = root / info["video_path"].format(video_key=k, chunk_index=e[f"videos/{k}/chunk_index"], file_index=e[f"videos/{k}/file_index"])
            if not vpath.exists():
                problems.append(f"episode {i}: missing {vpath.relative_to(root)}")
            elif decode_videos:
                frames, stamps = video.decode(vpath, e[f"videos/{k}/from_timestamp"], e[f"videos/{k}/to_timestamp"])
                if frames.shape[0] != e["length"]:
                    problems.append(f"episode {i} {k}: {frames.shape[0]} video frames, expected {e['length']}")
                if list(frames.shape[1:]) != feats[k]["shape"]:
                    problems.append(f"episode {i} {k}: frame shape {frames.shape[1:]} != {feats[k]['shape']}")
    if info.get("codebase_version") != CODEBASE_VERSION:
        problems.append(f"codebase_version is {info.get('codebase_version')!r}, expected {CODEBASE_VERSION!r}")
    return problems


def main(argv: list[str] | None = None) -> int:
    """``python -m streampi.data.lerobot <dir>``: run the format check and print a summary."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root")
    args = ap.parse_args(argv)
    problems = check_format(args.root)
    for p in problems:
        print("FAIL", p)
    if not problems:
        ds = LeRobotDataset(args.root)
        print(f"OK {args.root}: {ds.num_episodes} episodes, {ds.num_frames} frames, tasks {ds.tasks}, cameras {ds.cameras}")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
