"""Simulator node: a ``sim.make`` task paced in real time behind the same keys as the real rig.

Arm commands drive the simulated arms through ``robot.sim_arm.SimArm`` (the same Arm interface as
the real PiPER, e-stop included); arm states go out at ``--state-hz``, the three cameras plus the
privileged world state (for ``--policy expert:<task>``) at ``--fps``. Message stamps use this host's
monotonic clock, so a chunk computed from a frame can be aligned by the executor on the same host.
Episodes end on success or timeout; the result is published and (``--auto-reset``) the next seed
starts. ``sim/reset`` (queryable) switches task / seed on request.

``--hold-until-turn``: while the task says it is not the robot's turn (``TaskEnv.robot_turn``; in the
shell game until the game master lets go) the node asks for a hold on the ``hold`` key, and lifts it
when the turn comes; the executor then sets chunks aside and keeps the arms still, as ``streampi eval
--hold-until-turn`` does in lockstep. A hold is re-sent once a second, so a restarted executor learns
it; a release is sent once, at the turn (an operator's ``ctl hold`` meanwhile lasts until the next
change). The policy is not told: it still sees and caches those frames.
"""
from __future__ import annotations

import argparse
import queue
import threading
import time

import numpy as np

import sim as simlib
from nodes import messages as M
from nodes.node import Manifest, Node, Port, add_args, now, setup_logging
from robot.sim_arm import SimArm
from streampi.types import ARMS, CAMERAS, CONTROL_HZ

MANIFEST = Manifest(
    node="sim",
    doc="MuJoCo two-arm rig in real time: commands in; arm states, cameras, world state, episodes out",
    reads=(
        Port("arm_command", "joint + gripper targets per arm (applied through SimArm)"),
        Port("estop", "hold the simulated arms where they are (like the PiPER quick stop) until released"),
    ),
    writes=(
        Port("arm_state", "measured joints + gripper per arm at --state-hz"),
        Port("image", "the three rendered cameras at --fps, stamped at render time"),
        Port("world", "privileged world state for scripted experts, with each camera frame"),
        Port("episode", "episode result, published right after the reset that ends it"),
        Port("instruction", "the task's instruction, on reset and once a second"),
        Port("cache_reset", "a new episode started: the policy should forget the last one"),
        Port("hold", "--hold-until-turn: hold the arms until the task lets the robot act, then release"),
    ),
    serves=(Port("sim_reset", "reset to a task + seed; replies with the new episode's instruction"),),
)
MAX_LAG = 0.2  # [s] behind real time by more than this: skip ahead rather than fast-forward


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node sim", description=MANIFEST.doc))
    p.add_argument("--task", default="shell_game", choices=simlib.TASKS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--level", default=None, help="task level (see the task's docstring)")
    p.add_argument("--option", action="append", default=[], type=simlib.option_arg, metavar="KEY=VALUE",
                   help="task option for --task, as in `streampi record` (e.g. swaps=none)")
    p.add_argument("--image-size", type=int, default=96,
                   help="camera resolution; keep the one the policy was trained on (recordings: 96)")
    p.add_argument("--fps", type=float, default=CONTROL_HZ)
    p.add_argument("--state-hz", type=float, default=200.0)
    p.add_argument("--jpeg-quality", type=int, default=0, help="0 = raw RGB (same host); 1-100 = JPEG")
    p.add_argument("--auto-reset", action=argparse.BooleanOptionalAction, default=True,
                   help="start the next seed when an episode ends")
    p.add_argument("--reset-pause", type=float, default=1.0, help="seconds to keep simulating after the end")
    p.add_argument("--hold-until-turn", action=argparse.BooleanOptionalAction, default=False,
                   help="hold the arms (hold key) until the task lets the robot act (the shell game: the release)")
    return p.parse_args(argv)


def task_options(args: argparse.Namespace) -> dict:
    """``sim.make`` keyword arguments for ``--task`` from ``--level`` and ``--option KEY=VALUE``."""
    kw = dict(args.option)
    if args.level:
        kw["level"] = args.level
    return kw


class SimNode:
    def __init__(self, node: Node, args: argparse.Namespace) -> None:
        self.node, self.args = node, args
        self.env = None
        self.task, self.seed = args.task, args.seed
        self._commands: dict[str, np.ndarray] = {}
        self._estop: bool | None = None  # pending e-stop change for the loop
        self._lock = threading.Lock()
        self._requests: queue.Queue = queue.Queue()
        self.state_pubs = {a: node.publisher("arm_state", express=True, arm=a) for a in ARMS}
        self.image_pubs = {c: node.publisher("image", reliable=True, camera=c) for c in CAMERAS}
        self.world_pub = node.publisher("world", reliable=True)
        self.episode_pub = node.publisher("episode", reliable=True)
        self.instr_pub = node.publisher("instruction", reliable=True)
        self.reset_pub = node.publisher("cache_reset", reliable=True)
        self.hold_pub = node.publisher("hold", reliable=True) if args.hold_until_turn else None
        self.held: bool | None = None  # what the hold key last said (None: nothing yet)
        self.frame_seq = self.state_seq = 0
        self.ended: M.EpisodeResult | None = None
        self.ended_at = 0.0
        self.rtf = 1.0
        self.estopped = False
        self._load(self.task, self.seed)
        node.subscribe("arm_command", self.on_command)
        node.subscribe("estop", self.on_estop)
        node.serve("sim_reset", self.on_reset)
        node.info = lambda: {"task": self.task, "seed": self.seed, "sim_time": float(self.env.sim.time),
                             "real_time_factor": round(self.rtf, 3), "estop": self.estopped, "hold": self.held}

    # -- callbacks (Zenoh threads): hand over to the loop, MuJoCo is single-threaded

    def on_command(self, msg: M.JointCommand) -> None:
        with self._lock:
            self._commands[msg.arm] = msg.position

    def on_estop(self, msg: M.EStop) -> None:
        with self._lock:
            self._estop = msg.engaged

    def on_reset(self, req: M.SimReset) -> M.SimResetReply:
        done: queue.Queue = queue.Queue()
        self._requests.put((req, done))
        try:
            return done.get(timeout=20.0)
        except queue.Empty:
            return M.SimResetReply(False, req.task, req.seed or 0, error="the simulator loop did not answer")

    # -- episodes

    def _load(self, task: str, seed: int) -> None:
        if self.env is None or task != self.task:
            kw = task_options(self.args) if task == self.args.task else {}
            env = simlib.make(task, seed=seed, image_size=self.args.image_size, **kw)  # may refuse: keep the old
            if self.env is not None:
                self.env.close()
            self.env = env
            self.arms = SimArm.pair(self.env.sim, clock=now)
        self.task, self.seed = task, seed
        self.env.reset(seed=seed)
        for arm in self.arms:
            arm.resume()
            arm.enable()
            if self.estopped:  # an e-stop outlives the episode
                arm.estop()
        with self._lock:
            self._commands.clear()  # commands aimed at the previous episode's arms
        self.t0, self.sim_t0 = now(), float(self.env.sim.time)
        self.ended, self.last_instr = None, -1.0
        self.node.log.info("episode: %s seed %d: %s", task, seed, self.env.instruction)

    def _new_episode(self, task: str, seed: int, reason: str) -> None:
        prev = self.ended or M.EpisodeResult(self.task, self.seed, False, self._steps(), float(self.env.sim.time),
                                             now(), reason, self.env.outcome())
        self._load(task, seed)
        self._publish_state()
        if reason != "start":
            self.episode_pub.put(prev)
        self.instr_pub.put(M.Instruction(self.env.instruction, now(), "sim"))
        self.reset_pub.put(M.CacheReset(now(), f"sim reset: {task} seed {seed}"))
        self._publish_hold(again=True)
        self.last_instr = now()

    def _steps(self) -> int:
        return int(round(float(self.env.sim.time) * CONTROL_HZ))

    def _check_end(self) -> None:
        if self.ended is not None:
            return
        self.env.steps = self._steps()  # TaskEnv counts control steps; we drive env.sim directly
        success = bool(self.env.success())
        if success or self.env.sim.time >= self.env.episode_seconds:
            self.ended = M.EpisodeResult(self.task, self.seed, success, self._steps(), float(self.env.sim.time),
                                         now(), "success" if success else "timeout", self.env.outcome())
            self.ended_at = now()
            self.node.count("episodes")
            self.node.count("successes", int(success))
            self.node.log.info("episode %s seed %d ended: %s", self.task, self.seed, self.ended.reason)

    # -- publishing

    def _publish_hold(self, again: bool = False) -> None:
        """--hold-until-turn: the hold key follows ``env.robot_turn()``. Sent on a change, and ``again`` while held
        (a restarted executor learns it); a release is said once, so it does not undo an operator's `ctl hold`."""
        if self.hold_pub is None:
            return
        held = self.ended is None and not self.env.robot_turn()
        if held != self.held or (again and held):
            self.held = held
            self.hold_pub.put(M.Hold(held, now(), "sim", f"{self.task}: not the robot's turn" if held else ""))

    def _publish_state(self) -> None:
        t = now()
        for arm in self.arms:
            fb = arm.read()
            self.state_pubs[arm.name].put(M.JointState(arm.name, t, fb.position.astype(np.float32), None,
                                                       self.state_seq))
        self.state_seq += 1

    def _publish_frame(self) -> None:
        t = now()
        images = self.env.sim.render()
        q = self.args.jpeg_quality or None
        world = self.env.privileged()
        self.world_pub.put(M.WorldState(self.task, t, world, self.seed, self.frame_seq))
        for cam, img in images.items():
            self.image_pubs[cam].put(M.Image.from_array(cam, img, t, self.frame_seq, q))
        self.frame_seq += 1

    # -- loop

    def _apply_inputs(self) -> None:
        with self._lock:
            commands, self._commands = self._commands, {}
            estop, self._estop = self._estop, None
        if estop is True:
            self.estopped = True
            for arm in self.arms:
                arm.estop()
        elif estop is False:
            self.estopped = False
            for arm in self.arms:
                arm.resume()
                arm.enable()
        for name, q in commands.items():
            self.arms[ARMS.index(name)].command(q)

    def run(self) -> None:
        state_period, frame_period = 1.0 / self.args.state_hz, 1.0 / self.args.fps
        next_state = next_frame = now()
        self.instr_pub.put(M.Instruction(self.env.instruction, now(), "sim"))
        self.reset_pub.put(M.CacheReset(now(), f"sim start: {self.task} seed {self.seed}"))
        self._publish_hold(again=True)
        self.last_instr = now()
        self.node.state = "ok"
        while self.node.running:
            try:
                req, done = self._requests.get_nowait()
                try:
                    self._new_episode(req.task or self.task, self.seed + 1 if req.seed is None else req.seed, "reset")
                    done.put(M.SimResetReply(True, self.task, self.seed, self.env.instruction))
                except Exception as e:  # unknown task, bad level: report, keep the old episode running
                    done.put(M.SimResetReply(False, req.task, req.seed or 0, error=f"{type(e).__name__}: {e}"))
            except queue.Empty:
                pass
            self._apply_inputs()
            # physics follows the wall clock; after a long stall it skips ahead instead of racing
            target = self.sim_t0 + (now() - self.t0)
            behind = target - float(self.env.sim.time)
            if behind > MAX_LAG:
                self.node.count("lag_skips")
                self.t0 += behind - frame_period
                behind = frame_period
            if behind > 0:
                self.env.sim.advance(behind)
            wall = max(now() - self.t0, 1e-6)
            self.rtf = (float(self.env.sim.time) - self.sim_t0) / wall
            t = now()
            if t >= next_state:
                self._publish_state()
                next_state = max(next_state + state_period, t - state_period)
            if t >= next_frame:
                self._publish_frame()
                self._check_end()
                self._publish_hold()
                next_frame = max(next_frame + frame_period, t - frame_period)
            if t - self.last_instr >= 1.0:
                self.instr_pub.put(M.Instruction(self.env.instruction, t, "sim"))
                self._publish_hold(again=True)
                self.last_instr = t
            if self.ended is not None and self.args.auto_reset and t - self.ended_at >= self.args.reset_pause:
                self._new_episode(self.task, self.seed + 1, self.ended.reason)
            wake = min(next_state, next_frame) - now()
            if wake > 0:
                time.sleep(min(wake, 0.005))


def main(argv: list[str]) -> int:
    args = parse(argv)
    setup_logging(args.log_level, args.name or "sim")
    node = Node.from_args(MANIFEST, args)
    node.install_signal_handlers()
    try:
        SimNode(node, args).run()
    finally:
        node.close()
    return 0
