"""PiPER parameters from public sources; everything else (URDF, MJCF, limits) derives from here.

Kinematics: piper-sdk 0.6.x ``piper_sdk/kinematics/piper_fk.py``, modified (Craig) DH for firmware
with ``dh_is_offset=1`` (S-V1.6-3 and later). Joint limits: piper-sdk ``piper_param_manager.py``
(the firmware enforces these). Masses and actuator gains: the MuJoCo Menagerie ``agilex_piper``
model (numbers only).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Modified DH, one row per joint: a_{i-1} [m], alpha_{i-1} [rad], d_i [m], theta offset [rad].
DH_A = (0.0, 0.0, 0.28503, -0.02198, 0.0, 0.0)
DH_ALPHA = (0.0, -math.pi / 2, 0.0, math.pi / 2, -math.pi / 2, math.pi / 2)
DH_D = (0.123, 0.0, 0.0, 0.25075, 0.0, 0.091)
DH_THETA_OFFSET = (0.0, math.radians(-172.22), math.radians(-102.78), 0.0, 0.0, 0.0)

# Joint position limits [rad] (lower, upper), j1..j6.
JOINT_LOWER = np.array([-2.6179, 0.0, -2.967, -1.745, -1.22, -2.0944])
JOINT_UPPER = np.array([2.6179, 3.14, 0.0, 1.745, 1.22, 2.0944])
GRIPPER_RANGE = (0.0, 0.07)  # total opening [m]; two fingers, 0..0.035 m each
FINGER_REACH = 0.135  # fingertips beyond the flange [m]

# Motion limits used by the executor. The vendor does not publish jerk limits; these are
# conservative values chosen so a 200 Hz ruckig stream stays well inside the motor capabilities.
JOINT_MAX_VELOCITY = np.array([3.0, 3.0, 3.0, 3.0, 3.0, 3.0])  # rad/s
JOINT_MAX_ACCELERATION = np.array([15.0, 15.0, 15.0, 20.0, 20.0, 20.0])  # rad/s^2
JOINT_MAX_JERK = np.array([200.0, 200.0, 200.0, 300.0, 300.0, 300.0])  # rad/s^3
GRIPPER_MAX_VELOCITY = 0.2  # m/s
GRIPPER_MAX_ACCELERATION = 2.0  # m/s^2
GRIPPER_MAX_JERK = 40.0  # m/s^3

HOME_QPOS = np.array([0.0, 1.57, -1.3485, 0.0, 0.0, 0.0])

# Link masses [kg] (Menagerie): base, link1..link6 (link6 includes the gripper), each finger.
LINK_MASSES = (0.1625, 0.0979, 0.2909, 0.2908, 0.1271, 0.1447, 1.2)
FINGER_MASS = 0.0265


@dataclass(frozen=True)
class ActuatorGains:
    kp: float
    kv: float
    force_range: float


# Position actuators (Menagerie): j1-j3, j4, j5-j6, gripper.
JOINT_GAINS = (
    ActuatorGains(80.0, 5.0, 100.0),
    ActuatorGains(80.0, 5.0, 100.0),
    ActuatorGains(80.0, 5.0, 100.0),
    ActuatorGains(40.0, 5.0, 100.0),
    ActuatorGains(10.0, 1.5, 100.0),
    ActuatorGains(10.0, 1.5, 100.0),
)
GRIPPER_GAINS = ActuatorGains(40.0, 5.0, 10.0)
JOINT_FRICTION_LOSS = 0.3
JOINT_ARMATURE = 0.005


def arm_lower() -> np.ndarray:
    """(7,) lower limits of one arm's command vector: 6 joints then the gripper."""
    return np.append(JOINT_LOWER, GRIPPER_RANGE[0])


def arm_upper() -> np.ndarray:
    """(7,) upper limits of one arm's command vector."""
    return np.append(JOINT_UPPER, GRIPPER_RANGE[1])


def state_lower() -> np.ndarray:
    """(14,) lower limits of the two-arm vector, left arm first."""
    return np.tile(arm_lower(), 2)


def state_upper() -> np.ndarray:
    """(14,) upper limits of the two-arm vector."""
    return np.tile(arm_upper(), 2)
