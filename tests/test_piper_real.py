"""PiperArm against the fake PiPER firmware on python-can's virtual bus (no hardware)."""
from __future__ import annotations

import itertools
import math
import struct
import time

import numpy as np
import pytest
from fake_piper import ENABLE, GRIPPER_CTRL, JOINT_CTRL, MOTION_CTRL_1, MOTION_CTRL_2, FakePiper

from robot.piper_real import PiperArm, rad_to_wire, wire_to_rad

_ports = itertools.count()


@pytest.fixture
def rig():
    # piper-sdk keeps one interface per channel name: a fresh name per test
    port = f"vpiper{next(_ports)}"
    fw = FakePiper(port, joints_mdeg=[10_000, 90_000, -45_000, 5_000, -2_500, 1_234], gripper_um=20_000)
    arm = PiperArm(port, "left", bustype="virtual").connect()
    yield fw, arm
    arm.close()
    fw.close()


def _wait(pred, timeout=2.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_feedback_is_decoded_to_radians_and_metres(rig):
    fw, arm = rig
    assert _wait(lambda: np.all(np.isfinite(arm.read().position)))
    fb = arm.read()
    want = np.radians([10.0, 90.0, -45.0, 5.0, -2.5, 1.234])
    np.testing.assert_allclose(fb.position[:6], want, atol=1e-9)
    assert fb.position[6] == pytest.approx(0.020)
    assert abs(fb.timestamp - time.monotonic()) < 0.5  # wall-clock frame stamps mapped to monotonic
    assert not fb.enabled and not fb.estopped and fb.error == ""


def test_enable_sends_0x471_and_the_motion_mode(rig):
    fw, arm = rig
    assert arm.enable(timeout=2.0)
    enable = fw.frames(ENABLE)
    assert enable and enable[-1][1][:2] == bytes([7, 0x02])  # all motors, enable
    assert fw.wait_for(MOTION_CTRL_2)
    mode = fw.frames(MOTION_CTRL_2)[-1][1]
    assert mode[:4] == bytes([0x01, 0x01, 100, 0x00])  # CAN control, MOVE J, 100 %, position mode
    grip = fw.frames(GRIPPER_CTRL)[-1][1]
    assert struct.unpack(">iHB", grip[:7]) == (20_000, 1000, 0x01)  # holds its opening, enabled
    assert _wait(lambda: arm.read().enabled)
    arm.disable()
    assert _wait(lambda: fw.frames(ENABLE)[-1][1][:2] == bytes([7, 0x01]))
    assert _wait(lambda: not arm.read().enabled)


def test_joint_and_gripper_commands_use_the_right_ids_and_units(rig):
    fw, arm = rig
    assert arm.enable()
    q = np.array([0.1, 1.0, -0.5, 0.2, -0.1, 0.3, 0.05])
    n0 = len(fw.frames(*JOINT_CTRL))
    arm.command(q)
    assert fw.wait_for(JOINT_CTRL[2], count=1)
    assert _wait(lambda: len(fw.frames(*JOINT_CTRL)) >= n0 + 3)
    frames = fw.frames(*JOINT_CTRL)[-3:]
    assert [i for i, _ in frames] == [0x155, 0x156, 0x157]
    mdeg = [v for _, d in frames for v in struct.unpack(">ii", d)]
    assert mdeg == [round(math.degrees(x) * 1000) for x in q[:6]]
    assert struct.unpack(">i", fw.frames(GRIPPER_CTRL)[-1][1][:4])[0] == 50_000  # 0.05 m in 0.001 mm
    # the fake firmware moved there; feedback comes back in radians / metres
    # joints 1-2, 3-4, 5-6 and the gripper arrive in separate frames: wait for all of them
    assert _wait(lambda: np.allclose(arm.read().position, q, atol=1e-4)), arm.read().position
    np.testing.assert_allclose(arm.read().position, q, atol=1e-4)


def test_commands_are_validated_and_clamped(rig):
    fw, arm = rig
    assert arm.enable()
    with pytest.raises(ValueError):
        arm.command(np.full(7, np.nan))
    with pytest.raises(ValueError):
        arm.command(np.zeros(6))
    arm.command(np.array([9.0, 1.0, -0.5, 0.0, 0.0, 0.0, 0.5]))  # j1 and gripper beyond limits
    assert _wait(lambda: len(fw.frames(JOINT_CTRL[0])) > 0)
    j1 = struct.unpack(">ii", fw.frames(JOINT_CTRL[0])[-1][1])[0]
    assert j1 == rad_to_wire([2.6179])[0]
    assert struct.unpack(">i", fw.frames(GRIPPER_CTRL)[-1][1][:4])[0] == 70_000


def test_estop_is_sent_and_reported_and_blocks_commands(rig):
    fw, arm = rig
    assert arm.enable()
    arm.estop()
    assert fw.wait_for(MOTION_CTRL_1)
    assert fw.frames(MOTION_CTRL_1)[-1][1][0] == 0x01
    assert _wait(lambda: arm.read().estopped and arm.read().error == "emergency stop")
    n = len(fw.frames(*JOINT_CTRL))
    arm.command(np.array([0.2, 1.0, -0.5, 0.0, 0.0, 0.0, 0.01]))
    time.sleep(0.05)
    assert len(fw.frames(*JOINT_CTRL)) == n and arm.ignored_commands == 1
    arm.resume()
    assert _wait(lambda: fw.frames(MOTION_CTRL_1)[-1][1][0] == 0x02)
    assert _wait(lambda: not arm.read().estopped)
    assert arm.enable()


def test_no_feedback_reads_as_nan_not_as_the_zero_pose():
    port = f"vpiper{next(_ports)}"
    arm = PiperArm(port, bustype="virtual").connect()  # nobody answers on this bus
    try:
        assert np.all(np.isnan(arm.read().position[:6]))
        assert not arm.enable(timeout=0.1)
    finally:
        arm.close()


def test_unit_conversions_round_trip():
    q = np.array([-2.6179, 3.14, -2.967, 1.745, -1.22, 2.0944])
    np.testing.assert_allclose(wire_to_rad(rad_to_wire(q)), q, atol=math.radians(0.0005))
