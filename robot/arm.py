"""The arm interface the executor's loop drives, identical for the real PiPER and the simulator.

One ``Arm`` is one physical arm: a (7,) command / feedback vector = 6 joints [rad] then the
gripper opening [m]. ``ArmPair`` joins a left and a right arm into the shared 14-dim layout.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from streampi.types import ARM_DIM, STATE_DIM


@dataclass
class ArmFeedback:
    position: np.ndarray  # (7,) float64: joints [rad], gripper opening [m]
    timestamp: float  # when the newest joint/gripper feedback was received [s, time.monotonic()]
    enabled: bool  # all motors enabled (as far as the arm reports it)
    estopped: bool = False
    error: str = ""  # firmware / simulator status text; "" when nominal
    extra: dict = field(default_factory=dict)  # driver-specific (feedback rates, gripper effort, ...)


@runtime_checkable
class Arm(Protocol):
    name: str

    def enable(self, timeout: float = 2.0) -> bool:
        """Power the motors and enter joint-position control; True once the arm reports enabled."""

    def disable(self) -> None:
        """Stop holding position (motors unpowered)."""

    def command(self, q7: np.ndarray) -> None:
        """Joint-position target (7,); non-finite values raise ValueError, out-of-range are clamped."""

    def read(self) -> ArmFeedback:
        """The latest feedback (never blocks on the hardware)."""

    def estop(self) -> None:
        """Hardware emergency stop; commands are ignored until ``resume()``."""

    def resume(self) -> None:
        """Release the emergency stop (call ``enable()`` again afterwards)."""


def check_command(q7: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(7,) float64 command clamped into [lower, upper]; ValueError on a wrong shape or NaN/inf."""
    q = np.asarray(q7, dtype=np.float64)
    if q.shape != (ARM_DIM,):
        raise ValueError(f"arm command must have shape ({ARM_DIM},), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"arm command has non-finite values: {q}")
    return np.clip(q, lower, upper)


class ArmPair:
    """Two ``Arm``s as one 14-dim device (left first), for the executor loop."""

    def __init__(self, left: Arm, right: Arm) -> None:
        self.arms = (left, right)

    def enable(self, timeout: float = 2.0) -> bool:
        return all([a.enable(timeout) for a in self.arms])

    def disable(self) -> None:
        for a in self.arms:
            a.disable()

    def command(self, q14: np.ndarray) -> None:
        q14 = np.asarray(q14, dtype=np.float64)
        if q14.shape != (STATE_DIM,):
            raise ValueError(f"command must have shape ({STATE_DIM},), got {q14.shape}")
        self.arms[0].command(q14[:ARM_DIM])
        self.arms[1].command(q14[ARM_DIM:])

    def read(self) -> tuple[np.ndarray, list[ArmFeedback]]:
        """(14,) measured state and the two arms' feedback."""
        fb = [a.read() for a in self.arms]
        return np.concatenate([f.position for f in fb]), fb

    def estop(self) -> None:
        for a in self.arms:
            a.estop()

    def resume(self) -> None:
        for a in self.arms:
            a.resume()
