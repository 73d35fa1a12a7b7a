"""Plain data types shared by the model runtime, the simulator, the executor and the nodes.

Conventions (the ALOHA layout the paper's rig uses):
- state and action vectors are 14-dim float32: per arm 6 absolute joint positions [rad] then the
  gripper opening [m, 0..0.07], left arm first;
- camera names are ``front``, ``left_wrist``, ``right_wrist``; images are HxWx3 uint8 RGB;
- timestamps are seconds on one monotonic clock shared by the producer and the consumer
  (``time.monotonic()`` in one process; simulated time in lockstep runs).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CAMERAS: tuple[str, ...] = ("front", "left_wrist", "right_wrist")
ARMS: tuple[str, ...] = ("left", "right")
JOINTS_PER_ARM = 6
ARM_DIM = JOINTS_PER_ARM + 1  # 6 joints + gripper
STATE_DIM = 2 * ARM_DIM  # 14
ACTION_DIM = STATE_DIM
CONTROL_HZ = 30.0  # observation / action-chunk rate (the paper records at 30 FPS)


def arm_slice(arm: str) -> slice:
    """Slice of a 14-dim vector that belongs to ``arm`` ("left" or "right")."""
    i = ARMS.index(arm)
    return slice(i * ARM_DIM, (i + 1) * ARM_DIM)


@dataclass
class Observation:
    """One time step as the policy sees it."""

    images: dict[str, np.ndarray]  # camera name -> (H, W, 3) uint8
    state: np.ndarray  # (14,) float32
    instruction: str
    timestamp: float  # time the images were captured [s]


@dataclass(frozen=True)
class CachedFrame:
    """A unit held in the policy's KV cache: which observation it came from."""

    seq: int  # running index of the policy step that encoded it
    timestamp: float  # capture time of its observation [s]


@dataclass
class ActionChunk:
    """H future 14-dim joint targets, the first one meant for ``timestamp``, spaced by ``dt``."""

    actions: np.ndarray  # (H, 14) float32, unnormalized (radians / metres)
    timestamp: float  # capture time of the observation it was computed from [s]
    dt: float = 1.0 / CONTROL_HZ
    cache_frames: list[CachedFrame] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)  # name -> seconds
    source: str = "policy"  # "policy" or "expert:<task>" (scripted demos are labelled)

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[0])

    def times(self) -> np.ndarray:
        """(H,) absolute time each action is meant for."""
        return self.timestamp + self.dt * np.arange(self.horizon)
