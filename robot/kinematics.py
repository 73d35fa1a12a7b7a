"""PiPER kinematics with Pinocchio, on the URDF generated from ``robot/piper/params.py``.

``ArmKinematics``: one arm in its own base frame: forward kinematics of the flange, the fingertip
centre (``tip``) and the grasp point (``grasp``, mid finger pads), frame Jacobians, and
damped-least-squares IK that respects the joint limits.
``TwoArmKinematics``: both arms at their rig mounts (``robot/piper/rig.py``), world-frame FK / IK,
and collision checking (self, arm-arm, arm-table) through Pinocchio's coal bindings.

Joint vectors: ``q6`` = six arm joints [rad]; two-arm vectors are the shared 14-dim layout.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robot.piper import links as L
from robot.piper import params as P
from robot.piper import rig, urdf
from streampi.types import ARMS, STATE_DIM, arm_slice

FRAMES = ("flange", "tip", "grasp")
_URDF_FRAME = {"flange": "link6", "tip": "tip", "grasp": "grasp"}


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (6,) joints, inside the limits
    success: bool
    pos_error: float  # [m]
    rot_error: float  # [rad]
    iterations: int


def _se3(t: np.ndarray) -> pin.SE3:
    return pin.SE3(np.asarray(t[:3, :3], float), np.asarray(t[:3, 3], float))


class ArmKinematics:
    """One PiPER arm, base frame = the arm's mounting point (the SDK's base frame)."""

    def __init__(self) -> None:
        self.model = pin.buildModelFromXML(urdf.urdf())
        self.data = self.model.createData()
        self.lower = P.JOINT_LOWER.copy()
        self.upper = P.JOINT_UPPER.copy()
        self._fid = {f: self.model.getFrameId(_URDF_FRAME[f]) for f in FRAMES}

    def _full_q(self, q6: np.ndarray, gripper: float = 0.0) -> np.ndarray:
        q = np.zeros(self.model.nq)
        q[:6] = q6
        q[6:8] = gripper / 2
        return q

    def fk(self, q6: np.ndarray, frame: str = "flange") -> np.ndarray:
        """(4, 4) pose of ``frame`` in the arm's base frame."""
        pin.framesForwardKinematics(self.model, self.data, self._full_q(np.asarray(q6, float)))
        return self.data.oMf[self._fid[frame]].homogeneous.copy()

    def jacobian(self, q6: np.ndarray, frame: str = "flange", local: bool = False) -> np.ndarray:
        """(6, 6) frame Jacobian [linear; angular] w.r.t. the six joints.

        ``local=False``: LOCAL_WORLD_ALIGNED (velocity of the frame origin in base axes);
        ``local=True``: expressed in the frame itself.
        """
        q = self._full_q(np.asarray(q6, float))
        ref = pin.LOCAL if local else pin.LOCAL_WORLD_ALIGNED
        j = pin.computeFrameJacobian(self.model, self.data, q, self._fid[frame], ref)
        return j[:, :6].copy()

    def ik(self, target: np.ndarray, q0: np.ndarray, frame: str = "grasp", *, position_only: bool = False,
           axis: np.ndarray | None = None, axis_of: str = "z", max_iter: int = 200, damping: float = 1e-3, tol_pos: float = 1e-4,
           tol_rot: float = 1e-3) -> IKResult:
        """Damped least squares towards ``target`` (4, 4, base frame) from ``q0``, clamped to limits.

        Modes: full pose (default); ``position_only``; or ``axis`` = (3,) direction in the base
        frame that the frame's ``axis_of`` ("x", "y" or "z") axis must point along, rotation about
        it free (z: top grasps of round objects at any yaw; y: fingers closing along a given line
        at any lean). ``rot_error`` is the angle between the wanted and the reached orientation
        (or axis).
        """
        want = _se3(target)
        q = self._full_q(np.clip(np.asarray(q0, float), self.lower, self.upper))
        fid = self._fid[frame]
        free_axis = None if axis is None else np.asarray(axis, float) / np.linalg.norm(axis)
        col = "xyz".index(axis_of)
        it = 0
        for it in range(1, max_iter + 1):
            pin.framesForwardKinematics(self.model, self.data, q)
            cur = self.data.oMf[fid]
            if position_only or free_axis is not None:
                jac = pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:, :6]
                err = want.translation - cur.translation  # (3,) in base axes
                pe, re = float(np.linalg.norm(err)), 0.0
                if free_axis is not None:
                    z = cur.rotation[:, col]
                    perp = np.eye(3) - np.outer(z, z)  # spin about the axis is free
                    err = np.concatenate([err, np.cross(z, free_axis)])
                    jac = np.vstack([jac[:3], perp @ jac[3:]])
                    re = float(np.arccos(np.clip(z @ free_axis, -1, 1)))
                else:
                    jac = jac[:3]
                step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(len(err)), err)
            else:
                diff = cur.actInv(want)  # current -> desired, in the current frame
                err = pin.log6(diff).vector  # (6,)
                pe, re = float(np.linalg.norm(diff.translation)), float(np.linalg.norm(err[3:]))
                jac = pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL)[:, :6]
                jac = pin.Jlog6(diff.inverse()) @ jac
                step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            if pe < tol_pos and re < tol_rot:
                break
            q[:6] = np.clip(q[:6] + np.clip(step, -0.5, 0.5), self.lower, self.upper)
        pin.framesForwardKinematics(self.model, self.data, q)
        cur = self.data.oMf[fid]
        pe = float(np.linalg.norm(cur.translation - want.translation))
        if position_only:
            re = 0.0
        elif free_axis is not None:
            re = float(np.arccos(np.clip(cur.rotation[:, col] @ free_axis, -1, 1)))
        else:
            re = float(np.linalg.norm(pin.log3(cur.actInv(want).rotation)))
        return IKResult(q[:6].copy(), pe < 10 * tol_pos and re < 10 * tol_rot, pe, re, it)


class TwoArmKinematics:
    """Both arms at their rig mounts: world-frame FK/IK and collision checks."""

    def __init__(self, mounts: dict[str, np.ndarray] | None = None, with_table: bool = True) -> None:
        self.mounts = mounts or rig.mounts()
        self.arm = ArmKinematics()
        table = (rig.TABLE_CENTER, rig.TABLE_HALF) if with_table else None
        xml = urdf.two_arm_urdf(self.mounts, table)
        self.model = pin.buildModelFromXML(xml)
        self.data = self.model.createData()
        self.geom_model = pin.buildGeomFromUrdfString(self.model, xml, pin.GeometryType.COLLISION)
        self._q_index = []  # two-arm pinocchio q index per (arm, joint) in our 16-dof actuated order
        for a in ARMS:
            for j in (*L.JOINT_NAMES, *L.FINGER_JOINTS):
                self._q_index.append(self.model.joints[self.model.getJointId(f"{a}_{j}")].idx_q)
        self._add_collision_pairs()
        self.geom_data = pin.GeometryData(self.geom_model)
        # GJK must start from its default guess: seeded with the previous query's (coal's cached guess,
        # on by default) it missed 1 cm box-box penetrations of the fingers depending on what was
        # checked before (tests/test_executor_collisions.py)
        with warnings.catch_warnings():  # the switch is deprecated in coal 3 but still the one that acts
            warnings.simplefilter("ignore", DeprecationWarning)
            for req in self.geom_data.collisionRequests:
                req.enable_cached_gjk_guess = False

    # --- world-frame kinematics ----------------------------------------------------------------
    def fk(self, arm: str, q6: np.ndarray, frame: str = "grasp") -> np.ndarray:
        """(4, 4) world pose of ``arm``'s ``frame``."""
        return self.mounts[arm] @ self.arm.fk(q6, frame)

    def ik(self, arm: str, target_world: np.ndarray, q0: np.ndarray, frame: str = "grasp", **kw) -> IKResult:
        """IK for a world-frame target of ``arm``'s ``frame`` (see ``ArmKinematics.ik``)."""
        return self.arm.ik(np.linalg.inv(self.mounts[arm]) @ target_world, q0, frame, **kw)

    # --- collisions ------------------------------------------------------------------------------
    def _link_of(self, geom: pin.GeometryObject) -> str:
        return self.model.frames[geom.parentFrame].name

    def _add_collision_pairs(self) -> None:
        chain = {n: i for i, n in enumerate(L.LINK_NAMES)} | {"finger1": 7, "finger2": 7}

        def skip(a: str, b: str) -> bool:
            if a == "table" or b == "table":
                other = b if a == "table" else a
                return other.endswith(("base_link", "link1"))  # the base stands on the table
            arm_a, arm_b = a.split("_", 1)[0], b.split("_", 1)[0]
            if arm_a != arm_b:
                return False
            la, lb = chain[a.split("_", 1)[1]], chain[b.split("_", 1)[1]]
            return abs(la - lb) <= 2  # neighbours (and their neighbours) overlap by construction

        names = [self._link_of(g) for g in self.geom_model.geometryObjects]
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                if names[i] != names[j] and not skip(names[i], names[j]):
                    self.geom_model.addCollisionPair(pin.CollisionPair(i, j))

    def _pin_q(self, q14: np.ndarray) -> np.ndarray:
        q14 = np.asarray(q14, float)
        if q14.shape != (STATE_DIM,):
            raise ValueError(f"q14 must have shape ({STATE_DIM},), got {q14.shape}")
        q = pin.neutral(self.model)
        vals = []
        for a in ARMS:
            v = q14[arm_slice(a)]
            vals += [*v[:6], v[6] / 2, v[6] / 2]
        q[self._q_index] = vals
        return q

    def collisions(self, q14: np.ndarray) -> list[tuple[str, str]]:
        """Pairs of colliding links (self, arm-arm, arm-table) at ``q14``."""
        q = self._pin_q(q14)
        pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, False)
        out = set()
        for k, res in enumerate(self.geom_data.collisionResults):
            if res.isCollision():
                p = self.geom_model.collisionPairs[k]
                a = self._link_of(self.geom_model.geometryObjects[p.first])
                b = self._link_of(self.geom_model.geometryObjects[p.second])
                out.add(tuple(sorted((a, b))))
        return sorted(out)

    def in_collision(self, q14: np.ndarray) -> bool:
        """Whether any pair of ``collisions()`` collides; stops at the first and names none
        (~0.05 ms vs ~0.3 ms: the executor checks plan knots with it)."""
        return bool(pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, self._pin_q(q14), True))
