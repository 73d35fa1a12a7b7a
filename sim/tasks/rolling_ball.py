"""Rolling ball (interception): a ball rolls across the table towards the robots at a random speed
and heading; put a gripper in its way before it passes the arms. This is the paper's "rolling object
grasping" reduced to its memory part, like MIKASA-Robo's Intercept.

Why a ball and not the bottle: a lying bottle rolls across its own axis, so one frame of it shows the
line it moves along (see ``rolling_bottle``). A uniformly coloured ball looks the same whichever way
it turns: one frame gives its position and nothing about its velocity. Starts are spread over the far
table, so the position does not give the heading away either; two frames do.

Physics: a sphere (r = 2.5 cm) with a little rolling friction, launched rolling without slip at
0.16-0.26 m/s within 30 degrees of straight at the robots. It crosses the catch line (x = 0.28 m) after
0.9-1.7 s (draws that come sooner are redrawn: the arm could not get there), at a lateral position
spread over +-0.27 m (90 % within +-0.18 m). Level "touch" (the only one): success when
a grasp site comes within 5 cm of the ball's centre while the ball is still in front of the end line
(x >= 0.20 m); a gripper that arrives after the ball has passed does not count.

The expert starts lowering both open grippers to a guard pose that is the same in every episode. From
0.2 s on (once two frames 5 apart exist) it reads where the ball will cross the catch line from the
privileged state (the task rolls a copy of the world forward at reset) and brings the nearer arm's
gripper down onto that point before the ball gets there.

Option ``hide_after=S`` (seconds; default: never): from S seconds on the cameras stop drawing the ball, as if
it rolled on under a screen. With the ball in sight to the end, a policy can chase where it is now and
meet it without ever knowing its velocity (a likely reason why the single-frame model does as well as T=5 in
the main table); hidden before it nears the catch line, the crossing point must come from the frames in
which it was seen. On seeds 100000-100099 the crossing point lies more than the 5 cm catch radius sideways
from where the ball is when it vanishes (``unseen_drift_cm``, in the outcome) in 62 episodes of 100 when it
vanishes after the first frame (1/30 s), 39 after 0.3 s, 28 after 0.4 s, 8 after 0.6 s: what stopping the ball
where it was last seen would miss. The physics, the expert and success are the same either way.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from sim import experts as E
from sim.tasks.base import OBJ_BITS, TaskEnv, free_body

RADIUS = 0.025
MASS = 0.06
# [m]; slows the ball by ~0.015 m/s^2, so it crosses the table at a nearly steady speed. The ball's geom has
# priority over the table's, whose default rolling friction (0.001) would stop it within ~0.3 s.
ROLL_FRICTION = 0.00005
SPEED = (0.16, 0.26)  # [m/s]
MAX_HEADING = math.radians(30)  # from straight at the robots (-x)
START_X = (0.46, 0.52)  # the far table, inside the front camera's view
START_Y = (-0.15, 0.15)
CATCH_X = 0.28  # the expert meets the ball here
END_X = 0.20  # a catch must happen before the ball's centre passes this line
CATCH_RADIUS = 0.05  # [m] grasp site to ball centre: the ball has run into the open gripper
EXPERT_WAIT = 0.2  # [s] the expert acts on the heading only once a second frame could show it
CATCH_HEIGHT = RADIUS + 0.01  # grasp point height: the fingertips stay ~1.3 cm above the table
GUARD_TIME = 0.6  # [s] ready pose to guard pose
GUARD_Y = 0.14  # [m] the guard pose's grasp points at y = +-GUARD_Y ...
GUARD_HEIGHT = 0.09  # ... and this high, half-way between the ready pose and the table
MIN_CROSS_TIME = 0.9  # [s] draws that reach the catch line sooner are redrawn


class RollingBall(TaskEnv):
    name = "rolling_ball"
    instruction = "Stop the rolling ball."
    episode_seconds = 2.5
    levels = ("touch",)

    def objects_xml(self) -> str:
        # The rolling sphere is in geom group 3, which the cameras do not draw; what they see is a sphere on a
        # mocap body that follows its position but never turns. A 12-slice sphere shades differently as it
        # rotates, and its spin axis lies across its heading: a frame would leak the heading a real ball hides.
        ball = (f'<geom name="ball" type="sphere" size="{RADIUS}" mass="{MASS}" condim="6" priority="1" group="3" '
                f'friction="1.0 0.005 {ROLL_FRICTION}" rgba="0.85 0.35 0.15 1" {OBJ_BITS}/>')
        seen = (f'<body name="ball_seen" mocap="true" pos="0.5 0 {RADIUS}"><geom name="ball_seen" type="sphere" '
                f'size="{RADIUS}" rgba="0.85 0.35 0.15 1" contype="0" conaffinity="0"/></body>')
        return free_body("ball", ball, (0.5, 0.0, RADIUS)) + seen

    def __init__(self, seed: int = 0, image_size: int = 96, level: str | None = None, hide_after: float | str | None = None):
        self.hide_after = None if hide_after is None else float(hide_after)  # [s]; a task option arrives as text
        self.hidden_pos = None  # [m] (x, y) where the ball is when the cameras stop showing it (hide_after)
        if self.hide_after is not None and not self.hide_after >= 0:
            raise ValueError(f"rolling_ball: hide_after must be a time >= 0 in seconds, got {hide_after!r}")
        super().__init__(seed, image_size, level)
        self._ball_geom = self.named_geoms("ball")
        self._ball_qpos = self.sim.model.joint("ball_free").qposadr[0]
        self._seen_mocap = self.sim.model.body("ball_seen").mocapid[0]
        self._seen_geom = self.sim.model.geom("ball_seen").id
        self._reset_outcome()

    def _reset_outcome(self) -> None:
        self.caught = False  # a grasp site came within CATCH_RADIUS of the ball in front of the end line
        self.touched = False  # an arm touched the ball (anywhere, any time)
        self.closest = math.inf  # [m] nearest either grasp site came to the ball while it was in front of the end line
        # [m] (y, z) of the grasp site nearest the crossing point sideways, the last time before the ball would cross the
        # catch line (cross_time) or was caught: where the policy put its gripper for the ball, right or wrong
        self.placement: tuple[float, float] | None = None

    def _pre_step(self, sim) -> None:
        self._place_seen_ball()
        if not self.caught and sim.time <= self.cross_time + 1e-9:
            g = self.grasp_positions()
            near = int(np.argmin(np.abs(g[:, 1] - self.cross_pos[1])))
            self.placement = (float(g[near, 1]), float(g[near, 2]))
        ball = sim.body_pos("ball")
        self.touched |= bool(self.arm_contacts(self._ball_geom)[0])
        if ball[0] >= END_X:
            grasp_to_ball = np.linalg.norm(self.grasp_positions() - ball, axis=1)  # (2,) left, right
            self.closest = min(self.closest, float(grasp_to_ball.min()))
            self.caught |= self.closest <= CATCH_RADIUS

    def _randomize(self, rng: np.random.Generator, options: dict) -> None:
        self._reset_outcome()
        for _ in range(100):
            start = np.array([rng.uniform(*START_X), rng.uniform(*START_Y)])
            heading = math.pi + rng.uniform(-MAX_HEADING, MAX_HEADING)
            speed = rng.uniform(*SPEED)
            self._launch(start, heading, speed)
            if self.cross_time >= MIN_CROSS_TIME and abs(self.cross_pos[1]) < 0.3:
                return
        raise RuntimeError(f"{self.name}: no admissible launch in 100 draws (seed {self.seed})")

    def _launch(self, start: np.ndarray, heading: float, speed: float) -> None:
        d = np.array([math.cos(heading), math.sin(heading), 0.0])
        spin = np.cross([0.0, 0.0, 1.0], d) * speed / RADIUS  # rolling without slip along d
        # free joint: linear velocity in world axes, angular velocity in body axes (= world at the identity pose)
        self.set_free_pose("ball", [start[0], start[1], RADIUS], vel=[*(d * speed), *spin])
        self._place_seen_ball()
        self.launch = {"start": start.tolist(), "heading": float(heading), "speed": float(speed)}
        ahead, t = self.simulate_ahead(lambda data: data.body("ball").xpos[0] <= CATCH_X, max_time=3.0)
        self.cross_pos = ahead.body("ball").xpos.copy()
        self.cross_time = t
        self.hidden_pos = None
        if self.hide_after is not None:
            at_hide, _ = self.simulate_ahead(lambda data: False, max_time=self.hide_after)
            self.hidden_pos = at_hide.body("ball").xpos[:2].copy()

    def _place_seen_ball(self) -> None:
        """The drawn ball goes where the physical one is (from qpos, so both agree after the next forward pass),
        in group 3, which the cameras do not draw, once it is hidden (``hide_after``)."""
        d = self.sim.data
        d.mocap_pos[self._seen_mocap] = d.qpos[self._ball_qpos: self._ball_qpos + 3]
        self.sim.model.geom_group[self._seen_geom] = 3 if self.hidden else 0

    @property
    def hidden(self) -> bool:
        """The cameras no longer show the ball (``hide_after`` has passed)."""
        return self.hide_after is not None and self.sim.time >= self.hide_after - 1e-9

    def success(self) -> bool:
        return self.caught

    def task_state(self) -> dict:
        vadr = self.sim.model.joint("ball_free").dofadr[0]
        return {"ball": self.sim.body_pos("ball").tolist(), "ball_vel": self.sim.data.qvel[vadr: vadr + 3].tolist(),
                "cross_pos": self.cross_pos.tolist(), "cross_time": float(self.cross_time), "launch": self.launch}

    def outcome(self) -> dict:
        out = {"touched_ball": self.touched, "closest_cm": round(100 * self.closest, 1),
               "cross_y_cm": round(100 * float(self.cross_pos[1]), 1), "drift_cm": self.drift_cm()}
        if self.hidden_pos is not None:
            out["unseen_drift_cm"] = self.unseen_drift_cm()
        if self.placement is not None:
            out["arm_y_cm"] = round(100 * self.placement[0], 1)  # compare with cross_y_cm
            out["arm_height_cm"] = round(100 * (self.placement[1] - RADIUS), 1)  # above the ball's centre
        return out

    def drift_cm(self) -> float:
        """How far sideways the ball goes from its start to the catch line [cm]: what its heading adds to
        where it was first seen, i.e. what one frame cannot tell."""
        return round(100 * abs(float(self.cross_pos[1]) - self.launch["start"][1]), 1)

    def unseen_drift_cm(self) -> float | None:
        """With ``hide_after``: how far sideways the ball goes after the cameras lose it [cm], i.e. by how
        much going to where it was last seen misses the crossing point; None without the option."""
        if self.hidden_pos is None:
            return None
        return round(100 * abs(float(self.cross_pos[1]) - float(self.hidden_pos[1])), 1)

    def expert(self) -> "RollingBallExpert":
        return RollingBallExpert()


class RollingBallExpert(E.Expert):
    """Lower both open grippers to a guard pose in front of the arms (the same in every episode), wait
    until the heading could be seen, then bring the nearer arm to where the ball crosses the catch line."""

    task = "rolling_ball"

    def __init__(self) -> None:
        super().__init__()
        self.committed = False  # the plan uses the crossing point

    def reset(self) -> None:
        super().reset()
        self.committed = False

    def update(self, priv: dict) -> None:
        t = priv["time"]
        if self.plan is None:  # knows nothing yet: the guard pose
            self.plan = E.Keyframes().add(t, E.ready_q14()).add(t + GUARD_TIME, guard_q14())
        if self.committed or t < EXPERT_WAIT - 1e-9:
            return
        cross = np.array(priv["cross_pos"])
        arm = E.arm_for(cross[1])
        now = self.plan.sample(np.array([t]))[0]
        guard = guard_q14()
        # fingers open across the ball's path, so it rolls into the gap between them
        catch = E.across_grasp(arm, [cross[0], cross[1], CATCH_HEIGHT], [0.0, 1.0], guard[E.arm_slice(arm)][:6])
        above = E.offset(arm, catch, [0, 0, 0.04])
        arrive = max(t + 0.45, min(priv["cross_time"] - 0.35, t + 0.6))
        plan = E.Keyframes().add(t, now)
        plan.add(t + 0.65 * (arrive - t), E.with_arm(guard, arm, above, E.OPEN))
        plan.add(arrive, E.with_arm(guard, arm, catch, E.OPEN))
        self.plan, self.committed = plan, True


@functools.lru_cache(maxsize=1)
def guard_q14() -> np.ndarray:
    """(14,) both open grippers low in front of their arms, pointing down: where every episode starts to act from."""
    q = np.array(E.ready_q14())
    for arm in ("left", "right"):
        sl = E.arm_slice(arm)
        y = GUARD_Y if arm == "left" else -GUARD_Y
        q[sl.start: sl.start + 6] = E.across_grasp(arm, [CATCH_X - 0.02, y, GUARD_HEIGHT], [0.0, 1.0], q[sl][:6])
    q.setflags(write=False)
    return q
