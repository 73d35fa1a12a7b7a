"""Executor + robot.kinematics: collision refusal (arm-arm, arm-table) and Cartesian chunks via IK."""
from __future__ import annotations

import numpy as np
import pytest
from executor_testlib import HOME, PERIOD, Recorder, chunk

from robot.executor import ChunkExecutor, ExecutorConfig
from robot.executor.kin import TwoArmChecker


@pytest.fixture(scope="module")
def checker() -> TwoArmChecker:
    return TwoArmChecker()


def _toward(target: np.ndarray, n: int = 12) -> np.ndarray:
    return HOME + np.linspace(0, 1, n)[:, None] * (target - HOME)


def test_chunk_driving_the_arms_into_each_other_is_refused(checker):
    ex = ChunkExecutor(ExecutorConfig(), kinematics=checker)
    ex.tick(0.0, HOME)
    inward = HOME.copy()
    inward[0], inward[7] = -1.2, 1.2  # both arms swing toward the middle
    assert checker.collides(inward)
    assert not ex.submit(chunk(_toward(inward), 0.0))
    assert ex.counters["rejected_collision"] == 1
    assert "collision" in ex.status()["last_reject"]
    assert ex.submit(chunk(_toward(HOME + 0.05), 0.0))  # a free motion is fine


def test_chunk_driving_an_arm_into_the_table_is_refused(checker):
    ex = ChunkExecutor(ExecutorConfig(), kinematics=checker)
    ex.tick(0.0, HOME)
    down = HOME.copy()
    down[1], down[2] = 2.8, -0.3
    assert any("table" in pair for pair in checker.kin.collisions(down))
    assert not ex.submit(chunk(_toward(down), 0.0))
    assert ex.counters["rejected_collision"] == 1


def test_collision_check_is_on_by_default():
    ex = ChunkExecutor(ExecutorConfig())
    assert ex.status()["collision_check"] == "on"


def test_cartesian_chunks_are_solved_by_ik_and_tracked(checker):
    ex = ChunkExecutor(ExecutorConfig(cartesian=True, merge="latest"), kinematics=checker)
    rec = Recorder(ex)
    rec.tick(0.0, HOME)
    dt = 1 / 30
    joints = np.stack([HOME + 0.15 * np.sin(2.0 * i * dt) * np.tile([1, 0.5, -0.5, 0.3, 0.3, 0.2, 0.0], 2) for i in range(12)])
    poses = np.stack([checker.pose14(q) for q in joints])
    assert ex.submit(chunk(poses, 0.0, dt))
    plan = np.asarray(ex.status()["plan"]["points"])
    # IK seeded from the previous solution lands on the same joint branch
    np.testing.assert_allclose(plan, np.clip(joints, ex.target_lower, ex.target_upper), atol=5e-3)
    for k in range(1, 60):
        rec.tick(k * PERIOD)
    reached = checker.pose14(rec.q[-1])
    want = poses[min(int(rec.t[-1] / dt), len(poses) - 1)]  # the pose the plan is passing now
    assert np.abs(reached[:3] - want[:3]).max() < 0.02


def test_unreachable_cartesian_pose_refuses_the_chunk(checker):
    ex = ChunkExecutor(ExecutorConfig(cartesian=True), kinematics=checker)
    ex.tick(0.0, HOME)
    poses = np.tile(checker.pose14(HOME), (5, 1))
    poses[3, 0] = 3.0  # 3 m in front of the robot
    assert not ex.submit(chunk(poses, 0.0))
    assert ex.counters["rejected_ik"] == 1
