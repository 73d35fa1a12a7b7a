"""``TaskEnv``: a task on the two-arm rig: objects, randomized episodes, success, privileged state.

Episodes are deterministic per seed: ``reset()`` replays the episode of ``self.seed``;
``reset(seed=k)`` switches to episode ``k``. ``step(action)`` holds the 14-dim joint target for one
control period (1/30 s = 16-17 physics steps at 500 Hz) and returns the next observation.
Bad actions: wrong shape / NaN / inf raise ``ValueError`` (nothing is applied); out-of-limit
values are clamped to the joint and gripper limits (see ``sim.scene.TwoArmSim.set_command``).
"""
from __future__ import annotations

import mujoco
import numpy as np

from sim import experts
from sim.scene import SimConfig, TwoArmSim
from streampi.types import CONTROL_HZ, Observation

# contype / conaffinity of task objects: touch the table, each other and the arms (see robot/piper/mjcf.py)
OBJ_BITS = 'contype="1" conaffinity="3"'


def free_body(name: str, geoms: str, pos=(0, 0, 0), extra: str = "") -> str:
    """MJCF of a free-floating body."""
    return (f'<body name="{name}" pos="{pos[0]:.6g} {pos[1]:.6g} {pos[2]:.6g}"><freejoint name="{name}_free"/>'
            f"{extra}{geoms}</body>")


class TaskEnv:
    name = "base"
    instruction = ""
    episode_seconds = 8.0
    levels: tuple[str, ...] = ("default",)

    def __init__(self, seed: int = 0, image_size: int = 96, level: str | None = None):
        self.level = level or self.levels[0]
        if self.level not in self.levels:
            raise ValueError(f"{self.name}: unknown level {self.level!r}; choose from {self.levels}")
        self.seed = int(seed)
        self.sim = TwoArmSim(SimConfig(image_size=image_size), objects_xml=self.objects_xml())
        self.sim.pre_step.append(self._pre_step)
        self._arm_geom_mask = np.zeros(self.sim.model.ngeom, bool)  # (ngeom,) geoms of either arm
        self._arm_geom_mask[self.geom_ids("left_")] = True
        self._arm_geom_mask[self.geom_ids("right_")] = True
        self._grasp_sites = np.array([self.sim.model.site(f"{arm}_grasp").id for arm in ("left", "right")])
        self.steps = 0
        self.rng = np.random.default_rng(self.seed)

    # --- to override -----------------------------------------------------------------------
    def objects_xml(self) -> str:
        return ""

    def _randomize(self, rng: np.random.Generator, options: dict) -> None:
        """Draw and place this episode's objects (called after the arms are at the ready pose)."""

    def _pre_step(self, sim: TwoArmSim) -> None:
        """Runs before every physics step (scripted world motion, contact bookkeeping)."""

    def success(self) -> bool:
        raise NotImplementedError

    def task_state(self) -> dict:
        """Task-specific privileged entries (msgpack-able)."""
        return {}

    def outcome(self) -> dict:
        """How far a failed episode got, for evaluation reports (JSON-able; e.g. which objects an arm touched)."""
        return {}

    def expert(self) -> experts.Expert:
        raise NotImplementedError

    def robot_turn(self) -> bool:
        """May the robot act now? A task with a staged start (the shell game's game master) says no until it is
        over; a rollout with ``hold_until_turn`` then keeps the arms at their start pose."""
        return True

    # --- episode loop ------------------------------------------------------------------------
    @property
    def max_steps(self) -> int:
        return int(round(self.episode_seconds * CONTROL_HZ))

    @property
    def done(self) -> bool:
        return self.steps >= self.max_steps

    def reset(self, seed: int | None = None, options: dict | None = None) -> Observation:
        """Start the episode of ``seed`` (default: this env's seed); ``options`` override draws."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.sim.reset(experts.ready_q14())
        self._randomize(self.rng, dict(options or {}))
        mujoco.mj_forward(self.sim.model, self.sim.data)
        self.steps = 0
        return self.observation()

    def step(self, action: np.ndarray) -> Observation:
        self.advance(action)
        return self.observation()

    def advance(self, action: np.ndarray) -> None:
        """``step`` without rendering (for success checks that need no images)."""
        self.sim.set_command(action)
        self.sim.advance(1.0 / CONTROL_HZ)
        self.steps += 1

    def observation(self) -> Observation:
        return Observation(images=self.sim.render(), state=self.sim.joint_state(),
                           instruction=self.instruction, timestamp=self.sim.time)

    def privileged(self) -> dict:
        """World state for scripted experts (msgpack-able: str, float, int, lists)."""
        return {"task": self.name, "level": self.level, "time": float(self.sim.time), "step": self.steps,
                "q": self.sim.joint_state().astype(float).tolist(), **self.task_state()}

    # --- helpers for tasks ---------------------------------------------------------------------
    def set_free_pose(self, body: str, pos, quat=(1.0, 0.0, 0.0, 0.0), vel=None) -> None:
        j = self.sim.model.joint(f"{body}_free")
        adr, vadr = j.qposadr[0], j.dofadr[0]
        self.sim.data.qpos[adr: adr + 3] = pos
        self.sim.data.qpos[adr + 3: adr + 7] = quat
        self.sim.data.qvel[vadr: vadr + 6] = 0.0 if vel is None else vel

    def simulate_ahead(self, stop, max_time: float) -> tuple[mujoco.MjData, float]:
        """Step a copy of the world (arms holding their pose) until ``stop(data)`` or ``max_time``
        seconds: (the copy, its time since now). Lets a task know at reset where its objects go."""
        m, d = self.sim.model, mujoco.MjData(self.sim.model)
        mujoco.mj_copyData(d, m, self.sim.data)
        t = 0.0
        while t < max_time and not stop(d):
            mujoco.mj_step(m, d)
            t += m.opt.timestep
        return d, t

    def geom_ids(self, prefix: str) -> np.ndarray:
        """Ids of every geom whose body name starts with ``prefix``."""
        m = self.sim.model
        return np.array([g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith(prefix)], int)

    def named_geoms(self, *names: str) -> np.ndarray:
        """Ids of the geoms called ``names``, in that order (for ``arm_contacts``)."""
        return np.array([self.sim.model.geom(n).id for n in names], int)

    def grasp_positions(self) -> np.ndarray:
        """(2, 3) world positions of the left and right grasp sites (between the fingertips)."""
        return self.sim.data.site_xpos[self._grasp_sites]

    def arm_contacts(self, geoms: np.ndarray) -> np.ndarray:
        """Which of ``geoms`` touch an arm geom right now: (len(geoms),) bool."""
        d = self.sim.data
        hit = np.zeros(len(geoms), bool)
        if d.ncon == 0:
            return hit
        pairs = d.contact.geom[: d.ncon]  # (ncon, 2)
        arm = self._arm_geom_mask[pairs]  # (ncon, 2)
        for k, g in enumerate(geoms):
            hit[k] = bool(np.any(((pairs[:, 0] == g) & arm[:, 1]) | ((pairs[:, 1] == g) & arm[:, 0])))
        return hit

    def close(self) -> None:
        self.sim.close()
