"""Pen into bottle (precision + memory): move the pen from one bottle into the other one.

Two identical narrow bottles stand on the table, the pen stands in one of them. Patterns (the
paper's): ``M-F`` middle bottle -> far-right bottle, ``M-M`` left -> right (both in the middle
row), ``F-M`` far-right -> middle. M-F and F-M use the same two places in opposite directions, so
a frame with the pen in the far-right bottle is the end of M-F and the start of F-M: only memory
tells a policy whether it is done. Bottles get up to 1 cm of jitter.

Precision: the bottle's opening leaves 6 mm of play around the pen. Success (physical): the pen
stands released in the target bottle (its lower end inside the bottle, below the rim, within the
opening) and has stayed so for ``SETTLE`` seconds, so a policy that pulls the pen out again right
after inserting it does not count.
"""
from __future__ import annotations

from functools import cached_property

import numpy as np

from sim import experts as E
from sim.tasks.base import OBJ_BITS, TaskEnv, free_body
from sim.tasks.cup_sleeve import ring_geoms

BOTTLE_INNER = 0.015
BOTTLE_WALL = 0.004
BOTTLE_HEIGHT = 0.055
BOTTLE_FLOOR = 0.004
BOTTLE_SEGMENTS = 12
PEN_RADIUS = 0.009  # a marker pen
PEN_HALF = 0.048  # capsule half-length: total length 0.11 m
PEN_MASS = 0.01
PLACES = {"L": (0.27, 0.08), "M": (0.30, 0.0), "R": (0.27, -0.08), "F": (0.40, -0.10)}
PATTERNS = {"M-F": ("M", "F"), "M-M": ("L", "R"), "F-M": ("F", "M")}
JITTER = 0.01
SETTLE = 1.0  # [s] the pen must rest released in the target this long


class PenBottle(TaskEnv):
    name = "pen_bottle"
    instruction = "Insert the pen from one bottle into another bottle."
    episode_seconds = 8.0
    levels = ("insert",)

    def objects_xml(self) -> str:
        bottles = []
        for i in range(2):
            g = ring_geoms(f"bottle{i}", BOTTLE_INNER, BOTTLE_WALL, BOTTLE_HEIGHT, BOTTLE_SEGMENTS, "0.35 0.55 0.75 1")
            g += (f'<geom name="bottle{i}_floor" type="cylinder" size="{BOTTLE_INNER + BOTTLE_WALL} {BOTTLE_FLOOR / 2}" '
                  f'pos="0 0 {BOTTLE_FLOOR / 2}" rgba="0.35 0.55 0.75 1" {OBJ_BITS}/>')
            bottles.append(f'<body name="bottle{i}" mocap="true" pos="0.3 {0.1 * i} 0">{g}</body>')
        pen = (f'<geom name="pen" type="capsule" size="{PEN_RADIUS} {PEN_HALF}" mass="{PEN_MASS}" condim="4" '
               f'friction="1.5 0.05 0.001" rgba="0.85 0.2 0.2 1" {OBJ_BITS}/>')
        return "\n".join(bottles) + free_body("pen", pen, (0.3, 0.0, 0.1))

    def _randomize(self, rng: np.random.Generator, options: dict) -> None:
        self.pattern = options.get("pattern") or str(rng.choice(list(PATTERNS)))
        src, dst = PATTERNS[self.pattern]
        self.bottles = np.array([np.array(PLACES[p]) + rng.uniform(-JITTER, JITTER, 2) for p in (src, dst)])
        for i in range(2):
            self.sim.data.mocap_pos[i] = [*self.bottles[i], 0.0]
        self.set_free_pose("pen", [*self.bottles[0], BOTTLE_FLOOR + PEN_HALF + PEN_RADIUS])
        self._settled_since = None
        # how far a failed episode got (outcome()); updated with the success bookkeeping
        self.touched = self.out_of_source = self.inserted = self.released_in = self.left_after_release = False
        self.closest_to_target = float("inf")  # [m] pen's lower end to the target's axis, near its rim

    def pen_ends(self) -> tuple[np.ndarray, np.ndarray]:
        """(bottom, top) world positions of the pen's axis ends."""
        p = self.sim.body_pos("pen")
        axis = self.sim.data.body("pen").xmat.reshape(3, 3)[:, 2]
        if axis[2] < 0:
            axis = -axis
        return p - axis * PEN_HALF, p + axis * PEN_HALF

    def _end_in(self, bottom: np.ndarray, i: int) -> bool:
        """Whether a pen whose lower end is at ``bottom`` stands in bottle ``i``."""
        return bool(np.linalg.norm(bottom[:2] - self.bottles[i]) < BOTTLE_INNER and bottom[2] < BOTTLE_HEIGHT - 0.02)

    def _pre_step(self, sim) -> None:
        if sim.physics_steps % 10:  # bookkeeping at 50 Hz is plenty
            return
        held = bool(self.arm_contacts(self._pen_geom)[0])
        bottom, _ = self.pen_ends()
        inside = self._end_in(bottom, 1)
        self.touched |= held
        self.out_of_source |= bool(bottom[2] > BOTTLE_HEIGHT)
        if bottom[2] < BOTTLE_HEIGHT + 0.03:
            self.closest_to_target = min(self.closest_to_target, float(np.linalg.norm(bottom[:2] - self.bottles[1])))
        self.inserted |= inside
        self.left_after_release |= self.released_in and not inside  # the end of M-F looks like the start of F-M
        self.released_in |= inside and not held
        ok = inside and not held
        if not ok:
            self._settled_since = None
        elif self._settled_since is None:
            self._settled_since = sim.time

    @cached_property
    def _pen_geom(self) -> np.ndarray:
        return self.named_geoms("pen")

    def success(self) -> bool:
        return self._settled_since is not None and self.sim.time - self._settled_since >= SETTLE

    def task_state(self) -> dict:
        bottom, top = self.pen_ends()
        return {"pattern": self.pattern, "source": [*self.bottles[0].tolist(), 0.0],
                "target": [*self.bottles[1].tolist(), 0.0], "pen": self.sim.body_pos("pen").tolist(),
                "pen_bottom": bottom.tolist(), "pen_top": top.tolist()}

    def outcome(self) -> dict:
        return {"touched_pen": self.touched, "pen_out": self.out_of_source,
                "closest_cm": round(100 * self.closest_to_target, 1), "inserted": self.inserted,
                "released_in": self.released_in, "left_after_release": self.left_after_release}

    def expert(self) -> "PenBottleExpert":
        return PenBottleExpert()


class PenBottleExpert(E.CarryExpert):
    """Grasp the pen near its top, lift it out, carry it over the target, line its lower end up
    with the opening (closed loop on the pen's measured pose, twice), lower it in, let go."""

    task = "pen_bottle"
    GRASP_BELOW_TOP = 0.025  # grasp point below the pen's top: the fingertips stay above the rim
    CLEARANCE = 0.015  # pen's lower end above the rim while carrying [m]

    def _plan_carry(self, priv: dict) -> None:
        top, bottom = np.array(priv["pen_top"]), np.array(priv["pen_bottom"])
        dst = np.array(priv["target"])
        self.arm = arm = E.arm_for(min(dst[1], np.array(priv["source"])[1]))  # one arm serves both bottles
        q0 = E.ready_q14()
        seed = q0[E.arm_slice(arm)][:6]
        g = top - [0, 0, self.GRASP_BELOW_TOP - PEN_RADIUS]  # (pen_top is the end of its axis)
        above = E.across_grasp(arm, g + [0, 0, 0.04], E.side_grasp_dir(arm, g), seed)
        down = E.line(arm, above, [0, 0, -0.04], 3)  # straight down around the pen
        grasp = down[-1]
        self.hang = g[2] - bottom[2]  # grasp point above the pen's lower end
        lift_dz = BOTTLE_HEIGHT + self.CLEARANCE - bottom[2]
        lifted = E.line(self.arm, grasp, [0, 0, lift_dz], 4)
        carry_z = g[2] + lift_dz
        self.over = E.across_grasp(arm, [dst[0], dst[1], carry_z], E.side_grasp_dir(arm, dst), lifted[-1])
        plan = E.Keyframes().add(priv["time"], q0)
        # settle above the pen before going down: a lagging arm must not land a finger on its top
        plan.then(0.8, self._q(above, E.OPEN)).then(0.3, self._q(above, E.OPEN))
        for q in down:
            plan.then(0.15, self._q(q, E.OPEN))
        plan.then(0.5, self._q(grasp, E.CLOSED))
        for q in lifted:
            plan.then(0.25, self._q(q, E.CLOSED))
        plan.then(1.0, self._q(self.over, E.CLOSED)).then(0.4, self._q(self.over, E.CLOSED))
        self.plan = plan

    def _placement_error(self, priv: dict) -> np.ndarray:
        bottom, dst = np.array(priv["pen_bottom"]), np.array(priv["target"])
        return dst[:2] - bottom[:2]

    def _plan_put_down(self, priv: dict) -> None:
        bottom = np.array(priv["pen_bottom"])
        depth = bottom[2] - (BOTTLE_FLOOR + 0.012)  # lower until the pen nearly touches the floor
        down = E.line(self.arm, self.over, [0, 0, -depth], 6)
        for q in down:
            self.plan.then(0.15, self._q(q, E.CLOSED))
        retreat = E.offset(self.arm, down[-1], [0, 0, 0.05])
        self.plan.then(0.3, self._q(down[-1], E.OPEN)).then(0.5, self._q(retreat, E.OPEN))
