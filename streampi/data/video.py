"""Encoding and decoding episode videos with PyAV (one mp4 per camera per file)."""
from __future__ import annotations

import os
from pathlib import Path

import av
import numpy as np

# SVT-AV1 prints a banner to stderr for every encoder it opens; 1 = errors only.
os.environ.setdefault("SVT_LOG", "1")

# codec name in PyAV -> name LeRobot writes into info.json
CODEC_NAMES = {"libsvtav1": "av1", "libx264": "h264", "mpeg4": "mpeg4"}


def encode(path: Path, frames: np.ndarray, fps: int, codec: str = "libsvtav1", crf: int = 30, gop: int = 2) -> None:
    """Write (N, H, W, 3) uint8 RGB frames to ``path``; frame i has pts i / fps.

    ``gop=2`` (LeRobot's default) keeps random access cheap for readers that seek.
    """
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be (N, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    n, h, w, _ = frames.shape
    if h % 2 or w % 2:
        raise ValueError(f"yuv420p needs even image sizes, got {h}x{w}")
    options = {"crf": str(crf), "g": str(gop)}
    if codec == "libsvtav1":
        options["preset"] = "8"
    with av.open(str(path), "w", format="mp4") as container:
        stream = container.add_stream(codec, rate=fps, options=options)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        for i in range(n):
            frame = av.VideoFrame.from_ndarray(frames[i], format="rgb24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def decode(path: Path, start: float = 0.0, end: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Decode frames with ``start <= timestamp < end`` -> ((N, H, W, 3) uint8, (N,) timestamps)."""
    frames, stamps = [], []
    half = None
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        fps = float(stream.average_rate or stream.guessed_rate or 30)
        half = 0.5 / fps  # tolerance: timestamps are multiples of 1/fps
        if start > 0:
            container.seek(int(max(0.0, start - 1.0) / stream.time_base), stream=stream, backward=True)
        for frame in container.decode(stream):
            t = float(frame.pts * stream.time_base)
            if t < start - half:
                continue
            if end is not None and t >= end - half:
                break
            frames.append(frame.to_ndarray(format="rgb24"))
            stamps.append(t)
    if not frames:
        raise ValueError(f"{path}: no frames in [{start}, {end})")
    return np.stack(frames), np.asarray(stamps)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB between two uint8 arrays."""
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))
