"""The executor's view of ``robot.kinematics``: collision refusal and Cartesian chunks via IK.

Cartesian chunk layout (14 per row, like joint chunks): per arm, left first,
``[x, y, z, rx, ry, rz, gripper]`` = the grasp point's world position [m] (rig frame, see
``robot/piper/rig.py``), its orientation as a rotation vector [rad], and the gripper opening [m].
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from robot.kinematics import TwoArmKinematics
from streampi.types import ARMS, STATE_DIM, arm_slice


GRIPPER_LINKS = ("link6", "finger1", "finger2")  # link6 carries the palm


class TwoArmChecker:
    def __init__(self, kinematics: TwoArmKinematics | None = None, frame: str = "grasp") -> None:
        self.kin = kinematics or TwoArmKinematics()
        self.frame = frame

    def collides(self, q14: np.ndarray) -> bool:
        """True if ``q14`` puts an arm into itself, the other arm or the table."""
        return self.kin.in_collision(q14)

    def ik(self, poses14: np.ndarray, seed14: np.ndarray) -> np.ndarray:
        """(14,) joints reaching both arms' poses from ``seed14``; raises ValueError if unreachable."""
        poses14 = np.asarray(poses14, dtype=np.float64)
        seed14 = np.asarray(seed14, dtype=np.float64)
        if poses14.shape != (STATE_DIM,) or seed14.shape != (STATE_DIM,):
            raise ValueError("poses and seed must be (14,)")
        q = np.empty(STATE_DIM)
        for arm in ARMS:
            s = arm_slice(arm)
            pose = poses14[s]
            target = np.eye(4)
            target[:3, :3] = pin.exp3(pose[3:6])
            target[:3, 3] = pose[:3]
            res = self.kin.ik(arm, target, seed14[s][:6], self.frame)
            if not res.success:
                raise ValueError(f"{arm} pose unreachable (position error {res.pos_error:.4f} m, rotation {res.rot_error:.4f} rad)")
            q[s] = np.append(res.q, pose[6])
        return q

    def pose14(self, q14: np.ndarray) -> np.ndarray:
        """Inverse of the layout above: the (14,) Cartesian row for joint vector ``q14``."""
        out = np.empty(STATE_DIM)
        for arm in ARMS:
            s = arm_slice(arm)
            t = self.kin.fk(arm, np.asarray(q14, dtype=np.float64)[s][:6], self.frame)
            out[s] = np.concatenate([t[:3, 3], pin.log3(t[:3, :3]), [q14[s][6]]])
        return out

    def lift_off_table(self, q14: np.ndarray, max_lift: float, step: float) -> np.ndarray | None:
        """``q14`` with the grasp point of every arm whose gripper touches the table raised, orientation
        kept, by the least multiple of ``step`` up to ``max_lift`` [m] that clears every collision; None
        if any other pair collides (arm-arm, a link above the wrist on the table) or no such lift clears."""
        q = np.asarray(q14, dtype=np.float64)
        arms = set()
        for a, b in self.kin.collisions(q):
            if "table" not in (a, b):
                return None
            arm, part = (b if a == "table" else a).split("_", 1)
            if part not in GRIPPER_LINKS:
                return None
            arms.add(arm)
        if not arms:
            return q.copy()
        for k in range(1, int(round(max_lift / step)) + 1):
            out = q.copy()
            for arm in sorted(arms):
                joints = slice(arm_slice(arm).start, arm_slice(arm).start + 6)
                target = self.kin.fk(arm, q[joints], self.frame)
                target[2, 3] += k * step  # world z is up
                res = self.kin.ik(arm, target, q[joints], self.frame)
                if not res.success:
                    return None
                out[joints] = res.q
            if not self.kin.in_collision(out):
                return out
        return None
