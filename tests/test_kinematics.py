"""robot.kinematics: Jacobians, damped-least-squares IK within limits, collision checks."""
import numpy as np
import pinocchio as pin
import pytest

from robot.kinematics import ArmKinematics, TwoArmKinematics
from robot.piper import params, rig
from sim import experts as E


@pytest.fixture(scope="module")
def arm():
    return ArmKinematics()


@pytest.fixture(scope="module")
def pair():
    return TwoArmKinematics()


def test_tip_and_grasp_frames_sit_on_the_flange_axis(arm):
    q = np.array([0.3, 1.0, -0.8, 0.2, 0.4, -0.5])
    f, tip, grasp = (arm.fk(q, n) for n in ("flange", "tip", "grasp"))
    np.testing.assert_allclose(tip[:3, 3], f[:3, 3] + f[:3, 2] * params.FINGER_REACH, atol=1e-9)
    assert 0 < np.linalg.norm(grasp[:3, 3] - f[:3, 3]) < params.FINGER_REACH


@pytest.mark.parametrize("frame", ["flange", "tip"])
def test_jacobian_matches_finite_differences(arm, frame):
    rng = np.random.default_rng(0)
    for q in rng.uniform(params.JOINT_LOWER, params.JOINT_UPPER, size=(5, 6)):
        jac = arm.jacobian(q, frame)  # LOCAL_WORLD_ALIGNED: [v; w] in base axes
        t0 = arm.fk(q, frame)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = 1e-6
            t1 = arm.fk(q + dq, frame)
            v = (t1[:3, 3] - t0[:3, 3]) / 1e-6
            w = pin.log3(t1[:3, :3] @ t0[:3, :3].T) / 1e-6
            np.testing.assert_allclose(jac[:3, j], v, atol=1e-4)
            np.testing.assert_allclose(jac[3:, j], w, atol=1e-4)


def test_ik_recovers_reachable_poses_within_limits(arm):
    rng = np.random.default_rng(1)
    solved = 0
    for _ in range(40):
        q_true = rng.uniform(params.JOINT_LOWER * 0.8, params.JOINT_UPPER * 0.8)
        target = arm.fk(q_true, "grasp")
        seed = np.clip(q_true + rng.normal(0, 0.3, 6), params.JOINT_LOWER, params.JOINT_UPPER)
        res = arm.ik(target, seed, "grasp")
        assert np.all(res.q >= params.JOINT_LOWER) and np.all(res.q <= params.JOINT_UPPER)
        if res.success:
            solved += 1
            t = arm.fk(res.q, "grasp")
            assert np.linalg.norm(t[:3, 3] - target[:3, 3]) < 1e-3
            assert np.linalg.norm(pin.log3(t[:3, :3].T @ target[:3, :3])) < 1e-2
    assert solved >= 36  # local method from a nearby seed: nearly always


def test_ik_axis_mode_leaves_yaw_free(arm):
    target = np.eye(4)
    target[:3, 3] = [0.3, 0.0, 0.1]
    res = arm.ik(target, np.array([0, 1.2, -1.0, 0, 1.0, 0]), axis=[0, 0, -1])
    assert res.success
    t = arm.fk(res.q, "grasp")
    assert t[2, 2] < -0.999 and np.linalg.norm(t[:3, 3] - target[:3, 3]) < 1e-3


def test_ik_unreachable_reports_failure_and_stays_in_limits(arm):
    target = np.eye(4)
    target[:3, 3] = [2.0, 0, 0]  # far out of reach
    res = arm.ik(target, np.zeros(6), position_only=True)
    assert not res.success and res.pos_error > 1.0
    assert np.all(res.q >= params.JOINT_LOWER) and np.all(res.q <= params.JOINT_UPPER)


def test_world_frame_uses_the_rig_mounts(pair, arm):
    q = np.array([0.1, 1.2, -0.9, 0.0, 0.7, 0.0])
    for side in ("left", "right"):
        np.testing.assert_allclose(pair.fk(side, q), rig.mount(side) @ arm.fk(q, "grasp"), atol=1e-12)


def test_no_collision_at_rest_or_ready(pair):
    assert pair.collisions(np.zeros(14)) == []
    assert pair.collisions(np.array(E.ready_q14())) == []


def test_arm_arm_collision_detected(pair):
    # both arms swing towards each other (j1 = +-90 deg) and reach out: the forearms meet
    q = np.zeros(14)
    q[:6] = [-1.57, 1.6, -1.0, 0, 0, 0]
    q[7:13] = [1.57, 1.6, -1.0, 0, 0, 0]
    hits = pair.collisions(q)
    assert any(a.startswith("left_") and b.startswith("right_") for a, b in hits), hits


def test_arm_table_collision_detected(pair):
    q = np.array(E.ready_q14())
    q[1], q[2] = 2.6, -0.6  # left arm dives into the table
    hits = pair.collisions(q)
    assert any("table" in (a, b) for a, b in hits), hits
    assert not any(a.startswith("right_") or b.startswith("right_") for a, b in hits)


def test_self_collision_detected(pair):
    q = np.array(E.ready_q14())
    q[7:13] = [-0.95, 0.17, -0.01, -0.27, 0.44, -0.9]  # right arm folded: its gripper meets its shoulder
    hits = pair.collisions(q)
    assert any(a.startswith("right_") and b.startswith("right_") for a, b in hits), hits


def test_bad_shape_raises(pair):
    with pytest.raises(ValueError):
        pair.collisions(np.zeros(12))
