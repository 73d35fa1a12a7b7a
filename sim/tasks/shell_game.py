"""Shell game (memory): a ball is shown under one of three identical cups, the cups cover it and
are shuffled by 1-2 swaps, then the robot picks up the cup that holds it.

Patterns (the paper's Table, ``A->B``: the cup holding the ball moves from slot A to slot B; slots
L, M, R are the robot's left, middle, right): see ``PATTERNS``. Chance = 1/3.

Timeline at 30 Hz (frame f = t * 30; the cups are moved by a scripted game master, the arms hold
the ready pose until the decision):
  f 0-9    cups hover 9 cm above their slots, the ball is visible under one of them (the cue);
  f 9-12   the cups come down and cover it (at f 10 the ball is still in full view, the cup
           6.8 cm above the table); from f 12 on the ball is never visible;
  f 12+7k  swap k (7 frames, 0.23 s): the two cups trade places along opposite arcs (the one moving
           to the robot's right passes in front), at constant angular speed so every in-between
           frame shows which pair moves;
  release  = f 12 + 7 * swaps: the game master lets go, the expert may use the answer from now on.
Window coverage: at decision time a model must still see a cue frame (f <= 10) and one in-between
frame of every swap (swap k has 6 of them, f 13+7k .. 18+7k, so a gap <= 6 between history frames
always lands in it; a gap of 7 misses it exactly when two history frames fall on 12+7k and
19+7k: a window 7 apart ending at f 19, 26, 33, ... (19, 12, 5, 0) holds none of swap 0's).
1 swap: release at f 19, needs a span of >= 9 frames; 2 swaps: release at f 26, needs >= 16.
A T=5 window at delta ~ U{3..7} spans 12-28 frames: it always reaches the cue of 1-swap episodes
and reaches that of 2-swap ones when the four gaps add up to >= 16 (94.4 % of draws; always at a
fixed delta = 5, span 20). A single frame (T=1) at decision time sees three identical covered
cups: chance.

Hidden-state hygiene: cups are identical and opaque, the ball does not collide with anything (it
is a mocap marker the game master keeps under its cup, so it cannot push a cup), the expert's arms
hold the same pose whatever the answer (a learned policy's need not, unless the rollout holds them:
``hold_until_turn``, with ``robot_turn`` true from the release on), and the robot state carries
nothing about it: the frames from
f 12 to the release are pixel-identical for every ball position under the same pair sequence
(tests/test_sim_shell_game.py). The expert builds its plan only once ``phase == "decide"``.

Levels: ``lift`` (default; success = the right cup is >= 5 cm up and no other cup is lifted) and
``touch`` (success = an arm touched the right cup and has touched no other one).
Swap sets: ``paper`` (the 15 patterns, default), ``none`` (no shuffle, like MIKASA-Robo's ShellGame), ``easy`` (0-1 swaps: 3 + 6 patterns, for a
curriculum), ``all`` (0-2 swaps, 18 patterns).
"""
from __future__ import annotations

import math

import numpy as np

from sim import experts as E
from sim.tasks.base import OBJ_BITS, TaskEnv, free_body

SLOT_NAMES = ("L", "M", "R")
SLOT_X = 0.30
SLOT_Y = (0.13, 0.0, -0.13)  # L (robot's left, +y), M, R
CUP_RADIUS = 0.028
CUP_HEIGHT = 0.075
CUP_MASS = 0.03
BALL_RADIUS = 0.025  # nearly the cup radius: a cue a 96 px, 9-token view still resolves (at 0.018 it was ~4 px)
HOVER = 0.09  # cup bottom height while the ball is shown [m]
ARC_DEPTH = 0.075  # how far the swapping cups move towards / away from the robot [m]
FPS = 30.0
CUE_FRAMES = 9
LOWER_FRAMES = 3
SWAP_FRAMES = 7
COVERED_FRAME = CUE_FRAMES + LOWER_FRAMES

PATTERNS_1 = ("L-M", "L-R", "M-L", "M-R", "R-M", "R-L")
PATTERNS_2 = ("L-M-R", "L-M-L", "L-R-M", "M-L-M", "M-R-M", "M-L-R", "R-M-R", "R-L-M", "R-L-R")
PATTERNS = PATTERNS_1 + PATTERNS_2  # the paper's 15
SWAP_SETS = {"paper": PATTERNS, "none": ("L", "M", "R"), "easy": ("L", "M", "R") + PATTERNS_1, "all": ("L", "M", "R") + PATTERNS}


def parse_pattern(p: str) -> tuple[int, list[tuple[int, int]]]:
    """"L-M-R" -> (start slot 0, swaps [(0, 1), (1, 2)])."""
    slots = [SLOT_NAMES.index(s) for s in p.split("-")]
    return slots[0], list(zip(slots[:-1], slots[1:]))


def release_time(n_swaps: int) -> float:
    return (COVERED_FRAME + SWAP_FRAMES * n_swaps) / FPS


def cup_positions(t: float, pairs: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Game-master schedule: ((3, 3) cup centres, (3,) slot of each cup) at time ``t``.

    Cup i starts at slot i; ``slot_of`` is where each cup is after the swaps completed by ``t``.
    Only the pair sequence matters, never where the ball is.
    """
    slots = np.array([[SLOT_X, y, CUP_HEIGHT / 2] for y in SLOT_Y])
    slot_of = np.arange(3)
    f = t * FPS
    if f < COVERED_FRAME:
        pos = slots.copy()
        s = np.clip((f - CUE_FRAMES) / LOWER_FRAMES, 0.0, 1.0)
        pos[:, 2] += HOVER * 0.5 * (1 + math.cos(math.pi * s))
        return pos, slot_of
    moving: dict[int, np.ndarray] = {}
    for k, (a, b) in enumerate(pairs):
        s = float(np.clip((f - COVERED_FRAME - SWAP_FRAMES * k) / SWAP_FRAMES, 0.0, 1.0))
        if s <= 0.0:
            break
        ca, cb = int(np.flatnonzero(slot_of == a)[0]), int(np.flatnonzero(slot_of == b)[0])
        if s >= 1.0:
            slot_of[ca], slot_of[cb] = b, a
            continue
        mid, half = (slots[a] + slots[b]) / 2, (slots[a] - slots[b]) / 2
        ang = math.pi * s
        front = 1.0 if SLOT_Y[b] < SLOT_Y[a] else -1.0  # the cup moving right (-y) passes in front (+x)
        bow = np.array([front * ARC_DEPTH * math.sin(ang), 0.0, 0.0])
        moving = {ca: mid + half * math.cos(ang) + bow, cb: mid - half * math.cos(ang) - bow}
        break
    pos = slots[slot_of].copy()
    for c, p in moving.items():
        pos[c] = p
    return pos, slot_of


class ShellGame(TaskEnv):
    name = "shell_game"
    instruction = "Pick up the cup that contains the hidden object after the shuffles."
    episode_seconds = 4.5
    levels = ("lift", "touch")

    def __init__(self, seed: int = 0, image_size: int = 96, level: str | None = None, swaps: str = "paper"):
        if swaps not in SWAP_SETS:
            raise ValueError(f"shell_game: swaps must be one of {tuple(SWAP_SETS)}, got {swaps!r}")
        self.swap_set = SWAP_SETS[swaps]
        super().__init__(seed, image_size, level)
        self._cup_geoms = self.named_geoms(*(f"cup{i}_body" for i in range(3)))
        self.pattern, self.start_slot, self.pairs = "L", 0, []
        self.touched = np.zeros(3, bool)

    def objects_xml(self) -> str:
        h = CUP_HEIGHT / 2
        cups = []
        for i in range(3):
            geoms = (f'<geom name="cup{i}_body" type="cylinder" size="{CUP_RADIUS} {h}" rgba="0.85 0.86 0.88 1" '
                     f'mass="{CUP_MASS}" friction="1.5 0.02 0.001" condim="4" {OBJ_BITS}/>'
                     f'<geom name="cup{i}_band" type="cylinder" size="{CUP_RADIUS + 0.002} 0.006" pos="0 0 {-h + 0.006}" '
                     f'rgba="0.2 0.35 0.75 1" contype="0" conaffinity="0" mass="0.001"/>')
            cups.append(free_body(f"cup{i}", geoms, (SLOT_X, SLOT_Y[i], h)))
        ball = (f'<body name="ball" mocap="true" pos="{SLOT_X} 0 {BALL_RADIUS}"><geom name="ball" type="sphere" '
                f'size="{BALL_RADIUS}" rgba="0.9 0.15 0.1 1" contype="0" conaffinity="0"/></body>')
        return "\n".join(cups) + ball

    # --- episode ---------------------------------------------------------------------------------
    def _randomize(self, rng: np.random.Generator, options: dict) -> None:
        self.pattern = options.get("pattern") or str(rng.choice(self.swap_set))
        self.start_slot, self.pairs = parse_pattern(self.pattern)
        if "start" in options:  # tests: same pair sequence, ball under another cup
            self.start_slot = int(options["start"])
        if "pairs" in options:
            self.pairs = [tuple(p) for p in options["pairs"]]
        self.release = release_time(len(self.pairs))
        self.touched[:] = False
        self._apply_schedule(0.0)

    def _apply_schedule(self, t: float) -> None:
        pos, _ = cup_positions(t, self.pairs)
        for i in range(3):
            self.set_free_pose(f"cup{i}", pos[i])
        ball_cup = self.start_slot  # cup i starts at slot i
        self.sim.data.mocap_pos[0] = [pos[ball_cup, 0], pos[ball_cup, 1], BALL_RADIUS]

    def _pre_step(self, sim) -> None:
        if sim.time < self.release - 1e-9:
            self._apply_schedule(sim.time)
        else:
            self.touched |= self.arm_contacts(self._cup_geoms)

    def phase(self) -> str:
        t = self.sim.time
        return "cue" if t * FPS < COVERED_FRAME else "shuffle" if t < self.release - 1e-9 else "decide"

    def robot_turn(self) -> bool:
        return self.phase() == "decide"

    def cup_pos(self) -> np.ndarray:
        return np.stack([self.sim.body_pos(f"cup{i}") for i in range(3)])

    @property
    def answer(self) -> int:
        """Index of the cup body that holds the ball (cup i starts at slot i)."""
        return self.start_slot

    def success(self) -> bool:
        z = self.cup_pos()[:, 2] - CUP_HEIGHT / 2
        others = [i for i in range(3) if i != self.answer]
        if self.level == "touch":
            return bool(self.touched[self.answer] and not self.touched[others].any())
        return bool(z[self.answer] > 0.05 and np.all(z[others] < 0.02))

    def task_state(self) -> dict:
        return {"phase": self.phase(), "release_time": self.release, "pattern": self.pattern,
                "cups": self.cup_pos().tolist(), "ball": self.sim.data.mocap_pos[0].tolist(),
                "answer": int(self.answer), "touched": self.touched.tolist()}

    def outcome(self) -> dict:
        return {"touched": [bool(t) for t in self.touched], "answer": int(self.answer)}  # motor competence vs memory

    def expert(self) -> "ShellGameExpert":
        return ShellGameExpert(self.level)


class ShellGameExpert(E.Expert):
    """Waits (ready pose) until the game master lets go, then goes for the cup with the ball."""

    task = "shell_game"

    def __init__(self, level: str = "lift"):
        super().__init__()
        self.level = level

    def update(self, priv: dict) -> None:
        if self.plan is not None or priv["phase"] != "decide":
            return  # the answer may be used only after it is hidden and the shuffle is over
        cx, cy, _ = priv["cups"][priv["answer"]]
        arm = E.arm_for(cy)
        q0 = E.ready_q14()
        seed = q0[E.arm_slice(arm)][:6]
        top = CUP_HEIGHT
        # pads vertical across the cup, orientation fixed from here on: straight-line moves only,
        # so a lagging arm (e.g. behind the executor's smoothing) cannot swing into a cup
        gripper = E.CLOSED if self.level == "touch" else E.OPEN
        above = E.across_grasp(arm, [cx, cy, top + 0.06], E.side_grasp_dir(arm, [cx, cy]), seed)
        plan = E.Keyframes().add(priv["time"], q0).then(0.8, E.with_arm(q0, arm, above, gripper))
        if self.level == "touch":
            # fingertips (22 mm beyond the grasp point) press 5 mm into the top
            for q in E.line(arm, above, [0, 0, 0.022 - 0.005 - 0.06], 3):
                plan.then(0.15, E.with_arm(q0, arm, q, E.CLOSED))
        else:
            down = E.line(arm, above, [0, 0, -0.09], 4)  # grasp point 3 cm below the top
            for q in down:
                plan.then(0.15, E.with_arm(q0, arm, q, E.OPEN))
            plan.then(0.4, E.with_arm(q0, arm, down[-1], E.CLOSED))
            for q in E.line(arm, down[-1], [0, 0, 0.10], 3):
                plan.then(0.2, E.with_arm(q0, arm, q, E.CLOSED))
        self.plan = plan
