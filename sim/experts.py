"""Scripted-expert building blocks: Cartesian poses through IK, and joint-space keyframe plans.

An expert turns privileged world state into joint targets: ``act(privileged, horizon)`` returns
(H, 14) targets at 30 Hz, the k-th meant to be reached by ``time + (k + 1) / 30`` (each is held for
one control period by ``TaskEnv.step``). Experts keep a plan (``Keyframes``) that they build once
the information they may use is available, so a chunk requested early never carries later
knowledge.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from robot.kinematics import TwoArmKinematics
from robot.piper import params
from streampi.types import ARMS, CONTROL_HZ, STATE_DIM, arm_slice

DT = 1.0 / CONTROL_HZ
OPEN = params.GRIPPER_RANGE[1]
CLOSED = params.GRIPPER_RANGE[0]
# Top grasps lean 20 degrees (more if needed) about the fingers' closing axis: the PiPER wrist
# (j5 within +-1.22 rad) cannot point straight down above ~8 cm at 30 cm reach.
GRASP_TILT = math.radians(20)
READY_TILT = math.radians(50)  # ready pose: gripper pitched 50 degrees below horizontal
READY_GRASP_POINT = (0.13, 0.17)  # (x forward of the base, z) of the grasp point at the ready pose [m]
_IK_SEED = np.array([0.0, 1.2, -1.0, 0.0, 1.0, 0.0])


@functools.lru_cache(maxsize=1)
def kinematics() -> TwoArmKinematics:
    return TwoArmKinematics()


def pose(pos, z_axis, yaw: float | None = None) -> np.ndarray:
    """(4, 4) target for the grasp frame at ``pos``; with ``yaw`` the fingers' closing axis (y) is
    horizontal at angle ``yaw``; without it only the z axis is prescribed."""
    t = np.eye(4)
    t[:3, 3] = pos
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    y = np.array([math.cos(yaw or 0.0), math.sin(yaw or 0.0), 0.0])
    y -= (y @ z) * z
    y /= np.linalg.norm(y)
    t[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    return t


class PlanningError(RuntimeError):
    """The expert found no motion for the state it is in (e.g. a perturbed arm dropped the object and the
    correction it would need is out of reach): the episode is a failed demonstration, not a bug."""


def solve(arm: str, target: np.ndarray, seed: np.ndarray, free_yaw: bool = True) -> np.ndarray:
    """(6,) joints putting ``arm``'s grasp frame at ``target``; raises if IK does not converge."""
    kin = kinematics()
    if free_yaw:
        res = kin.ik(arm, target, seed, axis=target[:3, 2])
    else:
        res = kin.ik(arm, target, seed)
    if not res.success:
        raise PlanningError(f"IK failed for {arm} at {np.round(target[:3, 3], 3)}: "
                           f"{res.pos_error * 1000:.1f} mm, {math.degrees(res.rot_error):.1f} deg")
    return res.q


def across_grasp(arm: str, pos, closing_dir, seed: np.ndarray, tilt: float = GRASP_TILT) -> np.ndarray:
    """(6,) joints for a top grasp at ``pos`` whose fingers close along the horizontal
    ``closing_dir`` (e.g. across a lying bottle). The approach axis leans ``tilt`` about the
    closing axis, so both pads stay vertical to the object; of the equivalent candidates (lean
    either way, fingers flipped) the reachable one closest to ``seed`` wins."""
    c = np.array([closing_dir[0], closing_dir[1], 0.0])
    c /= np.linalg.norm(c)
    along = np.cross([0.0, 0.0, 1.0], c)  # horizontal, perpendicular to the closing axis
    kin = kinematics()
    for lean_angle in (tilt, tilt + math.radians(12), tilt + math.radians(24)):  # lean more if out of reach
        q = _across_candidates(kin, arm, pos, c, along, seed, lean_angle)
        if q is not None:
            return q
    # last resort: any lean, fingers still closing along c (rotation about the closing axis free)
    for flip in (1.0, -1.0):
        t = np.eye(4)
        t[:3, 3] = pos
        res = kin.ik(arm, t, seed, axis=flip * c, axis_of="y")
        if res.success and kinematics().fk(arm, res.q, "grasp")[2, 2] < -0.3:  # still pointing down-ish
            return res.q
    raise PlanningError(f"no reachable across-grasp for {arm} at {np.round(pos, 3)}")


def _across_candidates(kin, arm, pos, c, along, seed, tilt):
    best, best_cost = None, math.inf
    for lean in (1.0, -1.0):
        z = -math.cos(tilt) * np.array([0.0, 0.0, 1.0]) + lean * math.sin(tilt) * along
        for flip in (1.0, -1.0):
            y = flip * c
            t = np.eye(4)
            t[:3, :3] = np.column_stack([np.cross(y, z), y, z])
            t[:3, 3] = pos
            res = kin.ik(arm, t, seed)
            if res.success:
                cost = float(np.abs(res.q - seed).sum())
                if cost < best_cost:
                    best, best_cost = res.q, cost
    return best


def offset(arm: str, q6: np.ndarray, dpos, frame: str = "grasp") -> np.ndarray:
    """(6,) joints moving ``frame`` by ``dpos`` (world) from ``q6``, keeping the orientation when
    reachable and otherwise changing it as little as damped least squares does (position only)."""
    kin = kinematics()
    t = kin.fk(arm, q6, frame)
    t[:3, 3] += dpos
    res = kin.ik(arm, t, q6, frame)
    if not res.success:
        res = kin.ik(arm, t, q6, frame, position_only=True)
    if not res.success:
        raise PlanningError(f"cannot move {arm} by {np.round(dpos, 3)} from {np.round(t[:3, 3], 3)}")
    return res.q


def side_grasp_dir(arm: str, pos) -> np.ndarray:
    """(2,) closing direction for an upright object at ``pos``: across the line from ``arm``'s
    base, so the gripper leans away from the robot and both pads stay vertical."""
    base = kinematics().mounts[arm][:3, 3]
    d = np.asarray(pos[:2], float) - base[:2]
    d /= np.linalg.norm(d)
    return np.array([-d[1], d[0]])


def line(arm: str, q6: np.ndarray, dpos, n: int, frame: str = "grasp") -> list[np.ndarray]:
    """``n`` joint vectors along the straight line from ``q6``'s ``frame`` by ``dpos`` (the last
    one at the end); joint-space interpolation between far-apart IK solutions would bow."""
    out, q = [], np.asarray(q6, float)
    for k in range(1, n + 1):
        q = offset(arm, q, np.asarray(dpos, float) / n, frame)
        out.append(q)
    return out


@functools.lru_cache(maxsize=1)
def ready_q14() -> np.ndarray:
    """(14,) the tasks' start pose: both grippers open, above the near table, tilted forward."""
    kin = kinematics()
    q = np.zeros(STATE_DIM)
    z = [math.cos(READY_TILT), 0.0, -math.sin(READY_TILT)]
    for arm in ARMS:
        base = kin.mounts[arm][:3, 3]
        target = pose(base + [READY_GRASP_POINT[0], 0.0, READY_GRASP_POINT[1]], z_axis=z)
        q[arm_slice(arm)] = [*solve(arm, target, _IK_SEED), OPEN]
    q.setflags(write=False)
    return q


def _smooth(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling on [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)


@dataclass
class Keyframes:
    """A joint-space plan: (time [s], q14) pairs, smooth between, held after the last one."""

    times: list[float] = field(default_factory=list)
    qs: list[np.ndarray] = field(default_factory=list)

    def add(self, t: float, q14: np.ndarray) -> "Keyframes":
        if self.times and t < self.times[-1]:
            raise ValueError("keyframes must be added in time order")
        self.times.append(float(t))
        self.qs.append(np.asarray(q14, float).copy())
        return self

    def then(self, duration: float, q14: np.ndarray) -> "Keyframes":
        """Move to ``q14`` over ``duration`` seconds after the last keyframe."""
        return self.add(self.times[-1] + duration, q14)

    @property
    def end(self) -> float:
        return self.times[-1]

    def last(self) -> np.ndarray:
        return self.qs[-1].copy()

    def sample(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 14) targets."""
        ts = np.asarray(self.times)
        qs = np.stack(self.qs)
        out = np.empty((len(times), qs.shape[1]))
        for i, t in enumerate(times):
            k = int(np.searchsorted(ts, t, side="right"))
            if k == 0:
                out[i] = qs[0]
            elif k == len(ts):
                out[i] = qs[-1]
            else:
                s = _smooth(np.array((t - ts[k - 1]) / max(ts[k] - ts[k - 1], 1e-9)))
                out[i] = qs[k - 1] + s * (qs[k] - qs[k - 1])
        return out


def with_arm(q14: np.ndarray, arm: str, q6: np.ndarray | None = None, gripper: float | None = None) -> np.ndarray:
    """Copy of ``q14`` with ``arm``'s joints and/or gripper replaced."""
    q = np.array(q14, float)
    sl = arm_slice(arm)
    if q6 is not None:
        q[sl.start: sl.start + 6] = q6
    if gripper is not None:
        q[sl.stop - 1] = gripper
    return q


def arm_for(y: float) -> str:
    """The arm that serves a point at lateral position ``y`` (left arm for the left part of the table)."""
    return "left" if y > 0.03 else "right"


class Expert:
    """Base scripted expert: holds ``ready_q14()`` until a subclass builds a plan."""

    task = "base"

    def __init__(self) -> None:
        self.plan: Keyframes | None = None
        self._last_time = -math.inf

    def reset(self) -> None:
        self.plan = None
        self._last_time = -math.inf

    def update(self, priv: dict) -> None:
        """Build or extend ``self.plan`` from what ``priv`` allows the expert to know now."""

    def act(self, privileged: dict, horizon: int) -> np.ndarray:
        """(horizon, 14) float32 joint targets at 30 Hz from the privileged state."""
        t = float(privileged["time"])
        if t < self._last_time - 1e-9:  # time went backwards: a new episode
            self.reset()
        self._last_time = t
        self.update(privileged)
        times = t + DT * np.arange(1, horizon + 1)
        if self.plan is None:
            return np.tile(ready_q14().astype(np.float32), (horizon, 1))
        return self.plan.sample(times).astype(np.float32)


class CarryExpert(Expert):
    """One arm carries a held object over its target, corrects what is left of the offset twice (the
    arm's tracking error under joint friction is a few mm, more than the play these tasks allow),
    then puts the object down: the stage machine the cup and pen experts share.

    A subclass plans the carry (sets ``self.arm``, ``self.over`` — the carry pose above the target —
    and ``self.plan``), says how far the held object still is from its target and plans the descent.
    """

    def reset(self) -> None:
        super().reset()
        self.stage = 0  # 0 nothing planned, 1-2 correcting, 3 ready to put down, 4 putting down

    def update(self, priv: dict) -> None:
        if self.plan is None:
            self._plan_carry(priv)
            self.stage = 1
        elif self.stage in (1, 2) and priv["time"] >= self.plan.end:
            self._correct(priv)  # twice: the second pass removes what the first move left
        elif self.stage == 3 and priv["time"] >= self.plan.end:
            self._plan_put_down(priv)
            self.stage = 4

    def _plan_carry(self, priv: dict) -> None:
        raise NotImplementedError

    def _placement_error(self, priv: dict) -> np.ndarray:
        """(2,) [m] world x, y from where the held object's lower end is to where it should be."""
        raise NotImplementedError

    def _plan_put_down(self, priv: dict) -> None:
        raise NotImplementedError

    def _correct(self, priv: dict) -> None:
        dx, dy = self._placement_error(priv)
        self.over = offset(self.arm, self.over, [dx, dy, 0.0])
        self.plan.then(0.25, self._q(self.over, CLOSED)).then(0.35, self._q(self.over, CLOSED))
        self.stage += 1

    def _q(self, q6: np.ndarray, gripper: float) -> np.ndarray:
        """Both arms' targets: ``self.arm`` at ``q6`` with ``gripper``, the other at the ready pose."""
        return with_arm(ready_q14(), self.arm, q6, gripper)
