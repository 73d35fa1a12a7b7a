"""The key-expression layout: every key lives under ``streampi/<robot>/``.

``<robot>`` names the rig (``sim``, ``real``, ``lab-a``...): pointing a node at other arm keys is
only a matter of ``--robot``. Keys are written here once, as templates relative to the namespace;
node manifests (``nodes/node.py``) refer to them by name, and docs/ARCHITECTURE.md lists them
(a test checks the doc against this table).

Liveliness tokens live under ``streampi/<robot>/@alive/<node>``: the ``@`` chunk is verbatim in
Zenoh, so ``streampi/<robot>/**`` data subscriptions never see them.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from streampi.types import ARMS, CAMERAS

ROOT = "streampi"
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")  # one key chunk, no wildcards or '@'


@dataclass(frozen=True)
class KeySpec:
    """One key of the layout: template below ``streampi/<robot>/`` and what travels on it."""

    name: str
    template: str  # may contain {camera}, {arm} or {node}
    message: str  # message kind from nodes/messages.py ("" for liveliness tokens)
    doc: str
    queryable: bool = False  # request/response (session.get) rather than pub/sub


_SPECS = (
    KeySpec("image", "camera/{camera}/image", "image", "one camera frame (JPEG or raw RGB), 30 Hz"),
    KeySpec("arm_state", "arm/{arm}/state", "joint_state", "measured joints + gripper of one arm, >= 100 Hz"),
    KeySpec("arm_command", "arm/{arm}/command", "joint_command", "joint + gripper target for one arm, 200 Hz"),
    KeySpec("chunk", "policy/chunk", "chunk", "action chunk (H x 14) with its observation time"),
    KeySpec("cache_status", "policy/cache", "cache_status", "frames held in the policy's KV cache"),
    KeySpec("instruction", "policy/instruction", "instruction", "new language instruction for the policy"),
    KeySpec("cache_reset", "policy/reset", "cache_reset", "flush the policy's KV cache"),
    KeySpec("executor_status", "executor/status", "status", "executor state: chunk in use, watchdog, e-stop, counters"),
    KeySpec("estop", "estop", "estop", "engage (latched) or release the e-stop"),
    KeySpec("hold", "hold", "hold", "hold the arms where they are until released; not latched (task pauses)"),
    KeySpec("sim_reset", "sim/reset", "sim_reset", "queryable: reset the simulator to a task + seed", True),
    KeySpec("episode", "sim/episode", "episode", "episode result (success, steps, duration, the task's outcome: e.g. the cups touched)"),
    KeySpec("world", "sim/world", "world", "privileged world state for scripted experts (sim only)"),
    KeySpec("status", "status/{node}", "status", "heartbeat and counters of one node, 2 Hz"),
    KeySpec("alive", "@alive/{node}", "", "liveliness token of one running node"),
)
SPECS: dict[str, KeySpec] = {s.name: s for s in _SPECS}


def check_name(value: str, what: str = "name") -> str:
    """A robot / node / camera name must be one plain key chunk."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(f"invalid {what} {value!r}: use letters, digits, '_', '-', '.' (one key chunk)")
    return value


@dataclass(frozen=True)
class Keys:
    """Full key expressions for one robot namespace."""

    robot: str

    def __post_init__(self) -> None:
        check_name(self.robot, "robot")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot}"

    def key(self, name: str, **fields: str) -> str:
        """``key("image", camera="front")`` -> ``streampi/<robot>/camera/front/image``."""
        spec = SPECS[name]
        if "camera" in fields and fields["camera"] not in CAMERAS:
            raise ValueError(f"unknown camera {fields['camera']!r}; expected one of {CAMERAS}")
        if "arm" in fields and fields["arm"] not in ARMS:
            raise ValueError(f"unknown arm {fields['arm']!r}; expected one of {ARMS}")
        for k, v in fields.items():
            check_name(v, k)
        try:
            return f"{self.prefix}/{spec.template.format(**fields)}"
        except KeyError as e:
            raise ValueError(f"key {name!r} ({spec.template}) needs field {e.args[0]!r}") from None

    # Short-hands for the common keys.
    def image(self, camera: str) -> str:
        return self.key("image", camera=camera)

    def arm_state(self, arm: str) -> str:
        return self.key("arm_state", arm=arm)

    def arm_command(self, arm: str) -> str:
        return self.key("arm_command", arm=arm)

    def alive(self, node: str) -> str:
        return self.key("alive", node=node)

    def alive_all(self) -> str:
        return f"{self.prefix}/@alive/*"

    def status(self, node: str) -> str:
        return self.key("status", node=node)

    def node_of_alive(self, key: str) -> str:
        """Node name from a liveliness key ``streampi/<robot>/@alive/<node>``."""
        return str(key).rsplit("/", 1)[-1]


def expand(template: str) -> list[str]:
    """All concrete relative keys of a template (one per camera / arm); ``{node}`` is kept."""
    if "{camera}" in template:
        return [template.replace("{camera}", c) for c in CAMERAS]
    if "{arm}" in template:
        return [template.replace("{arm}", a) for a in ARMS]
    return [template]
