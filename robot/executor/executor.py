"""ChunkExecutor: action chunks in, smooth, limited, safe 14-dim joint commands out at a fixed rate.

Data flow per accepted chunk (``submit``): validate -> (Cartesian: IK) -> collision check -> drop the
actions whose time has passed -> merge with the plan in use (latest / linear / ensemble) -> new plan.
Per tick (``tick(now, measured)``): sample the plan at ``now + lookahead`` -> clamp into the joint
limits -> per arm one ruckig step (see otg.py), or a jerk-limited stop when there is nothing fresh
to follow (no plan, watchdog, e-stop).

The commands come from the executor's own trajectory state, never from the measured state, so they
stay continuous whatever the feedback does. The measured state is used (1) to initialise that state
on the first tick and on the first tick after ``reset_estop()`` (only once the trajectory is at rest,
so a reset during a stop cannot cause a velocity step), and (2) for the tracking error in ``status()``.
"""
from __future__ import annotations

import collections
import logging
import math
import threading
import time
from typing import Any

import numpy as np

from robot.executor.config import ArmLimits, ExecutorConfig
from robot.executor.otg import ArmOTG
from robot.executor.plan import Plan, merge_ensemble, merge_latest, merge_linear
from robot.executor.validate import ChunkRejected, check_actions, check_timing, finite_number
from streampi.types import ARM_DIM, STATE_DIM, arm_slice

log = logging.getLogger("robot.executor")

PLAN_AHEAD_KNOTS = 60  # knots of the merged plan exposed in status()


class ChunkExecutor:
    def __init__(self, config: ExecutorConfig | None = None, kinematics: Any = None) -> None:
        """``kinematics``: an object with ``collides(q14) -> bool`` and, for Cartesian chunks,
        ``ik(poses14, seed14) -> q14``; None loads ``robot.kinematics`` when the config needs it."""
        self.cfg = config or ExecutorConfig()
        self.limits = ArmLimits.piper(self.cfg.limit_scale)
        self.lower = np.tile(self.limits.lower, 2)
        self.upper = np.tile(self.limits.upper, 2)
        lo, hi = self.limits.target_box(self.cfg.position_margin)
        self.target_lower, self.target_upper = np.tile(lo, 2), np.tile(hi, 2)
        tol = np.append(np.full(6, self.cfg.range_tolerance), self.cfg.gripper_tolerance)
        self.range_tol = np.tile(tol, 2)
        # target velocities are kept a little under the limit so ruckig always accepts them
        self.vmax = np.tile(self.limits.velocity, 2)
        self.amax = np.tile(self.limits.acceleration, 2)
        self.jmax = np.tile(self.limits.jerk, 2)
        self._kin = kinematics
        self._kin_error: str | None = None
        if self._kin is None and (self.cfg.check_collisions or self.cfg.cartesian):
            self._kin, self._kin_error = _load_kinematics()
            if self._kin_error and self.cfg.cartesian:
                raise RuntimeError(f"Cartesian mode needs robot.kinematics: {self._kin_error}")
        # trajectory groups: (slice of the 14-dim vector, generator); per arm joints, then gripper
        self._groups = [
            (slice(o + lo, o + hi), ArmOTG(self.limits.select(slice(lo, hi))))
            for o in (0, ARM_DIM)
            for lo, hi in ((0, ARM_DIM - 1), (ARM_DIM - 1, ARM_DIM))
        ]
        self._lock = threading.Lock()
        self.counters: collections.Counter[str] = collections.Counter()
        self._seq = 0
        self._now: float | None = None
        self._initialized = False
        self._plan: Plan | None = None
        self._slopes: np.ndarray | None = None
        self._recent: collections.deque[Plan] = collections.deque(maxlen=self.cfg.ensemble_chunks)
        self._chunk_info: dict[str, Any] | None = None
        self._last_accept: float | None = None
        self._estop_reason: str | None = None
        self._reinit = False
        self._watchdog = False
        self._mode = "idle"
        self._last_reject = ""
        self._command = np.zeros(STATE_DIM)
        self._target = np.zeros(STATE_DIM)
        self._measured: np.ndarray | None = None

    # ------------------------------------------------------------------ chunks in
    def submit(self, chunk: Any, now: float | None = None) -> bool:
        """Accept or refuse a chunk. ``now``: arrival time on the tick clock (default: the last
        tick's time). Refusals are counted under ``rejected_<reason>`` and logged; nothing raises."""
        try:
            with self._lock:
                if self._estop_reason is not None:
                    raise ChunkRejected("estop", f"e-stop latched ({self._estop_reason})")
                now = self._now if now is None else now
            if now is not None:
                if not finite_number(now):
                    raise ChunkRejected("timing", f"arrival time {now!r} is not a finite number")
                now = float(now)
            ts, dt = check_timing(chunk, now, self.cfg)
            bounds = (None, None) if self.cfg.cartesian else (self.lower, self.upper)
            actions = check_actions(chunk, self.cfg, *bounds, tol=self.range_tol)
            horizon = len(actions)
            times = ts + dt * np.arange(horizon)
            if now is not None:
                # latency alignment: keep the last knot at or before `now` (to interpolate from)
                if times[-1] < now:
                    raise ChunkRejected("stale", f"all actions are in the past (last {now - times[-1]:.3f} s ago)")
                i0 = max(int(np.searchsorted(times, now, side="right")) - 1, 0)
                times, actions = times[i0:], actions[i0:]
            if self.cfg.cartesian:
                actions = self._solve_ik(actions)
            self._check_collisions(actions)
        except ChunkRejected as e:
            with self._lock:
                self.counters[f"rejected_{e.reason}"] += 1
                self._last_reject = str(e)
            log.warning("chunk refused: %s", e)
            return False
        with self._lock:
            if self._estop_reason is not None:  # latched while we were checking
                self.counters["rejected_estop"] += 1
                return False
            self._accept(chunk, times, actions, ts, dt, now, horizon)
        return True

    def _accept(
        self, chunk: Any, times: np.ndarray, actions: np.ndarray, ts: float, dt: float, now: float | None, horizon: int
    ) -> None:
        new = Plan(times, actions)
        t_merge = times[0] if now is None else now
        if self.cfg.merge == "latest":
            plan = merge_latest(times, actions)
        elif self.cfg.merge == "linear":
            plan = merge_linear(self._plan, times, actions, t_merge, self.cfg.crossfade_steps, dt)
        else:
            plan = merge_ensemble([*self._recent, new], times, self.cfg.ensemble_m)
        self._recent.append(new)
        self._plan = Plan(plan.times, np.clip(plan.points, self.target_lower, self.target_upper))
        self._slopes = self._plan.tangents()
        self._seq += 1
        self._last_accept = t_merge if now is not None else None
        self._watchdog = False
        self.counters["accepted"] += 1
        self._chunk_info = {
            "seq": self._seq,
            "timestamp": ts,
            "dt": dt,
            "horizon": horizon,
            "source": str(getattr(chunk, "source", "")),
            "arrival": now,
        }

    def _solve_ik(self, poses: np.ndarray) -> np.ndarray:
        seed = self._command.copy()
        out = np.empty_like(poses)
        for i, pose in enumerate(poses):
            try:
                q = np.asarray(self._kin.ik(pose, seed), dtype=np.float64)
            except Exception as e:  # an unreachable pose must refuse the chunk, not crash the loop
                raise ChunkRejected("ik", f"pose {i}: {e}") from None
            if q.shape != (STATE_DIM,) or not np.all(np.isfinite(q)):
                raise ChunkRejected("ik", f"pose {i}: no solution")
            if np.any(q < self.lower - self.range_tol) or np.any(q > self.upper + self.range_tol):
                raise ChunkRejected("range", f"IK solution for pose {i} outside the joint limits")
            out[i] = seed = np.clip(q, self.lower, self.upper)
            _yield_gil()
        return out

    def _check_collisions(self, actions: np.ndarray) -> None:
        if not self.cfg.check_collisions or self._kin is None:
            return
        idx = list(range(0, len(actions), self.cfg.collision_stride))
        if idx[-1] != len(actions) - 1:
            idx.append(len(actions) - 1)
        for i in idx:
            if self._kin.collides(actions[i]):
                raise ChunkRejected("collision", f"action {i} puts the arms in collision (arm-arm or arm-table)")
            _yield_gil()

    # ------------------------------------------------------------------ commands out
    def tick(self, now: float, measured_state: Any) -> np.ndarray:
        """Advance to time ``now`` [s] and return the (14,) float64 joint command for it."""
        measured = _as_state(measured_state)
        now = float(now)
        with self._lock:
            if not self._initialized and (measured is None or not math.isfinite(now)):
                raise ValueError("the executor starts from the measured state: need a finite (14,) vector and time")
            # after reset_estop(): re-initialise once at rest and given valid feedback (until then
            # the executor keeps holding its own state)
            if not self._initialized or (self._reinit and measured is not None and self._all_at_rest()):
                for s, g in self._groups:
                    g.reset(measured[s])
                self._initialized, self._reinit = True, False
                if self._now is None:
                    self._now = now
                self.counters["initialized"] += 1
            t_prev = self._now
            if not math.isfinite(now) or now < t_prev:
                self.counters["clock_backwards"] += 1
                h = 0.0
            else:
                h = min(now - t_prev, self.cfg.max_step)
                if now - t_prev > self.cfg.max_step:
                    self.counters["overruns"] += 1
                self._now = now
            self.counters["ticks"] += 1
            self._measured = measured
            self._step(t_prev, h)
            self._command = np.concatenate([g.p for _, g in self._groups])
            self._check_tracking()
            return self._command.copy()

    def _step(self, t_prev: float, h: float) -> None:
        """Advance the trajectory state from time ``t_prev`` by ``h`` seconds."""
        now = self._now
        if self._estop_reason is not None:
            mode = "estop"
        elif self._plan is None:
            mode = "idle"
        elif self._last_accept is not None and now - self._last_accept > self.cfg.watchdog_timeout:
            if not self._watchdog:
                self._watchdog = True
                self.counters["watchdog_trips"] += 1
                log.warning("watchdog: no fresh chunk for %.3f s, braking to a hold", now - self._last_accept)
            mode = "watchdog"
        else:
            if self._last_accept is None:  # chunks arrived before the first tick: start the clock now
                self._last_accept = now
            mode = "tracking"
        self._mode = mode
        if h <= 0.0:
            return
        if mode != "tracking":
            for _, g in self._groups:
                g.brake(h)
            self._target = np.concatenate([g.p for _, g in self._groups])
            return
        p, v, a = self._target_state(t_prev + self.cfg.blend + self.cfg.lookahead)
        self._target = p
        for s, g in self._groups:
            if not g.track(p[s], v[s], a[s], h, self.cfg.blend):
                self.counters["safety_brakes"] += 1

    def _target_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The plan's (p, v, a) at ``t``, shaped into a state ruckig accepts as a target."""
        p, v, a = self._plan.sample(t, self._slopes)
        p = np.clip(p, self.target_lower, self.target_upper)
        a = np.clip(a, -0.8 * self.amax, 0.8 * self.amax)
        # Near a limit, only approach it as fast as one could still stop before it (at amax / 2).
        room_up = np.sqrt(self.amax * np.maximum(self.upper - p, 0.0))
        room_dn = np.sqrt(self.amax * np.maximum(p - self.lower, 0.0))
        v = np.clip(v, np.maximum(-room_dn, -0.95 * self.vmax), np.minimum(room_up, 0.95 * self.vmax))
        # ruckig refuses targets whose acceleration would carry the velocity past its limit
        drift = a * np.abs(a) / (2 * self.jmax)
        a = np.where(np.abs(v + drift) > 0.98 * self.vmax, 0.0, a)
        return p, v, a

    def _check_tracking(self) -> None:
        lim = self.cfg.max_tracking_error
        if lim is None or self._measured is None or self._estop_reason is not None:
            return
        err = float(np.max(np.abs(self._measured - self._command)))
        if err > lim:
            self._latch(f"tracking error {err:.3f} > {lim}")

    def _all_at_rest(self) -> bool:
        return all(g.at_rest for _, g in self._groups)

    # ------------------------------------------------------------------ safety
    def estop(self, reason: str = "requested") -> None:
        """Latch the e-stop: brake to a hold and refuse every chunk until ``reset_estop()``."""
        with self._lock:
            self._latch(reason)

    def _latch(self, reason: str) -> None:
        if self._estop_reason is None:
            self._estop_reason = reason
            self.counters["estops"] += 1
            log.warning("e-stop latched: %s", reason)

    def reset_estop(self) -> None:
        """Release the e-stop. The plan is dropped; once the trajectory is at rest the next tick
        re-initialises it from the measured state, then new chunks are followed again."""
        with self._lock:
            if self._estop_reason is None:
                return
            self._estop_reason = None
            self._plan = self._slopes = None
            self._recent.clear()
            self._chunk_info = None
            self._last_accept = None
            self._reinit = True
            self.counters["estop_resets"] += 1

    @property
    def estopped(self) -> bool:
        return self._estop_reason is not None

    # ------------------------------------------------------------------ introspection
    def status(self) -> dict[str, Any]:
        """State for the dashboard; only plain lists, floats, ints, strings (msgpack-able)."""
        with self._lock:
            now = self._now
            chunk = dict(self._chunk_info) if self._chunk_info else None
            if chunk is not None and now is not None:
                chunk["index"] = int(math.floor((now - chunk["timestamp"]) / chunk["dt"]))
                chunk["age"] = now - chunk["timestamp"]
            plan = None
            if self._plan is not None:
                ahead = self._plan.ahead(now if now is not None else self._plan.times[0], PLAN_AHEAD_KNOTS)
                plan = {"times": ahead.times.tolist(), "points": ahead.points.tolist()}
            meas = self._measured
            err = None
            if meas is not None:
                d = np.abs(meas - self._command)
                err = {
                    "max": float(d.max()),
                    "left": float(d[arm_slice("left")].max()),
                    "right": float(d[arm_slice("right")].max()),
                }
            return {
                "mode": self._mode,
                "time": now,
                "merge": self.cfg.merge,
                "estop": self._estop_reason is not None,
                "estop_reason": self._estop_reason or "",
                "command": self._command.tolist(),
                "velocity": np.concatenate([g.v for _, g in self._groups]).tolist(),
                "target": self._target.tolist(),
                "measured": None if meas is None else meas.tolist(),
                "tracking_error": err,
                "target_error": float(np.max(np.abs(self._target - self._command))),
                "chunk": chunk,
                "plan": plan,
                "counters": dict(self.counters),
                "last_reject": self._last_reject,
                "collision_check": "off" if not self.cfg.check_collisions else (self._kin_error or "on"),
            }


def _yield_gil() -> None:
    """Let a waiting control-loop thread run. Checks in a submit() thread otherwise keep the GIL
    for up to the interpreter's switch interval (5 ms): in one measurement that was 3.8 ms p99
    jitter of a 200 Hz tick() loop (0.6 ms with a 0.5 ms switch interval). Releasing it after
    every knot bounds the wait to about one check (~0.3 ms)."""
    time.sleep(0)


def _as_state(x: Any) -> np.ndarray | None:
    """(14,) float64 or None when the measured state is missing or malformed."""
    if x is None:
        return None
    try:
        a = np.asarray(x, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    if a.shape != (STATE_DIM,) or not np.all(np.isfinite(a)):
        return None
    return a


def _load_kinematics() -> tuple[Any, str | None]:
    try:
        from robot.executor.kin import TwoArmChecker
    except ImportError as e:
        return None, f"unavailable ({e})"
    try:
        return TwoArmChecker(), None
    except Exception as e:  # a broken model must not stop the executor from running without it
        return None, f"unavailable ({e})"

