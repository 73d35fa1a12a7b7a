"""Synthetic stack traffic over real Zenoh: what sim + policy + executor would publish, without them.

Used by the dashboard soak (``python -m dashboards.soak``) and by the dashboard tests before / beside
the real stack: three 224 px camera streams (JPEG or raw RGB) at 30 Hz, arm states, an action chunk and a cache
status every ``delta`` frames (the cache entries carry the timestamps of frames really published),
executor status with a latching e-stop, and liveliness tokens for the nodes it stands in for.
Every message is a real ``nodes.messages`` message on the real key layout.
"""
from __future__ import annotations

import threading
from collections import deque

import cv2
import numpy as np
import zenoh

from nodes import messages as M
from nodes.keys import Keys
from nodes.node import Rate, now
from robot.piper import params as P
from streampi.types import ARMS, CAMERAS, arm_slice

HOME = np.tile(np.append(P.HOME_QPOS, 0.03), 2).astype(np.float32)  # (14,)


def router_config(port: int) -> zenoh.Config:
    """A router session listening on loopback only (what the supervisor hosts)."""
    return _loopback_config("router", "listen", port)


def client_config(port: int) -> zenoh.Config:
    """A client session of the router on loopback ``port``."""
    return _loopback_config("client", "connect", port)


def _loopback_config(mode: str, side: str, port: int) -> zenoh.Config:
    # not nodes.node.zenoh_config: zenoh.json5 turns shared memory on, which these sessions leave off
    cfg = zenoh.Config()
    cfg.insert_json5("mode", f'"{mode}"')
    cfg.insert_json5(f"{side}/endpoints", f'["tcp/127.0.0.1:{port}"]')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def pattern_frames(camera: str, n: int, size: int = 224, quality: int = 80, raw: bool = False) -> list[bytes]:
    """``n`` frames of a moving, camera-coloured test pattern, JPEG (or raw RGB) bytes made once."""
    colour = {"front": (200, 80, 60), "left_wrist": (60, 170, 90), "right_wrist": (70, 100, 210)}[camera]
    out = []
    for i in range(n):
        img = np.full((size, size, 3), 235, np.uint8)
        img[: size // 2] = colour
        x = int((i / n) * (size - 40))
        cv2.rectangle(img, (x, size // 3), (x + 40, 2 * size // 3), (20, 20, 20), -1)
        cv2.putText(img, f"{camera} {i:02d}", (8, size - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 2)
        if raw:
            out.append(img.tobytes())
            continue
        ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
        assert ok
        out.append(buf.tobytes())
    return out


class SyntheticTraffic:
    """Publishes one tick of stack traffic per ``tick()`` call (call it at the camera rate)."""

    def __init__(self, session: zenoh.Session, robot: str, *, size: int = 224, delta: int = 5,
                 cache: str = "sliding", frames: int = 5, horizon: int = 30, nodes=("sim", "policy", "executor"),
                 encoding: str = "jpeg"):
        self.session = session
        self.keys = Keys(robot)
        self.delta, self.cache, self.capacity, self.horizon = delta, cache, frames, horizon
        if encoding not in ("jpeg", "rgb8"):
            raise ValueError(f"encoding must be jpeg or rgb8, got {encoding!r}")
        self.encoding = encoding  # rgb8 = what the sim node sends by default (same host)
        self._frames = {cam: pattern_frames(cam, 60, size, raw=encoding == "rgb8") for cam in CAMERAS}
        self._size = size
        self._pub = {name: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                     for name, key in self._keys().items()}
        self._tokens = {n: session.liveliness().declare_token(self.keys.alive(n)) for n in nodes}
        self.i = 0
        self.seq = 0
        self.entries: deque[M.CachedFrame] = deque()
        self.estop = False
        self._lock = threading.Lock()
        self._estop_sub = session.declare_subscriber(self.keys.key("estop"), self._on_estop)

    def _keys(self) -> dict[str, str]:
        k = self.keys
        keys = {f"image/{c}": k.image(c) for c in CAMERAS}
        keys.update({f"state/{a}": k.arm_state(a) for a in ARMS})
        keys.update(chunk=k.key("chunk"), cache=k.key("cache_status"), executor=k.key("executor_status"))
        return keys

    def _on_estop(self, sample: zenoh.Sample) -> None:
        try:
            msg = M.decode(sample.payload.to_bytes(), "estop")
        except M.DecodeError:
            return
        self.estop = bool(msg.engaged)  # latched until an explicit release, like ChunkExecutor

    def drop_node(self, node: str) -> None:
        """Withdraw a liveliness token, as a crashed node would."""
        with self._lock:
            self._tokens.pop(node).undeclare()

    def revive_node(self, node: str, fresh_cache: bool = True) -> None:
        """The node is back; a restarted policy starts with an empty cache and seq from 0."""
        with self._lock:
            self._tokens[node] = self.session.liveliness().declare_token(self.keys.alive(node))
            if node == "policy" and fresh_cache:
                self.entries.clear()
                self.seq = 0

    def pose(self, t: float) -> np.ndarray:
        q = HOME.copy()
        for s, arm in ((1.0, "left"), (-1.0, "right")):
            sl = arm_slice(arm)
            q[sl][0] = 0.4 * s * np.sin(0.5 * t)
            q[sl][1] = 1.57 + 0.2 * np.sin(0.7 * t)
        return q

    def tick(self) -> None:
        with self._lock:
            self._tick()

    def _tick(self) -> None:
        t = now()
        i = self.i
        front_stamp = t
        for cam in CAMERAS:
            data = self._frames[cam][i % 60]
            msg = M.Image(cam, t, i, self._size, self._size, self.encoding, data)
            self._pub[f"image/{cam}"].put(M.encode(msg))
        q = self.pose(t)
        for arm in ARMS:
            self._pub[f"state/{arm}"].put(M.encode(M.JointState(arm, t, q[arm_slice(arm)], seq=i)))
        if i % self.delta == 0 and "policy" in self._tokens:  # a dead policy sends nothing
            if self.cache == "tumbling" and len(self.entries) >= self.capacity:
                self.entries.clear()
            self.entries.append(M.CachedFrame(self.seq, front_stamp))
            while len(self.entries) > self.capacity:
                self.entries.popleft()
            self.seq += 1
            times = np.arange(self.horizon) / 30.0
            actions = np.stack([self.pose(t + dt) for dt in times]).astype(np.float32)
            self._pub["chunk"].put(M.encode(M.Chunk(self.seq, t, 1 / 30, actions, tuple(self.entries),
                                                    {"total_s": 0.03 + 0.005 * np.sin(t)}, "policy", now())))
            self._pub["cache"].put(M.encode(M.CacheStatus(
                now(), f"synthetic T={self.capacity} {self.cache}", self.capacity, self.capacity, tuple(self.entries),
                {"cache": self.cache})))
        if i % 3 == 0:
            estop = self.estop
            # the fields ChunkExecutor.status() reports that the dashboard reads; 200 Hz ticks
            info = {"estop": estop, "mode": "estop" if estop else "tracking",
                    "tracking_error": {"max": 0.002 + 0.001 * np.sin(t), "left": 0.002, "right": 0.001}}
            self._pub["executor"].put(M.encode(M.Status("executor", t, info["mode"], {"ticks": int(200 * t)}, info)))
        self.i += 1

    def run(self, stop: threading.Event, hz: float = 30.0) -> None:
        """Tick at ``hz`` until ``stop`` is set (absolute deadlines, no drift)."""
        rate = Rate(hz)
        while rate.wait(stop):
            self.tick()

    def close(self) -> None:
        self._estop_sub.undeclare()
        for p in self._pub.values():
            p.undeclare()
        for tok in self._tokens.values():
            tok.undeclare()

