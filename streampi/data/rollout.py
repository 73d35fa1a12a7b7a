"""One lockstep episode: simulator + a chunk source (scripted expert or policy) + the executor.

The same loop records demonstrations (``streampi record``) and evaluates policies
(``streampi eval``), so a policy sees at test time exactly the dynamics its data came from:
every ``δ`` frames the chunk source gets the newest observation and returns an ``ActionChunk``;
between frames the ``ChunkExecutor`` is ticked at its control rate and its commands drive the
physics. With ``executor=False`` the chunk's targets go straight to ``env.step`` instead.

Noise injection (``perturb_std > 0``, for recording, DART-style): the arms execute each chunk plus a
slowly varying joint offset while the recorded label stays the source's own chunk. A learned
policy never holds a pose exactly; demonstrations that only ever show the exact pose teach it to
read its own small drift as a decision. With the offsets the data shows the expert's labels
pulling the arms back from poses it never commanded.

A ``driver`` (DAgger-style, for recording): the arms execute the driver's chunks (a trained
policy's) while the labels still come from ``source`` (the expert), so the data covers the states
the policy itself reaches, each labelled with what the expert would do there.

Holding until the robot's turn (``hold_until_turn``): while the task says it is not the robot's turn
(``TaskEnv.robot_turn``: in the shell game, until the game master lets go), the arms hold their start pose
whatever the source or driver asks; the source is still called every δ frames, so a streaming policy still
caches those frames. Why: a policy that sees the ball may move the arms a little while it holds, differently for
each cup, and a single-frame policy can then read the answer off its own pose after the ball is hidden (session 37:
in DAgger episodes driven by T=5 models the arms' state at frames 6-14 told the cup in 54-61 % of episodes, chance
33 %; in the expert's, 31-35 %).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from robot.piper import params
from streampi.types import ARMS, CONTROL_HZ, ActionChunk, Observation, arm_slice

ChunkSource = Callable[[Observation], ActionChunk]
_LOWER, _UPPER = params.state_lower(), params.state_upper()


@dataclass(frozen=True)
class RolloutConfig:
    max_frames: int = 300
    interval: int = 5  # δ: frames between chunk requests
    jitter: tuple[int, int] | None = None  # draw δ ~ U{lo..hi} per request instead (test-time jitter)
    executor: bool = True
    control_hz: float = 200.0
    # The executor tracks its plan this far ahead of now: compensates the position servos' lag
    # (with 0 the scripted expert misses its shell-game grasps; 2 frames make it succeed).
    lookahead: float = 2.0 / CONTROL_HZ
    # Clip chunks to the joint / gripper limits before submitting: a learned policy overshoots
    # them slightly (e.g. gripper 0.08 m for "fully open"), which the executor would refuse.
    clip_to_limits: bool = True
    table_lift: float = 0.0  # [m] the executor's ExecutorConfig.table_lift (0 = refuse gripper-table knots)
    stop_on_success: bool = True
    extra_frames: int = 0  # frames kept after success (lets a recorded demo show the outcome)
    perturb_std: float = 0.0  # [rad] std of the executed offset per arm joint (0 = off); see the module doc
    perturb_gripper_std: float = 0.002  # [m] the same for each gripper (only with perturb_std > 0)
    perturb_corr: float = 0.8  # correlation of the offsets of successive chunks (AR(1): a slow drift)
    hold_until_turn: bool = False  # the arms hold their start pose until env.robot_turn() (see the module doc)


@dataclass
class RolloutResult:
    success: bool
    frames: int
    images: dict[str, list[np.ndarray]] = field(default_factory=dict)  # camera -> frames (if recorded)
    states: list[np.ndarray] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    chunk_times: list[float] = field(default_factory=list)  # seconds per chunk request
    rejected: int = 0
    table_lifts: int = 0  # knots the executor raised out of the table (RolloutConfig.table_lift)


@functools.lru_cache(maxsize=1)
def _collision_checker():
    """The executor's collision checker, loaded once per process: building it from the URDF costs about 50 ms, which
    every episode paid before (it holds no state between calls)."""
    from robot.executor.kin import TwoArmChecker

    return TwoArmChecker()


def perturbation_scale(cfg: RolloutConfig) -> np.ndarray:
    """(14,) std of the executed offset: ``perturb_std`` on arm joints, ``perturb_gripper_std`` on grippers."""
    scale = np.full(len(_LOWER), cfg.perturb_std)
    scale[[arm_slice(a).stop - 1 for a in ARMS]] = cfg.perturb_gripper_std
    return scale


def clip_to_limits(chunk: ActionChunk, cfg: RolloutConfig) -> ActionChunk:
    """Clip ``chunk``'s targets to the joint limits in place (when ``cfg.clip_to_limits``) and return it."""
    if cfg.clip_to_limits:
        chunk.actions = np.clip(chunk.actions, _LOWER, _UPPER).astype(np.float32)
    return chunk


def run_episode(env, source: ChunkSource, cfg: RolloutConfig, rng: np.random.Generator | None = None, record: bool = False,
                driver: ChunkSource | None = None) -> RolloutResult:
    """Run one episode from ``env.reset()``. ``record`` keeps every frame's images/state/label;
    ``driver`` moves the arms instead of ``source``, whose chunks stay the labels (see the module doc)."""
    import time

    rng = rng or np.random.default_rng(0)
    obs = env.reset()
    sim = env.sim
    executor = None
    if cfg.executor:
        from robot.executor import ChunkExecutor
        from robot.executor.config import ExecutorConfig

        executor = ChunkExecutor(ExecutorConfig(control_hz=cfg.control_hz, lookahead=cfg.lookahead, table_lift=cfg.table_lift),
                                 kinematics=_collision_checker())
        executor.tick(sim.time, sim.joint_state())
    result = RolloutResult(success=False, frames=0)
    if record:
        result.images = {cam: [] for cam in obs.images}
    t0 = sim.time
    chunk: ActionChunk | None = None
    chunk_start = 0
    next_request = 0
    success_at: int | None = None
    start_pose = np.asarray(obs.state, np.float32)  # (14,) what the arms hold until the robot's turn
    offset = np.zeros(len(_LOWER))  # (14,) executed minus labelled target (noise injection)
    scale = perturbation_scale(cfg) if cfg.perturb_std > 0 else None
    for f in range(cfg.max_frames):
        if f >= next_request:
            t = time.perf_counter()
            chunk = source(obs)
            result.chunk_times.append(time.perf_counter() - t)
            chunk_start = f
            clip_to_limits(chunk, cfg)
            executed = chunk if driver is None else clip_to_limits(driver(obs), cfg)
            if cfg.hold_until_turn and not env.robot_turn():
                executed = replace(executed, actions=np.tile(start_pose, (executed.horizon, 1)))
            if scale is not None:
                rho = cfg.perturb_corr
                offset = rho * offset + np.sqrt(1 - rho * rho) * scale * rng.standard_normal(len(scale))
                noisy = np.clip(executed.actions + offset, _LOWER, _UPPER).astype(np.float32)
                executed = replace(executed, actions=noisy)
            if executor is not None and not executor.submit(executed, now=sim.time):
                result.rejected += 1
            step = cfg.interval if cfg.jitter is None else int(rng.integers(cfg.jitter[0], cfg.jitter[1] + 1))
            next_request = f + step
        label = chunk.actions[min(f - chunk_start, chunk.horizon - 1)]
        if record:
            for cam, img in obs.images.items():
                result.images[cam].append(img)
            result.states.append(np.asarray(obs.state, np.float32))
            result.actions.append(np.asarray(label, np.float32))
        if executor is None:
            obs = env.step(executed.actions[min(f - chunk_start, executed.horizon - 1)])
        else:
            frame_end = t0 + (f + 1) / CONTROL_HZ
            while sim.time < frame_end - 1e-9:
                sim.set_command(executor.tick(sim.time, sim.joint_state()))
                sim.advance(1.0 / cfg.control_hz)
            obs = env.observation()
        result.frames = f + 1
        if success_at is None and env.success():
            success_at = f
            result.success = True
        if cfg.stop_on_success and success_at is not None and f - success_at >= cfg.extra_frames:
            break
    if executor is not None:
        result.table_lifts = executor.counters["table_lifts"]
    return result
