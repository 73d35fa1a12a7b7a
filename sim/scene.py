"""The two-arm PiPER scene in MuJoCo: table, two arms, three cameras, optional task objects.

``TwoArmSim`` is the low-level simulator: joint-position commands in, 14-dim joint state and
camera images out, physics at 500 Hz. It knows nothing about tasks; a task adds its objects as MJCF
and may register ``pre_step`` hooks (a scripted "game master" moving cups, say) that run before
every physics step, so they also run when the Zenoh node drives the simulator in real time.

Commands are absolute targets (per arm 6 joints [rad] then gripper opening [m], left arm first).
Bad commands: a wrong shape or a non-finite value raises ``ValueError`` and leaves the previous
command in force; values outside the joint / gripper limits are clamped to the limits
(``last_clamped`` tells whether the last command was).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from robot.piper import mjcf, params, rig
from robot.piper import links as L
from streampi.types import ARMS, CAMERAS, STATE_DIM

PHYSICS_DT = 0.002  # 500 Hz
ARM_PREFIX = {"left": "left_", "right": "right_"}


@dataclass(frozen=True)
class SimConfig:
    image_size: int = 96  # square camera images (96 px for training, 224 px for the dashboard)
    cameras: tuple[str, ...] = CAMERAS
    physics_dt: float = PHYSICS_DT


def _look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> str:
    f = (target - pos) / np.linalg.norm(target - pos)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(-f, x)
    return " ".join(f"{v:.6g}" for v in (*x, *y))


def scene_xml(objects_xml: str = "", physics_dt: float = PHYSICS_DT) -> str:
    """Full MJCF of the rig; ``objects_xml`` goes into the worldbody (task objects)."""
    tc, th = rig.TABLE_CENTER, rig.TABLE_HALF
    arms = "\n".join(mjcf.arm_body(ARM_PREFIX[a], rig.mount(a), camera=f"{a}_wrist") for a in ARMS)
    acts = "\n".join(mjcf.arm_actuators(ARM_PREFIX[a]) for a in ARMS)
    cam = rig.FRONT_CAMERA_POS
    return f"""<mujoco model="streampi_two_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{physics_dt}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="6"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <global offwidth="640" offheight="640"/>
  </visual>
  <default>
    <geom contype="1" conaffinity="3" friction="1.0 0.02 0.001" solref="0.005 1"/>
  </default>
  <worldbody>
    <light name="top" pos="0.3 0 1.5" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <geom name="floor" type="plane" size="3 3 0.1" pos="0 0 -0.75" rgba="0.35 0.37 0.4 1" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="{tc[0]} {tc[1]} {tc[2]}" size="{th[0]} {th[1]} {th[2]}" rgba="0.55 0.45 0.35 1"/>
    <camera name="front" pos="{cam[0]} {cam[1]} {cam[2]}" xyaxes="{_look_at_xyaxes(cam, rig.FRONT_CAMERA_TARGET)}" fovy="{rig.FRONT_CAMERA_FOVY}"/>
{arms}
{objects_xml}
  </worldbody>
  <actuator>
{acts}
  </actuator>
</mujoco>
"""


class TwoArmSim:
    """Two PiPER arms on a table. ``time`` is simulated seconds since ``reset``."""

    def __init__(self, config: SimConfig = SimConfig(), objects_xml: str = ""):
        self.config = config
        self.model = mujoco.MjModel.from_xml_string(scene_xml(objects_xml, config.physics_dt))
        self.data = mujoco.MjData(self.model)
        self.pre_step: list[Callable[["TwoArmSim"], None]] = []
        self._lower, self._upper = params.state_lower(), params.state_upper()
        self._qadr = np.array([self.model.joint(f"{ARM_PREFIX[a]}{j}").qposadr[0] for a in ARMS
                               for j in (*L.JOINT_NAMES, *L.FINGER_JOINTS)])  # (16,)
        self._renderers: dict[int, mujoco.Renderer] = {}
        self.last_clamped = False
        self._steps = 0
        self._owed = 0.0  # simulated time requested by advance() but not yet stepped [s]
        self._command = np.zeros(STATE_DIM)
        self.reset()

    # --- state -------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._steps * self.config.physics_dt

    @property
    def physics_steps(self) -> int:
        """Physics steps since ``reset``."""
        return self._steps

    def reset(self, q14: np.ndarray | None = None) -> None:
        """Zero the physics, put both arms at ``q14`` (default: the SDK zero pose) and hold it."""
        mujoco.mj_resetData(self.model, self.data)
        q = np.zeros(STATE_DIM) if q14 is None else self._check(q14)
        self.data.qpos[self._qadr] = self._to_actuated(q)
        self._steps, self._owed = 0, 0.0
        self.set_command(q)
        mujoco.mj_forward(self.model, self.data)

    def joint_state(self) -> np.ndarray:
        """(14,) measured joints [rad] and gripper openings [m] (sum of the two fingers)."""
        qa = self.data.qpos[self._qadr].reshape(2, 8)
        return np.concatenate([np.append(qa[i, :6], qa[i, 6] + qa[i, 7]) for i in range(2)]).astype(np.float32)

    def command(self) -> np.ndarray:
        return self._command.copy()

    # --- commands ----------------------------------------------------------------------------
    def _check(self, q14) -> np.ndarray:
        q = np.asarray(q14, dtype=np.float64)
        if q.shape != (STATE_DIM,):
            raise ValueError(f"command must have shape ({STATE_DIM},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"command has non-finite values: {q}")
        return q

    @staticmethod
    def _to_actuated(q14: np.ndarray) -> np.ndarray:
        """(14,) -> (16,): each arm's gripper opening is split equally between its two fingers."""
        out = []
        for i in range(2):
            a = q14[7 * i: 7 * i + 7]
            out += [*a[:6], a[6] / 2, a[6] / 2]
        return np.array(out)

    def set_command(self, q14: np.ndarray) -> np.ndarray:
        """Hold ``q14`` as the joint-position target; returns the (clamped) target in force."""
        q = self._check(q14)
        clamped = np.clip(q, self._lower, self._upper)
        self.last_clamped = bool(np.any(clamped != q))
        self._command = clamped
        self.data.ctrl[:16] = self._to_actuated(clamped)
        return clamped.copy()

    # --- time --------------------------------------------------------------------------------
    def step_physics(self, n: int = 1) -> None:
        for _ in range(n):
            for hook in self.pre_step:
                hook(self)
            mujoco.mj_step(self.model, self.data)
            self._steps += 1

    def advance(self, seconds: float) -> None:
        """Run physics for ``seconds`` (rounded to whole 2 ms steps; the remainder carries over)."""
        if not (seconds >= 0 and math.isfinite(seconds)):
            raise ValueError(f"advance() needs a finite non-negative duration, got {seconds}")
        self._owed += seconds
        n = int(round(self._owed / self.config.physics_dt))
        self._owed -= n * self.config.physics_dt
        self.step_physics(n)

    # --- rendering ---------------------------------------------------------------------------
    def render(self, size: int | None = None) -> dict[str, np.ndarray]:
        """{camera: (S, S, 3) uint8} for every configured camera; ``size`` overrides the default."""
        s = size or self.config.image_size
        r = self._renderers.get(s)
        if r is None:
            r = self._renderers[s] = mujoco.Renderer(self.model, s, s)
        out = {}
        for cam in self.config.cameras:
            r.update_scene(self.data, camera=cam)
            out[cam] = r.render().copy()
        return out

    def close(self) -> None:
        for r in self._renderers.values():
            try:
                r.close()
            except Exception:  # noqa: BLE001 - EGL may refuse to make a context current while
                pass  # others are alive (seen with several sims in one process); freeing is best effort
        self._renderers.clear()

    # --- poses (for tasks, experts and tests) -------------------------------------------------
    def site_pose(self, name: str) -> np.ndarray:
        """(4, 4) world pose of a site, e.g. ``left_tip``, ``right_grasp``."""
        s = self.data.site(name)
        t = np.eye(4)
        t[:3, :3] = s.xmat.reshape(3, 3)
        t[:3, 3] = s.xpos
        return t

    def body_pos(self, name: str) -> np.ndarray:
        return self.data.body(name).xpos.copy()

    def body_quat(self, name: str) -> np.ndarray:
        return self.data.body(name).xquat.copy()
