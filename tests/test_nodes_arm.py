"""The real-arm node against the fake PiPER firmware on python-can's virtual bus (no hardware):
commands on the key become CAN joint frames, feedback becomes arm states, e-stop is immediate and
a network release does not re-power the arm."""
import argparse
import threading
import time

import numpy as np
import pytest

from fake_piper import FakePiper
from nodes import messages as M
from nodes.arm import MANIFEST, ArmNode
from nodes.node import Node
from nodes.probe import Probe, free_port, wait_for
from robot.piper_real import PiperArm


def _args(**kw):
    base = dict(arm="left", can="vcan_arm_node", state_hz=100.0, enable_timeout=3.0, remote_resume=False)
    base.update(kw)
    return argparse.Namespace(**base)


def test_arm_node_bridges_keys_to_can(router):
    channel = f"vcan_arm_{free_port()}"
    fw = FakePiper(channel, joints_mdeg=[1000, 0, 0, 0, 0, 0])
    arm = PiperArm(channel, "left", bustype="virtual").connect()
    node = Node(MANIFEST, robot="armtest", connect=[router], name="arm-left")
    probe = Probe("armtest", router)
    try:
        assert arm.enable(3.0)
        an = ArmNode(node, arm, _args(can=channel))
        t = threading.Thread(target=an.run, daemon=True)
        t.start()
        probe.watch("arm_state", arm="left")
        assert probe.wait_for(lambda: probe.count("arm_state") > 5, 20)
        assert abs(probe.latest("arm_state").position[0] - np.radians(1.0)) < 1e-4  # 1000 mdeg -> rad
        target = np.array([0.2, 0.5, -0.4, 0.1, 0.0, 0.3, 0.03], np.float32)

        def tracked():
            probe.put("arm_command", M.JointCommand("left", time.monotonic(), target), arm="left")
            return np.abs(probe.latest("arm_state").position - target).max() < 1e-3

        assert wait_for(tracked, 20, poll=0.05), probe.latest("arm_state").position
        assert fw.frames(0x155)  # joint command frames went out on CAN
        # garbage on the command key is counted, never sent
        probe.put("arm_command", M.JointCommand("left", 0.0, np.full(7, np.nan, np.float32)), arm="left")
        assert wait_for(lambda: node.rejects.counts.get("joint_command", 0) >= 1, 10)
        # e-stop: immediate firmware e-stop; a release on the key does not re-power the arm
        probe.put("estop", M.EStop(True, 0.0, "test", "button"))
        assert wait_for(lambda: fw.estopped, 10)
        probe.put("estop", M.EStop(False, 0.0, "test"))
        assert wait_for(lambda: node.counters().get("resume_refused", 0) >= 1, 10)
        assert fw.estopped and an.estopped
        sent = arm.sent_commands
        probe.put("arm_command", M.JointCommand("left", time.monotonic(), target * 0), arm="left")
        assert not wait_for(lambda: arm.sent_commands > sent, 1.0)
    finally:
        node.stop()
        probe.close()
        node.close()
        arm.close()
        fw.close()
