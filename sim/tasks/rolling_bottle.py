"""Rolling bottle (dynamics): a bottle lying on its side rolls across the table with a random
speed and direction and slows down; pick it up. One frame carries no velocity, so a single-frame
policy cannot tell where the bottle is going; two frames can.

Physics: the bottle is a capsule (r = 2.6 cm) with rolling friction, launched rolling without
slip at 0.15-0.35 m/s in a random direction; it comes to rest 5-30 cm further within ~1.8 s. The
start is drawn so that the rest point lies in the arms' reach. Success: the bottle's centre is at
least 5 cm above its resting height (lifted).

The expert reads the bottle's rest point and stop time from the privileged state (the task rolls a
copy of the world forward at reset), hovers above the rest point, and grasps across the bottle
once it has stopped.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from sim import experts as E
from sim.tasks.base import OBJ_BITS, TaskEnv, free_body

RADIUS = 0.026
HALF_LENGTH = 0.06
MASS = 0.08
ROLL_FRICTION = 0.0008  # [m]; measured deceleration ~0.2 m/s^2
DECEL = 0.2
SPEED = (0.15, 0.35)
REST_X = (0.24, 0.40)
REST_Y = (-0.22, 0.22)


class RollingBottle(TaskEnv):
    name = "rolling_bottle"
    instruction = "Pick up the rolling bottle."
    episode_seconds = 4.5
    levels = ("lift",)

    def objects_xml(self) -> str:
        geoms = (f'<geom name="bottle" type="capsule" size="{RADIUS} {HALF_LENGTH}" mass="{MASS}" condim="6" '
                 f'friction="1.5 0.01 {ROLL_FRICTION}" rgba="0.2 0.65 0.35 1" {OBJ_BITS}/>'
                 f'<geom name="bottle_neck" type="cylinder" size="0.011 0.02" pos="0 0 {HALF_LENGTH + RADIUS}" '
                 f'rgba="0.9 0.9 0.9 1" contype="0" conaffinity="0" mass="0.001"/>')
        return free_body("bottle", geoms, (0.3, 0.0, RADIUS))

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._bottle_geom = self.named_geoms("bottle")
        self._reset_outcome()

    def _reset_outcome(self) -> None:
        self.touched = False  # an arm touched the bottle
        self.closest = math.inf  # [m] nearest either grasp site came to the bottle's centre
        self.max_rise = 0.0  # [m] highest the bottle's centre got above lying on the table

    def _pre_step(self, sim) -> None:
        bottle = sim.body_pos("bottle")
        self.touched |= bool(self.arm_contacts(self._bottle_geom)[0])
        self.max_rise = max(self.max_rise, float(bottle[2] - RADIUS))
        grasp_to_bottle = np.linalg.norm(self.grasp_positions() - bottle, axis=1)  # (2,) left, right
        self.closest = min(self.closest, float(grasp_to_bottle.min()))

    def _randomize(self, rng: np.random.Generator, options: dict) -> None:
        self._reset_outcome()
        while True:
            rest = np.array([rng.uniform(*REST_X), rng.uniform(*REST_Y)])
            ang = rng.uniform(0, 2 * math.pi)
            speed = rng.uniform(*SPEED)
            d = np.array([math.cos(ang), math.sin(ang)])
            start = rest - d * speed ** 2 / (2 * DECEL)
            if 0.15 < start[0] < 0.6 and abs(start[1]) < 0.35:
                break
        self.launch = {"start": start.tolist(), "direction": float(ang), "speed": float(speed)}
        dvec = np.array([d[0], d[1], 0.0])
        axis = np.cross([0.0, 0.0, 1.0], dvec)  # rolling along d means spinning about z x d
        rot = np.column_stack([[0.0, 0.0, 1.0], dvec, axis])  # body z = bottle axis
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        # free joint: linear velocity in world axes, angular velocity in body axes
        self.set_free_pose("bottle", [start[0], start[1], RADIUS], quat, [*(dvec * speed), 0.0, 0.0, speed / RADIUS])
        self._predict_rest()

    def _predict_rest(self) -> None:
        """Roll a copy of the world forward (arms holding still) to find where the bottle stops."""
        vadr = self.sim.model.joint("bottle_free").dofadr[0]
        ahead, self.stop_time = self.simulate_ahead(lambda d: np.linalg.norm(d.qvel[vadr: vadr + 3]) < 0.003, max_time=3.0)
        self.rest_pos = ahead.body("bottle").xpos.copy()
        self.rest_axis = ahead.body("bottle").xmat.reshape(3, 3)[:, 2].copy()

    def success(self) -> bool:
        return bool(self.sim.body_pos("bottle")[2] > RADIUS + 0.05)

    def task_state(self) -> dict:
        vadr = self.sim.model.joint("bottle_free").dofadr[0]
        return {"bottle": self.sim.body_pos("bottle").tolist(), "bottle_quat": self.sim.body_quat("bottle").tolist(),
                "bottle_vel": self.sim.data.qvel[vadr: vadr + 3].tolist(), "rest_pos": self.rest_pos.tolist(),
                "rest_axis": self.rest_axis.tolist(), "stop_time": float(self.stop_time), **{"launch": self.launch}}

    def outcome(self) -> dict:
        return {"touched_bottle": self.touched, "closest_cm": round(100 * self.closest, 1),
                "max_rise_cm": round(100 * self.max_rise, 1), "roll_cm": self.roll_cm()}

    def roll_cm(self) -> float:
        """How far this episode's bottle rolls from its launch point to where it stops [cm]."""
        return round(100 * float(np.linalg.norm(self.rest_pos[:2] - np.array(self.launch["start"]))), 1)

    def expert(self) -> "RollingBottleExpert":
        return RollingBottleExpert()


class RollingBottleExpert(E.Expert):
    """Hover above where the bottle will stop, grasp across it once it has, lift."""

    task = "rolling_bottle"

    def update(self, priv: dict) -> None:
        if self.plan is not None:
            return
        rest, axis = np.array(priv["rest_pos"]), np.array(priv["rest_axis"])
        arm = E.arm_for(rest[1])
        q0 = E.ready_q14()
        seed = q0[E.arm_slice(arm)][:6]
        closing = np.cross([0.0, 0.0, 1.0], axis)  # horizontal, across the bottle
        grasp = E.across_grasp(arm, rest + [0, 0, 0.004], closing[:2], seed)
        above = E.offset(arm, grasp, [0, 0, 0.07])
        lift = E.offset(arm, grasp, [0, 0, 0.085])
        t = priv["time"]
        descend_at = max(t + 1.0, priv["stop_time"] + 0.1)
        plan = E.Keyframes().add(t, q0).add(t + 0.9, E.with_arm(q0, arm, above, E.OPEN))
        plan.add(descend_at, E.with_arm(q0, arm, above, E.OPEN))
        plan.then(0.4, E.with_arm(q0, arm, grasp, E.OPEN)).then(0.3, E.with_arm(q0, arm, grasp, E.CLOSED))
        plan.then(0.6, E.with_arm(q0, arm, lift, E.CLOSED))
        self.plan = plan
