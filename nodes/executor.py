"""Executor node: ``robot.executor.ChunkExecutor`` at a fixed rate between chunk and arm keys.

Chunks are submitted with their arrival time on this host's clock (the clock the sim / camera
stamps observations with on the robot PC). Every tick publishes one command per arm; the
executor's own status goes out on ``executor/status`` at 10 Hz for the dashboard.
"""
from __future__ import annotations

import argparse
import collections
import threading

import numpy as np

from nodes import messages as M
from nodes.node import Manifest, Node, Port, Rate, add_args, now, setup_logging
from robot.executor import ChunkExecutor, ExecutorConfig
from robot.executor.timing import request_realtime_priority
from streampi.types import ARMS, STATE_DIM, arm_slice

MANIFEST = Manifest(
    node="executor",
    doc="runs ChunkExecutor at 200 Hz: chunks in, jerk-limited per-arm joint commands out",
    reads=(
        Port("chunk", "action chunks, submitted with their arrival time (stale/bad ones refused)"),
        Port("arm_state", "measured joints of both arms (start state, tracking error)"),
        Port("estop", "latch / release the executor's e-stop"),
        Port("episode", "an episode ended in sim: restart from the measured state (arms were reset)"),
    ),
    writes=(
        Port("arm_command", "joint + gripper targets per arm, every tick"),
        Port("executor_status", "ChunkExecutor.status(): mode, chunk in use, plan ahead, counters, 10 Hz"),
    ),
)
STATE_STALE = 0.25  # [s] arm state older than this is reported (commands continue from the plan)


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node executor", description=MANIFEST.doc))
    p.add_argument("--hz", type=float, default=200.0)
    p.add_argument("--merge", choices=("latest", "linear", "ensemble"), default="linear")
    p.add_argument("--watchdog", type=float, default=0.5, help="no fresh chunk for this long -> hold [s]")
    p.add_argument("--lookahead", type=float, default=0.0)
    p.add_argument("--no-collisions", action="store_true", help="skip arm-arm / arm-table checks of chunks")
    p.add_argument("--realtime", action="store_true",
                   help="run the control loop under SCHED_FIFO (needs CAP_SYS_NICE; refused -> default scheduler, logged)")
    return p.parse_args(argv)


class ExecutorNode:
    def __init__(self, node: Node, config: ExecutorConfig) -> None:
        self.node, self.config = node, config
        self.executor = ChunkExecutor(config)
        self._carried: collections.Counter = collections.Counter()  # counters of executors replaced at resets
        self._lock = threading.Lock()
        self._state = np.full(STATE_DIM, np.nan)
        self._state_at = {a: -1.0 for a in ARMS}
        self._restart = False
        self._chunk_ref: tuple[int, float] | None = None  # (policy seq, obs stamp) of the newest accepted chunk
        self.cmd_pubs = {a: node.publisher("arm_command", express=True, arm=a) for a in ARMS}
        self.status_pub = node.publisher("executor_status")
        node.subscribe("chunk", self.on_chunk)
        node.subscribe("arm_state", self.on_state)
        node.subscribe("estop", self.on_estop)
        node.subscribe("episode", self.on_episode)
        node.info = self.info

    def on_chunk(self, msg: M.Chunk) -> None:
        accepted = self.executor.submit(msg.to_chunk(), now=now())
        self.node.count("chunks_accepted" if accepted else "chunks_refused")
        if accepted:  # set after submit returns: a tick that reads it already plans with this chunk
            with self._lock:
                self._chunk_ref = (msg.seq, msg.timestamp)

    def on_state(self, msg: M.JointState) -> None:
        with self._lock:
            self._state[arm_slice(msg.arm)] = msg.position
            self._state_at[msg.arm] = now()

    def on_estop(self, msg: M.EStop) -> None:
        if msg.engaged:
            self.executor.estop(f"{msg.source or 'estop key'}: {msg.reason}".strip(": "))
        else:
            self.executor.reset_estop()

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
        return {"mode": st["mode"], "estop": st["estop"], "counters": self.counters(st["counters"]),
                "chunk": st["chunk"]}

    def run(self) -> None:
        rate, seq, last_status = Rate(self.config.control_hz), 0, 0.0
        while self.node.running:
            q = self.measured()
            if q is None:
                self.node.state = "waiting for arm state"
            else:
                with self._lock:
                    restart, self._restart = self._restart, False
                    if restart:
                        self._chunk_ref = None
                    ref = self._chunk_ref
                if restart:  # the sim reset the arms: start over from where they are now
                    old = self.executor
                    with self._lock:
                        self._carried.update(old.counters)
                    self.executor = ChunkExecutor(self.config)
                    if old.estopped:
                        self.executor.estop("kept across an episode reset")
                t = now()
                cmd = self.executor.tick(t, q)
                ref_seq, ref_stamp = ref if ref is not None else (None, None)
                for arm in ARMS:
                    self.cmd_pubs[arm].put(M.JointCommand(arm, t, cmd[arm_slice(arm)].astype(np.float32), seq,
                                                          chunk_seq=ref_seq, chunk_stamp=ref_stamp))
                seq += 1
                if t - last_status >= 0.1:  # status() copies the plan ahead: not every tick
                    last_status = t
                    st = self.executor.status()
                    st["counters"] = self.counters(st["counters"])
                    st["loop_overruns"] = rate.overruns
                    self.node.state = st["mode"]
                    self.status_pub.put(M.Status(self.node.name, t, st["mode"], st["counters"], st))
            if not rate.wait(self.node.stop_event):
                break


def main(argv: list[str]) -> int:
    args = parse(argv)
    setup_logging(args.log_level, args.name or "executor")
    cfg = ExecutorConfig(control_hz=args.hz, merge=args.merge, watchdog_timeout=args.watchdog,
                         lookahead=args.lookahead, check_collisions=not args.no_collisions)
    node = Node.from_args(MANIFEST, args)
    node.install_signal_handlers()
    if args.realtime:  # the loop runs on this (main) thread; Zenoh's threads keep the default policy
        node.log.info("control loop scheduler: %s", request_realtime_priority())
    try:
        ExecutorNode(node, cfg).run()
    finally:
        node.close()
    return 0
