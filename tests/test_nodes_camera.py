"""Camera node: synthetic pattern (raw and JPEG) and a video file, on the simulator's camera keys."""
import subprocess
import sys

import cv2
import numpy as np
import pytest

from nodes.camera import Pattern
from nodes.probe import REPO, Probe

pytestmark = pytest.mark.stack


def _run_camera(ep, *args):
    return subprocess.Popen([sys.executable, "-m", "streampi", "node", "camera", "--robot", "camtest",
                             "--connect", ep, *args], cwd=str(REPO))


def _stop(proc):
    proc.send_signal(2)  # SIGINT: the node closes its session and exits 0
    assert proc.wait(timeout=10) == 0


def test_pattern_changes_every_frame_and_differs_per_camera():
    a, b = Pattern(64, 48, "front"), Pattern(64, 48, "left_wrist")
    assert a.read(0).shape == (48, 64, 3) and a.read(0).dtype == np.uint8
    assert not np.array_equal(a.read(0), a.read(1))
    assert not np.array_equal(a.read(0), b.read(0))


def test_pattern_on_two_keys_raw_and_jpeg(router):
    with Probe("camtest", router) as p:
        p.watch("image")
        raw = _run_camera(router, "--camera", "front", "--width", "64", "--height", "48", "--fps", "20")
        jpg = _run_camera(router, "--camera", "right_wrist", "--width", "64", "--height", "48", "--fps", "20",
                          "--jpeg-quality", "80", "--name", "cam2")
        try:
            assert p.wait_for(lambda: len({m.camera for m in p.messages("image")}) == 2 and p.count("image") > 10, 60)
            front = p.latest("image", lambda m: m.camera == "front")
            right = p.latest("image", lambda m: m.camera == "right_wrist")
            assert front.encoding == "rgb8" and right.encoding == "jpeg"
            assert front.to_array().shape == right.to_array().shape == (48, 64, 3)
            seqs = [m.seq for m in p.messages("image") if m.camera == "front"]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        finally:
            _stop(raw)
            _stop(jpg)


def test_video_file_source_loops(router, tmp_path):
    path = str(tmp_path / "clip.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (80, 60))
    for i in range(5):
        frame = np.zeros((60, 80, 3), np.uint8)
        frame[:, :, 2] = 40 * i  # red ramp (BGR on disk)
        w.write(frame)
    w.release()
    with Probe("camtest", router) as p:
        p.watch("image")
        cam = _run_camera(router, "--camera", "left_wrist", "--source", path, "--width", "40", "--height", "30",
                          "--fps", "30")
        try:
            assert p.wait_for(lambda: p.count("image") >= 12, 60)  # more frames than the clip has: it loops
            img = p.latest("image").to_array()
            assert img.shape == (30, 40, 3)
            reds = {int(m.to_array()[..., 0].mean() // 20) for m in p.messages("image")}
            assert len(reds) >= 3 and all(int(m.to_array()[..., 2].mean()) < 10 for m in p.messages("image"))
        finally:
            _stop(cam)


def test_unopenable_source_fails_clearly(router):
    proc = subprocess.run([sys.executable, "-m", "streampi", "node", "camera", "--connect", router,
                           "--source", "/nonexistent/video.mp4"], cwd=str(REPO), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode != 0 and "cannot open camera source" in proc.stderr
