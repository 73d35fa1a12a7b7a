"""What the dashboard knows: a plain, thread-safe state object fed with decoded messages.

No Zenoh and no viser here. The node (``dashboards/node.py``) calls the ``on_*`` methods from its
subscriber threads; the UI (``dashboards/ui.py``) reads consistent copies through the getters at
its own refresh rate. Everything is bounded (rings and latest values), so memory stays flat however
long the dashboard runs.

Cached-frame thumbnails: the policy's cache status only names its entries (seq, capture timestamp).
The dashboard keeps a short ring of small thumbnails of the frames it has already received and
matches each new cache entry to the frame with the nearest timestamp, so no image travels twice.
A matched thumbnail is pinned for as long as its entry stays in the cache, so the ring only has to
span the policy's latency, not the cache's time window.
"""
from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import cv2
import numpy as np

from streampi.types import ARM_DIM, CAMERAS, STATE_DIM, arm_slice

# (N, 14) joint vectors -> (N, 2, 3) gripper-tip positions in the world frame, left arm first.
TipFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class DashboardConfig:
    frame_ring: int = 300  # recent thumbnails to match new cache entries against: 10 s at 30 Hz
    thumb_width: int = 80  # px
    thumb_camera: str = "front"  # which view stands for a cached unit
    match_tolerance: float = 0.02  # s; a cache entry and a frame further apart than this do not match
    plot_points: int = 300  # samples kept per plot series
    path_points: int = 240  # executed gripper-tip positions kept (8 s at 30 Hz)
    path_period: float = 1.0 / 30.0  # s; executed path sampling period
    stale_after: float = 1.0  # s without a frame -> the camera is shown as stale


@dataclass
class Frame:
    image: np.ndarray  # (H, W, 3) uint8
    timestamp: float
    received: float  # local receive time
    count: int  # frames received on this camera so far


@dataclass(frozen=True)
class Thumb:
    """One cache entry as shown: its thumbnail if the frame was seen, else ``image is None``."""

    seq: int
    timestamp: float
    age: float  # s, relative to the newest frame on the thumbnail camera
    image: np.ndarray | None


@dataclass
class CacheView:
    policy: str = "?"  # the policy's name, e.g. "StreamPI T=5 tumbling/stream" or "expert:shell_game"
    frames: int = 0  # T the policy runs with
    capacity: int = 0
    entries: tuple[tuple[int, float], ...] = ()  # (seq, timestamp), oldest first
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. cache ("tumbling" | "sliding"), mode, tokens
    received: float = float("nan")
    event: str = ""  # "fill" | "slide" | "flush" | "reset": what the last update did


@dataclass
class ChunkView:
    actions: np.ndarray  # (H, 14)
    timestamp: float
    dt: float
    source: str
    tips: np.ndarray | None  # (H, 2, 3) gripper tips, None without kinematics
    received: float


@dataclass
class NodeHealth:
    alive: bool = False
    since: float = float("nan")  # time of the last change
    appearances: int = 0  # how many times the token appeared (restarts = appearances - 1)
    status: dict[str, Any] = field(default_factory=dict)  # last heartbeat / status message
    status_received: float = float("nan")


class Series:
    """A bounded (t, value) ring for one plot."""

    def __init__(self, maxlen: int) -> None:
        self._t: deque[float] = deque(maxlen=maxlen)
        self._v: deque[float] = deque(maxlen=maxlen)

    def append(self, t: float, v: float) -> None:
        if np.isfinite(t) and np.isfinite(v):
            self._t.append(float(t))
            self._v.append(float(v))

    def __len__(self) -> int:
        return len(self._t)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._t, dtype=np.float64), np.array(self._v, dtype=np.float64)


PLOTS: dict[str, str] = {  # series name -> axis label
    "inference_ms": "policy inference per step [ms]",
    "chunk_age_ms": "chunk age at arrival [ms]",
    "executor_hz": "executor loop rate [Hz]",
    "tracking_mrad": "tracking error [mrad]",
}


def inference_seconds(timings: dict[str, float]) -> float:
    """The policy's step time from a chunk's timings (``StreamPolicy``: ``total_s``; the policy
    node adds ``node_step_s``, its whole step); NaN when the chunk carries neither."""
    for key in ("total_s", "node_step_s", "total"):
        if key in timings:
            return float(timings[key])
    return float("nan")


def tracking_error(value: Any) -> float | None:
    """Largest |measured - commanded| from the executor status: a number, a list, or
    ``{"max": ..., "left": ..., "right": ...}`` (ChunkExecutor.status()); None if absent."""
    if value is None:
        return None
    if isinstance(value, dict):
        value = value.get("max")
        return None if value is None else float(value)
    return float(np.max(np.abs(np.asarray(value, dtype=np.float64))))


def cache_event(old: Sequence[tuple[int, float]], new: Sequence[tuple[int, float]]) -> str:
    """What one cache update did, from the (seq, timestamp) entries before and after."""
    if not new:
        return "flush" if old else "empty"
    if not old:
        return "fill"
    if new[-1][0] < old[-1][0]:
        return "reset"  # seq went back: the policy was restarted or reset
    if new[0][0] > old[-1][0]:
        return "flush"  # every old unit gone at once (tumbling)
    if new[0][0] > old[0][0]:
        return "slide"  # the oldest units dropped, the rest kept (sliding)
    return "fill" if len(new) > len(old) else "same"


def _find(d: dict[str, Any], *names: str, default: Any = None) -> Any:
    for n in names:
        if n in d:
            return d[n]
    return default


class DashboardModel:
    """Latest state of the stack as seen from the dashboard; every method is thread-safe."""

    def __init__(self, config: DashboardConfig = DashboardConfig(), tip_fn: TipFn | None = None) -> None:
        if config.thumb_camera not in CAMERAS:
            raise ValueError(f"thumb_camera must be one of {CAMERAS}, got {config.thumb_camera!r}")
        self.config = config
        self.tip_fn = tip_fn
        self._lock = threading.Lock()
        self._frames: dict[str, Frame] = {}
        self._thumbs: deque[tuple[float, np.ndarray]] = deque(maxlen=config.frame_ring)
        self._pinned: dict[tuple[int, float], np.ndarray] = {}  # (seq, timestamp) -> thumbnail of a cache entry
        self._cache = CacheView()
        self._state = np.full(STATE_DIM, np.nan, dtype=np.float32)
        self._chunk: ChunkView | None = None
        self._prev_chunk: ChunkView | None = None
        self._path: deque[np.ndarray] = deque(maxlen=config.path_points)  # (2, 3) each
        self._path_last = -np.inf
        self._series = {name: Series(config.plot_points) for name in PLOTS}
        self._nodes: dict[str, NodeHealth] = {}
        self._executor: dict[str, Any] = {}
        self._executor_received = float("nan")
        self._malformed: dict[str, int] = {}
        self._instruction = ""
        self._episode: dict[str, Any] = {}
        # bumped on every change of a topic, so the UI only redraws what changed
        self._versions: dict[str, int] = {}
        # set on every new camera frame: the UI wakes up for it instead of polling (no dropped frames)
        self.frame_event = threading.Event()

    # ------------------------------------------------------------------ inputs
    def _bump(self, topic: str) -> None:
        self._versions[topic] = self._versions.get(topic, 0) + 1

    def on_image(self, camera: str, image: np.ndarray, timestamp: float, now: float) -> None:
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}")
        thumb = None
        if camera == self.config.thumb_camera:
            h, w = image.shape[:2]
            tw = self.config.thumb_width
            thumb = cv2.resize(image, (tw, max(1, round(h * tw / w))), interpolation=cv2.INTER_AREA)
        with self._lock:
            prev = self._frames.get(camera)
            self._frames[camera] = Frame(image, float(timestamp), now, (prev.count if prev else 0) + 1)
            if thumb is not None:
                if self._thumbs and timestamp < self._thumbs[-1][0]:
                    self._thumbs.clear()  # the clock went back (a restarted camera host): old frames are void
                self._thumbs.append((float(timestamp), thumb))
            self._bump(f"image/{camera}")
        self.frame_event.set()

    def on_joint_state(self, arm: str, q: np.ndarray, timestamp: float, now: float) -> None:
        q = np.asarray(q, dtype=np.float32).reshape(-1)
        if q.shape != (ARM_DIM,):
            raise ValueError(f"joint state of one arm must have {ARM_DIM} values, got {q.shape}")
        with self._lock:
            self._state[arm_slice(arm)] = q
            self._bump("state")
            sample_path = (
                self.tip_fn is not None
                and now - self._path_last >= self.config.path_period
                and np.isfinite(self._state).all()
            )
            state = self._state.copy() if sample_path else None
            if sample_path:
                self._path_last = now
        if state is not None:  # FK outside the lock
            tips = np.asarray(self.tip_fn(state[None]), dtype=np.float32)[0]
            with self._lock:
                self._path.append(tips)
                self._bump("path")

    def on_chunk(
        self,
        actions: np.ndarray,
        timestamp: float,
        dt: float,
        now: float,
        timings: dict[str, float] | None = None,
        source: str = "policy",
    ) -> None:
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[1] != STATE_DIM:
            raise ValueError(f"chunk actions must be (H, {STATE_DIM}), got {actions.shape}")
        tips = np.asarray(self.tip_fn(actions), dtype=np.float32) if self.tip_fn is not None else None
        view = ChunkView(actions, float(timestamp), float(dt), source, tips, now)
        with self._lock:
            self._prev_chunk, self._chunk = self._chunk, view
            self._series["chunk_age_ms"].append(now, 1e3 * (now - timestamp))
            if timings:
                self._series["inference_ms"].append(now, 1e3 * inference_seconds(timings))
            self._bump("chunk")
            self._bump("plots")

    def on_cache_status(self, status: dict[str, Any], now: float) -> None:
        entries = tuple(
            (int(e["seq"]), float(e["timestamp"])) for e in status.get("entries", ())
        )
        with self._lock:
            event = cache_event(self._cache.entries, entries)
            if event == "same":  # a periodic re-send: keep showing what the last change was
                event = self._cache.event
            known = {"policy", "frames", "capacity", "entries"}
            self._cache = CacheView(
                policy=str(status.get("policy", status.get("cache", "?"))),
                frames=int(status.get("frames", 0)),
                capacity=int(status.get("capacity", status.get("frames", 0))),
                entries=entries,
                extra={k: v for k, v in status.items() if k not in known},
                received=now,
                event=event,
            )
            self._bump("cache")

    def on_executor_status(self, status: dict[str, Any], now: float) -> None:
        """``status``: ChunkExecutor.status() merged with the message's counters, plus ``stamp``
        (the executor's clock when it sent it). The loop rate comes from the ``ticks`` counter."""
        with self._lock:
            prev, prev_at = self._executor, self._executor_received
            self._executor = dict(status)
            self._executor_received = now
            rate = _find(status, "loop_hz", "rate_hz")
            if rate is None and "ticks" in status and "ticks" in prev:
                dt = float(status.get("stamp", now)) - float(prev.get("stamp", prev_at))
                if dt > 0 and status["ticks"] >= prev["ticks"]:
                    rate = (status["ticks"] - prev["ticks"]) / dt
            if rate is not None:
                self._series["executor_hz"].append(now, float(rate))
            err = tracking_error(_find(status, "tracking_error", "tracking_error_rad"))
            if err is not None:
                self._series["tracking_mrad"].append(now, 1e3 * err)
            self._bump("executor")
            self._bump("plots")

    def on_alive(self, node: str, alive: bool, now: float) -> None:
        with self._lock:
            h = self._nodes.setdefault(node, NodeHealth())
            if alive and not h.alive:
                h.appearances += 1
            if alive != h.alive or not np.isfinite(h.since):
                h.since = now
            h.alive = alive
            self._bump("nodes")

    def on_node_status(self, node: str, status: dict[str, Any], now: float) -> None:
        with self._lock:
            h = self._nodes.setdefault(node, NodeHealth())
            h.status = dict(status)
            h.status_received = now
            self._bump("nodes")

    def set_malformed(self, counts: dict[str, int]) -> None:
        """Bad payloads this dashboard dropped, per message kind (from the node's reject counter)."""
        with self._lock:
            if counts != self._malformed:
                self._malformed = dict(counts)
                self._bump("nodes")

    def on_instruction(self, text: str) -> None:
        with self._lock:
            self._instruction = text
            self._bump("instruction")

    def on_episode(self, result: dict[str, Any]) -> None:
        with self._lock:
            self._episode = dict(result)
            self._bump("episode")

    # ----------------------------------------------------------------- outputs
    def versions(self) -> dict[str, int]:
        with self._lock:
            return dict(self._versions)

    def frame(self, camera: str) -> Frame | None:
        with self._lock:
            return self._frames.get(camera)

    def camera_stale(self, camera: str, now: float) -> bool:
        f = self.frame(camera)
        return f is None or now - f.received > self.config.stale_after

    def cache(self) -> CacheView:
        with self._lock:
            return self._cache

    def cache_thumbnails(self) -> list[Thumb]:
        """One ``Thumb`` per cache entry, oldest first, matched to received frames by timestamp."""
        with self._lock:
            entries = self._cache.entries
            ring = list(self._thumbs)
            pinned = dict(self._pinned)
        stamps = np.array([t for t, _ in ring])  # ascending
        newest = stamps[-1] if len(stamps) else float("nan")
        out = []
        for seq, ts in entries:
            img = pinned.get((seq, ts))
            if img is None and len(ring):
                i = int(np.searchsorted(stamps, ts))
                j = min((k for k in (i - 1, i) if 0 <= k < len(ring)), key=lambda k: abs(stamps[k] - ts))
                if abs(stamps[j] - ts) <= self.config.match_tolerance:
                    img = ring[j][1]
            out.append(Thumb(seq, ts, float(newest - ts), img))
        with self._lock:  # pin what is in the cache now, forget what left it
            if self._cache.entries == entries:
                self._pinned = {(t.seq, t.timestamp): t.image for t in out if t.image is not None}
        return out

    def state(self) -> np.ndarray:
        with self._lock:
            return self._state.copy()

    def chunks(self) -> tuple[ChunkView | None, ChunkView | None]:
        """(current, previous) action chunk."""
        with self._lock:
            return self._chunk, self._prev_chunk

    def executed_path(self) -> np.ndarray:
        """(N, 2, 3) gripper tips measured over the last seconds, oldest first."""
        with self._lock:
            if not self._path:
                return np.zeros((0, 2, 3), dtype=np.float32)
            return np.stack(self._path)

    def series(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            return self._series[name].arrays()

    def nodes(self) -> dict[str, NodeHealth]:
        with self._lock:
            return {
                k: NodeHealth(h.alive, h.since, h.appearances, dict(h.status), h.status_received)
                for k, h in self._nodes.items()
            }

    def malformed(self) -> dict[str, int]:
        with self._lock:
            return dict(self._malformed)

    def executor(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._executor)

    def executor_age(self, now: float) -> float:
        """Seconds since the last executor status (inf before the first)."""
        with self._lock:
            return now - self._executor_received if np.isfinite(self._executor_received) else float("inf")

    def estop_latched(self) -> bool | None:
        """The executor's e-stop state as it last reported it; None before any report."""
        with self._lock:
            if not self._executor:
                return None
            v = _find(self._executor, "estop", "estop_latched", "e_stop")
            if v is None:  # no flag: the status message's state string says it
                return self._executor.get("state") == "estop" if "state" in self._executor else None
            return bool(v)

    def executor_hold(self) -> str | None:
        """Why the executor holds the arms (its ``hold`` key: a task's pause, not an e-stop), as it last reported;
        None when it does not, or before any report."""
        with self._lock:
            if not self._executor.get("hold"):
                return None
            return str(self._executor.get("hold_reason") or "hold key")

    def instruction(self) -> str:
        with self._lock:
            return self._instruction

    def episode(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._episode)


def trajectory_colors(n: int, alpha: float = 1.0) -> np.ndarray:
    """(n, 3) uint8 colours from early (blue) to late (yellow), blended toward white by 1 - alpha."""
    t = np.linspace(0.0, 1.0, max(n, 1))[:n]
    start, end = np.array([40, 90, 230.0]), np.array([250, 200, 30.0])
    rgb = start[None] * (1 - t[:, None]) + end[None] * t[:, None]
    rgb = alpha * rgb + (1 - alpha) * 255.0
    return rgb.clip(0, 255).astype(np.uint8)


def polyline_segments(points: np.ndarray, colors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points (+ (N, 3) colours) -> viser line segments (N-1, 2, 3) and their colours."""
    points = np.asarray(points, dtype=np.float32)
    segs = np.stack([points[:-1], points[1:]], axis=1)
    if colors is None:
        return segs, np.zeros((len(segs), 2, 3), dtype=np.uint8)
    colors = np.asarray(colors, dtype=np.uint8)
    return segs, np.stack([colors[:-1], colors[1:]], axis=1)


def format_age(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "—"
    return f"{seconds * 1e3:.0f} ms" if seconds < 1.0 else f"{seconds:.1f} s"


def summarize(values: Sequence[float]) -> str:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return "—"
    return f"last {v[-1]:.1f}, p50 {np.median(v):.1f}, max {v.max():.1f}"
