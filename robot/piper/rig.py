"""The two-arm rig: where the arms, the table and the front camera are (world frame).

World frame: origin on the table top between the two arm bases, x forward (away from the
robots, into the workspace), y to the robots' left, z up. Both arms face +x, side by side like
the paper's ALOHA-style PiPER rig; the left arm is at +y. Shared by ``sim.scene`` and
``robot.kinematics`` so simulation and collision checks agree.
"""
from __future__ import annotations

import numpy as np

ARM_SPACING = 0.50  # distance between the two arm bases [m]
TABLE_CENTER = np.array([0.30, 0.0, -0.02])  # the table is a box whose top face is z = 0
TABLE_HALF = np.array([0.45, 0.55, 0.02])
FRONT_CAMERA_POS = np.array([0.68, 0.0, 0.55])
FRONT_CAMERA_TARGET = np.array([0.28, 0.0, 0.0])
FRONT_CAMERA_FOVY = 48.0


def mount(arm: str) -> np.ndarray:
    """(4, 4) world pose of ``arm``'s base ("left" at +y, "right" at -y), facing +x."""
    if arm not in ("left", "right"):
        raise ValueError(f"arm must be 'left' or 'right', got {arm!r}")
    t = np.eye(4)
    t[1, 3] = ARM_SPACING / 2 if arm == "left" else -ARM_SPACING / 2
    return t


def mounts() -> dict[str, np.ndarray]:
    return {"left": mount("left"), "right": mount("right")}
