"""Executor configuration and the per-arm limit vectors it derives from the PiPER parameter table."""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Literal

import numpy as np

from robot.piper import params

MergeRule = Literal["latest", "linear", "ensemble"]


@dataclass(frozen=True)
class ExecutorConfig:
    control_hz: float = 200.0  # tick rate the caller drives tick() at
    # --- merging a new chunk with the plan in use
    merge: MergeRule = "linear"
    crossfade_steps: int = 5  # "linear": blend old -> new over k chunk steps
    ensemble_m: float = 0.01  # "ensemble": ACT weight exp(-m * i), i = 0 for the oldest chunk
    ensemble_chunks: int = 8  # "ensemble": at most this many recent chunks are averaged
    # --- timing
    lookahead: float = 0.0  # [s] track the plan this far ahead of `now` (servo lag compensation)
    blend: float = 0.04  # [s] each tick plans to reach the plan state this far ahead (see otg.py)
    max_step: float = 2.0 / 200.0  # [s] the trajectory never advances more than this per tick
    watchdog_timeout: float = 0.5  # [s] no accepted chunk for this long -> brake to a hold
    max_future: float = 0.5  # [s] chunks stamped further ahead of `now` are refused (clock mismatch)
    min_dt: float = 1e-3  # [s] accepted range of chunk.dt
    max_dt: float = 1.0
    max_horizon: int = 1000
    # --- limits
    position_margin: float = 0.01  # [rad] joint targets are kept this far inside the limits
    range_tolerance: float = 0.05  # [rad] joint values further outside the limits refuse the chunk
    # [m] the same for the gripper opening. Wider than for joints: a finger target past fully open or
    # closed is harmless once clamped, and flow-matching policies overshoot the range ends their
    # demonstrations sit on (a trained shell-game model: by up to 1.5 cm, whole chunks refused)
    gripper_tolerance: float = 0.03
    limit_scale: float = 1.0  # scales the velocity / acceleration / jerk limits (<= 1 is safer)
    max_tracking_error: float | None = None  # [rad or m] measured vs commanded; exceeded -> e-stop
    # --- collisions and Cartesian chunks (robot.kinematics)
    check_collisions: bool = True
    collision_stride: int = 1  # check every n-th knot (and the last) of a plan: ~0.05 ms per knot
    # [s] the check runs this far ahead of what the next tick samples, about the fastest stop from full
    # speed (0.28 s), so a plan cut at a colliding knot found there can stop at the knot before it.
    # submit checks that far (and through the cross-fade), refusing the chunk; the ticks the rest.
    collision_lead: float = 0.3
    collision_eager: bool = False  # check every knot of a chunk in submit (slower first command)
    cartesian: bool = False  # chunks hold per arm [x, y, z, rx, ry, rz, gripper] (rotation vector)
    # [m] a knot whose only collisions are a gripper (palm or fingers) with the table has that arm's grasp
    # point raised, orientation kept, by the least multiple of table_lift_step up to this that clears it,
    # instead of the chunk being refused (0 = off: refuse). Grasping something that lies on the table puts
    # the fingertips millimetres above it, well inside a learned policy's error (rolling bottle: 8 mm).
    table_lift: float = 0.0
    table_lift_step: float = 0.005

    def __post_init__(self) -> None:
        if self.merge not in ("latest", "linear", "ensemble"):
            raise ValueError(f"merge must be latest, linear or ensemble, got {self.merge!r}")
        if min(self.control_hz, self.max_step, self.watchdog_timeout, self.blend) <= 0:
            raise ValueError("control_hz, max_step, watchdog_timeout and blend must be positive")
        if self.crossfade_steps < 1 or self.ensemble_chunks < 1 or self.collision_stride < 1:
            raise ValueError("crossfade_steps, ensemble_chunks and collision_stride must be >= 1")
        if self.collision_lead < 0:
            raise ValueError("collision_lead must be >= 0")
        if self.table_lift < 0 or self.table_lift_step <= 0:
            raise ValueError("table_lift must be >= 0 and table_lift_step > 0")
        if not 0.0 < self.limit_scale <= 1.0:
            raise ValueError("limit_scale must be in (0, 1]")

    @property
    def period(self) -> float:
        return 1.0 / self.control_hz


@dataclass(frozen=True)
class ArmLimits:
    """(7,) per-DoF limits of one arm: 6 joints [rad, rad/s, ...] then the gripper [m, m/s, ...]."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    @classmethod
    def piper(cls, scale: float = 1.0) -> "ArmLimits":
        return cls(
            lower=params.arm_lower(),
            upper=params.arm_upper(),
            velocity=scale * np.append(params.JOINT_MAX_VELOCITY, params.GRIPPER_MAX_VELOCITY),
            acceleration=scale * np.append(params.JOINT_MAX_ACCELERATION, params.GRIPPER_MAX_ACCELERATION),
            jerk=scale * np.append(params.JOINT_MAX_JERK, params.GRIPPER_MAX_JERK),
        )

    def select(self, idx: slice) -> "ArmLimits":
        """The limits of a subset of the DoFs (e.g. the joints or the gripper)."""
        return ArmLimits(self.lower[idx], self.upper[idx], self.velocity[idx], self.acceleration[idx], self.jerk[idx])

    def target_box(self, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Limits shrunk by ``margin`` on the joints (the gripper may use its full range)."""
        m = np.append(np.full(6, margin), 0.0)
        return self.lower + m, self.upper - m


def add_table_lift_arg(parser: argparse.ArgumentParser) -> None:
    """``--table-lift M`` (``ExecutorConfig.table_lift``), shared by every command that runs an executor."""
    parser.add_argument("--table-lift", type=float, default=0.0, metavar="M",
                        help="executor: raise a knot whose only collision is a gripper with the table by up to M metres "
                             "instead of refusing the chunk (0 = refuse)")
