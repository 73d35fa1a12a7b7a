"""ChunkExecutor: action chunks in, smooth, limited, safe 14-dim joint commands out at a fixed rate.

Data flow per accepted chunk (``submit``): validate -> (Cartesian: IK) -> drop the actions whose
time has passed -> merge with the plan in use (latest / linear / ensemble) -> collision check of the
merged knots due soon -> new plan.
Per tick (``tick(now, measured)``): collision check of the plan's next knots (if not yet done) ->
sample the plan at ``now + lookahead`` -> clamp into the joint limits -> per arm one ruckig step
(see otg.py), or a jerk-limited stop when there is nothing fresh to follow (no plan, watchdog, e-stop,
hold).

Holding (``hold()`` / ``release_hold()``) is a pause that belongs to the task, not a safety stop: the
arms brake to rest where they are and every chunk is set aside (``held_chunks``, not a refusal: no
warning, no ``rejected_`` counter) until the release; nothing is latched and the trajectory state is
kept, so the first chunk after the release is followed from where the arms stopped. The shell game
uses it while the game master shuffles: a policy that sees the ball must not drift the arms in a way
that tells the cup later.

Collision check (arm-arm, arm-table; off with ``check_collisions=False``): every knot of the merged
plan is checked before a tick may sample it, but not all in ``submit``. There, only the knots up to
``collision_lead`` + ``crossfade_steps`` knots past the one due at arrival are checked; if one of
them collides the chunk is refused (``rejected_collision``) and the plan in use stays. The rest are
checked by the ticks, ``collision_lead`` knots ahead of the next tick's sample; a colliding knot
found there ends the plan at the last checked-safe knot before it, so the arm comes to rest there
(``collision_truncations``), until a new chunk replaces the plan. Ticks only sample the checked
prefix of the plan (its tangents included), so no unchecked knot ever shapes a command. Knots a new
chunk replaces before they are due are never checked: per chunk the check costs a few knots, not
the whole horizon. ``collision_eager=True`` checks every knot in ``submit`` (refusing the chunk).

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
        self._full: Plan | None = None  # the accepted (merged) plan, all knots
        self._checked = 0  # its first knots that passed the collision check ...
        self._plan: Plan | None = None  # ... which are what the ticks sample
        self._slopes: np.ndarray | None = None
        self._last_collision = ""
        self._cut = False  # the plan was cut at a colliding knot: go straight to its end and stop
        self._recent: collections.deque[Plan] = collections.deque(maxlen=self.cfg.ensemble_chunks)
        self._chunk_info: dict[str, Any] | None = None
        self._last_accept: float | None = None
        self._estop_reason: str | None = None
        self._hold_reason: str | None = None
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
                self._check_not_stopped()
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
        except ChunkRejected as e:
            with self._lock:
                self._refuse(e)
            return False
        # Merge and early check under the lock: the merge reads the plan in use, the check shares the
        # kinematics data with the ticks' checks, and both are short (~0.05 ms per knot).
        with self._lock:
            try:
                self._check_not_stopped()  # latched or held while we were validating
                t_merge = times[0] if now is None else now
                if self.cfg.table_lift > 0 and self._checking():
                    actions = self._lift_off_table(actions)
                new = Plan(times, actions)
                plan = self._merge(new, t_merge, dt)
                n = len(plan.times)
                if not self.cfg.collision_eager:  # and through the cross-fade: there the chunk takes over
                    fade = int(np.searchsorted(plan.times, t_merge, side="left")) + self.cfg.crossfade_steps + 1
                    n = min(max(self._knots_needed(plan, t_merge), fade), n)
                bad = self._first_collision(plan, 0, n)
                if bad is not None:
                    raise ChunkRejected("collision", f"action {bad} puts the arms in collision (arm-arm or arm-table)")
            except ChunkRejected as e:
                self._refuse(e)
                return False
            self._accept(chunk, plan, new, n, ts, dt, now, horizon)
        return True

    def _check_not_stopped(self) -> None:
        if self._estop_reason is not None:
            raise ChunkRejected("estop", f"e-stop latched ({self._estop_reason})")
        if self._hold_reason is not None:
            raise ChunkRejected("hold", f"holding ({self._hold_reason})")

    def _refuse(self, e: ChunkRejected) -> None:
        if e.reason == "hold":  # the hold working as meant, several times a second: no fault, no warning
            self.counters["held_chunks"] += 1
            log.debug("chunk set aside: %s", e)
            return
        self.counters[f"rejected_{e.reason}"] += 1
        self._last_reject = str(e)
        log.warning("chunk refused: %s", e)

    def _merge(self, new: Plan, t_merge: float, dt: float) -> Plan:
        """The new chunk merged with the plan in use (all of its knots, checked or not: the merged
        knots are what gets checked), clamped into the target box."""
        times, actions = new.times, new.points
        if self.cfg.merge == "latest":
            plan = merge_latest(times, actions)
        elif self.cfg.merge == "linear":
            plan = merge_linear(self._full, times, actions, t_merge, self.cfg.crossfade_steps, dt)
        else:
            plan = merge_ensemble([*self._recent, new], times, self.cfg.ensemble_m)
        return Plan(plan.times, np.clip(plan.points, self.target_lower, self.target_upper))

    def _accept(
        self, chunk: Any, plan: Plan, new: Plan, checked: int, ts: float, dt: float, now: float | None, horizon: int
    ) -> None:
        self._recent.append(new)
        self._full = plan
        self._set_checked(checked)
        self._cut = False
        self._seq += 1
        self._last_accept = now  # None: chunks before the first tick; the first tick starts the clock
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

    # ------------------------------------------------------------------ collision check
    def _checking(self) -> bool:
        return self.cfg.check_collisions and self._kin is not None

    def _knots_needed(self, plan: Plan, now: float) -> int:
        """How many knots of ``plan`` must be checked before the next tick after ``now``: those up to
        ``collision_lead`` past the latest time that tick can sample, and one more (its tangent)."""
        t = now + self.cfg.max_step + self.cfg.blend + self.cfg.lookahead + self.cfg.collision_lead
        return min(int(np.searchsorted(plan.times, t, side="left")) + 2, len(plan.times))

    def _lift_off_table(self, actions: np.ndarray) -> np.ndarray:
        """``actions`` (H, 14) with each knot that puts only a gripper into the table raised clear of it
        (``table_lift``; counted as ``table_lifts``). Knots it cannot fix stay for the check to refuse."""
        out = actions
        for i in range(len(actions)):
            if not self._kin.collides(actions[i]):
                continue
            lifted = self._kin.lift_off_table(actions[i], self.cfg.table_lift, self.cfg.table_lift_step)
            if lifted is not None:
                out = actions.copy() if out is actions else out
                out[i] = np.clip(lifted, self.lower, self.upper)
                self.counters["table_lifts"] += 1
        return out

    def _first_collision(self, plan: Plan, start: int, stop: int) -> int | None:
        """Index of the first colliding knot in [start, stop) (every ``collision_stride``-th knot and
        the plan's last are checked), or None."""
        if not self._checking():
            return None
        last = len(plan.times) - 1
        for i in range(start, stop):
            if i % self.cfg.collision_stride and i != last:
                continue
            self.counters["collision_knots_checked"] += 1
            if self._kin.collides(plan.points[i]):
                return i
        return None

    def _set_checked(self, n: int) -> None:
        """Let the ticks follow the first ``n`` knots of the accepted plan (all of them when the check
        is off). The tangents come from those knots alone, so an unchecked knot shapes no command."""
        full = self._full
        self._checked = len(full.times) if not self._checking() else max(min(n, len(full.times)), 1)
        self._plan = Plan(full.times[: self._checked], full.points[: self._checked])
        self._slopes = self._plan.tangents()

    def _check_ahead(self, now: float) -> None:
        """Extend the checked prefix of the plan to what the next tick may need; at a colliding knot
        end the plan at the last checked-safe knot before it."""
        full = self._full
        if full is None or self._checked >= len(full.times):
            return
        need = self._knots_needed(full, now)
        if need <= self._checked:
            return
        bad = self._first_collision(full, self._checked, need)
        if bad is None:
            self._set_checked(need)
            return
        stride = self.cfg.collision_stride
        safe = ((bad - 1) // stride) * stride  # the last knot checked before `bad`
        self._full = Plan(full.times[: safe + 1], full.points[: safe + 1])
        self._set_checked(safe + 1)
        self._cut = True
        self.counters["collision_truncations"] += 1
        self._last_collision = (f"chunk {self._seq}: knot at t={full.times[bad]:.3f} puts the arms in collision; "
                                f"plan ends at t={full.times[safe]:.3f}")
        log.warning("collision ahead: %s", self._last_collision)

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
            self._check_ahead(self._now)
            self._step(t_prev, h)
            self._command = np.concatenate([g.p for _, g in self._groups])
            self._check_tracking()
            return self._command.copy()

    def _step(self, t_prev: float, h: float) -> None:
        """Advance the trajectory state from time ``t_prev`` by ``h`` seconds."""
        now = self._now
        if self._estop_reason is not None:
            mode = "estop"
        elif self._hold_reason is not None:
            mode = "hold"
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
        # A cut plan's end is approached at rest from now on, not blend ahead of the plan's own
        # (still moving) state: the stop then begins with the full lead of distance left.
        p, v, a = self._target_state(math.inf if self._cut else t_prev + self.cfg.blend + self.cfg.lookahead)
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
            self._drop_plan()
            self._reinit = True
            self.counters["estop_resets"] += 1

    def _drop_plan(self) -> None:
        self._plan = self._slopes = self._full = None
        self._recent.clear()
        self._chunk_info = None
        self._last_accept = None

    def hold(self, reason: str = "requested") -> None:
        """Brake to rest where the arms are and set chunks aside until ``release_hold()`` (see the module doc).
        The plan in use is dropped: after the release nothing old resumes, the next chunk starts from rest."""
        with self._lock:
            if self._hold_reason is None:
                self.counters["holds"] += 1
                log.info("holding: %s", reason)
                self._drop_plan()
            self._hold_reason = reason

    def release_hold(self) -> None:
        """End a hold: the next chunk is followed again (an e-stop, if latched, stays latched)."""
        with self._lock:
            if self._hold_reason is not None:
                log.info("hold released (%s)", self._hold_reason)
            self._hold_reason = None

    @property
    def kinematics(self) -> Any:
        """The collision / IK model in use (None without one). A replacement executor can share it instead of
        loading the Pinocchio models again (~11 ms, on the executor node's 200 Hz thread at every episode reset)."""
        return self._kin

    @property
    def estopped(self) -> bool:
        return self._estop_reason is not None

    @property
    def hold_reason(self) -> str | None:
        """Why the executor holds (None: it does not)."""
        return self._hold_reason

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
            if self._full is not None:
                t = now if now is not None else self._full.times[0]
                ahead = self._full.ahead(t, PLAN_AHEAD_KNOTS)
                plan = {"times": ahead.times.tolist(), "points": ahead.points.tolist(),
                        # the ticks follow the plan up to here; later knots are not collision-checked yet
                        "checked_until": float(self._plan.times[-1])}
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
                "hold": self._hold_reason is not None,
                "hold_reason": self._hold_reason or "",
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
                "last_collision": self._last_collision,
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

