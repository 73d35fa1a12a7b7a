"""The generated PiPER URDF / MJCF agree with piper-sdk's own forward kinematics."""
import math

import mujoco
import numpy as np
import pinocchio as pin
from piper_sdk.kinematics.piper_fk import C_PiperForwardKinematics

from robot.kinematics import ArmKinematics
from robot.piper import mjcf, params, urdf


def _rpy_deg_to_matrix(r, p, y):
    return pin.rpy.rpyToMatrix(math.radians(r), math.radians(p), math.radians(y))


def test_urdf_file_is_up_to_date():
    assert urdf.URDF_PATH.read_text() == urdf.urdf(), "run: python -m robot.piper.urdf"


def test_urdf_parses_with_limits_from_params():
    model = pin.buildModelFromXML(urdf.urdf())
    assert model.nq == 8  # 6 joints + 2 fingers
    np.testing.assert_allclose(model.lowerPositionLimit[:6], params.JOINT_LOWER)
    np.testing.assert_allclose(model.upperPositionLimit[:6], params.JOINT_UPPER)
    np.testing.assert_allclose(model.upperPositionLimit[6:], params.GRIPPER_RANGE[1] / 2)


def test_flange_matches_piper_sdk_fk_1000_configs():
    sdk = C_PiperForwardKinematics(dh_is_offset=0x01)  # the firmware our DH table is for
    kin = ArmKinematics()
    rng = np.random.default_rng(0)
    worst_mm, worst_deg = 0.0, 0.0
    for q in rng.uniform(params.JOINT_LOWER, params.JOINT_UPPER, size=(1000, 6)):
        x, y, z, r, p, yw = sdk.CalFK(list(q))[-1]  # flange: mm and degrees (ZYX roll-pitch-yaw)
        t = kin.fk(q, "flange")
        worst_mm = max(worst_mm, float(np.linalg.norm(t[:3, 3] * 1000 - [x, y, z])))
        r_sdk = _rpy_deg_to_matrix(r, p, yw)
        worst_deg = max(worst_deg, math.degrees(np.linalg.norm(pin.log3(r_sdk.T @ t[:3, :3]))))
    assert worst_mm < 1.0, worst_mm
    assert worst_deg < 0.5, worst_deg


def test_mujoco_sites_match_pinocchio():
    model = mujoco.MjModel.from_xml_string(mjcf.arm_mjcf())
    data = mujoco.MjData(model)
    kin = ArmKinematics()
    rng = np.random.default_rng(1)
    for q in rng.uniform(params.JOINT_LOWER, params.JOINT_UPPER, size=(200, 6)):
        data.qpos[:6] = q
        mujoco.mj_kinematics(model, data)
        for site in ("flange", "tip", "grasp"):
            t = kin.fk(q, site)
            assert np.linalg.norm(data.site(site).xpos - t[:3, 3]) < 1e-3
            np.testing.assert_allclose(data.site(site).xmat.reshape(3, 3), t[:3, :3], atol=1e-6)


def test_mjcf_uses_params_gains_and_gravity_compensation():
    model = mujoco.MjModel.from_xml_string(mjcf.arm_mjcf())
    for i, g in enumerate(params.JOINT_GAINS):
        assert model.actuator_gainprm[i, 0] == g.kp
    assert model.actuator_gainprm[6, 0] == params.GRIPPER_GAINS.kp
    moving = [model.body(f"link{i}").id for i in range(1, 7)]
    assert np.all(model.body_gravcomp[moving] == 1.0)
    # link6 is listed with its gripper, so base + links + fingers = the listed total
    assert abs(model.body_mass[1:].sum() - sum(params.LINK_MASSES)) < 1e-9
    np.testing.assert_allclose(model.jnt_range[:6, 0], params.JOINT_LOWER)


def test_mujoco_arm_holds_a_pose_under_gravity():
    model = mujoco.MjModel.from_xml_string(mjcf.arm_mjcf())
    data = mujoco.MjData(model)
    q = np.array([0.3, 1.2, -1.0, 0.2, 0.5, 0.1])
    data.qpos[:6] = q
    data.ctrl[:6] = q
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert np.max(np.abs(data.qpos[:6] - q)) < 0.01
