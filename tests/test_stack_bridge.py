"""The multi-machine layout in miniature: two supervisor-hosted routers on different loopback
ports ("robot PC" and "GPU host"), linked router to router. A camera node on the robot PC feeds a
real StreamPolicy (a random-weight tiny checkpoint) on the GPU host; the chunks come back to the
robot PC, carrying the capture stamps of the frames that crossed over."""
import time

import numpy as np
import pytest
import torch

from nodes import messages as M
from nodes.probe import LaunchedStack, Probe, free_port, wait_for
from streampi import checkpoint
from streampi.model import StreamPI
from streampi.model.config import preset
from streampi.model.normalize import identity_stats

pytestmark = pytest.mark.stack
ROBOT = "bridge"


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("ckpt")
    checkpoint.save(d, StreamPI(preset("tiny")), {"state": identity_stats(14), "actions": identity_stats(14)})
    return d


def test_camera_on_one_host_feeds_policy_on_the_other(tmp_path, tiny_checkpoint):
    robot_pc = f"""
robot = "{ROBOT}"
[[node]]
name = "cameras"
type = "camera"
args = ["--camera", "front", "--camera", "left_wrist", "--camera", "right_wrist", "--fps", "15",
        "--width", "96", "--height", "96"]
"""
    gpu_host = f"""
robot = "{ROBOT}"
[[node]]
name = "policy"
args = ["--policy", "{tiny_checkpoint}", "--frames", "2", "--delta", "3", "--threads", "1", "--stale", "2.0"]
env = {{ OMP_NUM_THREADS = "1" }}
"""
    port_a, port_b = free_port(), free_port()
    with LaunchedStack(robot_pc, tmp_path, port=port_a, name="robot_pc") as a, \
            LaunchedStack(gpu_host, tmp_path, port=port_b, name="gpu_host",
                          extra_args=["--router-connect", f"tcp/127.0.0.1:{port_a}"]) as b, \
            Probe(ROBOT, a.endpoint) as p:  # the probe sits on the robot PC, like the executor would
        p.watch("chunk")
        p.watch("image")
        p.watch("cache_status")
        assert p.wait_for(lambda: p.alive.get("cameras") and p.alive.get("policy"), 90), a.logs() + b.logs()
        # the probe plays the arms: joint states published on the robot PC's router
        q = np.zeros(7, np.float32)

        def chunks_arrived():
            for arm in ("left", "right"):
                p.put("arm_state", M.JointState(arm, time.monotonic(), q), arm=arm)
            return p.count("chunk") >= 2

        assert wait_for(chunks_arrived, 90, poll=0.05), a.logs() + b.logs()
        chunk = p.latest("chunk")
        assert chunk.source == "policy" and chunk.actions.shape[1] == 14 and np.all(np.isfinite(chunk.actions))
        # the frames the policy cached are frames the robot PC's camera published
        stamps = {round(m.timestamp, 6) for m in p.messages("image")}
        assert chunk.cache_frames and all(round(f.timestamp, 6) in stamps for f in chunk.cache_frames)
        cache = p.latest("cache_status")
        assert cache is not None and cache.frames == 2
        # the GPU host's policy node connected only to its own router
        assert f"--connect tcp/127.0.0.1:{port_b}" in (b.log_dir / "policy.log").read_text()
