"""Jerk-limited online trajectory (ruckig) for a group of DoFs, with a position-limit guarantee.

The executor runs one group per arm for the six joints (time-synchronised, so a large move is a
straight line in joint space) and one per gripper: in one problem the slow gripper would stretch
every joint's motion to its own duration, and a gripper stop would brake the joints too.

The executor owns the commanded trajectory (position, velocity, acceleration per DoF) and advances
it each tick. A tracking step asks ruckig for the time-optimal trajectory from the current state to
the streamed target and samples it ``h`` seconds ahead. Ruckig keeps velocity, acceleration and jerk
within the limits but knows nothing about joint limits, so every candidate state is checked for
*stop safety*: the fastest jerk-limited stop from it must stay inside the joint limits. If the
candidate fails (or ruckig refuses the input), the arm brakes instead along that same fastest stop.
Braking from a stop-safe state keeps it stop-safe, so by induction the commanded positions never
leave the limits, and since every step starts from the previous state, position, velocity and
acceleration stay continuous whichever branch was taken.
"""
from __future__ import annotations

import numpy as np
import ruckig

from robot.executor.config import ArmLimits

_TOL = 1e-9  # numerical slack on the stop-extent check [rad or m]; brake() clips it away


class ArmOTG:
    def __init__(self, limits: ArmLimits) -> None:
        """``limits``: (n,) vectors for the n DoFs of this group."""
        self.limits = limits
        self.dofs = n = len(limits.lower)
        self._otg = ruckig.Ruckig(n)
        self._traj = ruckig.Trajectory(n)
        self._track = self._input(ruckig.ControlInterface.Position)
        self._brake = self._input(ruckig.ControlInterface.Velocity)
        self._brake.target_velocity = [0.0] * n
        self._brake.target_acceleration = [0.0] * n
        # Tracking: the target is the plan's state (p, v, a) `blend` seconds ahead, to be reached in
        # no less than `blend` (minimum_duration, which needs time synchronisation). Re-planning a
        # time-optimal reach-it-now trajectory every tick chatters at the acceleration limit
        # instead (bang-bang); with a 30-50 ms blend a smooth plan is followed to < 1 mrad.
        self._track.synchronization = ruckig.Synchronization.Time
        # The fastest stop lets every DoF stop on its own (shortest stopping distance).
        self.p = np.zeros(n)
        self.v = np.zeros(n)
        self.a = np.zeros(n)
        # The longest fastest stop within the limits: from full speed while still accelerating (the
        # stop extent grows with |v| and with a along v; a 3000-state sample never exceeded it). A
        # state within the limits and this far from both position limits needs no ruckig stop check.
        # Half of a tick's CPU was those checks; the executor node competes with the policy for cores.
        _, reach = self.stop_extent(np.zeros(n), limits.velocity.copy(), limits.acceleration.copy())
        self._far = 1.05 * reach + 1e-3

    def _input(self, interface: "ruckig.ControlInterface") -> "ruckig.InputParameter":
        inp = ruckig.InputParameter(self.dofs)
        inp.control_interface = interface
        inp.synchronization = ruckig.Synchronization.No
        inp.max_velocity = self.limits.velocity.tolist()
        inp.max_acceleration = self.limits.acceleration.tolist()
        inp.max_jerk = self.limits.jerk.tolist()
        return inp

    def reset(self, position: np.ndarray) -> None:
        """Start at rest at ``position`` (clamped into the limits)."""
        self.p = np.clip(np.asarray(position, dtype=np.float64), self.limits.lower, self.limits.upper)
        self.v = np.zeros(self.dofs)
        self.a = np.zeros(self.dofs)

    @property
    def at_rest(self) -> bool:
        return bool(np.all(np.abs(self.v) < 1e-6) and np.all(np.abs(self.a) < 1e-6))

    def _sample(self, inp: "ruckig.InputParameter", h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        inp.current_position = self.p.tolist()
        inp.current_velocity = self.v.tolist()
        inp.current_acceleration = self.a.tolist()
        result = self._otg.calculate(inp, self._traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise ruckig.RuckigError(f"ruckig returned {result}")
        p, v, a = self._traj.at_time(h)
        return np.asarray(p), np.asarray(v), np.asarray(a)

    def stop_extent(self, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,) lowest and highest position the fastest stop from state (p, v, a) passes through."""
        self._brake.current_position = p.tolist()
        self._brake.current_velocity = v.tolist()
        self._brake.current_acceleration = a.tolist()
        self._otg.calculate(self._brake, self._traj)
        final = np.asarray(self._traj.at_time(self._traj.duration)[0])
        lo, hi = np.minimum(p, final), np.maximum(p, final)
        # The stop is monotonic except when the acceleration already opposes a small velocity so
        # strongly that the velocity crosses zero while the jerk brings the acceleration back
        # (|v| < a^2 / 2j): the turning point then lies beyond both ends. It is reached during the
        # first, constant-jerk phase, at the smaller root of |v| - |a| t + j t^2 / 2 = 0.
        j = self.limits.jerk
        sv, av, aa = np.sign(v), np.abs(v), np.abs(a)
        turns = (v * a < 0) & (av < aa * aa / (2 * j))
        if np.any(turns):
            t = (aa - np.sqrt(np.maximum(aa * aa - 2 * j * av, 0.0))) / j
            turn = p + sv * (av * t - aa * t * t / 2 + j * t**3 / 6)
            lo = np.where(turns, np.minimum(lo, turn), lo)
            hi = np.where(turns, np.maximum(hi, turn), hi)
        return lo, hi

    def _stop_safe(self, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> bool:
        lim = self.limits
        if ((p - lim.lower > self._far) & (lim.upper - p > self._far)
                & (np.abs(v) <= lim.velocity) & (np.abs(a) <= lim.acceleration)).all():
            return True
        if np.any(p < self.limits.lower) or np.any(p > self.limits.upper):
            return False
        lo, hi = self.stop_extent(p, v, a)
        return bool(np.all(lo >= self.limits.lower - _TOL) and np.all(hi <= self.limits.upper + _TOL))

    def track(self, target_p: np.ndarray, target_v: np.ndarray, target_a: np.ndarray, h: float, blend: float) -> bool:
        """Advance ``h`` seconds toward the target state, to be reached in ``blend`` seconds;
        False if it had to brake instead."""
        self._track.target_position = target_p.tolist()
        self._track.target_velocity = target_v.tolist()
        self._track.target_acceleration = target_a.tolist()
        self._track.minimum_duration = blend
        try:
            p, v, a = self._sample(self._track, h)
        except (ruckig.RuckigError, RuntimeError, ValueError):
            self.brake(h)
            return False
        if not self._stop_safe(p, v, a):
            self.brake(h)
            return False
        self.p, self.v, self.a = p, v, a
        return True

    def brake(self, h: float) -> None:
        """Advance ``h`` seconds along the fastest jerk-limited stop (a hold once at rest)."""
        if self.at_rest:
            self.v[:] = 0.0
            self.a[:] = 0.0
            return
        p, v, a = self._sample(self._brake, h)
        # The stop cannot leave the limits from a stop-safe state; the clip only removes rounding.
        self.p = np.clip(p, self.limits.lower, self.limits.upper)
        self.v, self.a = v, a
