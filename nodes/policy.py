"""Policy node: the latest frame per camera + the latest arm states -> ``StreamPolicy.step`` every
δ camera frames -> action chunk and cache status.

    streampi node policy --policy checkpoints/shell_game --frames 5 --cache sliding --delta 3-7
    streampi node policy --policy expert:shell_game      # scripted expert, labelled as such
    streampi node policy --policy auto                   # a shipped checkpoint if any, else the expert

δ is fixed (``--delta 5``) or drawn from U{a..b} after every step (``--delta 3-7``, as the paper
deploys). A frame counts once every camera the policy consumes has delivered a new one
(``--wake views``, default: for the sim, the last view of a render), so a step never pairs a fresh
view with the previous render's other views (whose older stamp would then date the observation);
``--wake clock`` counts the ``--clock-camera``'s frames instead. A step is skipped, counted and reported when a camera's newest frame arrived more than
``--stale`` seconds ago. Expert mode runs ``sim`` experts on the privileged world state the sim
node publishes with every frame; its chunks and cache status carry ``expert:<task>`` so a demo is
never mistaken for the learned policy.
"""
from __future__ import annotations

import argparse
import os
import threading
from pathlib import Path

import numpy as np

from nodes import messages as M
from nodes.node import Manifest, Node, Port, add_args, now, setup_logging
from streampi.types import CAMERAS, CONTROL_HZ, STATE_DIM, ActionChunk, Observation, arm_slice

MANIFEST = Manifest(
    node="policy",
    doc="StreamPolicy (or a scripted expert) every δ frames: cameras + states in, action chunks out",
    reads=(
        Port("image", "latest frame per camera (model mode); a complete set of new views paces the steps"),
        Port("arm_state", "latest joints of both arms: the state in the prompt"),
        Port("world", "privileged world state (expert mode only); paces expert steps"),
        Port("instruction", "language instruction: the task's (source sim) or an operator's override"),
        Port("cache_reset", "flush the KV cache (new episode, operator button)"),
    ),
    writes=(
        Port("chunk", "the action chunk of each step, stamped with its observation's capture time"),
        Port("cache_status", "which frames the KV cache holds, after each step and at 2 Hz"),
    ),
)
REPO = Path(__file__).resolve().parents[1]
# Where `--policy auto` looks for a trained checkpoint (a directory with model.safetensors).
CHECKPOINT_CANDIDATES = ("checkpoints/shell_game", "checkpoints/default")


def find_checkpoint() -> Path | None:
    env = os.environ.get("STREAMPI_CHECKPOINT")
    for c in ([env] if env else []) + [str(REPO / c) for c in CHECKPOINT_CANDIDATES]:
        if c and (Path(c) / "model.safetensors").is_file():
            return Path(c)
    return None


def parse_delta(text: str) -> tuple[int, int]:
    lo, _, hi = str(text).partition("-")
    a, b = int(lo), int(hi or lo)
    if not 1 <= a <= b:
        raise argparse.ArgumentTypeError(f"--delta must be N or A-B with 1 <= A <= B, got {text!r}")
    return a, b


def parse(argv: list[str]) -> argparse.Namespace:
    p = add_args(argparse.ArgumentParser(prog="streampi node policy", description=MANIFEST.doc))
    p.add_argument("--policy", default="auto", help="checkpoint dir, expert:<task>, or auto")
    p.add_argument("--task", default="shell_game", help="expert task for --policy auto without a checkpoint")
    p.add_argument("--frames", type=int, default=5, help="T: units in the KV cache")
    p.add_argument("--cache", choices=("tumbling", "sliding"), default="tumbling")
    p.add_argument("--mode", choices=("stream", "recompute"), default="stream")
    p.add_argument("--delta", type=parse_delta, default=(5, 5), help="step every N frames, or A-B (uniform)")
    p.add_argument("--stale", type=float, default=0.5, help="skip a step if a camera is older than this [s]")
    p.add_argument("--wake", choices=("views", "clock"), default="views",
                   help="a frame counts when every consumed camera has a new one (views) or on --clock-camera's")
    p.add_argument("--clock-camera", choices=CAMERAS, default="front")
    p.add_argument("--horizon", type=int, default=50, help="expert chunk length (model: its own)")
    p.add_argument("--instruction", default="", help="instruction until one arrives on the key")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's default)")
    p.add_argument("--cpu", type=int, default=-1,
                   help="keep the stepping thread on this CPU (-1: let the OS move it); see pin_thread")
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args(argv)


def pin_thread(cpu: int, log) -> bool:
    """Keep the calling thread on one CPU (Linux). A step streams the model's weights and KV cache
    through the core's caches; when the OS moves the thread to the other core after each idle
    wait, a step can start cold (bench e2e, delta 3, a quiet minute: step p50 65 ms unpinned, 49 ms
    pinned) -- but a pinned thread cannot flee another busy process on its core, so this is for a
    machine whose cores the stack owns. Zenoh's threads stay unpinned. False (and a warning) where
    the OS refuses."""
    if cpu < 0:
        return False
    try:
        os.sched_setaffinity(0, {cpu})  # 0 = the calling thread
        return True
    except (AttributeError, OSError, ValueError) as e:
        log.warning("cannot pin the policy thread to CPU %d: %s", cpu, e)
        return False


class Runner:
    """What the node steps: ``step(obs, world) -> ActionChunk``, ``reset()``, ``cache_status()``."""

    label = "policy"
    needs_images = True
    cameras: tuple[str, ...] = CAMERAS  # the views the runner consumes

    def step(self, obs: Observation | None, world: M.WorldState | None) -> ActionChunk:
        raise NotImplementedError

    def reset(self) -> None: ...

    def set_instruction(self, operator: str) -> None:
        """An operator instruction arrived ("" = cleared); runners that override obs.instruction use it."""

    def cache_status(self) -> dict:
        raise NotImplementedError


class ModelRunner(Runner):
    """A checkpoint configured as it was trained (``streampi.evaluate.load_policy``: its views and its
    training instruction, which an operator instruction overrides until cleared)."""

    def __init__(self, path: Path, args: argparse.Namespace) -> None:
        from streampi.evaluate import load_policy, trained_instruction

        self.trained = trained_instruction(str(path))
        self.policy = load_policy(str(path), device=args.device, frames=args.frames, cache=args.cache,
                                  mode=args.mode, seed=args.seed)
        self.label = f"policy:{path.name}"
        self.cameras = tuple(self.policy.cameras)

    def step(self, obs, world):
        return self.policy.step(obs)

    def reset(self):
        self.policy.reset()

    def set_instruction(self, operator: str) -> None:
        self.policy.set_instruction(operator or self.trained)

    def cache_status(self):
        return self.policy.cache_status()


class ExpertRunner(Runner):
    """A scripted expert driven by the sim's privileged state (demos before a checkpoint exists)."""

    needs_images = False

    def __init__(self, task: str, horizon: int) -> None:
        self.horizon = horizon
        self._build(task)

    def _build(self, task: str) -> None:
        import sim

        env = sim.make(task)  # only to get the task's expert; its simulator is not stepped
        self.expert, self.task = env.expert(), task
        env.close()
        self.label = f"expert:{task}"
        self.steps = 0

    def step(self, obs, world):
        if world.task != self.task:  # the sim switched task
            self._build(world.task)
        actions = self.expert.act(world.data, self.horizon)  # first action is for world time + 1/30 s
        self.steps += 1
        return ActionChunk(actions.astype(np.float32), world.timestamp + 1.0 / CONTROL_HZ, source=self.label)

    def reset(self):
        self.expert.reset()

    def cache_status(self):
        return {"policy": self.label, "frames": 0, "capacity": 0, "entries": [], "cache": "none (scripted expert)",
                "steps": self.steps}


class PolicyNode:
    def __init__(self, node: Node, runner: Runner, args: argparse.Namespace) -> None:
        self.node, self.runner, self.args = node, runner, args
        self.rng = np.random.default_rng(args.seed)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self.images: dict[str, tuple[M.Image, float]] = {}  # camera -> (message, arrival time)
        self.frame_arrival = 0.0  # arrival time of the newest view of the last observation
        self.fresh: set[str] = set()  # cameras with a frame since the last counted frame (--wake views)
        self.state = np.full(STATE_DIM, np.nan, np.float32)
        self.world: tuple[M.WorldState, float] | None = None
        self.instruction = {"sim": "", "operator": ""}
        self.default_instruction = args.instruction
        self._applied_operator = ""  # the operator instruction the runner was last told about
        self._reset = False
        self.frames_since = 0
        self.delta = self._draw_delta()
        self.seq = 0
        self.last_skip = ""
        self.chunk_pub = node.publisher("chunk", reliable=True)
        self.cache_pub = node.publisher("cache_status")
        if runner.needs_images:
            node.subscribe("image", self.on_image)
        else:
            node.subscribe("world", self.on_world)
        node.subscribe("arm_state", self.on_state)
        node.subscribe("instruction", self.on_instruction)
        node.subscribe("cache_reset", self.on_cache_reset)
        node.info = lambda: {"policy": runner.label, "delta": list(args.delta), "steps": self.seq,
                             "last_skip": self.last_skip, "instruction": self.current_instruction()}

    def _draw_delta(self) -> int:
        a, b = self.args.delta
        return int(self.rng.integers(a, b + 1))

    # -- callbacks

    def _tick(self) -> None:
        with self._lock:
            self.frames_since += 1
            due = self.frames_since >= self.delta
        if due:
            self._wake.set()

    def on_image(self, msg: M.Image) -> None:
        with self._lock:
            self.images[msg.camera] = (msg, now())
            if self.args.wake == "clock":
                counted = msg.camera == self.args.clock_camera
            else:
                self.fresh.add(msg.camera)
                counted = self.fresh.issuperset(self.runner.cameras)
                if counted:
                    self.fresh.clear()
        if counted:
            self._tick()

    def on_world(self, msg: M.WorldState) -> None:
        with self._lock:
            self.world = (msg, now())
        self._tick()

    def on_state(self, msg: M.JointState) -> None:
        with self._lock:
            self.state[arm_slice(msg.arm)] = msg.position

    def on_instruction(self, msg: M.Instruction) -> None:
        with self._lock:
            self.instruction["sim" if msg.source == "sim" else "operator"] = msg.text

    def on_cache_reset(self, msg: M.CacheReset) -> None:
        with self._lock:
            self._reset = True
        self.node.count("cache_resets")

    def current_instruction(self) -> str:
        return self.instruction["operator"] or self.instruction["sim"] or self.default_instruction

    # -- stepping

    def _observation(self) -> tuple[Observation | None, M.WorldState | None, str]:
        """What to step on, or a reason to skip."""
        t = now()
        with self._lock:
            state = self.state.copy()
            images = dict(self.images)
            world = self.world
        if np.isnan(state).any():
            return None, None, "no arm state yet"
        if not self.runner.needs_images:
            if world is None or t - world[1] > self.args.stale:
                return None, None, "world state stale"
            return None, world[0], ""
        cams = self.runner.cameras
        for cam in cams:
            if cam not in images:
                return None, None, f"no frame from camera {cam}"
            if t - images[cam][1] > self.args.stale:
                return None, None, f"camera {cam} stale ({t - images[cam][1]:.2f} s)"
        try:
            pixels = {cam: images[cam][0].to_array() for cam in cams}
        except M.DecodeError as e:
            self.node.rejects.add("image", str(e))
            return None, None, "undecodable frame"
        stamp = min(images[cam][0].timestamp for cam in cams)  # the oldest view bounds the age
        self.frame_arrival = max(images[cam][1] for cam in cams)  # when the last view used came in
        return Observation(pixels, state, self.current_instruction(), stamp), None, ""

    def step_once(self) -> bool:
        with self._lock:
            reset, self._reset = self._reset, False
            self.frames_since = 0
            operator = self.instruction["operator"]
        if reset:
            self.runner.reset()
        if operator != self._applied_operator:
            self._applied_operator = operator
            try:
                self.runner.set_instruction(operator)
            except ValueError as e:  # e.g. longer than the model's prompt: keep the previous one
                self.node.count("instructions_refused")
                self.node.log.warning("instruction refused: %s", e)
        obs, world, why = self._observation()
        if why:
            self.node.count("skipped_steps")
            if why != self.last_skip:
                self.node.log.warning("skipping a step: %s", why)
            self.last_skip, self.node.state = why, f"waiting: {why}"
            return False
        t0 = now()
        try:
            chunk = self.runner.step(obs, world)
        except ValueError as e:  # an observation the model refuses (e.g. a prompt too long): skip, report
            self.node.count("step_errors")
            why = f"step refused: {e}"
            if why != self.last_skip:
                self.node.log.error("%s", why)
            self.last_skip, self.node.state = why, f"error: {e}"[:200]
            return False
        t = now()
        chunk.timings["node_step_s"] = t - t0
        chunk.timings["obs_age_s"] = t - chunk.timestamp  # capture -> chunk ready
        if obs is not None:  # capture -> last view received -> step start: where the wait goes
            chunk.timings["capture_to_receive_s"] = self.frame_arrival - obs.timestamp
            chunk.timings["receive_to_step_s"] = t0 - self.frame_arrival
        self.chunk_pub.put(M.Chunk.from_chunk(chunk, self.seq, sent=t))
        self.cache_pub.put(M.CacheStatus.from_status(self.runner.cache_status(), t))
        self.seq += 1
        self.delta = self._draw_delta()
        self.last_skip, self.node.state = "", "ok"
        self.node.count("steps")
        return True

    def run(self) -> None:
        pin_thread(self.args.cpu, self.node.log)
        last_cache = 0.0
        while self.node.running:
            if self._wake.wait(0.25):
                self._wake.clear()
                self.step_once()
            else:  # nothing is arriving: say why no step happens
                _, _, why = self._observation()
                if why:
                    if why != self.last_skip:
                        self.node.log.warning("waiting: %s", why)
                    self.last_skip, self.node.state = why, f"waiting: {why}"
            if now() - last_cache >= 0.5:
                last_cache = now()
                self.cache_pub.put(M.CacheStatus.from_status(self.runner.cache_status(), last_cache))


def make_runner(args: argparse.Namespace, log) -> Runner:
    spec = args.policy
    if spec == "auto":
        ckpt = find_checkpoint()
        if ckpt is None:
            log.warning("no trained checkpoint found (%s): running the scripted expert for %s, labelled expert:%s",
                        ", ".join(CHECKPOINT_CANDIDATES), args.task, args.task)
            return ExpertRunner(args.task, args.horizon)
        spec = str(ckpt)
    if spec.startswith("expert:"):
        return ExpertRunner(spec.split(":", 1)[1], args.horizon)
    return ModelRunner(Path(spec), args)


def main(argv: list[str]) -> int:
    args = parse(argv)
    setup_logging(args.log_level, args.name or "policy")
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    node = Node.from_args(MANIFEST, args)
    try:
        runner = make_runner(args, node.log)  # loading a model can take seconds: Ctrl-C interrupts it
        node.install_signal_handlers()
        node.log.info("running %s", runner.label)
        PolicyNode(node, runner, args).run()
    except KeyboardInterrupt:
        node.log.info("interrupted while starting")
    finally:
        node.close()
    return 0
