"""``recorder`` node: records live Zenoh traffic (cameras, arm states, arm commands) as a LeRobot
v3.0 dataset — the same format as ``streampi record`` — e.g. teleoperation on the real rig.

    python -m nodes.recorder --robot real --out data/teleop --task "find the ball" --episode-seconds 20

Frames are clocked by the front camera: each front image becomes one frame when every other
camera has an image within ``max_skew`` of it and both arms have a state and a command; the
frame's action is the latest command (what the arms were told to do), its state the latest
measurement. An episode ends on a ``sim/episode`` message (simulator runs), after
``--episode-seconds``, or at shutdown; every finished episode is written at once (crash-safe).
``LiveRecorder`` is the plain core, usable without Zenoh.
"""
from __future__ import annotations

import argparse
import logging
import threading

import numpy as np

from streampi.data.lerobot import Episode, LeRobotWriter
from streampi.types import ARMS, ARM_DIM, CAMERAS, CONTROL_HZ, arm_slice

log = logging.getLogger("streampi.recorder")


class LiveRecorder:
    """Assembles frames from asynchronous messages into episodes and writes them."""

    def __init__(self, writer: LeRobotWriter, task: str, clock_camera: str = "front", max_skew: float = 0.05,
                 min_frames: int = 10, max_frames: int | None = None):
        self.writer, self.task = writer, task
        self.cameras = writer.cameras
        if clock_camera not in self.cameras:
            raise ValueError(f"clock camera {clock_camera!r} is not recorded ({self.cameras})")
        self.clock_camera, self.max_skew = clock_camera, max_skew
        self.min_frames, self.max_frames = min_frames, max_frames
        self._lock = threading.Lock()
        self._images: dict[str, tuple[float, np.ndarray]] = {}
        self._state: dict[str, np.ndarray] = {}
        self._command: dict[str, np.ndarray] = {}
        self._frames: list[tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]] = []
        self._last_stamp: float | None = None
        self.dropped = 0  # clock frames without a complete set of inputs
        self.discarded = 0  # episodes shorter than min_frames

    # -- inputs (thread-safe; called from Zenoh callbacks)

    def on_state(self, arm: str, position: np.ndarray) -> None:
        with self._lock:
            self._state[arm] = np.asarray(position, np.float32).reshape(ARM_DIM)

    def on_command(self, arm: str, position: np.ndarray) -> None:
        with self._lock:
            self._command[arm] = np.asarray(position, np.float32).reshape(ARM_DIM)

    def on_image(self, camera: str, image: np.ndarray, timestamp: float) -> int | None:
        """Returns the episode index when this frame completed an episode (``max_frames``)."""
        if camera not in self.cameras:
            return None
        with self._lock:
            self._images[camera] = (float(timestamp), image)
            if camera != self.clock_camera:
                return None
            if self._last_stamp is not None and timestamp - self._last_stamp < 0.5 / CONTROL_HZ:
                return None  # faster than 30 Hz: keep one frame per period
            complete = all(c in self._images and abs(self._images[c][0] - timestamp) <= self.max_skew for c in self.cameras)
            complete = complete and all(a in self._state and a in self._command for a in ARMS)
            if not complete:
                self.dropped += 1
                return None
            self._last_stamp = float(timestamp)
            state, action = np.zeros(2 * ARM_DIM, np.float32), np.zeros(2 * ARM_DIM, np.float32)
            for arm in ARMS:
                state[arm_slice(arm)], action[arm_slice(arm)] = self._state[arm], self._command[arm]
            self._frames.append(({c: self._images[c][1] for c in self.cameras}, state, action))
            full = self.max_frames is not None and len(self._frames) >= self.max_frames
        return self.end_episode() if full else None

    # -- episodes

    @property
    def frames(self) -> int:
        return len(self._frames)

    def end_episode(self, success: bool | None = None) -> int | None:
        """Write the frames so far as one episode (None if too short); start a new one."""
        with self._lock:
            frames, self._frames, self._last_stamp = self._frames, [], None
        if len(frames) < self.min_frames:
            self.discarded += bool(frames)
            return None
        images = {c: np.stack([f[0][c] for f in frames]) for c in self.cameras}
        extra = {} if success is None else {"success": bool(success)}
        ep = Episode(images, np.stack([f[1] for f in frames]), np.stack([f[2] for f in frames]), self.task, extra=extra)
        index = self.writer.add_episode(ep)
        log.info("episode %d: %d frames", index, len(frames))
        return index


def _manifest():
    from nodes.node import Manifest, Port

    return Manifest(
        "recorder",
        "records cameras + arm states + arm commands as a LeRobot v3.0 dataset",
        reads=(Port("image", "every camera (the front camera clocks the frames)"),
               Port("arm_state", "measured joints of both arms: observation.state"),
               Port("arm_command", "commanded joints of both arms: action"),
               Port("episode", "episode end (simulator)")),
    )


def main(argv: list[str] | None = None) -> int:
    from nodes import node as N

    ap = N.add_args(argparse.ArgumentParser(prog="recorder", description=__doc__.splitlines()[0]))
    ap.add_argument("--out", required=True)
    ap.add_argument("--task", required=True, help="instruction stored with every episode")
    ap.add_argument("--image-size", type=int, default=96, help="recorded images are resized to this square size")
    ap.add_argument("--episode-seconds", type=float, default=None)
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    N.setup_logging(args.log_level, "recorder")
    import cv2

    size = args.image_size
    writer = LeRobotWriter(args.out, image_shape=(size, size), resume=args.resume)
    max_frames = int(args.episode_seconds * CONTROL_HZ) if args.episode_seconds else None
    rec = LiveRecorder(writer, args.task, max_frames=max_frames)
    node = N.Node.from_args(_manifest(), args)
    node.install_signal_handlers()

    def on_image(msg) -> None:
        img = msg.to_array()
        if img.shape[:2] != (size, size):
            img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        rec.on_image(msg.camera, img, msg.timestamp)

    for cam in CAMERAS:
        node.subscribe("image", on_image, camera=cam)
    for arm in ARMS:
        node.subscribe("arm_state", lambda m: rec.on_state(m.arm, m.position), arm=arm)
        node.subscribe("arm_command", lambda m: rec.on_command(m.arm, m.position), arm=arm)
    node.subscribe("episode", lambda m: rec.end_episode(m.success))
    node.info = lambda: {"episodes": writer.num_episodes, "frames": rec.frames, "dropped": rec.dropped}
    node.state = "ok"
    try:
        while node.sleep(0.5):
            pass
    finally:
        rec.end_episode()
        node.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
