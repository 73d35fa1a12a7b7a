"""Generate the MuJoCo body of one PiPER arm from ``params.py`` (via ``links.py``).

The arm is a chain of bodies, one hinge per DH joint, two slide fingers; position actuators with
the Menagerie gains; gravity compensation on every body (as the real controller does); joint
friction loss and armature from ``params``. The caller (``sim/scene.py``) places it in a scene.

Collision bits: arm geoms have contype 2 / conaffinity 1, scene geoms contype 1 / conaffinity 3,
so an arm touches the table and objects but never itself or the other arm (the simulator does not
model self-collision; ``robot.kinematics`` checks it before motions are sent).
"""
from __future__ import annotations

import numpy as np

from robot.piper import links as L
from robot.piper import params as P

ARM_CONTYPE, ARM_CONAFFINITY = 2, 1
FINGER_FRICTION = "2.0 0.05 0.001"  # generous, so light objects do not slip out (no welds)


def _v(x) -> str:
    return " ".join(f"{float(a):.9g}" for a in np.ravel(x))


def _geom_xml(g: L.Geom, name: str, mass: float, finger: bool) -> str:
    common = (f'name="{name}" rgba="{_v(g.rgba)}" mass="{mass:.9g}" contype="{ARM_CONTYPE}" '
              f'conaffinity="{ARM_CONAFFINITY}" group="1"')
    if finger:
        common += f' friction="{FINGER_FRICTION}" condim="4" solref="0.005 1"'
    if g.kind in ("capsule", "cylinder"):
        return f'<geom type="{g.kind}" size="{g.size[0]:.9g}" fromto="{_v(g.p0)} {_v(g.p1)}" {common}/>'
    if g.kind == "sphere":
        return f'<geom type="sphere" size="{g.size[0]:.9g}" pos="{_v(g.pos)}" {common}/>'
    return f'<geom type="box" size="{_v(g.size)}" pos="{_v(g.pos)}" {common}/>'


def _body_open(name: str, t: np.ndarray) -> str:
    return f'<body name="{name}" pos="{_v(t[:3, 3])}" quat="{_v(L.quat_from_matrix(t[:3, :3]))}" gravcomp="1">'


def _wrist_camera(prefix: str, camera: str) -> str:
    """A camera on the palm, looking along the fingers (the flange z axis), tilted to see the tips."""
    view = np.array([0.12, 0.0, 1.0])
    view /= np.linalg.norm(view)
    x_cam = np.array([0.0, 1.0, 0.0])
    y_cam = np.cross(-view, x_cam)  # MuJoCo cameras look along -z
    return f'<camera name="{camera}" pos="-0.055 0 0.045" xyaxes="{_v(x_cam)} {_v(y_cam)}" fovy="85"/>'


def arm_body(prefix: str, base: np.ndarray, camera: str | None = None) -> str:
    """``<body>`` XML of one arm rooted at world pose ``base`` (4, 4); names start with ``prefix``.

    Angles are radians: the enclosing model needs ``<compiler angle="radian"/>``.
    """
    lk = {l.name: l for l in L.links()}
    joints = L.joints()

    def geoms(link: L.Link) -> list[str]:
        finger = link.name.startswith("finger")
        return [_geom_xml(g, f"{prefix}{link.name}_g{k}", link.mass / len(link.geoms), finger)
                for k, g in enumerate(link.geoms)]

    lines = [_body_open(prefix + "base_link", base).replace(' gravcomp="1"', ""), *geoms(lk["base_link"])]
    for j in joints[:6]:
        lines.append(_body_open(prefix + j.child, j.origin))
        lines.append(f'<joint name="{prefix}{j.name}" type="hinge" axis="0 0 1" range="{j.lower:.9g} {j.upper:.9g}" '
                     f'armature="{P.JOINT_ARMATURE}" frictionloss="{P.JOINT_FRICTION_LOSS}"/>')
        lines += geoms(lk[j.child])
    # now inside link6: sites, wrist camera, fingers
    lines.append(f'<site name="{prefix}flange" pos="0 0 0" size="0.005" group="5"/>')
    lines.append(f'<site name="{prefix}tip" pos="{_v(L.tip_offset()[:3, 3])}" size="0.005" group="5"/>')
    lines.append(f'<site name="{prefix}grasp" pos="{_v(L.grasp_offset()[:3, 3])}" size="0.005" group="5"/>')
    if camera:
        lines.append(_wrist_camera(prefix, camera))
    for j in joints[6:]:
        lines.append(_body_open(prefix + j.child, j.origin))
        lines.append(f'<joint name="{prefix}{j.name}" type="slide" axis="{_v(j.axis)}" range="{j.lower:.9g} {j.upper:.9g}" '
                     f'armature="{P.JOINT_ARMATURE}" damping="2"/>')
        lines += geoms(lk[j.child])
        lines.append("</body>")
    lines += ["</body>"] * 7  # link6..link1 and base
    return "\n".join(lines)


def arm_actuators(prefix: str) -> str:
    """Position actuators: six joints, then one per finger (each finger gets half the opening)."""
    out = []
    for j, g in zip(L.joints()[:6], P.JOINT_GAINS):
        out.append(f'<position name="{prefix}{j.name}" joint="{prefix}{j.name}" kp="{g.kp}" kv="{g.kv}" '
                   f'ctrlrange="{j.lower:.9g} {j.upper:.9g}" forcerange="{-g.force_range} {g.force_range}"/>')
    g = P.GRIPPER_GAINS
    for j in L.joints()[6:]:
        out.append(f'<position name="{prefix}{j.name}" joint="{prefix}{j.name}" kp="{g.kp}" kv="{g.kv}" '
                   f'ctrlrange="{j.lower:.9g} {j.upper:.9g}" forcerange="{-g.force_range} {g.force_range}"/>')
    return "\n".join(out)


def arm_mjcf(prefix: str = "", base: np.ndarray | None = None) -> str:
    """A stand-alone MJCF model of one arm on the floor (for tests and inspection)."""
    base = np.eye(4) if base is None else base
    return (f'<mujoco model="piper"><compiler angle="radian"/><option timestep="0.002" integrator="implicitfast"/>'
            f"<worldbody>{arm_body(prefix, base)}</worldbody><actuator>{arm_actuators(prefix)}</actuator></mujoco>")
