"""SimArm: the Arm interface over TwoArmSim, and the executor closing the loop through it."""
from __future__ import annotations

import numpy as np
import pytest
from executor_testlib import HOME, PERIOD, limit_violations, stream

from robot.arm import Arm, ArmPair
from robot.executor import ChunkExecutor, ExecutorConfig
from robot.piper_real import PiperArm
from robot.sim_arm import SimArm
from sim.scene import TwoArmSim


@pytest.fixture
def sim():
    s = TwoArmSim()
    s.reset(HOME)
    yield s
    s.close()


def test_both_arms_implement_the_protocol(sim):
    left, right = SimArm.pair(sim)
    assert isinstance(left, Arm) and isinstance(right, Arm)
    assert isinstance(PiperArm("vcheck", bustype="virtual"), Arm)


def test_each_simarm_commands_its_own_half(sim):
    left, right = SimArm.pair(sim)
    assert left.enable() and right.enable()
    target = HOME[:7] + np.array([0.2, 0.1, -0.1, 0.0, 0.0, 0.0, 0.02])
    left.command(target)
    sim.advance(1.0)
    np.testing.assert_allclose(left.read().position[:6], target[:6], atol=0.02)
    np.testing.assert_allclose(right.read().position[:6], HOME[7:13], atol=0.02)  # untouched
    fb = left.read()
    assert fb.enabled and fb.timestamp == pytest.approx(sim.time)


def test_disabled_or_estopped_simarm_ignores_commands(sim):
    left, _ = SimArm.pair(sim)
    left.command(HOME[:7] + 0.1)
    assert left.ignored_commands == 1  # not enabled yet
    left.enable()
    left.estop()
    left.command(HOME[:7] + 0.1)
    assert left.ignored_commands == 2 and left.read().estopped
    with pytest.raises(ValueError):
        left.command(np.full(7, np.nan))
    left.resume()
    assert not left.read().enabled  # enable again after an e-stop, as on the real arm


def wave(t: float) -> np.ndarray:
    q = HOME.copy()
    q[0] += 0.3 * np.sin(2.0 * t)
    q[7 + 3] += 0.3 * np.sin(3.0 * t)
    q[6] = 0.03 + 0.02 * np.sin(2.0 * t)
    return q


def test_executor_drives_the_simulated_arms_through_the_arm_interface(sim):
    arms = ArmPair(*SimArm.pair(sim))
    assert arms.enable()
    ex = ChunkExecutor(ExecutorConfig(check_collisions=False))
    measured, _ = arms.read()
    cmds, errs, times = [], [], []
    for k in range(int(2.0 / PERIOD)):
        t = k * PERIOD
        if k % 10 == 0 and k > 0:
            ex.submit(stream(wave, t - 0.05), now=t)
        cmd = ex.tick(t, measured)
        arms.command(cmd)
        sim.advance(PERIOD)
        measured, _ = arms.read()
        cmds.append(cmd)
        times.append(t)
        errs.append(np.abs(measured - cmd).max())
    assert limit_violations(np.asarray(times), np.asarray(cmds)) == {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}
    # the commands follow the reference; the simulated PD servos lag them by about v * kv / kp
    # (0.9 rad/s * 5 / 40 = 0.11 rad on j4, measured 0.11; j1: 0.04)
    assert np.abs(np.asarray(cmds)[-1] - wave(times[-1])).max() < 2e-3
    assert max(errs[100:]) < 0.15
    assert ex.status()["tracking_error"]["max"] < 0.15
