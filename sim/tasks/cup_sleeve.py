"""Cup into sleeve (precision): pick up the paper cup and put it into the cup sleeve, which
stands at one of five positions (the paper's center, left-far, right-far, left-near, right-near;
plus up to 1 cm of jitter). The sleeve is a short cone: 7 mm of play around the cup at the bottom,
18 mm at its rim.

Success (physical): the cup stands upright inside the sleeve (centre within the play of the
sleeve's axis, bottom on the table) and the gripper has let go of it.
"""
from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from robot.piper import links as L
from sim import experts as E
from sim.tasks.base import OBJ_BITS, TaskEnv, free_body

CUP_RADIUS = 0.026
CUP_HEIGHT = 0.09
CUP_MASS = 0.02
SLEEVE_INNER = 0.033  # at the bottom: 7 mm of play around the cup
SLEEVE_FLARE = math.radians(15)  # a sleeve is a cone: 1.8 cm of play at its top rim
SLEEVE_WALL = 0.005
SLEEVE_HEIGHT = 0.04
SLEEVE_SEGMENTS = 16
SLEEVE_POSITIONS = {
    "center": (0.37, 0.0),
    "left-far": (0.40, 0.15),
    "right-far": (0.40, -0.15),
    "left-near": (0.24, 0.16),
    "right-near": (0.24, -0.16),
}
CUP_START_X = (0.20, 0.25)
CUP_START_Y = (-0.04, 0.04)
JITTER = 0.01


def ring_geoms(name: str, inner: float, wall: float, height: float, n: int, rgba: str, flare: float = 0.0) -> str:
    """A hollow cylinder or cone (open both ends) of ``n`` overlapping boxes standing on z = 0;
    ``inner`` is the inner radius at the bottom, the walls lean out by ``flare`` [rad]."""
    slant = height / math.cos(flare)
    r_mid = inner + wall / 2 + 0.5 * height * math.tan(flare)
    half_w = (inner + wall + height * math.tan(flare)) * math.tan(math.pi / n) * 1.05
    out = []
    for k in range(n):
        a = 2 * math.pi * k / n
        rot = L.rot_z(a) @ _rot_y(flare)
        q = L.quat_from_matrix(rot[:3, :3])
        out.append(f'<geom name="{name}_w{k}" type="box" size="{wall / 2:.6g} {half_w:.6g} {slant / 2:.6g}" '
                   f'pos="{r_mid * math.cos(a):.6g} {r_mid * math.sin(a):.6g} {height / 2:.6g}" '
                   f'quat="{q[0]:.6g} {q[1]:.6g} {q[2]:.6g} {q[3]:.6g}" rgba="{rgba}" {OBJ_BITS}/>')
    return "".join(out)


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def cup_bottom(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Centre of the cup's base from its body pose (the part that has to enter the sleeve)."""
    w, x, y, z = quat
    up = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    return pos - up * CUP_HEIGHT / 2


class CupSleeve(TaskEnv):
    name = "cup_sleeve"
    instruction = "Pick up the paper cup and put it into the cup sleeve."
    episode_seconds = 7.0
    levels = ("place",)

    def objects_xml(self) -> str:
        cup = (f'<geom name="cup" type="cylinder" size="{CUP_RADIUS} {CUP_HEIGHT / 2}" mass="{CUP_MASS}" '
               f'friction="1.5 0.02 0.001" condim="4" rgba="0.95 0.93 0.85 1" {OBJ_BITS}/>'
               f'<geom name="cup_rim" type="cylinder" size="{CUP_RADIUS + 0.002} 0.004" pos="0 0 {CUP_HEIGHT / 2 - 0.006}" '
               f'rgba="0.75 0.55 0.3 1" contype="0" conaffinity="0" mass="0.0005"/>')
        sleeve = ring_geoms("sleeve", SLEEVE_INNER, SLEEVE_WALL, SLEEVE_HEIGHT, SLEEVE_SEGMENTS, "0.55 0.35 0.2 1", SLEEVE_FLARE)
        # the sleeve is a mocap body: fixed during the episode, moved between episodes
        return (free_body("cup", cup, (0.22, 0.0, CUP_HEIGHT / 2))
                + f'<body name="sleeve" mocap="true" pos="0.37 0 0">{sleeve}</body>')

    def _randomize(self, rng: np.random.Generator, options: dict) -> None:
        self.position = options.get("position") or str(rng.choice(list(SLEEVE_POSITIONS)))
        sx, sy = SLEEVE_POSITIONS[self.position]
        self.sleeve_xy = np.array([sx, sy]) + rng.uniform(-JITTER, JITTER, 2)
        self.sim.data.mocap_pos[0] = [*self.sleeve_xy, 0.0]
        cup = [rng.uniform(*CUP_START_X), rng.uniform(*CUP_START_Y)]
        self.set_free_pose("cup", [*cup, CUP_HEIGHT / 2])
        self._finger_geoms = None
        # how far a failed episode got (outcome())
        self.touched, self.max_rise, self.closest, self.entered = False, 0.0, float("inf"), False

    def _pre_step(self, sim) -> None:
        if sim.physics_steps % 10:  # 50 Hz is plenty for the outcome bookkeeping
            return
        centre = sim.body_pos("cup")
        bottom = cup_bottom(centre, sim.body_quat("cup"))
        self.touched |= bool(self.arm_contacts(self._cup_geom)[0])
        # the centre above its standing height (a cup knocked onto its side reads below zero, not as a lift)
        self.max_rise = max(self.max_rise, float(centre[2]) - CUP_HEIGHT / 2)
        if bottom[2] < SLEEVE_HEIGHT + 0.02:  # base at or below the carry height over the sleeve
            self.closest = min(self.closest, float(np.linalg.norm(bottom[:2] - self.sleeve_xy)))
        self.entered |= self.cup_in_sleeve()

    @cached_property
    def _cup_geom(self) -> np.ndarray:
        return self.named_geoms("cup")

    def cup_in_sleeve(self) -> bool:
        p = self.sim.body_pos("cup")
        up = self.sim.data.body("cup").xmat.reshape(3, 3)[2, 2]
        off = np.linalg.norm(p[:2] - self.sleeve_xy)
        return bool(up > 0.95 and off < SLEEVE_INNER - CUP_RADIUS + 0.002 and p[2] - CUP_HEIGHT / 2 < 0.01)

    def success(self) -> bool:
        if not self.cup_in_sleeve():
            return False
        return not bool(self.arm_contacts(self._cup_geom)[0])

    def task_state(self) -> dict:
        return {"cup": self.sim.body_pos("cup").tolist(), "cup_quat": self.sim.body_quat("cup").tolist(),
                "sleeve": [*self.sleeve_xy.tolist(), 0.0], "sleeve_position": self.position}

    def outcome(self) -> dict:
        up = float(self.sim.data.body("cup").xmat.reshape(3, 3)[2, 2])
        return {"position": self.position, "touched_cup": self.touched, "raised_cm": round(100 * self.max_rise, 1),
                "closest_cm": round(100 * self.closest, 1), "entered": self.entered, "upright_at_end": up > 0.95}

    def expert(self) -> "CupSleeveExpert":
        return CupSleeveExpert()


class CupSleeveExpert(E.CarryExpert):
    """Grasp the cup from above, carry it over the sleeve, correct the remaining offset between cup
    and sleeve twice, lower it in, let go."""

    task = "cup_sleeve"
    GRASP_BELOW_TOP = 0.03  # grasp point this far below the cup's rim [m]

    def _plan_carry(self, priv: dict) -> None:
        cup, sleeve = np.array(priv["cup"]), np.array(priv["sleeve"])
        self.arm = arm = E.arm_for(sleeve[1])
        q0 = E.ready_q14()
        seed = q0[E.arm_slice(arm)][:6]
        gz = cup[2] + CUP_HEIGHT / 2 - self.GRASP_BELOW_TOP  # grasp height at the start
        grasp = E.across_grasp(arm, [cup[0], cup[1], gz], E.side_grasp_dir(arm, cup), seed)
        above = E.offset(arm, grasp, [0, 0, 0.05])
        self.carry_dz = SLEEVE_HEIGHT + 0.025  # lift the cup bottom clear of the sleeve
        lift = E.offset(arm, grasp, [0, 0, self.carry_dz])
        self.over = E.across_grasp(arm, [sleeve[0], sleeve[1], gz + self.carry_dz], E.side_grasp_dir(arm, sleeve), lift)
        plan = E.Keyframes().add(priv["time"], q0)
        plan.then(0.8, self._q(above, E.OPEN)).then(0.4, self._q(grasp, E.OPEN)).then(0.3, self._q(grasp, E.CLOSED))
        plan.then(0.5, self._q(lift, E.CLOSED)).then(0.9, self._q(self.over, E.CLOSED)).then(0.3, self._q(self.over, E.CLOSED))
        self.plan = plan

    def _placement_error(self, priv: dict) -> np.ndarray:
        sleeve = np.array(priv["sleeve"])
        bottom = cup_bottom(np.array(priv["cup"]), np.array(priv["cup_quat"]))
        return sleeve[:2] - bottom[:2]

    def _plan_put_down(self, priv: dict) -> None:
        down = E.line(self.arm, self.over, [0, 0, -self.carry_dz + 0.004], 8)
        for q in down:
            self.plan.then(0.14, self._q(q, E.CLOSED))
        retreat = E.offset(self.arm, down[-1], [0, 0, 0.06])
        self.plan.then(0.3, self._q(down[-1], E.OPEN)).then(0.5, self._q(retreat, E.OPEN))
