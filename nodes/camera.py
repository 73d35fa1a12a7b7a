"""Camera node: OpenCV capture (device index/path or video file) or a synthetic pattern, published
on the same ``camera/<name>/image`` keys the simulator's cameras use.

    streampi node camera --camera front --source 0            # /dev/video0
    streampi node camera --camera front --source clip.mp4     # a video file, looped
    streampi node camera --camera front --camera left_wrist --source pattern --fps 30
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from nodes import messages as M
from nodes.node import Manifest, Node, Port, Rate, add_args, now, setup_logging
from streampi.types import CAMERAS

MANIFEST = Manifest(
    node="camera",
    doc="captures frames from a device, a video file or a synthetic pattern",
    writes=(Port("image", "one frame per camera per period, stamped at capture"),),
)


class Pattern:
    """A cheap moving test image: colour gradient, a sweeping bar, and the frame number in binary,
    different per camera so a mixed-up key is visible."""

    def __init__(self, width: int, height: int, camera: str) -> None:
        y, x = np.mgrid[0:height, 0:width].astype(np.float32)
        k = CAMERAS.index(camera) if camera in CAMERAS else 0
        self.base = np.stack([x / width, y / height, np.full_like(x, (k + 1) / 4)], -1) * 255
        self.base = self.base.astype(np.uint8)
        self.w = width

    def read(self, i: int) -> np.ndarray:
        img = self.base.copy()
        c = (i * 4) % self.w
        img[:, c:c + 4] = 255
        for b in range(min(16, img.shape[1] // 8)):  # frame counter, one 8-px block per bit
            img[:8, b * 8:(b + 1) * 8] = 255 if (i >> b) & 1 else 0
        return img


class Capture:
    """OpenCV source; a video file loops, a device keeps its own rate."""

    def __init__(self, source: str, width: int, height: int) -> None:
        import cv2

        self.cv2 = cv2
        self.is_file = Path(source).is_file() and not source.startswith("/dev/")
        self.cap = cv2.VideoCapture(int(source) if source.isdigit() else source)
        if not self.cap.isOpened():
            raise RuntimeError(f"cannot open camera source {source!r}")
        if not self.is_file:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.size = (width, height)

    def read(self, i: int) -> np.ndarray | None:
        ok, frame = self.cap.read()
        if not ok and self.is_file:  # loop the clip
            self.cap.set(self.cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = self.cap.read()
        if not ok:
            return None
        if (frame.shape[1], frame.shape[0]) != self.size:
            frame = self.cv2.resize(frame, self.size, interpolation=self.cv2.INTER_AREA)
        return np.ascontiguousarray(frame[:, :, ::-1])  # BGR -> RGB

    def close(self) -> None:
        self.cap.release()


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node camera", description=MANIFEST.doc))
    p.add_argument("--camera", action="append", choices=CAMERAS, default=None,
                   help="camera key(s) to publish on (repeatable; default: front)")
    p.add_argument("--source", default="pattern", help="'pattern', a device index / path, or a video file")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--width", type=int, default=224)
    p.add_argument("--height", type=int, default=224)
    p.add_argument("--jpeg-quality", type=int, default=0, help="0 = raw RGB (same host); 1-100 = JPEG")
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    args = parse(argv)
    setup_logging(args.log_level, args.name or "camera")
    cameras = args.camera or ["front"]
    if args.source == "pattern":
        sources = {c: Pattern(args.width, args.height, c) for c in cameras}
    else:
        try:
            cap = Capture(args.source, args.width, args.height)
        except RuntimeError as e:
            logging.getLogger("streampi.camera").error("%s", e)
            return 1
        sources = {c: cap for c in cameras}  # one device fanned out to several keys
    node = Node.from_args(MANIFEST, args)
    node.install_signal_handlers()
    pubs = {c: node.publisher("image", reliable=True, camera=c) for c in cameras}
    quality = args.jpeg_quality or None
    node.state = "ok"
    node.info = lambda: {"cameras": cameras, "source": args.source, "fps": args.fps}
    rate, seq, last = Rate(args.fps), 0, None
    try:
        while node.running:
            stamp = now()
            captured: dict[int, np.ndarray | None] = {}  # a capture shared by cameras is read once
            for c in cameras:
                src = sources[c]
                if id(src) not in captured:
                    captured[id(src)] = src.read(seq)
                frame = captured[id(src)]
                if frame is None:
                    node.count("capture_failures")
                    continue
                pubs[c].put(M.Image.from_array(c, frame, stamp, seq, quality))
            seq += 1
            if not rate.wait(node.stop_event):
                break
    finally:
        for src in {id(s): s for s in sources.values()}.values():
            if hasattr(src, "close"):
                src.close()
        node.close()
    return 0
