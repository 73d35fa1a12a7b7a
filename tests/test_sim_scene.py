"""TwoArmSim: commands, limits, bad input, determinism, cameras."""
import numpy as np
import pytest

from robot.piper import params
from sim.scene import SimConfig, TwoArmSim
from streampi.types import CAMERAS


@pytest.fixture(scope="module")
def sim():
    s = TwoArmSim(SimConfig(image_size=64))
    yield s
    s.close()


def _pose():
    q = np.zeros(14)
    q[:6] = q[7:13] = [0.2, 1.3, -1.0, 0.1, 0.6, 0.0]
    q[6], q[13] = 0.05, 0.03
    return q


def test_tracks_a_joint_command(sim):
    sim.reset()
    sim.set_command(_pose())
    sim.advance(1.5)
    assert abs(sim.time - 1.5) < 1e-9
    err = np.abs(sim.joint_state() - _pose())
    assert np.all(err[[0, 1, 2, 7, 8, 9]] < 0.01) and np.all(err[[6, 13]] < 0.002), err


def test_advance_keeps_30hz_and_200hz_time_exact(sim):
    sim.reset()
    for _ in range(30):
        sim.advance(1 / 30)  # 16 or 17 physics steps each, never drifting
    assert abs(sim.time - 1.0) < 1e-9
    for _ in range(200):  # the executor's command rate: 2 or 3 steps each
        sim.set_command(_pose())
        sim.advance(1 / 200)
    assert abs(sim.time - 2.0) < 1e-9 and sim.physics_steps == 1000


def test_bad_commands_raise_and_keep_previous(sim):
    sim.reset()
    good = sim.set_command(_pose())
    for bad in (np.zeros(13), np.zeros((2, 7)), np.full(14, np.nan), np.r_[np.zeros(13), np.inf]):
        with pytest.raises(ValueError):
            sim.set_command(bad)
    np.testing.assert_array_equal(sim.command(), good)
    with pytest.raises(ValueError):
        sim.advance(float("nan"))


def test_out_of_limit_commands_are_clamped(sim):
    sim.reset()
    q = _pose()
    q[1] = 10.0  # beyond j2's upper limit
    q[13] = 0.5  # gripper wider than 0.07 m
    held = sim.set_command(q)
    assert sim.last_clamped
    assert held[1] == params.JOINT_UPPER[1] and held[13] == params.GRIPPER_RANGE[1]
    sim.set_command(_pose())
    assert not sim.last_clamped


def test_deterministic(sim):
    out = []
    for _ in range(2):
        sim.reset()
        sim.set_command(_pose())
        sim.advance(0.5)
        out.append((sim.joint_state(), sim.render()["front"]))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_three_cameras_and_sizes(sim):
    imgs = sim.render()
    assert tuple(imgs) == CAMERAS
    for im in imgs.values():
        assert im.shape == (64, 64, 3) and im.dtype == np.uint8 and im.std() > 1
    assert sim.render(size=32)["left_wrist"].shape == (32, 32, 3)


def test_scene_sites_match_two_arm_kinematics(sim):
    import mujoco

    from robot.kinematics import TwoArmKinematics

    kin = TwoArmKinematics()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = np.concatenate([np.append(rng.uniform(params.JOINT_LOWER, params.JOINT_UPPER), 0.03) for _ in range(2)])
        sim.reset(q)
        mujoco.mj_kinematics(sim.model, sim.data)
        for arm in ("left", "right"):
            q6 = q[:6] if arm == "left" else q[7:13]
            for frame in ("flange", "tip", "grasp"):
                want = kin.fk(arm, q6, frame)
                got = sim.site_pose(f"{arm}_{frame}")
                assert np.linalg.norm(got[:3, 3] - want[:3, 3]) < 1e-3
                np.testing.assert_allclose(got[:3, :3], want[:3, :3], atol=1e-6)
