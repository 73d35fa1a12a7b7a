"""The PiPER kinematic tree and primitive geometry, derived from ``params.py``.

Both generators (``urdf.py`` for Pinocchio / the dashboard, ``mjcf.py`` for MuJoCo) render this one
description, so the two models cannot drift apart. Frames follow the SDK's modified-DH convention:
link ``i`` carries frame ``i``; joint ``i`` rotates about that frame's z axis; frame 6 is the flange.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot.piper import params as P


@dataclass(frozen=True)
class Geom:
    """A primitive in its link's frame: a capsule between two points, a sphere, or a box."""

    kind: str  # "capsule" | "sphere" | "box" | "cylinder"
    size: tuple[float, ...]  # capsule/cylinder/sphere: (radius,); box: half extents (x, y, z)
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # sphere / box / cylinder centre
    p0: tuple[float, float, float] | None = None  # capsule / cylinder segment ends
    p1: tuple[float, float, float] | None = None
    rgba: tuple[float, float, float, float] = (0.75, 0.75, 0.78, 1.0)


@dataclass(frozen=True)
class Link:
    name: str
    mass: float
    geoms: tuple[Geom, ...]


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) parent -> child frame at q = 0
    kind: str  # "revolute" (about z) | "prismatic" (along axis)
    axis: tuple[float, float, float]
    lower: float
    upper: float


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def dh_origin(i: int) -> np.ndarray:
    """Modified DH: frame i-1 -> frame i at q_i = 0 (the SDK's ``__LinkTransformtion``)."""
    return rot_x(P.DH_ALPHA[i]) @ trans(P.DH_A[i], 0, 0) @ rot_z(P.DH_THETA_OFFSET[i]) @ trans(0, 0, P.DH_D[i])


# Gripper geometry in the flange frame (z along the fingers, fingers slide along +-y).
PALM_LENGTH = 0.07  # flange -> finger roots [m]; long fingers leave room above a grasped object
PALM_HALF = (0.032, 0.048, PALM_LENGTH / 2)
FINGER_HALF = (0.012, 0.006, (P.FINGER_REACH - PALM_LENGTH) / 2)  # x width, y thickness, z length
GRASP_DEPTH = 0.022  # grasp point: this far back from the fingertips, mid-pad [m]

ARM_GREY = (0.72, 0.73, 0.76, 1.0)
JOINT_DARK = (0.25, 0.26, 0.28, 1.0)
FINGER_DARK = (0.15, 0.15, 0.17, 1.0)


def _next_origin(i: int) -> tuple[float, float, float]:
    """Origin of frame i+1 expressed in frame i (where link i's body ends)."""
    return tuple(float(v) for v in dh_origin(i)[:3, 3])  # dh_origin(i): joint i+1, frame i -> i+1


def links() -> list[Link]:
    """Base, link1..link6 (link6 = wrist flange + palm) and two fingers."""
    m = P.LINK_MASSES
    base = Link("base_link", m[0], (
        Geom("cylinder", (0.05,), p0=(0, 0, 0), p1=(0, 0, 0.06), rgba=JOINT_DARK),
        Geom("capsule", (0.04,), p0=(0, 0, 0.06), p1=(0, 0, P.DH_D[0] - 0.04), rgba=ARM_GREY),
    ))
    link1 = Link("link1", m[1], (Geom("sphere", (0.045,), rgba=JOINT_DARK),))
    link2 = Link("link2", m[2], (Geom("capsule", (0.035,), p0=(0, 0, 0), p1=_next_origin(2), rgba=ARM_GREY),))
    link3 = Link("link3", m[3], (Geom("capsule", (0.03,), p0=(0, 0, 0), p1=_next_origin(3), rgba=ARM_GREY),))
    link4 = Link("link4", m[4], (Geom("sphere", (0.035,), rgba=JOINT_DARK),))
    link5 = Link("link5", m[5], (Geom("capsule", (0.03,), p0=(0, 0, 0), p1=_next_origin(5), rgba=ARM_GREY),))
    link6 = Link("link6", m[6] - 2 * P.FINGER_MASS, (
        Geom("box", PALM_HALF, pos=(0, 0, PALM_LENGTH / 2), rgba=JOINT_DARK),
    ))
    fz = PALM_LENGTH + FINGER_HALF[2]
    # Finger body origin sits on the gripper axis; its pad's inner face is at y = +-q.
    finger1 = Link("finger1", P.FINGER_MASS, (Geom("box", FINGER_HALF, pos=(0, FINGER_HALF[1], fz), rgba=FINGER_DARK),))
    finger2 = Link("finger2", P.FINGER_MASS, (Geom("box", FINGER_HALF, pos=(0, -FINGER_HALF[1], fz), rgba=FINGER_DARK),))
    return [base, link1, link2, link3, link4, link5, link6, finger1, finger2]


LINK_NAMES = tuple(l.name for l in links()[:7])
JOINT_NAMES = tuple(f"joint{i + 1}" for i in range(6))
FINGER_JOINTS = ("finger1_joint", "finger2_joint")


def joints() -> list[Joint]:
    out = [
        Joint(JOINT_NAMES[i], LINK_NAMES[i], LINK_NAMES[i + 1], dh_origin(i), "revolute", (0.0, 0.0, 1.0),
              float(P.JOINT_LOWER[i]), float(P.JOINT_UPPER[i]))
        for i in range(6)
    ]
    half = P.GRIPPER_RANGE[1] / 2
    out.append(Joint(FINGER_JOINTS[0], "link6", "finger1", np.eye(4), "prismatic", (0.0, 1.0, 0.0), 0.0, half))
    out.append(Joint(FINGER_JOINTS[1], "link6", "finger2", np.eye(4), "prismatic", (0.0, -1.0, 0.0), 0.0, half))
    return out


def tip_offset() -> np.ndarray:
    """(4, 4) flange -> fingertip centre."""
    return trans(0, 0, P.FINGER_REACH)


def grasp_offset() -> np.ndarray:
    """(4, 4) flange -> grasp point (middle of the finger pads, where an object is held)."""
    return trans(0, 0, P.FINGER_REACH - GRASP_DEPTH)


def rpy_from_matrix(r: np.ndarray) -> tuple[float, float, float]:
    """URDF convention R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything in roll
        return math.atan2(-r[1, 2], r[1, 1]), pitch, 0.0
    return math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])


def quat_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix (MuJoCo order)."""
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return w, x, y, z
