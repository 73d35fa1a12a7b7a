"""The executor node's episode restart, in one process over a real Zenoh router: a sim episode ends, the next
tick starts a fresh ChunkExecutor from the measured state, keeps the e-stop latched and the counters, and
shares the collision model instead of loading it again."""
import numpy as np

from nodes import messages as M
from nodes.executor import MANIFEST, ExecutorNode
from nodes.node import Node
from robot.executor import ExecutorConfig
from robot.piper.params import HOME_QPOS
from streampi.types import ARMS


def test_an_episode_end_restarts_the_executor_with_the_same_collision_model(router):
    node = Node(MANIFEST, robot="extest", connect=[router], heartbeat=False)
    try:
        en = ExecutorNode(node, ExecutorConfig())
        home = np.append(HOME_QPOS, 0.02).astype(np.float32)
        assert en.tick(0) is None  # no arm state yet
        for arm in ARMS:
            en.on_state(M.JointState(arm, 0.0, home))
        assert en.tick(1) is not None
        first, kin = en.executor, en.executor.kinematics
        assert kin is not None
        en.on_estop(M.EStop(True, 0.0, source="test", reason="hold"))
        en.on_episode(M.EpisodeResult("shell_game", 1, False, 10, 1.0, reason="timeout"))
        assert en.tick(2) is not None
        assert en.executor is not first and en.executor.kinematics is kin
        assert en.executor.estopped  # an e-stop outlives the episode
    finally:
        node.close()


def test_a_hold_outlives_an_episode_restart_and_its_release_reaches_the_new_executor(router):
    node = Node(MANIFEST, robot="extest", connect=[router], heartbeat=False)
    try:
        en = ExecutorNode(node, ExecutorConfig(check_collisions=False))
        home = np.append(HOME_QPOS, 0.02).astype(np.float32)
        for arm in ARMS:
            en.on_state(M.JointState(arm, 0.0, home))
        en.on_hold(M.Hold(True, 0.0, source="sim", reason="shell_game: not the robot's turn"))
        en.on_episode(M.EpisodeResult("shell_game", 1, True, 10, 1.0, reason="success"))
        first = en.executor
        assert en.tick(1) is not None and en.executor is not first
        assert en.executor.hold_reason == "sim: shell_game: not the robot's turn" and en.info()["hold"]
        assert en.info()["mode"] == "hold"
        en.on_hold(M.Hold(False, 0.1, source="sim"))
        assert en.executor.hold_reason is None and en.tick(2) is not None and not en.info()["hold"]
    finally:
        node.close()
