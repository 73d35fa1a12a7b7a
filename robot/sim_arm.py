"""``SimArm``: the ``robot.arm.Arm`` interface over one arm of ``sim.scene.TwoArmSim``.

The simulator keeps one 14-dim command; each SimArm writes its own half. Whoever owns the
simulation loop advances physics (``sim.advance``); a SimArm only commands and reads. Differences
from the real arm, kept small on purpose: a disabled SimArm ignores commands but the simulated
motors keep holding the last target (a real disabled PiPER goes limp), and the e-stop holds the
arm where it is (like the PiPER's quick stop) until ``resume()``.
"""
from __future__ import annotations

import threading
from typing import Callable

import numpy as np

from robot.arm import ArmFeedback, check_command
from robot.piper import params
from streampi.types import arm_slice


class SimArm:
    def __init__(self, sim, arm: str, lock: threading.Lock | None = None, clock: Callable[[], float] | None = None):
        """``clock``: feedback timestamps (default the simulated time, the stack's clock in sim)."""
        self.sim = sim
        self.name = arm
        self._slice = arm_slice(arm)
        self._lock = lock or threading.Lock()
        self._clock = clock or (lambda: float(sim.time))
        self._enabled = False
        self._estopped = False
        self.ignored_commands = 0
        self.lower, self.upper = params.arm_lower(), params.arm_upper()

    @classmethod
    def pair(cls, sim, clock: Callable[[], float] | None = None) -> tuple["SimArm", "SimArm"]:
        lock = threading.Lock()
        return cls(sim, "left", lock, clock), cls(sim, "right", lock, clock)

    def enable(self, timeout: float = 2.0) -> bool:
        # Start holding where the arm is, as the real arm does when its motors are enabled.
        with self._lock:
            self._hold_here()
            self._enabled = True
        return True

    def disable(self) -> None:
        self._enabled = False

    def command(self, q7: np.ndarray) -> None:
        q = check_command(q7, self.lower, self.upper)
        if not self._enabled or self._estopped:
            self.ignored_commands += 1
            return
        with self._lock:
            full = self.sim.command()
            full[self._slice] = q
            self.sim.set_command(full)

    def read(self) -> ArmFeedback:
        with self._lock:
            pos = np.asarray(self.sim.joint_state(), dtype=np.float64)[self._slice].copy()
        return ArmFeedback(pos, self._clock(), self._enabled, self._estopped, "estop" if self._estopped else "")

    def estop(self) -> None:
        with self._lock:
            self._estopped = True
            self._hold_here()

    def resume(self) -> None:
        self._estopped = False
        self._enabled = False  # like the real arm: enable again after an e-stop

    def _hold_here(self) -> None:
        full = self.sim.command()
        full[self._slice] = np.clip(np.asarray(self.sim.joint_state(), dtype=np.float64)[self._slice], self.lower, self.upper)
        self.sim.set_command(full)
