"""Executor node: ``robot.executor.ChunkExecutor`` at a fixed rate between chunk and arm keys.

Chunks are submitted with their arrival time on this host's clock (the clock the sim / camera
stamps observations with on the robot PC). Every tick publishes one command per arm; the
executor's own status goes out on ``executor/status`` at 10 Hz for the dashboard.

Ticks run on a fixed 200 Hz grid (absolute deadlines). An accepted chunk also wakes the loop for one
extra tick right away (unless a scheduled one is due within ``ARRIVAL_TICK_MIN``), so its first
command does not wait up to a period for the grid (``arrival_ticks`` in the counters); the grid is
not shifted. ``status["loop"]`` carries the period error |actual - nominal period| of every
scheduled tick since the previous status (``streampi bench e2e`` reports it for the running stack).
"""
from __future__ import annotations

import argparse
import collections
import sys
import threading
import time

import numpy as np

from nodes import messages as M
from nodes.node import Manifest, Node, Port, add_args, now, setup_logging
from robot.executor import ChunkExecutor, ExecutorConfig
from robot.executor.config import add_table_lift_arg
from robot.executor.timing import request_realtime_priority
from streampi.types import ARMS, STATE_DIM, arm_slice

MANIFEST = Manifest(
    node="executor",
    doc="runs ChunkExecutor at 200 Hz: chunks in, jerk-limited per-arm joint commands out",
    reads=(
        Port("chunk", "action chunks, submitted with their arrival time (stale/bad ones refused)"),
        Port("arm_state", "measured joints of both arms (start state, tracking error)"),
        Port("estop", "latch / release the executor's e-stop"),
        Port("hold", "hold the arms where they are / let them move (chunks set aside meanwhile); kept across resets"),
        Port("episode", "an episode ended in sim: restart from the measured state (arms were reset)"),
    ),
    writes=(
        Port("arm_command", "joint + gripper targets per arm, every tick"),
        Port("executor_status", "ChunkExecutor.status(): mode, chunk in use, plan ahead, counters, 10 Hz"),
    ),
)
STATE_STALE = 0.25  # [s] arm state older than this is reported (commands continue from the plan)
ARRIVAL_TICK_MIN = 1e-3  # [s] no extra tick for a chunk when the next scheduled one is this close
# [s] Python hands the GIL to a waiting thread after this long (default 5 ms): the control loop waits
# for it whenever a Zenoh callback thread (chunks, 400 Hz arm states) holds it
SWITCH_INTERVAL = 5e-4


def _who_and_why(msg: M.EStop) -> str:
    """"source: reason" of an e-stop or hold message (its key's name where it names no source) for the executor."""
    return f"{msg.source or msg.KIND + ' key'}: {msg.reason}".strip(": ")


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node executor", description=MANIFEST.doc))
    p.add_argument("--hz", type=float, default=200.0)
    p.add_argument("--merge", choices=("latest", "linear", "ensemble"), default="linear")
    p.add_argument("--watchdog", type=float, default=0.5, help="no fresh chunk for this long -> hold [s]")
    p.add_argument("--lookahead", type=float, default=0.0)
    p.add_argument("--no-collisions", action="store_true", help="skip arm-arm / arm-table checks of chunks")
    p.add_argument("--eager-collisions", action="store_true",
                   help="check every knot of a chunk on arrival (default: the knots due soon, the rest tick by tick)")
    add_table_lift_arg(p)
    p.add_argument("--no-arrival-tick", action="store_true",
                   help="a new chunk waits for the next scheduled tick (default: one extra tick on arrival)")
    p.add_argument("--realtime", action="store_true",
                   help="run the control loop under SCHED_FIFO (needs CAP_SYS_NICE; refused -> default scheduler, logged)")
    return p.parse_args(argv)


class ExecutorNode:
    def __init__(self, node: Node, config: ExecutorConfig, arrival_tick: bool = True) -> None:
        self.node, self.config, self.arrival_tick = node, config, arrival_tick
        self.executor = ChunkExecutor(config)
        self._carried: collections.Counter = collections.Counter()  # counters of executors replaced at resets
        self._lock = threading.Lock()
        self._state = np.full(STATE_DIM, np.nan)
        self._state_at = {a: -1.0 for a in ARMS}
        self._restart = False
        self._hold: str | None = None  # the hold key's last word: why to hold (None: move)
        self._chunk_ref: tuple[int, float] | None = None  # (policy seq, obs stamp) of the newest accepted chunk
        self._arrived = threading.Event()  # a chunk was accepted: tick now
        self.arrival_ticks = 0
        self.cmd_pubs = {a: node.publisher("arm_command", express=True, arm=a) for a in ARMS}
        self.status_pub = node.publisher("executor_status")
        node.subscribe("chunk", self.on_chunk)
        node.subscribe("arm_state", self.on_state)
        node.subscribe("estop", self.on_estop)
        node.subscribe("hold", self.on_hold)
        node.subscribe("episode", self.on_episode)
        node.info = self.info

    def on_chunk(self, msg: M.Chunk) -> None:
        accepted = self.executor.submit(msg.to_chunk(), now=now())
        held = not accepted and self.executor.hold_reason is not None
        self.node.count("chunks_accepted" if accepted else "chunks_held" if held else "chunks_refused")
        if accepted:  # set after submit returns: a tick that reads it already plans with this chunk
            with self._lock:
                self._chunk_ref = (msg.seq, msg.timestamp)
            if self.arrival_tick:
                self._arrived.set()

    def on_state(self, msg: M.JointState) -> None:
        with self._lock:
            self._state[arm_slice(msg.arm)] = msg.position
            self._state_at[msg.arm] = now()

    def on_estop(self, msg: M.EStop) -> None:
        if msg.engaged:
            self.executor.estop(_who_and_why(msg))
        else:
            self.executor.reset_estop()

    def on_hold(self, msg: M.Hold) -> None:
        # the wish first, then the executor in use: a restart that replaces it in between reads the wish after
        self._hold = _who_and_why(msg) if msg.engaged else None
        if self._hold is not None:
            self.executor.hold(self._hold)
        else:
            self.executor.release_hold()

    def on_episode(self, msg: M.EpisodeResult) -> None:
        with self._lock:
            self._restart = True

    def measured(self) -> np.ndarray | None:
        with self._lock:
            if np.isnan(self._state).any():
                return None
            if now() - min(self._state_at.values()) > STATE_STALE:
                self.node.count("state_stale_ticks")
            return self._state.copy()

    def counters(self, current: dict) -> dict:
        """The executor's counters since the node started (executors are replaced at episode resets)."""
        with self._lock:
            return dict(self._carried + collections.Counter(current))

    def info(self) -> dict:
        st = self.executor.status()
        return {"mode": st["mode"], "estop": st["estop"], "hold": st["hold"], "counters": self.counters(st["counters"]),
                "chunk": st["chunk"]}

    def tick(self, seq: int) -> float | None:
        """One executor tick and its two arm commands; returns its time (None: no arm state yet)."""
        q = self.measured()
        if q is None:
            self.node.state = "waiting for arm state"
            return None
        with self._lock:
            restart, self._restart = self._restart, False
            if restart:
                self._chunk_ref = None
            ref = self._chunk_ref
        if restart:  # the sim reset the arms: start over from where they are now
            old = self.executor
            with self._lock:
                self._carried.update(old.counters)
            self.executor = ChunkExecutor(self.config, kinematics=old.kinematics)
            if old.estopped:
                self.executor.estop("kept across an episode reset")
            if self._hold is not None:  # the next episode's own hold may have arrived before this tick
                self.executor.hold(self._hold)
        t = now()
        cmd = self.executor.tick(t, q)
        ref_seq, ref_stamp = ref if ref is not None else (None, None)
        for arm in ARMS:
            self.cmd_pubs[arm].put(M.JointCommand(arm, t, cmd[arm_slice(arm)].astype(np.float32), seq,
                                                  chunk_seq=ref_seq, chunk_stamp=ref_stamp))
        return t

    def wait(self, deadline: float) -> bool:
        """Sleep until ``deadline``, ticking once whenever a chunk is accepted meanwhile; False on stop."""
        while self.node.running:
            delay = deadline - time.monotonic()
            if delay <= 0.0:
                return True
            if self._arrived.wait(delay):
                self._arrived.clear()
                if deadline - time.monotonic() > ARRIVAL_TICK_MIN and self.tick(self._seq) is not None:
                    self._seq += 1
                    self.arrival_ticks += 1
        return False

    def run(self) -> None:
        period = 1.0 / self.config.control_hz
        self._seq, last_status, overruns = 0, 0.0, 0
        prev: float | None = None
        errors: list[float] = []  # |period - nominal| of the scheduled ticks since the last status [ms]
        deadline = time.monotonic()
        while self.node.running:
            t = self.tick(self._seq)
            if t is not None:
                self._seq += 1
                if prev is not None:
                    errors.append(round(abs(t - prev - period) * 1e3, 4))
                prev = t
                if t - last_status >= 0.1:  # status() copies the plan ahead: not every tick
                    last_status = t
                    st = self.executor.status()
                    st["counters"] = self.counters(st["counters"])
                    st["loop_overruns"] = overruns
                    st["loop"] = {"hz": self.config.control_hz, "period_error_ms": errors, "arrival_ticks": self.arrival_ticks}
                    errors = []
                    self.node.state = st["mode"]
                    self.status_pub.put(M.Status(self.node.name, t, st["mode"], st["counters"], st))
            deadline += period
            if time.monotonic() > deadline:  # overran a whole period: skip ahead, keep the grid
                overruns += 1
                deadline += period * np.ceil((time.monotonic() - deadline) / period)
            if not self.wait(deadline):
                break


def main(argv: list[str]) -> int:
    args = parse(argv)
    setup_logging(args.log_level, args.name or "executor")
    cfg = ExecutorConfig(control_hz=args.hz, merge=args.merge, watchdog_timeout=args.watchdog,
                         lookahead=args.lookahead, check_collisions=not args.no_collisions,
                         collision_eager=args.eager_collisions, table_lift=args.table_lift)
    sys.setswitchinterval(SWITCH_INTERVAL)
    node = Node.from_args(MANIFEST, args)
    node.install_signal_handlers()
    if args.realtime:  # the loop runs on this (main) thread; Zenoh's threads keep the default policy
        node.log.info("control loop scheduler: %s", request_realtime_priority())
    try:
        ExecutorNode(node, cfg, arrival_tick=not args.no_arrival_tick).run()
    finally:
        node.close()
    return 0
